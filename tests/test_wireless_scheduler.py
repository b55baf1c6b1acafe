"""Lyapunov scheduler: exact vectorised solver against brute force and the cvxpy relaxation.

What the property test compares (see the scheduler module docstring): the relaxed
problem's feasible a form an interval containing every binary-feasible a, and its
objective is linear, so
- where the relaxed optimum a* is binary (|a*| or |a* - 1| <= 1e-6): the exact a equals
  round(a*) and the objectives agree within 1e-6 (and Gamma too unless V = Q);
- where a* is fractional (a constraint cuts [0, 1]): exact objective >= relaxed - 1e-6
  and the exact a is the one feasible binary end point (or the flagged fallback);
  a fractional a* with nothing cutting [0, 1] only happens on a flat face of the
  objective, and then the objectives agree within 1e-6;
- where the relaxation is infeasible: the exact solver flags the instance infeasible.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.koopman.error_model import PredictionErrorModel, polynomial_exponents
from wncs_mj.wireless import LyapunovScheduler, SchedulerConfig, Sensor, SensorConfig, error_constraint_coefficients

V, DELTA = 10.0, 0.3


def objective(a: np.ndarray, g: np.ndarray, q, pb, beta, p_sc, p_s) -> np.ndarray:
    return V * g + q * (a - g) - pb * (a * p_sc + p_s) + beta * (1 - a)


def random_models(rng: np.random.Generator, degree: int, n: int) -> list[PredictionErrorModel]:
    exps = polynomial_exponents(degree)
    out = []
    for _ in range(n):
        c = []
        for i, j in exps:
            base = {(1, 0): 0.02, (0, 1): 0.01, (2, 0): 0.01, (0, 2): 5e-4, (1, 1): 2e-3}.get((i, j), 2e-5)
            sign = rng.choice([-1.0, 1.0]) if (i, j) in ((0, 2), (0, 3)) else 1.0
            c.append(sign * base * rng.uniform(0.3, 2.0))
        out.append(PredictionErrorModel(degree, tuple(c)))
    return out


def random_instances(rng: np.random.Generator, n: int, models: list[PredictionErrorModel]):
    q = rng.uniform(0, 20, n)
    pb = rng.uniform(0, 1, n)
    beta = rng.integers(1, 31, n).astype(float)
    p_sc = pb * rng.uniform(0, 1.4, n)
    p_s = rng.uniform(0, 1e-3, n)
    r = rng.uniform(0, 3, n)
    which = np.arange(n) % len(models)
    err = np.array([models[w].predict(r[i : i + 1], beta[i : i + 1] + 1)[0] for i, w in enumerate(which)])
    return q, pb, beta, p_sc, p_s, r, which, err


def test_exact_against_brute_force_grid() -> None:
    rng = np.random.default_rng(0)
    n = 5000
    models = random_models(rng, 2, 10)
    q, pb, beta, p_sc, p_s, r, which, err = random_instances(rng, n, models)
    sched = LyapunovScheduler(SchedulerConfig(V=V, delta=DELTA))
    dec = sched.schedule(q, pb, beta, p_sc, p_s, err)
    assert dec.a.dtype == np.bool_ and dec.a.shape == (n,)
    assert np.all(dec.gamma >= dec.a) and np.all(dec.gamma <= 1)
    np.testing.assert_allclose(dec.objective, objective(dec.a, dec.gamma, q, pb, beta, p_sc, p_s), atol=1e-12)
    grid = np.linspace(0, 1, 101)
    best = np.full(n, np.inf)
    for a in (0.0, 1.0):
        feas = (err <= DELTA) if a == 0 else (p_sc <= pb)
        for g in grid[grid >= a]:
            f = objective(a, g, q, pb, beta, p_sc, p_s)
            best = np.where(feas, np.minimum(best, f), best)
    ok = ~dec.infeasible
    np.testing.assert_allclose(dec.objective[ok], best[ok], atol=1e-9)
    # constraints hold wherever feasible; no unaffordable transmission ever
    assert np.all(~dec.a | (p_sc <= pb))
    assert np.all(dec.a[ok] | (err[ok] <= DELTA))
    assert np.array_equal(dec.infeasible, (err > DELTA) & (p_sc > pb))
    assert 0.05 < dec.a.mean() < 0.95 and dec.infeasible.any()


def test_ties_and_fallback() -> None:
    sched = LyapunovScheduler(SchedulerConfig(V=10.0, delta=0.3))
    # f0 = beta - pb ps = 5, f1 = V - pb(p_sc + p_s) = 5 -> tie -> a = 0; V = Q -> smaller Gamma
    dec = sched.schedule(np.array([10.0]), np.array([1.0]), np.array([5.0]), 5.0, 0.0, np.array([0.0]))
    assert not dec.a[0] and dec.gamma[0] == 0.0 and dec.objective[0] == pytest.approx(5.0)
    # error too large, battery too small: fallback a = 0, flagged
    dec = sched.schedule(np.array([0.0]), np.array([0.01]), np.array([3.0]), 0.02, 0.0, np.array([1.0]))
    assert not dec.a[0] and dec.infeasible[0]
    # unknown (infinite) error forces a transmission when affordable
    dec = sched.schedule(np.array([0.0]), np.array([1.0]), np.array([1.0]), 0.1, 0.0, np.array([np.inf]))
    assert dec.a[0] and dec.gamma[0] == 1.0 and not dec.infeasible[0]
    # a large queue makes skipping (Gamma = 1 serves it) cheaper than sending
    dec = sched.schedule(np.array([30.0]), np.array([1.0]), np.array([12.0]), 0.1, 0.0, np.array([0.0]))
    assert not dec.a[0] and dec.gamma[0] == 1.0


def _transmission_steps(V: float, p_sc: float, steps: int) -> np.ndarray:
    """Steps at which the scheduler sends, perfect link, error bound never binding."""
    sched = LyapunovScheduler(SchedulerConfig(V=V, delta=DELTA))
    sensor = Sensor(SensorConfig(battery_j=1.0, sensing_j=1e-5), 1)
    sent = []
    for t in range(steps):
        dec = sched.schedule(sensor.queue, sensor.battery_j, sensor.aoi, p_sc, 1e-5, np.zeros(1))
        sensor.step(dec.a, dec.a, dec.gamma, p_sc)
        if dec.a[0]:
            sent.append(t)
    return np.asarray(sent)


def test_period_does_not_depend_on_sc_power() -> None:
    # at beta_{t-1} = V the two objectives differ by p_b p_SC only (1e-12 J and up here);
    # an exact comparison sends then, for every p_SC: the period is V steps
    for p_sc in np.geomspace(1e-12, 1e-2, 21):
        sent = _transmission_steps(20.0, float(p_sc), 400)
        assert sent.size >= 19
        np.testing.assert_array_equal(np.diff(sent), 20, err_msg=f"p_SC = {p_sc:.1e}")


def test_tie_is_decided_by_the_smallest_term() -> None:
    sched = LyapunovScheduler(SchedulerConfig(V=20.0, delta=DELTA))
    one = np.ones(1)
    # beta_{t-1} = V: f0 - f1 = p_b p_SC = 1e-15 > 0 -> send; the old relative tolerance called it a tie
    assert sched.schedule(np.zeros(1), 1e-3 * one, 20.0 * one, 1e-12, 1e-5, np.zeros(1)).a[0]
    # no energy term: an exact tie, skip
    assert not sched.schedule(np.zeros(1), one, 20.0 * one, 0.0, 1e-5, np.zeros(1)).a[0]
    # beta_{t-1} = V - 1: skipping is cheaper by 1 - p_b p_SC
    assert not sched.schedule(np.zeros(1), one, 19.0 * one, 1e-2, 1e-5, np.zeros(1)).a[0]


def test_quadratic_coefficients_match_substitution() -> None:
    rng = np.random.default_rng(4)
    for m in random_models(rng, 2, 20):
        r, beta = rng.uniform(0, 3), float(rng.integers(1, 30))
        c1, c2, c3 = error_constraint_coefficients(m, r, beta, DELTA)
        poly = lambda b: float((m.features(np.array([r]), np.array([b])) @ np.array(m.coefficients))[0])  # noqa: E731
        g1 = poly(1.0) - DELTA
        for a in (0.0, 0.3, 0.7, 1.0):
            expect = poly(1 + (1 - a) * beta) - DELTA - a * max(0.0, g1)
            assert c1 * a * a + c2 * a + c3 == pytest.approx(expect, abs=1e-12)


def _compare(degree: int, n: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    models = random_models(rng, degree, 25)
    q, pb, beta, p_sc, p_s, r, which, err = random_instances(rng, n, models)
    sched = LyapunovScheduler(SchedulerConfig(V=V, delta=DELTA))
    dec = sched.schedule(q, pb, beta, p_sc, p_s, err)
    counts = {"binary": 0, "fractional": 0, "flat": 0, "infeasible": 0, "sdp": 0}
    for i in range(n):
        m = models[which[i]]
        c1, *_ = error_constraint_coefficients(m, r[i], beta[i], DELTA)
        counts["sdp"] += c1 < 0
        rel = sched.schedule_cvxpy(q[i], pb[i], beta[i], p_sc[i], p_s[i], r[i], m)
        if rel.status not in ("optimal", "optimal_inaccurate"):
            counts["infeasible"] += 1
            assert dec.infeasible[i], (i, rel)
            continue
        assert dec.infeasible[i] or dec.objective[i] >= rel.objective - 1e-6, (i, rel, dec.objective[i])
        f0 = np.minimum(V - q[i], 0) + beta[i] - pb[i] * p_s[i]
        f1 = V - pb[i] * (p_sc[i] + p_s[i])
        if min(abs(rel.a), abs(rel.a - 1)) <= 1e-6:
            counts["binary"] += 1
            if abs(f0 - f1) > 1e-6:  # exact ties are resolved by rule, not by the solver
                assert dec.a[i] == (rel.a > 0.5), (i, rel, dec.a[i])
            assert abs(dec.objective[i] - rel.objective) <= 1e-6, (i, rel, dec.objective[i])
            if abs(V - q[i]) > 1e-6 and abs(f0 - f1) > 1e-6:
                assert abs(dec.gamma[i] - rel.gamma) <= 1e-5
        else:
            ok0, ok1 = err[i] <= DELTA, p_sc[i] <= pb[i]
            if ok0 and ok1:
                # nothing cuts [0, 1]: a fractional a* only on a flat face of the
                # objective, whose value then equals the binary optimum
                counts["flat"] += 1
                assert abs(dec.objective[i] - rel.objective) <= 1e-6, (i, rel, dec.objective[i])
                continue
            counts["fractional"] += 1
            if not dec.infeasible[i]:
                assert dec.a[i] == ok1  # the one feasible binary end point
    return counts


def test_exact_matches_cvxpy_degree2() -> None:
    n = int(os.environ.get("WNCS_SCHEDULER_INSTANCES", "10000"))
    counts = _compare(2, n, seed=11)
    assert counts["binary"] >= 0.6 * n and counts["sdp"] >= 0.2 * n
    assert counts["fractional"] > 0 and counts["infeasible"] > 0


@pytest.mark.parametrize("degree", [1, 3])
def test_exact_matches_cvxpy_other_degrees(degree: int) -> None:
    counts = _compare(degree, 500, seed=20 + degree)
    assert counts["binary"] >= 300


def test_rejects_bad_input() -> None:
    with pytest.raises(ConfigError, match="delta"):
        SchedulerConfig(delta=0.0)
    with pytest.raises(ConfigError, match="V"):
        SchedulerConfig(V=-1.0)
    s = LyapunovScheduler(SchedulerConfig())
    with pytest.raises(ConfigError, match="battery_j"):
        s.schedule(np.zeros(3), np.array([1.0, -1.0, 1.0]), np.ones(3), 0.1, 0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="aoi_prev"):
        s.schedule(np.zeros(3), np.ones(3), np.ones(2), 0.1, 0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="error_if_skip"):
        s.schedule(np.zeros(1), np.ones(1), np.ones(1), 0.1, 0.0, np.array([np.nan]))
    with pytest.raises(ConfigError, match="error_if_skip"):
        s.schedule(np.zeros(2), np.ones(2), np.ones(2), 0.1, 0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="queue"):
        s.schedule(-np.ones(2), np.ones(2), np.ones(2), 0.1, 0.0, np.zeros(2))


def test_wireless_loop_keeps_the_error_bound() -> None:
    """Scheduler + sensor + channel over many steps: E_hat(beta) <= delta is kept.

    E_hat = 0.01 beta (degree 1) and delta = 0.1 allow skipping only while
    beta_{t-1} + 1 <= 10. With a reliable link (outage 1e-9) the AoI therefore never
    exceeds 10; the battery never goes negative and pays every transmission; the queue
    stays bounded (Q <= V + 1: above V the objective prefers Gamma = 1).
    """
    from wncs_mj.wireless import RicianChannel, RicianChannelConfig, Sensor, SensorConfig

    rng = np.random.default_rng(7)
    n, steps = 200, 400
    model = PredictionErrorModel(1, (0.0, 0.01))
    ch = RicianChannel(RicianChannelConfig(outage_threshold=1e-9))
    p_sc = ch.least_power_w()
    sensor = Sensor(SensorConfig(battery_j=1.0, sensing_j=1e-5), n)
    sched = LyapunovScheduler(SchedulerConfig(V=10.0, delta=0.1))
    sent = 0
    for _ in range(steps):
        err = model.predict(rng.uniform(0, 2, n), sensor.aoi + 1)
        dec = sched.schedule(sensor.queue, sensor.battery_j, sensor.aoi, p_sc, 1e-5, err)
        assert not dec.infeasible.any()
        delivered = dec.a & ch.transmit(rng, np.where(dec.a, p_sc, 0.0))
        sensor.step(dec.a, delivered, dec.gamma, p_sc)
        sent += dec.a.sum()
        assert sensor.aoi.max() <= 10
        assert np.all(sensor.queue <= 11.0) and np.all(sensor.battery_j >= 0)
    assert 0 < sent / (n * steps) < 0.5  # it does skip: sending every step is not optimal

    # a battery that cannot pay: the error bound becomes infeasible and is flagged
    poor = Sensor(SensorConfig(battery_j=1e-3, sensing_j=0.0), n)
    flagged = False
    for _ in range(30):
        err = model.predict(np.ones(n), poor.aoi + 1)
        dec = sched.schedule(poor.queue, poor.battery_j, poor.aoi, 4e-4, 0.0, err)
        flagged |= bool(dec.infeasible.any())
        poor.step(dec.a, dec.a.copy(), dec.gamma, 4e-4)
        assert np.all(poor.battery_j >= 0)
    assert flagged and poor.aoi.max() > 10


@pytest.mark.parametrize("outage", [1e-4, 1e-3, 1e-2, 1e-1, 0.3])
def test_the_scheduler_with_independent_losses_matches_the_slack_bound_closed_form(outage: float) -> None:
    """Table stat_no_of_a's setting (V = 20, a slack error bound, a 1 J battery, the tiny
    SC power): the exact scheduler sends once beta reaches V and every step until a
    packet arrives, so transmissions per 1000 steps and the AoI before a delivery are
    :func:`slack_bound_prediction`'s (renewal-reward), whatever the outage -- about 50 to
    55 over the paper's thresholds, not its 50 to 454."""
    from wncs_mj.wireless.scheduler import slack_bound_prediction

    n, T, V, p_sc = 4000, 5000, 20.0, 3.4e-8
    rng = np.random.default_rng(11)
    sched = LyapunovScheduler(SchedulerConfig(V=V, delta=0.3))
    q, battery, aoi = np.zeros(n), np.ones(n), np.ones(n)
    sends, peaks = np.zeros(n), []
    for _ in range(T):
        dec = sched.schedule(q, battery, aoi, p_sc, 0.0, np.zeros(n))
        delivered = dec.a & (rng.random(n) >= outage)
        peaks.append(aoi[delivered])
        sends += dec.a
        aoi = np.where(delivered, 1.0, aoi + 1.0)
        q = np.maximum(q - dec.gamma, 0.0) + dec.a
        assert q.max() <= 1.0  # the queue never exceeds 1: it drops out of the choice
    pred = slack_bound_prediction(V, outage, battery_times_power=1.0 * p_sc)
    rate = 1000.0 * sends / T
    se = rate.std(ddof=1) / np.sqrt(n)
    assert abs(rate.mean() - 1000.0 * pred.sends_per_step) < 4 * se + 0.2  # 0.2: the first period's edge
    peak = np.concatenate(peaks)
    assert peak.mean() == pytest.approx(pred.peak_aoi_mean, abs=4 * peak.std() / np.sqrt(peak.size) + 1e-9)
    assert peak.var() == pytest.approx(pred.peak_aoi_var, rel=0.1, abs=1e-3)
