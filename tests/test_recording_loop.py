"""RunRecorder on the real closed loop: the file equals the evaluation's traces."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from rerun.chunk import RrdReader

from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.plants import load_plant
from wncs_mj.recording import RunRecorder


def scalar_series(path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    steps, values = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in RrdReader(path).stream():
            if chunk.entity_path != entity or chunk.is_static:
                continue
            rb = chunk.to_record_batch()
            steps += rb.column("step").to_pylist()
            values += [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
    order = np.argsort(steps)
    return np.asarray(steps)[order], np.asarray(values)[order]


def test_recording_of_a_real_evaluation_equals_its_traces(tmp_path):
    plant = load_plant("double_pendulum_cubic")
    config = EvaluationConfig(plant="double_pendulum_cubic", methods=("oracle",), sims=3, steps=70, seed=5)
    path = tmp_path / "eval.rrd"
    setup = prepare_evaluation(config, plant=plant)
    rec = RunRecorder(path, setup, (0, 2))
    try:
        result = run_evaluation(setup, on_block=rec.on_block, block_steps=30, progress=False)
    finally:
        rec.close()
    trace = result.traces["oracle"]
    for k in (0, 2):
        root = f"/oracle/sim_{k}"
        for key, entity in (("cost", "cost/J"), ("aoi", "sensor/aoi"), ("queue", "scheduler/queue"),
                            ("scheduled", "comms/scheduled"), ("error_true", "error/true")):
            steps, values = scalar_series(path, f"{root}/{entity}")
            np.testing.assert_array_equal(steps, np.arange(config.steps))
            np.testing.assert_array_equal(values, np.asarray(getattr(trace, key), float)[k, : config.steps])
        for j, name in enumerate(plant.state_names):
            _, values = scalar_series(path, f"{root}/state/{name}/true")
            np.testing.assert_array_equal(values, trace.x_true[k, : config.steps, j])
        steps, delta = scalar_series(path, f"{root}/error/delta")
        assert np.all(delta == pytest.approx(config.delta))
