"""Sensor state, vectorised over N simulations: battery, age of information, queue.

Paper eqs. (c3), (c4), ``aoi`` and ``virtual_queue``. One call to :meth:`Sensor.step`
closes control step t:

    battery:  p_b,t+1 = [p_b,t - a_t p_SC,t - p_s]^+, then p_b,t+1 = p_b,0 if
              (t + 1) is a multiple of T' (recharge; T' = None never recharges)
    AoI:      beta_t = 1 + (1 - d_t) beta_{t-1}, d_t = SC packet delivered at t
              (a scheduled packet that fades out costs energy, does not reset AoI)
    queue:    Q_t+1 = max(Q_t - Gamma_t, 0) + a_t,  Q_0 = 0

With SC delays a packet sampled at s and delivered at t has AoI t - s + 1 on arrival
(``Sensor.step(..., age=t - s)``); the battery pays at send time.

Initial AoI beta_0 = 1: the controller starts from the true initial state
(``controller.reset``), as if it had just been delivered. So ``aoi`` before step t is
beta_{t-1}, the scheduler evaluates the skip error at beta_{t-1} + 1, and after a
delivery at step t' with none since, ``aoi`` after step t is t - t' + 1.
Battery values are energies per step in J (the paper's "W" per unit time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_finite, check_int

__all__ = ["Sensor", "SensorConfig"]


@dataclass(frozen=True)
class SensorConfig:
    """Battery of the sensor.

    Attributes:
        battery_j: initial (and recharged) battery p_b,0 in J, > 0. Paper: 1.
        sensing_j: energy of sensing per step p_s in J, >= 0. Paper: 1e-5.
        recharge_steps: T', recharge to battery_j every T' steps (int >= 1); None = never.
    """

    battery_j: float = 1.0
    sensing_j: float = 1e-5
    recharge_steps: int | None = None

    def __post_init__(self) -> None:
        check_finite("battery_j", self.battery_j, low=0.0, low_open=True)
        check_finite("sensing_j", self.sensing_j, low=0.0)
        check_int("recharge_steps", self.recharge_steps, 1, optional=True)


def _bool_vec(name: str, value: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,) or arr.dtype != np.bool_:
        raise ConfigError(f"{name} has shape {arr.shape} dtype {arr.dtype}; accepted: bool array ({n},)")
    return arr


def _float_vec(name: str, value: np.ndarray | float, n: int) -> np.ndarray | np.float64:
    """``value`` checked finite: an (N,) float array, or a numpy float64 scalar for a Python
    or numpy scalar (it broadcasts in the arithmetic to the values a broadcast array gives;
    the loop passes the SC energy as one)."""
    if isinstance(value, (float, int, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_)):
        v = np.float64(value)
        if not math.isfinite(v):
            raise ConfigError(f"{name} has non-finite entries; accepted: finite numbers")
        return v
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        arr = np.broadcast_to(arr, (n,))
    # max (min) is NaN if any entry is NaN, +inf (-inf) if any entry is: two reductions
    # instead of an (N,) isfinite array.
    if n and not (math.isfinite(arr.max()) and math.isfinite(arr.min())):
        raise ConfigError(f"{name} has non-finite entries; accepted: finite numbers")
    return arr


class Sensor:
    """Battery (J), AoI (steps) and virtual queue of N sensors.

    Attributes (all (N,) float arrays, read them, do not write them):
        battery_j: p_b,t, the battery before step t.
        aoi: beta_{t-1}, the AoI at the end of the previous step (starts at 1).
        queue: Q_t (starts at 0).
        step_index: t, the number of completed steps.
    """

    def __init__(self, config: SensorConfig, n_sims: int) -> None:
        if not isinstance(config, SensorConfig):
            raise ConfigError(f"config={config!r} is not a SensorConfig")
        if isinstance(n_sims, bool) or not isinstance(n_sims, (int, np.integer)) or n_sims < 1:
            raise ConfigError(f"n_sims={n_sims!r}; accepted: an int >= 1")
        self.config = config
        self.n_sims = int(n_sims)
        self.reset()

    def reset(self) -> None:
        """Full battery, beta_0 = 1, Q_0 = 0, t = 0."""
        n = self.n_sims
        self.battery_j = np.full(n, float(self.config.battery_j))
        self.aoi = np.ones(n)
        self.queue = np.zeros(n)
        self.step_index = 0

    def can_pay(self, sc_power_w: np.ndarray | float) -> np.ndarray:
        """(N,) bool: a transmission costing sc_power_w (J this step) fits the battery."""
        return _float_vec("sc_power_w", sc_power_w, self.n_sims) <= self.battery_j

    def step(
        self,
        a: np.ndarray,
        delivered: np.ndarray,
        gamma: np.ndarray,
        sc_power_w: np.ndarray | float,
        *,
        age: np.ndarray | None = None,
    ) -> None:
        """Close one step.

        Args:
            a: (N,) bool, SC transmission scheduled (must be affordable: a p_SC <= p_b).
            delivered: (N,) bool, the SC packet arrived (implies ``a``).
            gamma: (N,) auxiliary Gamma_t with a <= Gamma <= 1.
            sc_power_w: scalar or (N,) energy of one SC transmission this step (J).
            age: SC delays only: (N,) int >= 0, steps since the delivered packet's
                sample (t - s); then beta_t = age + 1 where delivered, and ``delivered``
                implies ``a`` only where age is 0 (an older packet was sent earlier).
                None: every delivered packet was sampled now (age 0).
        Raises:
            ConfigError: on bad shapes, delivered without a, Gamma out of [a, 1], or a
                transmission the battery cannot pay for (nothing is changed then).
        """
        n = self.n_sims
        a = _bool_vec("a", a, n)
        delivered = _bool_vec("delivered", delivered, n)
        g = _float_vec("gamma", gamma, n)
        p_sc = _float_vec("sc_power_w", sc_power_w, n)
        if (p_sc < 0).any():
            raise ConfigError("sc_power_w has negative entries; accepted: energies >= 0 J")
        if age is not None:
            age = np.asarray(age)
            if age.shape != (n,) or not np.issubdtype(age.dtype, np.integer) or (age < 0).any():
                raise ConfigError(f"age has shape {age.shape} dtype {age.dtype}; accepted: ({n},) integers >= 0")
        now = delivered if age is None else delivered & (age == 0)
        if (now & ~a).any():
            idx = np.flatnonzero(now & ~a)[:5].tolist()
            raise ConfigError(f"delivered without a scheduled transmission in sims {idx}")
        if ((g > 1.0) | (g < a)).any():
            idx = np.flatnonzero((g > 1.0) | (g < a))[:5].tolist()
            raise ConfigError(f"gamma outside [a, 1] in sims {idx}; accepted: a <= gamma <= 1")
        broke = a & (p_sc > self.battery_j)
        if broke.any():
            idx = np.flatnonzero(broke)[:5].tolist()
            raise ConfigError(f"transmission scheduled that the battery cannot pay for in sims {idx}")

        spent = np.where(a, p_sc, 0.0) + self.config.sensing_j
        battery = np.maximum(self.battery_j - spent, 0.0)
        t_next = self.step_index + 1
        if self.config.recharge_steps is not None and t_next % self.config.recharge_steps == 0:
            battery = np.full(n, float(self.config.battery_j))
        self.battery_j = battery
        self.aoi = np.where(delivered, 1.0 if age is None else age + 1.0, self.aoi + 1.0)
        self.queue = np.maximum(self.queue - g, 0.0) + a.astype(float)
        self.step_index = t_next
