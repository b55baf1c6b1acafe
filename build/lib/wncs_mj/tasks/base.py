"""Shared pieces of the dm-control domains: a Physics with named readouts of the plant's
state and a balance Task that drives any :class:`~wncs_mj.plants.Plant`.

The Task's ``before_step`` sends ``force_command(plant, action)`` to MuJoCo: the same
function batched rollouts use, so an episode and ``plant.rollout`` from the same initial
state under the same actions give the same trajectory.

Reward: ``exp(-plant.stage_cost(x, u))`` in (0, 1], where x is the state after the step and
u the action just applied (before h): 1 exactly at the target with zero control, and
``exp(-J)`` decays with the paper's stage cost J = (x-x0)'Q(x-x0) + u'Ru. It is 0 once the
state has diverged (``plant.is_diverged``), which also ends the episode (discount 0) when
``terminate_on_divergence`` is set.
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

import mujoco
from wncs_mj.errors import ConfigError
from wncs_mj.plants import Plant, force_command

__all__ = ["PlantPhysics", "Balance", "make_environment", "DEFAULT_TIME_LIMIT_S"]

DEFAULT_TIME_LIMIT_S = 20.0
"""Episode length: 1000 control steps of 0.02 s, the paper's simulation length."""


class PlantPhysics(dm_mujoco.Physics):
    """dm-control Physics of a plant's MJCF; ``bind`` it to its :class:`Plant` first."""

    _plant: Plant

    @classmethod
    def from_plant(cls, plant: Plant) -> "PlantPhysics":
        """A physics built from ``plant.xml_path`` with the plant's simulation flags."""
        physics = cls.from_xml_path(str(plant.xml_path))
        # The same flags as the plant's model (no silent auto-reset on divergence).
        physics.model.opt.disableflags = int(plant.model.opt.disableflags)
        physics._plant = plant
        return physics

    @property
    def plant(self) -> Plant:
        return self._plant

    def state(self) -> np.ndarray:
        """x (D,) in the plant's order (per joint qpos then qvel)."""
        return self._plant.read_state(self.data)

    def set_state_vector(self, x: np.ndarray) -> None:
        """Set qpos/qvel from x (D,) and recompute derived quantities."""
        with self.reset_context():
            self._plant.write_state(self.data, x)

    def joint_position(self, name: str) -> float:
        """qpos of the 1-DOF joint called ``name`` (rad or m)."""
        return float(self.named.data.qpos[name][0])

    def joint_velocity(self, name: str) -> float:
        """qvel of the 1-DOF joint called ``name`` (rad/s or m/s)."""
        return float(self.named.data.qvel[name][0])


class Balance(base.Task):
    """Keep the plant at its target state from the plant's initial-state distribution."""

    def __init__(self, plant: Plant, random: int | np.random.Generator | None = None,
                 terminate_on_divergence: bool = True) -> None:
        """Args:
            plant: the plant this task drives.
            random: seed or ``numpy.random.Generator`` for the initial states (the
                same seed gives the same episodes); None draws fresh entropy.
            terminate_on_divergence: end the episode (discount 0) once diverged.
        """
        if isinstance(random, np.random.Generator):
            rng = random
        elif random is None or (isinstance(random, (int, np.integer)) and random >= 0):
            rng = np.random.default_rng(random)
        else:
            raise ConfigError(f"random {random!r} is not accepted: accepted None, an integer "
                              f">= 0 or a numpy.random.Generator")
        self._rng = rng
        super().__init__(random=np.random.RandomState(rng.integers(2**31)))
        self._plant = plant
        self._terminate = bool(terminate_on_divergence)
        self._last_action = np.zeros(plant.control_dim)

    @property
    def plant(self) -> Plant:
        return self._plant

    def action_spec(self, physics: PlantPhysics) -> specs.BoundedArray:
        """u before h, bounded by the plant's control limits."""
        return specs.BoundedArray(shape=(self._plant.control_dim,), dtype=np.float64,
                                  minimum=self._plant.control_low,
                                  maximum=self._plant.control_high,
                                  name="\t".join(self._plant.control_names))

    def initialize_episode(self, physics: PlantPhysics) -> None:
        x0 = self._plant.sample_initial_states(self._rng, 1)[0]
        physics.set_state_vector(x0)
        self._last_action = np.zeros(self._plant.control_dim)
        super().initialize_episode(physics)

    def before_step(self, action: Any, physics: PlantPhysics) -> None:
        action = np.asarray(getattr(action, "continuous_actions", action), dtype=np.float64)
        self._last_action = np.clip(action, self._plant.control_low, self._plant.control_high)
        physics.set_control(force_command(self._plant, action))

    def get_observation(self, physics: PlantPhysics) -> collections.OrderedDict:
        """``state``: x (D,) in the plant's order."""
        return collections.OrderedDict(state=physics.state())

    def get_reward(self, physics: PlantPhysics) -> float:
        x = physics.state()
        if self._plant.is_diverged(x):
            return 0.0
        return float(np.exp(-self._plant.stage_cost(x, self._last_action)))

    def get_termination(self, physics: PlantPhysics) -> float | None:
        if self._terminate and self._plant.is_diverged(physics.state()):
            return 0.0
        return None


def make_environment(plant: Plant, physics_cls: type[PlantPhysics] = PlantPhysics,
                     time_limit: float = DEFAULT_TIME_LIMIT_S,
                     random: int | np.random.Generator | None = None,
                     terminate_on_divergence: bool = True,
                     environment_kwargs: dict[str, Any] | None = None) -> control.Environment:
    """A dm-control Environment running :class:`Balance` on ``plant``.

    The control timestep is ``plant.control_period_s`` (physics sub-steps as the plant).
    """
    if not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise ConfigError(f"time_limit {time_limit!r} is not accepted: accepted seconds > 0")
    physics = physics_cls.from_plant(plant)
    task = Balance(plant, random=random, terminate_on_divergence=terminate_on_divergence)
    kwargs = dict(environment_kwargs or {})
    kwargs.setdefault("n_sub_steps", plant.n_substeps)
    return control.Environment(physics, task, time_limit=time_limit, **kwargs)
