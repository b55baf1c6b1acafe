"""The arguments of ``Controller.observe_delayed`` (a delivered state that is ``lag`` steps old).

A state packet sampled at step s that reaches the controller at step tau carries x_s; the
controller re-predicts it forward lag = tau - s steps under the actions it advanced its
own belief with over steps s .. tau - 1 (:mod:`wncs_mj.loop.closed_loop`, "Packet
delays"). Both controllers check their arguments here.
"""

from __future__ import annotations

import numpy as np

from wncs_mj.errors import ConfigError

__all__ = ["check_delayed"]


def check_delayed(n: int, control_dim: int, delivered: np.ndarray, lags: np.ndarray,
                  actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Validate ``observe_delayed``'s arguments for N = n simulations.

    Args:
        delivered: (N,) bool, a state arrived. lags: (N,) int >= 0, its age in steps.
        actions: (N, L, D') the actions over steps s .. s + L - 1 (row i: entries
            0 .. lags[i] - 1 are used), L >= the largest delivered lag.

    Returns:
        (delivered, lags (0 where not delivered), actions float64, the largest lag).

    Raises:
        ConfigError: a shape, dtype or value outside the above.
    """
    d = np.asarray(delivered)
    if d.shape != (n,) or d.dtype != np.bool_:
        raise ConfigError(f"delivered has shape {d.shape} dtype {d.dtype}; accepted: bool ({n},)")
    lag = np.asarray(lags)
    if lag.shape != (n,) or not np.issubdtype(lag.dtype, np.integer) or np.any(lag < 0):
        raise ConfigError(f"lags has shape {lag.shape} dtype {lag.dtype}; accepted: ({n},) integers >= 0")
    lag = np.where(d, lag, 0).astype(np.int64)
    u = np.asarray(actions, dtype=np.float64)
    steps = int(lag.max(initial=0))
    if u.ndim != 3 or u.shape[0] != n or u.shape[2] != control_dim or u.shape[1] < steps:
        raise ConfigError(f"actions has shape {u.shape}; accepted: ({n}, L >= {steps}, {control_dim})")
    return d, lag, u, steps
