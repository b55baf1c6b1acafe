"""The loop's speed paths give today's values: the physics overlapped in a thread, the
trace allocated unfilled, the tail cost read from the last finite state only, the
randomness read step by step from step-major blocks, one SC energy for all simulations."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation, stepper
from wncs_mj.loop.stepper import _last_finite_state
from wncs_mj.loop.trace import HELD, TRACE_FIELDS, Trace
from wncs_mj.wireless import Sensor, SensorConfig
from wncs_mj.wireless.link import StepColumns, fading_ok


def test_overlapped_physics_gives_the_sequential_traces(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = EvaluationConfig(methods=("oracle",), sims=5, steps=40)
    runs = {}
    for on in (False, True):
        monkeypatch.setattr(stepper, "OVERLAP_PHYSICS", on)
        runs[on] = run_evaluation(prepare_evaluation(cfg), progress=False).traces["oracle"]
    for k, a in runs[False].as_dict().items():
        assert np.array_equal(a, getattr(runs[True], k), equal_nan=a.dtype.kind == "f"), k


def test_last_finite_state_near_and_far() -> None:
    x = np.zeros((4, 31, 2))
    x[0, 20:] = np.nan          # diverged at 20 by turning NaN: last finite 19 (near)
    x[1, 3:] = np.inf           # last finite 2, 17 steps before upto = 19 (the full scan)
    x[2] = np.nan               # never finite: -1
    x[3, 25, 0] = 1e9           # diverged by the bound, itself finite: upto
    upto = np.array([20, 19, 30, 25])
    got = _last_finite_state(x, np.arange(4), upto)
    assert got.tolist() == [19, 2, -1, 25]


def test_stored_trace_pads_and_slices_to_the_masked_and_held_values() -> None:
    rng = np.random.default_rng(0)
    full = Trace.empty(3, 9, 2, 1)
    for name in TRACE_FIELDS:  # every simulation frozen from step 4 on: steps 4.. masked or held
        a = getattr(full, name)
        if a.ndim > 1:
            a[:, :5 if name in HELD else 4] = rng.integers(0, 3, a[:, :5 if name in HELD else 4].shape)
            if name in HELD:
                a[:, 5:] = a[:, 4:5]
    full.diverged_at[:] = [2, 4, 3]
    stored = full.resized(4, horizon_steps=9)
    assert (stored.steps, stored.stored_steps, stored.x_true.shape, stored.aoi.shape) == (9, 4, (3, 5, 2), (3, 4))
    assert stored.ran_mask().shape == (3, 4) and stored.steps_run().tolist() == [2, 4, 3]
    padded = stored.padded()
    assert padded.horizon_steps is None and padded.stored_steps == 9
    for name in TRACE_FIELDS:
        a, b = getattr(full, name), getattr(padded, name)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
        for start, stop in ((0, 9), (2, 6), (5, 9), (7, 7)):
            got, want = stored.slice_steps(start, stop)[name], full.slice_steps(start, stop)[name]
            assert np.array_equal(got, want, equal_nan=a.dtype.kind == "f"), (name, start, stop)
    assert stored.padded(6).stored_steps == 6 and stored.padded(6).steps == 9
    with pytest.raises(ValueError, match="padded"):
        stored.padded(3)
    with pytest.raises(ValueError, match="horizon_steps"):
        full.resized(9, horizon_steps=5)


def test_step_columns_hand_out_each_steps_column_in_and_out_of_order() -> None:
    rng = np.random.default_rng(3)
    values = rng.standard_normal((5, 23, 3))
    cols = StepColumns(values, chunk=4)
    # in order (across block edges and into the short last block), then jumps back and on
    for t in list(range(23)) + [2, 17, 18, 0, 22]:
        assert np.array_equal(cols[t], values[:, t]), t
    gains = rng.random((4, 9))
    ok = StepColumns(gains, lambda g: fading_ok(2.0, g, 1.0), chunk=3)
    for t in range(9):
        assert np.array_equal(ok[t], fading_ok(2.0, gains[:, t], 1.0)), t


def test_sensor_takes_one_energy_for_all_as_a_broadcast_array() -> None:
    a = np.array([True, False, True])
    gamma = np.array([1.0, 0.5, 1.0])
    one, many = Sensor(SensorConfig(), 3), Sensor(SensorConfig(), 3)
    one.step(a, a, gamma, np.float64(0.25))
    many.step(a, a, gamma, np.full(3, 0.25))
    for name in ("battery_j", "aoi", "queue"):
        assert np.array_equal(getattr(one, name), getattr(many, name)), name
    with pytest.raises(ConfigError, match="sc_power_w has non-finite"):
        one.step(a, a, gamma, np.float64(np.nan))
    with pytest.raises(ConfigError, match="battery cannot pay"):
        one.step(a, a, gamma, 5.0)
