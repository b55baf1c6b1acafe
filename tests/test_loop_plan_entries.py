"""The loop asks a prefix-stable controller only for the plan entries an actuator can apply.

``ActuatorCache.entries_read`` is checked against hand-counted arrivals; the loop's traces
with the shortened plans are checked equal, bit for bit in every field, to the loop asking
for all N_c entries (a wrapper that hides ``plans_prefix_stable``), on links that lose
commands (so later entries are applied), for the oracle and a shipped latent-LQR model,
under each actuator policy and with CA delays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.loop.trace import TRACE_FIELDS, Trace
from wncs_mj.wireless import ActuatorCache


def test_entries_read_counts_the_lost_packets_after_each_arrival() -> None:
    arrivals = np.array([[1, 0, 0, 1, 1, 0, 0, 0, 0, 1],
                         [1, 1, 1, 1, 1, 1, 1, 1, 1, 0]], dtype=bool)
    act = ActuatorCache("cache", 2, 4, 1)
    # row 0: t=0 then 2 lost -> 3; t=3 -> 1; t=4 then 4 lost, capped at N_c = 4; t=9 last -> 1
    # row 1: 1 everywhere but t=8, followed by the lost t=9 -> 2
    assert act.entries_read(arrivals, 10).tolist() == [3, 1, 1, 1, 4, 1, 1, 1, 2, 1]
    for policy in ("b1", "b2"):
        assert ActuatorCache(policy, 2, 4, 1).entries_read(arrivals, 10).tolist() == [1] * 10
    assert act.entries_read(None, 5).tolist() == [4] * 5  # delays: every entry may be read
    # many rows (chunked): the maximum over all of them
    many = np.ones((3000, 6), dtype=bool)
    many[2500, 2:] = False
    assert ActuatorCache("cache", 3000, 10, 1).entries_read(many, 6).tolist() == [1, 5, 1, 1, 1, 1]


def _entries_by_hand(ok: np.ndarray, nc: int) -> list[int]:
    """Per step, the most entries any row's actuator applies from the packet sent then."""
    n, T = ok.shape
    out = [1] * T
    for i in range(n):
        for t in range(T):
            if ok[i, t]:
                k = 1
                while k < nc and t + k < T and not ok[i, t + k]:
                    k += 1
                out[t] = max(out[t], k)
    return out


@pytest.mark.parametrize("seed", range(20))
def test_entries_read_equals_a_step_by_step_count(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ok = rng.random((7, 30)) > rng.random()
    assert ActuatorCache("cache", 7, 4, 1).entries_read(ok, 30).tolist() == _entries_by_hand(ok, 4)


class FullPlans:
    """The controller with ``plans_prefix_stable`` hidden: the loop asks it for N_c."""

    plans_prefix_stable = False

    def __init__(self, inner) -> None:
        self._inner, self.asked = inner, []

    def __getattr__(self, name: str):
        return getattr(self._inner, name)

    def plan(self, horizon: int) -> np.ndarray:
        self.asked.append(horizon)
        return self._inner.plan(horizon)


class Counting(FullPlans):
    plans_prefix_stable = True


def _run(cfg: EvaluationConfig, wrapper: type) -> tuple[Trace, list[int]]:
    setup = prepare_evaluation(cfg)
    m = cfg.methods[0]
    ctrl = wrapper(setup.controllers[m])
    setup = dataclasses.replace(setup, controllers={m: ctrl})
    return run_evaluation(setup, progress=False).traces[m], ctrl.asked


CASES = {
    "oracle_cache": dict(methods=("oracle",)),
    "oracle_cache_past_chunks": dict(methods=("oracle",), steps=150),  # entries worked out 64 steps at a time
    "oracle_b1": dict(methods=("oracle",), actuator="b1"),
    "oracle_b2": dict(methods=("oracle",), actuator="b2"),
    "oracle_perfect_forced": dict(methods=("oracle",), perfect_comms=True, force_ca_failures=4,
                                  ca_failure_start=5),
    "oracle_ca_delay": dict(methods=("oracle",), ca_delay_steps="uniform(0, 2)"),
    "proposed_cache": dict(methods=("proposed",)),
    "dkac_cache": dict(methods=("dkac",), plant="double_pendulum_cubic", clip="monotone"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_shortened_plans_leave_every_trace_value_bit_identical(name: str) -> None:
    if "oracle" not in name:
        pytest.importorskip("torch")
    settings = dict(plant="double_pendulum_tanh", sims=6, steps=40, seed=3, outage=0.3)
    settings.update(CASES[name])
    cfg = EvaluationConfig(**settings)
    full, asked_full = _run(cfg, FullPlans)
    short, asked = _run(cfg, Counting)
    assert set(asked_full) == {cfg.nc}
    assert full.horizon_steps == short.horizon_steps
    for name in TRACE_FIELDS:
        a, b = getattr(full, name), getattr(short, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    ran = int(full.steps_run().max())
    assert len(asked) == ran
    if cfg.ca_delay_steps != "0":
        assert set(asked) == {cfg.nc}  # a late packet may be read at any entry
    elif cfg.actuator != "cache":
        assert set(asked) == {1}
    else:  # lost commands make the actuator read later entries of some packets
        assert 1 in asked and max(asked) > 1 and sum(asked) < cfg.nc * len(asked)
    applied = np.isfinite(short.u_applied)
    assert applied[short.ran_mask()].all()  # no NaN entry of a packet was ever applied
