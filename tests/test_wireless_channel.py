"""Rician channel: Monte-Carlo outage against the Marcum-Q formula, power inverse, E|h|^2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.wireless import RicianChannel, RicianChannelConfig, db_to_linear, dbm_per_hz_to_w_per_hz, linear_to_db


@pytest.mark.parametrize("kappa, snr_db", [(0.0, 0.0), (1.0, 10.0), (3.0, 40.0), (10.0, 20.0)])
@pytest.mark.parametrize("target", [1e-2, 0.2, 0.6])
def test_monte_carlo_outage_matches_formula(kappa: float, snr_db: float, target: float) -> None:
    ch = RicianChannel(RicianChannelConfig(kappa=kappa, los_phase_rad=0.7, snr_threshold_db=snr_db, path_loss_db=30.0))
    p = ch.least_power_w(target)
    n = 1_000_000
    rng = np.random.default_rng(int(kappa * 100 + target * 1000))
    success = ch.transmit(rng, np.full(n, p))
    o_mc = 1.0 - success.mean()
    o = float(ch.outage_probability(p))
    assert abs(o - target) < 1e-9 * max(1.0, 1 / target)
    se = math.sqrt(o * (1 - o) / n)
    assert abs(o_mc - o) < 4 * se, (o_mc, o, se)
    # and at a power the inverse did not produce (half of it): outage is larger there
    success_half = ch.transmit(rng, np.full(n, p / 2))
    o_half = float(ch.outage_probability(p / 2))
    assert o_half > o
    assert abs((1.0 - success_half.mean()) - o_half) < 4 * math.sqrt(o_half * (1 - o_half) / n)


@pytest.mark.parametrize("kappa", [0.0, 2.0, 10.0])
def test_gain_moments(kappa: float) -> None:
    ch = RicianChannel(RicianChannelConfig(kappa=kappa, los_phase_rad=-2.1))
    g = ch.draw_gains(np.random.default_rng(3), (1000, 1000))
    assert g.shape == (1000, 1000) and np.all(g >= 0)
    var = (1 + 2 * kappa) / (1 + kappa) ** 2  # Var |h|^2 of a unit-power Rician gain
    assert abs(g.mean() - 1.0) < 4 * math.sqrt(var / g.size)
    assert abs(g.var() - var) / var < 0.01


def test_outage_against_independent_rayleigh_closed_form() -> None:
    # kappa = 0: |h|^2 ~ Exp(1), O(p) = 1 - exp(-x), x = gamma0 N0 W L / p
    ch = RicianChannel(RicianChannelConfig(kappa=0.0, snr_threshold_db=10.0))
    p = np.array([1e-10, 1e-9, 1e-8])
    x = 10.0 * 1e-3 * 10 ** (-16.8) * 2.4e9 / p
    np.testing.assert_allclose(ch.outage_probability(p), 1 - np.exp(-x), rtol=1e-10)


@pytest.mark.parametrize("kappa", [0.0, 0.5, 10.0, 50.0])
@pytest.mark.parametrize("o", [1e-6, 1e-3, 0.5, 0.99])
def test_least_power_round_trip(kappa: float, o: float) -> None:
    ch = RicianChannel(RicianChannelConfig(kappa=kappa, path_loss_db=12.0))
    p = ch.least_power_w(o)
    assert float(ch.outage_probability(p)) == pytest.approx(o, rel=1e-8)
    # least: a little less power misses the target
    assert float(ch.outage_probability(p * (1 - 1e-4))) > o


def test_outage_monotone_and_limits() -> None:
    ch = RicianChannel(RicianChannelConfig())
    p = np.logspace(-12, 0, 50)
    o = ch.outage_probability(p)
    assert np.all(np.diff(o) <= 0) and o[0] > 0.999 and o[-1] < 1e-10
    assert float(ch.outage_probability(0.0)) == 1.0
    assert not ch.transmit(np.random.default_rng(0), np.zeros(100)).any()


def test_design_measured_least_powers() -> None:
    paper = RicianChannel(RicianChannelConfig(kappa=10.0, snr_threshold_db=20.0, outage_threshold=1e-3))
    assert paper.least_power_w() == pytest.approx(3.4e-8, rel=0.01)
    hard = RicianChannel(RicianChannelConfig(kappa=3.0, snr_threshold_db=40.0, outage_threshold=1e-3))
    assert hard.least_power_w() == pytest.approx(7.7e-5, rel=0.01)


def test_path_loss_scales_power() -> None:
    a = RicianChannel(RicianChannelConfig(path_loss_db=0.0)).least_power_w()
    b = RicianChannel(RicianChannelConfig(path_loss_db=30.0)).least_power_w()
    assert b / a == pytest.approx(1000.0, rel=1e-12)


def test_unit_conversions() -> None:
    assert dbm_per_hz_to_w_per_hz(30.0) == pytest.approx(1.0)
    assert dbm_per_hz_to_w_per_hz(-168.0) == pytest.approx(10 ** (-19.8))
    assert db_to_linear(20.0) == pytest.approx(100.0)
    assert linear_to_db(1000.0) == pytest.approx(30.0)
    np.testing.assert_allclose(linear_to_db(db_to_linear(np.array([-3.0, 0.0, 7.5]))), [-3.0, 0.0, 7.5])


def test_same_seed_same_draws() -> None:
    ch = RicianChannel(RicianChannelConfig())
    p = np.full(1000, ch.least_power_w(0.3))
    s1 = ch.transmit(np.random.default_rng(5), p)
    s2 = ch.transmit(np.random.default_rng(5), p)
    assert np.array_equal(s1, s2)


@pytest.mark.parametrize(
    "kwargs",
    [{"kappa": -1.0}, {"outage_threshold": 0.0}, {"outage_threshold": 1.0}, {"bandwidth_hz": 0.0},
     {"path_loss_db": -1.0}, {"snr_threshold_db": float("nan")}],
)
def test_config_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        RicianChannelConfig(**kwargs)


def test_bad_power_rejected() -> None:
    ch = RicianChannel(RicianChannelConfig())
    with pytest.raises(ConfigError):
        ch.outage_probability(-1.0)
    with pytest.raises(ConfigError):
        ch.transmit(np.random.default_rng(0), np.ones((2, 2)))
    with pytest.raises(ConfigError):
        ch.least_power_w(1.5)
