"""The loop's speed paths give today's values: the physics overlapped in a thread, the
trace allocated unfilled, the tail cost read from the last finite state only."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation, stepper
from wncs_mj.loop.stepper import _last_finite_state
from wncs_mj.loop.trace import MASKED, Trace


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
