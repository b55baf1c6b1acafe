"""Cartpole domain with the gym CartPole constants and a continuous force (identity
transmission, control-affine)."""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.utils import containers

from wncs_mj.errors import ConfigError
from wncs_mj.plants import load_plant
from wncs_mj.tasks.base import DEFAULT_TIME_LIMIT_S, PlantPhysics, make_environment

SUITE = containers.TaggedTasks()
VARIANTS: dict[str, str] = {"identity": "cartpole"}


class Physics(PlantPhysics):
    """Readouts by joint name."""

    def cart_position(self) -> float:
        """x (m) along the rail."""
        return self.joint_position("x")

    def cart_velocity(self) -> float:
        """dx (m/s)."""
        return self.joint_velocity("x")

    def pole_angle(self) -> float:
        """theta (rad) from upright, positive tipping towards +x."""
        return self.joint_position("theta")

    def pole_angular_velocity(self) -> float:
        """dtheta (rad/s)."""
        return self.joint_velocity("theta")


@SUITE.add("benchmarking", "paper", "affine")
def balance(variant: str = "identity", time_limit: float = DEFAULT_TIME_LIMIT_S,
            random: int | np.random.Generator | None = None,
            terminate_on_divergence: bool = True,
            environment_kwargs: dict[str, Any] | None = None) -> control.Environment:
    """Balance the pole upright (gym's reset box) without leaving the 2.4 m track."""
    if variant not in VARIANTS:
        raise ConfigError(f"unknown cartpole variant {variant!r}: accepted {', '.join(VARIANTS)}")
    return make_environment(load_plant(VARIANTS[variant]), Physics, time_limit, random,
                            terminate_on_divergence, environment_kwargs)
