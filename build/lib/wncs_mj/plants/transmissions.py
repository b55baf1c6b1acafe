"""Actuator transmissions h(u): the map from controller output u to motor command.

The motors in the MJCF stay linear (force = gear * ctrl); a plant's transmission is
applied to the control array before it reaches MuJoCo, in exactly one place
(:func:`wncs_mj.plants.force_command`), which both batched rollouts and the dm-control
task's ``before_step`` call.

Transmissions (elementwise, same shape in and out):

- ``identity``: h(u) = u (control-affine plants, e.g. the cartpole).
- ``tanh``: h(u) = tanh(u); range (-1, 1), monotone.
- ``cubic``: h(u) = u - u^3 / 3; monotone on |u| <= 1 with h(+-1) = +-2/3, folding back
  beyond (h(+-sqrt(3)) = 0, h(+-2) = -+2/3): the control-non-affine case of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from wncs_mj.errors import ConfigError

__all__ = ["Transmission", "TRANSMISSIONS", "get_transmission"]


def _identity(u: np.ndarray) -> np.ndarray:
    return np.array(u, dtype=np.float64, copy=True)


def _identity_d(u: np.ndarray) -> np.ndarray:
    return np.ones_like(np.asarray(u, dtype=np.float64))


def _identity_inv(c: np.ndarray) -> np.ndarray:
    return np.array(c, dtype=np.float64, copy=True)


def _tanh(u: np.ndarray) -> np.ndarray:
    return np.tanh(np.asarray(u, dtype=np.float64))


def _tanh_d(u: np.ndarray) -> np.ndarray:
    return 1.0 / np.cosh(np.asarray(u, dtype=np.float64)) ** 2


def _tanh_inv(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    if np.any(np.abs(c) >= 1.0):
        raise ValueError(f"tanh cannot produce a force command of {c.tolist()}: accepted |c| < 1")
    return np.arctanh(c)


def _cubic(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    return u - u**3 / 3.0


def _cubic_d(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    return 1.0 - u**2


def _cubic_inv(c: np.ndarray) -> np.ndarray:
    # Monotone branch |u| <= 1: with u = 2 sin(phi), u - u^3/3 = (2/3) sin(3 phi).
    c = np.asarray(c, dtype=np.float64)
    if np.any(np.abs(c) > 2.0 / 3.0):
        raise ValueError(f"cubic cannot produce a force command of {c.tolist()}: accepted |c| <= 2/3")
    return 2.0 * np.sin(np.arcsin(np.clip(1.5 * c, -1.0, 1.0)) / 3.0)


@dataclass(frozen=True)
class Transmission:
    """An elementwise actuator transmission h.

    Attributes:
        name: ``"identity"``, ``"tanh"`` or ``"cubic"``.
        output_low, output_high: the supremum range of h (force command units);
            ``-inf``/``inf`` for identity.
        monotone_low, monotone_high: the interval of u around 0 on which h is increasing
            (``-1, 1`` for the cubic, unbounded otherwise). A controller that saturates
            should saturate here: beyond it the cubic's torque falls and changes sign.
    """

    name: str
    _fn: Callable[[np.ndarray], np.ndarray]
    _derivative: Callable[[np.ndarray], np.ndarray]
    _inverse: Callable[[np.ndarray], np.ndarray]
    output_low: float
    output_high: float
    monotone_low: float = -np.inf
    monotone_high: float = np.inf

    def apply(self, u: np.ndarray) -> np.ndarray:
        """h(u), elementwise; any shape in, same shape out (float64)."""
        return self._fn(u)

    def derivative(self, u: np.ndarray) -> np.ndarray:
        """dh/du, elementwise; same shape as ``u``."""
        return self._derivative(u)

    def inverse(self, c: np.ndarray) -> np.ndarray:
        """u with h(u) = c on the principal (monotone) branch, elementwise.

        Raises:
            ValueError: some entry of ``c`` is outside what h can produce.
        """
        return self._inverse(c)

    def __repr__(self) -> str:
        return f"Transmission({self.name!r})"


TRANSMISSIONS: dict[str, Transmission] = {
    "identity": Transmission("identity", _identity, _identity_d, _identity_inv, -np.inf, np.inf),
    "tanh": Transmission("tanh", _tanh, _tanh_d, _tanh_inv, -1.0, 1.0),
    "cubic": Transmission("cubic", _cubic, _cubic_d, _cubic_inv, -2.0 / 3.0, 2.0 / 3.0, -1.0, 1.0),
}


def get_transmission(name: str) -> Transmission:
    """The transmission called ``name``.

    Raises:
        ConfigError: unknown name (the message lists the accepted ones).
    """
    key = name.strip()
    if key not in TRANSMISSIONS:
        raise ConfigError(
            f"unknown transmission {name!r}: accepted {', '.join(sorted(TRANSMISSIONS))}"
        )
    return TRANSMISSIONS[key]
