"""Spec tests over every registered dm-control task, and task == batched rollout."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "disable")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from wncs_mj.errors import ConfigError  # noqa: E402
from wncs_mj.plants import load_plant  # noqa: E402
from wncs_mj.tasks import ALL_TASKS, TASKS_BY_TAG, VARIANTS, load, load_from_path  # noqa: E402

CASES = [(d, t, v) for d, t in ALL_TASKS for v in VARIANTS[d]]
IDS = [f"{d}-{t}-{v}" for d, t, v in CASES]


def _random_actions(env, rng: np.random.Generator, n: int) -> np.ndarray:
    spec = env.action_spec()
    return rng.uniform(spec.minimum, spec.maximum, size=(n,) + spec.shape)


def _episode(env, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ts = env.reset()
    states, rewards = [ts.observation["state"].copy()], []
    for a in actions:
        ts = env.step(a)
        states.append(ts.observation["state"].copy())
        rewards.append(ts.reward)
        if ts.last():
            break
    return np.array(states), np.array(rewards)


def test_registry_lists_every_family():
    assert set(ALL_TASKS) == {("double_pendulum", "balance"), ("cartpole", "balance")}
    assert VARIANTS["double_pendulum"] == ("tanh", "cubic")
    assert ("double_pendulum", "balance") in TASKS_BY_TAG["non_affine"]
    assert ("cartpole", "balance") in TASKS_BY_TAG["affine"]


def test_unknown_names_list_valid_ones():
    with pytest.raises(ConfigError, match="double_pendulum, cartpole"):
        load("acrobot", "balance")
    with pytest.raises(ConfigError, match="accepted balance"):
        load("cartpole", "swingup")
    with pytest.raises(ConfigError, match="tanh, cubic"):
        load("double_pendulum", "balance", variant="quartic")
    with pytest.raises(ConfigError, match="accepted variant"):
        load("cartpole", "balance", colour="red")


@pytest.mark.parametrize("domain,task,variant", CASES, ids=IDS)
def test_specs_values_and_rewards(domain, task, variant):
    env = load(domain, task, variant=variant, random=0)
    plant = env.physics.plant
    aspec, ospec = env.action_spec(), env.observation_spec()
    assert aspec.shape == (plant.control_dim,)
    np.testing.assert_array_equal(aspec.minimum, plant.control_low)
    np.testing.assert_array_equal(aspec.maximum, plant.control_high)
    assert list(ospec) == ["state"] and ospec["state"].shape == (plant.state_dim,)
    assert env.control_timestep() == pytest.approx(plant.control_period_s)
    rng = np.random.default_rng(1)
    states, rewards = _episode(env, _random_actions(env, rng, 60))
    assert np.all(np.isfinite(states))
    assert np.all((rewards >= 0.0) & (rewards <= 1.0))
    ospec["state"].validate(states[-1])
    # Holding at the target earns a reward near 1 (exactly exp(-u'Ru) there).
    env.reset()
    env.physics.set_state_vector(plant.target_state)
    ts = env.step(plant.holding_control)
    expected = np.exp(-plant.holding_control @ plant.control_weights @ plant.holding_control)
    assert ts.reward == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("domain,task,variant", CASES, ids=IDS)
def test_same_seed_same_episode_and_resets_randomised(domain, task, variant):
    actions = _random_actions(load(domain, task, variant=variant, random=0),
                              np.random.default_rng(2), 25)
    a = _episode(load(domain, task, variant=variant, random=7), actions)
    b = _episode(load(domain, task, variant=variant, random=7), actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    env = load(domain, task, variant=variant, random=8)
    plant = env.physics.plant
    starts = np.array([env.reset().observation["state"] for _ in range(20)])
    assert len({tuple(s) for s in starts}) == 20
    assert np.all(starts >= plant.initial_state_low) and np.all(starts <= plant.initial_state_high)
    other = load(domain, task, variant=variant, random=9).reset().observation["state"]
    assert not np.array_equal(other, a[0][0])


@pytest.mark.parametrize("domain,task,variant", CASES, ids=IDS)
def test_task_equals_batched_rollout(domain, task, variant):
    """Same initial state and actions: dm-control episode == plant.rollout, bit for bit."""
    env = load(domain, task, variant=variant, random=3, terminate_on_divergence=False)
    plant = env.physics.plant
    rng = np.random.default_rng(4)
    actions = _random_actions(env, rng, 40)
    actions[5] = plant.control_high * 1.5  # out of range: both paths clip the same way
    states, _ = _episode(env, actions)
    batched = load_plant(plant.name).rollout(states[:1], actions[None])[0]
    np.testing.assert_array_equal(states, batched)


def test_divergence_ends_the_episode_with_zero_reward():
    env = load("double_pendulum", "balance", variant="tanh", random=0)
    ts = env.reset()
    steps = 0
    while not ts.last():
        ts = env.step(np.zeros(2))  # no holding torque: the spring tips it over
        steps += 1
    assert steps < 200 and ts.discount == 0.0 and ts.reward == 0.0
    assert env.physics.plant.is_diverged(ts.observation["state"])


def test_load_from_path_runs_any_mjcf(tmp_path: Path):
    xml = tmp_path / "slider.xml"
    xml.write_text("""<mujoco model="slider"><option timestep="0.01"/><worldbody>
      <body name="b"><joint name="s" type="slide" axis="1 0 0"/>
      <geom type="box" size=".1 .1 .1" mass="1"/></body></worldbody>
      <actuator><motor name="f" joint="s" ctrlrange="-1 1"/></actuator></mujoco>""")
    env = load_from_path(xml, random=0, time_limit=0.5)
    assert env.action_spec().shape == (1,)
    states, rewards = _episode(env, np.full((100, 1), 0.5))
    assert len(states) == 26  # 0.5 s of 0.02 s steps, two physics steps each
    # Constant force 0.5 N on 1 kg, 50 semi-implicit Euler steps of h = 0.01 s:
    # x_n = x0 + v0 n h + a h^2 n (n + 1) / 2.
    n, h, acc = 50, 0.01, 0.5
    assert states[-1][0] == pytest.approx(
        states[0][0] + states[0][1] * n * h + acc * h**2 * n * (n + 1) / 2, abs=1e-12)
    assert np.all((rewards >= 0) & (rewards <= 1))
    with pytest.raises(ConfigError, match="time_limit"):
        load_from_path(xml, time_limit=-1.0)
