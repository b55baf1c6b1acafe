"""The loop's speed paths give today's values: the physics overlapped in a thread, the
trace allocated unfilled, the tail cost read from the last finite state only, the
randomness read step by step from step-major blocks, one SC energy for all simulations."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation, stepper
from wncs_mj.loop.stepper import _last_finite_state
from wncs_mj.loop.trace import MASKED, Trace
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


def test_unfilled_trace_is_completed_by_mask_steps() -> None:
    tr = Trace.empty(3, 6, 2, 1, prefilled=False)
    ref = Trace.empty(3, 6, 2, 1)
    tr.mask_steps(0, 6)
    for name in MASKED:
        a, b = getattr(tr, name), getattr(ref, name)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name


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
