"""The shipped proposed models stabilise every plant with perfect communication.

Perfect communication: the true state reaches the controller every step and the first
planned action is applied. 50 initial states drawn as the evaluation draws them (seed 0:
one SeedSequence child per simulation, its first grandchild for the initial state),
1000 steps, stabilised = plant.is_stabilised.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wncs_mj.control.koopman_lqr import KoopmanLQRController, perfect_communication_rollout
from wncs_mj.plants import load_plant

ROOT = Path(__file__).resolve().parents[1] / "checkpoints"
PLANTS = ("double_pendulum_tanh", "double_pendulum_cubic", "cartpole")


def evaluation_initial_states(plant, n: int = 50, seed: int = 0) -> np.ndarray:
    return np.stack([
        plant.sample_initial_states(np.random.default_rng(ss.spawn(4)[0]), 1)[0]
        for ss in np.random.SeedSequence(seed).spawn(n)
    ])


@pytest.mark.parametrize("plant_name", PLANTS)
def test_shipped_proposed_stabilises(plant_name: str) -> None:
    plant = load_plant(plant_name)
    ctrl = KoopmanLQRController.from_checkpoint(ROOT / plant_name / "proposed", plant, nc=10)
    x0 = evaluation_initial_states(plant)
    states, controls = perfect_communication_rollout(ctrl, plant, x0, 1000)
    stabilised = plant.is_stabilised(states)
    assert stabilised.mean() >= 0.95, f"{plant_name}: {stabilised.mean():.0%} of 50 stabilised"
    assert np.all(controls >= plant.control_low) and np.all(controls <= plant.control_high)
    # the shipped error model predicts a growing error with the age of information
    em = ctrl.error_model
    r = np.full(3, np.linalg.norm(x0, axis=1).mean())
    e = em.predict(r, np.array([1.0, 10.0, 30.0]))
    assert np.all(np.isfinite(e)) and e[2] > e[0]
