"""The shared-channel recording: every loop's plant and the channel's grants, read back
with rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from wncs_apps.cli import main
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig
from wncs_mj.loop.multi_loop import MultiLoopConfig, parse_loops, prepare_multi_loop, run_multi_loop
from wncs_mj.recording import summarize_recording
from wncs_mj.recording.multi_loop import record_multi_loop


def _scenario():
    cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*2,double_pendulum_tanh:oracle"),
                          evaluation=EvaluationConfig(sims=3, steps=25, outage=0.1), channels=1)
    setup = prepare_multi_loop(cfg)
    return setup, run_multi_loop(setup, progress=False)


def _columns(path: Path, entity: str) -> np.ndarray:
    reader = RrdReader(path)
    store = reader.recordings()[0]
    values = []
    for chunk in reader.stream(store=store):
        if chunk.entity_path == entity and not chunk.is_static:
            rb = chunk.to_record_batch()
            name = next(n for n in rb.schema.names if n.endswith("Scalars:scalars"))
            values += [v[0] for v in rb.column(name).to_pylist()]
    return np.asarray(values)


def test_recording_holds_every_loop_and_the_grants(tmp_path: Path) -> None:
    setup, result = _scenario()
    path = record_multi_loop(tmp_path / "shared.rrd", setup, result, sim_ids=(0, 2))
    summary = summarize_recording(path)
    assert summary.complete
    assert summary.methods == {"channel": (0, 2), "loop0": (0, 2), "loop1": (0, 2), "loop2": (0, 2)}
    assert summary.steps == (0, 24)
    for k in range(3):
        granted = _columns(path, f"/loop{k}/sim_2/channel/granted")
        assert np.array_equal(granted, k + 0.8 * result.grants[2, :, k])
    used = _columns(path, "/channel/sim_0/used")
    assert np.array_equal(used, result.grants[0].sum(axis=1)) and used.max() <= 1


def test_collisions_are_drawn_on_the_grants_timeline(tmp_path: Path) -> None:
    cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*4"), mac="slotted-aloha", channels=1,
                          evaluation=EvaluationConfig(sims=2, steps=30, outage=0.1, delta=0.02))
    setup = prepare_multi_loop(cfg)
    result = run_multi_loop(setup, progress=False)
    assert result.collided is not None and result.collided[1].any()
    path = record_multi_loop(tmp_path / "aloha.rrd", setup, result, sim_ids=(1,))
    for k in range(4):
        hit = _columns(path, f"/loop{k}/sim_1/channel/collided")
        assert hit.size == result.collided[1, :, k].sum()  # one cross per collided step
        assert np.all(hit == k + 0.8)  # on the loop's raised (sent) lane


def test_evaluate_records_a_scenario_and_refuses_bad_sims(tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    rc = main(["evaluate", "--loops", "cartpole:oracle,cartpole:oracle", "--sims", "2", "--steps", "10",
               "--record", str(out), "--record-sims", "2", "--no-progress"])
    assert rc == 0 and summarize_recording(out).methods["loop1"] == (0, 1)
    setup, result = _scenario()
    with pytest.raises(ConfigError, match="sim_ids"):
        record_multi_loop(tmp_path / "y.rrd", setup, result, sim_ids=(5,))
    assert not (tmp_path / "y.rrd").exists()


def test_replay_lists_loops_in_order_with_their_plants() -> None:
    from wncs_mj.recording.reader import _loop_plants, _natural

    names = ["loop10", "channel", "loop2", "loop0", "loop1"]
    assert sorted(names, key=_natural) == ["channel", "loop0", "loop1", "loop2", "loop10"]
    table = "| loop | plant file | sha256 |\n|---|---|---|\n| 0 cartpole:proposed | `a` | `b` |\n" \
            "| 10 double_pendulum_cubic:oracle | `c` | `d` |"
    assert _loop_plants(table) == {"loop0": "cartpole:proposed", "loop10": "double_pendulum_cubic:oracle"}
