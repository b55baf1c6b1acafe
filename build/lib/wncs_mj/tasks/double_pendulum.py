"""Double-pendulum domain: the spring-coupled pair of inverted pendulums of the paper.

Variants select the transmission (one MJCF each): ``tanh`` -> ``double_pendulum_tanh``,
``cubic`` -> ``double_pendulum_cubic``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.utils import containers

from wncs_mj.errors import ConfigError
from wncs_mj.plants import load_plant
from wncs_mj.tasks.base import DEFAULT_TIME_LIMIT_S, PlantPhysics, make_environment

SUITE = containers.TaggedTasks()
VARIANTS: dict[str, str] = {"tanh": "double_pendulum_tanh", "cubic": "double_pendulum_cubic"}


class Physics(PlantPhysics):
    """Readouts by joint/tendon name."""

    def angles(self) -> np.ndarray:
        """[theta1, theta2] (rad), positive tipping towards +x."""
        return np.array([self.joint_position("theta1"), self.joint_position("theta2")])

    def angular_velocities(self) -> np.ndarray:
        """[dtheta1, dtheta2] (rad/s)."""
        return np.array([self.joint_velocity("theta1"), self.joint_velocity("theta2")])

    def spring_length(self) -> float:
        """Current length of the spring tendon (m); 0.4 at upright, rest length 0.5."""
        return float(self.named.data.ten_length["spring"])


@SUITE.add("benchmarking", "paper", "non_affine")
def balance(variant: str = "tanh", time_limit: float = DEFAULT_TIME_LIMIT_S,
            random: int | np.random.Generator | None = None,
            terminate_on_divergence: bool = True,
            environment_kwargs: dict[str, Any] | None = None) -> control.Environment:
    """Balance both pendulums upright from the plant's initial-state box."""
    if variant not in VARIANTS:
        raise ConfigError(f"unknown double_pendulum variant {variant!r}: accepted "
                          f"{', '.join(VARIANTS)}")
    return make_environment(load_plant(VARIANTS[variant]), Physics, time_limit, random,
                            terminate_on_divergence, environment_kwargs)
