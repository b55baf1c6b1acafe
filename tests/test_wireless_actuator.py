"""Actuator policies: cache index arithmetic, exhausted cache, baselines B1/B2."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.wireless import ActuatorCache


def plan_at(t: int, nc: int, d: int, n: int = 1) -> np.ndarray:
    """Distinct planned actions: value 100 t + 10 k + j (+1000 per sim)."""
    k = np.arange(nc)[None, :, None]
    j = np.arange(d)[None, None, :]
    s = np.arange(n)[:, None, None]
    return (100.0 * t + 10.0 * k + j + 1000.0 * s).astype(float)


def run(policy: str, delivered: list[bool], nc: int = 3, d: int = 2) -> list[np.ndarray]:
    act = ActuatorCache(policy, n_sims=1, horizon_nc=nc, control_dim=d)
    return [act.apply(plan_at(t, nc, d), np.array([ok]))[0] for t, ok in enumerate(delivered)]


def test_cache_index_arithmetic_and_exhaustion() -> None:
    nc = 3
    delivered = [False, True, False, False, False, False, True, False]
    u = run("cache", delivered, nc=nc)
    np.testing.assert_array_equal(u[0], [0, 0])  # empty cache before any delivery
    np.testing.assert_array_equal(u[1], plan_at(1, nc, 2)[0, 0])  # delivered: planned[0]
    np.testing.assert_array_equal(u[2], plan_at(1, nc, 2)[0, 1])  # t - t' = 1
    np.testing.assert_array_equal(u[3], plan_at(1, nc, 2)[0, 2])  # t - t' = 2 = N_c - 1
    np.testing.assert_array_equal(u[4], [0, 0])  # t - t' = 3 = N_c: exhausted
    np.testing.assert_array_equal(u[5], [0, 0])
    np.testing.assert_array_equal(u[6], plan_at(6, nc, 2)[0, 0])
    np.testing.assert_array_equal(u[7], plan_at(6, nc, 2)[0, 1])


def test_b1_zero_on_failure() -> None:
    u = run("b1", [True, False, True, False])
    np.testing.assert_array_equal(u[0], plan_at(0, 3, 2)[0, 0])
    np.testing.assert_array_equal(u[1], [0, 0])
    np.testing.assert_array_equal(u[2], plan_at(2, 3, 2)[0, 0])
    np.testing.assert_array_equal(u[3], [0, 0])


def test_b2_repeats_last_received() -> None:
    u = run("b2", [False, True, False, False, True, False])
    np.testing.assert_array_equal(u[0], [0, 0])
    for t in (1, 2, 3):
        np.testing.assert_array_equal(u[t], plan_at(1, 3, 2)[0, 0])
    for t in (4, 5):
        np.testing.assert_array_equal(u[t], plan_at(4, 3, 2)[0, 0])


def test_vectorised_matches_single() -> None:
    rng = np.random.default_rng(0)
    n, nc, d, steps = 6, 4, 2, 30
    ok = rng.random((steps, n)) < 0.4
    for policy in ("cache", "b1", "b2"):
        batch = ActuatorCache(policy, n, nc, d)
        singles = [ActuatorCache(policy, 1, nc, d) for _ in range(n)]
        for t in range(steps):
            planned = plan_at(t, nc, d, n)
            ub = batch.apply(planned, ok[t])
            for i in range(n):
                np.testing.assert_array_equal(ub[i], singles[i].apply(planned[i : i + 1], ok[t, i : i + 1])[0])


def test_rejects_bad_input() -> None:
    with pytest.raises(ConfigError, match="cache, b1, b2"):
        ActuatorCache("hold", 1, 3, 2)
    with pytest.raises(ConfigError, match="horizon_nc"):
        ActuatorCache("cache", 1, 0, 2)
    act = ActuatorCache("cache", 2, 3, 1)
    with pytest.raises(ConfigError, match="planned"):
        act.apply(np.zeros((2, 2, 1)), np.array([True, True]))
    with pytest.raises(ConfigError, match="delivered"):
        act.apply(np.zeros((2, 3, 1)), np.array([1, 0]))
    assert act.step_index == 0
