"""Sensor battery / AoI / virtual queue recursions against hand-computed sequences."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.wireless import Sensor, SensorConfig

T, F = True, False


def test_hand_computed_sequences() -> None:
    s = Sensor(SensorConfig(battery_j=1.0, sensing_j=0.1, recharge_steps=None), n_sims=1)
    assert s.battery_j[0] == 1.0 and s.aoi[0] == 1.0 and s.queue[0] == 0.0
    # step: (a, delivered, gamma, p_sc)
    steps = [(T, T, 1.0, 0.3), (F, F, 0.0, 0.3), (T, F, 1.0, 0.3), (F, F, 0.5, 0.3), (T, T, 1.0, 0.05)]
    battery = [1.0 - 0.3 - 0.1, 0.6 - 0.1, 0.5 - 0.3 - 0.1, 0.1 - 0.1, 0.0]  # last: 0 - 0.05 - 0.1 -> 0
    aoi = [1, 2, 3, 4, 1]
    queue = [1.0, 1.0, 1.0, 0.5, 1.0]  # max(Q - G, 0) + a
    for k, (a, d, g, p) in enumerate(steps):
        if k == 4:
            # battery is 0: it cannot pay for p_sc = 0.05, so the step must be refused
            with pytest.raises(ConfigError, match="cannot pay"):
                s.step(np.array([a]), np.array([d]), np.array([g]), p)
            a, d, g = F, F, 0.0
            aoi[4], queue[4] = 5, 0.5
        s.step(np.array([a]), np.array([d]), np.array([g]), p)
        assert s.battery_j[0] == pytest.approx(battery[k], abs=1e-12), k
        assert s.aoi[0] == aoi[k], k
        assert s.queue[0] == pytest.approx(queue[k]), k
        assert s.step_index == k + 1


def test_faded_packet_costs_energy_and_keeps_aoi() -> None:
    s = Sensor(SensorConfig(battery_j=1.0, sensing_j=0.0), n_sims=2)
    for _ in range(3):
        s.step(np.array([F, F]), np.array([F, F]), np.zeros(2), 0.2)
    assert np.array_equal(s.aoi, [4, 4])
    s.step(np.array([T, T]), np.array([T, F]), np.ones(2), 0.2)  # sim 1's packet fades out
    np.testing.assert_allclose(s.battery_j, [0.8, 0.8])
    assert np.array_equal(s.aoi, [1, 5])
    np.testing.assert_allclose(s.queue, [1.0, 1.0])


def test_recharge_timing() -> None:
    s = Sensor(SensorConfig(battery_j=1.0, sensing_j=0.1, recharge_steps=3), n_sims=1)
    seen = []
    for _ in range(7):
        s.step(np.array([F]), np.array([F]), np.zeros(1), 0.0)
        seen.append(s.battery_j[0])
    # p_b at t = 1..7; recharged at t = 3 and 6 (multiples of T')
    np.testing.assert_allclose(seen, [0.9, 0.8, 1.0, 0.9, 0.8, 1.0, 0.9])


def test_battery_never_negative_random() -> None:
    rng = np.random.default_rng(1)
    n = 500
    s = Sensor(SensorConfig(battery_j=1.0, sensing_j=0.01, recharge_steps=None), n_sims=n)
    for _ in range(200):
        p_sc = rng.uniform(0, 0.2, n)
        a = (rng.random(n) < 0.5) & s.can_pay(p_sc)
        d = a & (rng.random(n) < 0.7)
        g = np.where(a, 1.0, rng.random(n))
        before = s.battery_j.copy()
        q_before = s.queue.copy()
        s.step(a, d, g, p_sc)
        assert np.all(s.battery_j >= 0)
        np.testing.assert_allclose(s.battery_j, np.maximum(before - np.where(a, p_sc, 0) - 0.01, 0))
        np.testing.assert_allclose(s.queue, np.maximum(q_before - g, 0) + a)
        assert np.all(s.queue >= 0) and np.all(s.aoi >= 1)


def test_bad_inputs_change_nothing() -> None:
    s = Sensor(SensorConfig(), n_sims=2)
    with pytest.raises(ConfigError, match="delivered"):
        s.step(np.array([F, F]), np.array([T, F]), np.zeros(2), 0.1)
    with pytest.raises(ConfigError, match="gamma"):
        s.step(np.array([T, F]), np.array([F, F]), np.array([0.5, 0.0]), 0.1)
    with pytest.raises(ConfigError, match="shape"):
        s.step(np.array([T]), np.array([F, F]), np.zeros(2), 0.1)
    assert s.step_index == 0 and np.all(s.battery_j == 1.0)


@pytest.mark.parametrize(
    "kwargs", [{"battery_j": 0.0}, {"sensing_j": -1.0}, {"recharge_steps": 0}, {"recharge_steps": 2.5}]
)
def test_config_rejects(kwargs: dict) -> None:
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        SensorConfig(**kwargs)
