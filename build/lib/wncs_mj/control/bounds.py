"""The box a controller clips its planned actions to.

Every controller takes its clip bounds as one constructor argument, ``clip_bounds``
(low (D',), high (D',)) in u units (before h), and :func:`wncs_mj.control.build_controller`
is the one place that chooses them for an evaluation. Today it passes
:func:`monotone_control_limits`: the plant's control limits narrowed to where h is
increasing (``Plant.monotone_control_low/high``, from the transmission's closed form:
[-1, 1] for the cubic, whose torque folds back beyond). :func:`control_range` is the
admissible range itself.
"""

from __future__ import annotations

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.plants import Plant

ClipBounds = tuple[np.ndarray, np.ndarray]
"""(low (D',), high (D',)) float64, low < high in every entry."""


def monotone_control_limits(plant: Plant) -> ClipBounds:
    """The widest box inside the control limits around u_hold where h is increasing.

    For ``identity`` and ``tanh`` this is the control limits; for the ``cubic``
    (h' = 1 - u^2) it is [-1, 1]: beyond it the force folds back and a linear
    feedback would push the wrong way (with the shipped [-2, 2] limits, clipping at
    +-2 gives h = -+2/3, the opposite of what was asked).
    """
    return (np.asarray(plant.monotone_control_low, dtype=np.float64).copy(),
            np.asarray(plant.monotone_control_high, dtype=np.float64).copy())


def control_range(plant: Plant) -> ClipBounds:
    """The plant's admissible control range (``control_low``, ``control_high``)."""
    return (np.asarray(plant.control_low, dtype=np.float64).copy(),
            np.asarray(plant.control_high, dtype=np.float64).copy())


def check_clip_bounds(bounds: ClipBounds | None, plant: Plant) -> ClipBounds:
    """``bounds`` as float64 copies, checked against ``plant``; None -> the monotone limits.

    Raises:
        ConfigError: not a (low, high) pair of (D',) finite arrays with low < high.
    """
    if bounds is None:
        return monotone_control_limits(plant)
    try:
        low, high = (np.array(b, dtype=np.float64) for b in bounds)
    except (TypeError, ValueError):
        raise ConfigError(f"clip_bounds={bounds!r}: accepted a (low, high) pair of arrays") from None
    Du = plant.control_dim
    if low.shape != (Du,) or high.shape != (Du,) or not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ConfigError(f"clip_bounds have shapes {low.shape}/{high.shape}: accepted two finite ({Du},) arrays")
    if np.any(low >= high):
        raise ConfigError(f"clip_bounds low {low.tolist()} >= high {high.tolist()}: accepted low < high in every entry")
    return low, high
