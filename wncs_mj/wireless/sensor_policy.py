"""Sensor policies: each loop's send decision, one call a step, from a read-only view.

The contract (a plug-in kind, :mod:`wncs_mj.plugins`): a policy is an object with

    decide(view: SensorView) -> bool array (N,)     # send this step

called once per control step with every simulation's :class:`SensorView` (the loop's
state before step t's decision). It may return a :class:`SendDecision` instead, to also
give the virtual queue's service Gamma_t and which transmissions its error bound forced
(the Lyapunov policy does); a plain bool array means Gamma_t = a_t and none forced.
Optional attributes and methods:

- ``needs_error_model`` (bool, default False): the policy reads
  ``view.predicted_error``; a controller without an error model is then refused in one
  line when the setup is prepared.
- ``reset(n)``: called at the start of every run with the number of simulations.

What the loop does with the decision: a send needs the battery to pay p_SC (a send it
cannot pay is not made: ``a_t p_SC <= p_b``, the paper's constraint); the SC link then
fades, collides or delays the packet (:mod:`wncs_mj.wireless.link`); the sensor's
battery, AoI and queue follow (:mod:`wncs_mj.wireless.sensor`). Under ``perfect_comms`` the
policy is not consulted.

The built-in ``lyapunov`` policy (:class:`LyapunovPolicy`, the paper's drift-plus-penalty
rule, :mod:`wncs_mj.wireless.scheduler`) is written on this view alone, which shows the
view is enough for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.plugins import SENSOR_POLICIES
from wncs_mj.wireless.scheduler import RowWeights, SchedulerConfig, decision_terms

__all__ = ["LyapunovPolicy", "SendDecision", "SensorPolicy", "SensorView", "as_send_decision",
           "lyapunov_policy", "read_only"]


@dataclass(frozen=True)
class SensorView:
    """What a sensor policy sees at step t, for N simulations (every array read-only).

    Attributes:
        step: t, the control step (0-based).
        aoi: (N,) int64, beta_{t-1}: the controller's age of information before this
            step's decision (1 right after a delivery).
        battery_j: (N,) float, p_b,t: the sensor's battery (J).
        sc_power_w: (N,) float, p_SC: the SC transmit power (W), also the energy one
            transmission costs (J).
        predicted_error: (N,) float or None: E_hat(||x_last - x0||, beta_{t-1} + 1), the
            controller's predicted error of its belief if this step is skipped (state
            units; +inf where the error model gave NaN); None where the controller has no
            error model.
        delta: the prediction-error threshold delta (state units).
        x_last_norm: (N,) float, ||x_last - x0||: the deviation from the target of the
            newest state the controller received (at t = 0 the initial state).
        queue: (N,) float, Q_t: the virtual queue of the drift-plus-penalty rule.
        sensing_j: p_s, the sensing energy per step (J).
        active: (N,) bool: the simulation still runs (a frozen, diverged one's decision
            is ignored).
    """

    step: int
    aoi: np.ndarray
    battery_j: np.ndarray
    sc_power_w: np.ndarray
    predicted_error: np.ndarray | None
    delta: float
    x_last_norm: np.ndarray
    queue: np.ndarray
    sensing_j: float
    active: np.ndarray

    @property
    def n(self) -> int:
        """N, the number of simulations."""
        return int(self.aoi.shape[0])


class SendDecision(NamedTuple):
    """A policy's full answer, each (N,).

    send: bool, transmit this step. gamma: Gamma_t in [send, 1], the virtual queue's
    service (None: ``send`` as floats). error_forced: bool, the transmissions the policy's
    error bound forced (None: none).
    """

    send: np.ndarray
    gamma: np.ndarray | None = None
    error_forced: np.ndarray | None = None


@runtime_checkable
class SensorPolicy(Protocol):
    """A sensor policy (module docstring)."""

    def decide(self, view: SensorView) -> Any:
        """(N,) bool (or a :class:`SendDecision`): send at step ``view.step``."""
        ...


def read_only(values: np.ndarray) -> np.ndarray:
    """A read-only view of ``values`` (the policy cannot write the loop's state)."""
    v = values.view()
    v.flags.writeable = False
    return v


def as_send_decision(got: Any, n: int, label: str) -> SendDecision:
    """A policy's return value as a checked :class:`SendDecision` of (N,) arrays.

    Raises:
        ConfigError: not a bool array of shape (N,) (nor a SendDecision of such), or a
            gamma outside [send, 1].
    """
    if isinstance(got, SendDecision):
        send, gamma, forced = got
    else:
        send, gamma, forced = got, None, None
    a = np.asarray(send)
    if a.shape != (n,) or a.dtype != np.bool_:
        raise ConfigError(f"sensor policy {label!r}: decide returned shape {a.shape} dtype {a.dtype}; "
                          f"accepted a bool array of shape ({n},) (send this step)")
    if gamma is None:
        g = a.astype(np.float64)
    else:
        g = np.asarray(gamma, dtype=np.float64)
        if g.shape != (n,) or not (np.all(g >= a) and np.all(g <= 1.0)):
            raise ConfigError(f"sensor policy {label!r}: gamma of shape {g.shape} outside [send, 1]; "
                              f"accepted ({n},) floats with send <= gamma <= 1")
    if forced is None:
        f = np.zeros(n, dtype=bool)
    else:
        f = np.asarray(forced)
        if f.shape != (n,) or f.dtype != np.bool_:
            raise ConfigError(f"sensor policy {label!r}: error_forced has shape {f.shape} dtype {f.dtype}; "
                              f"accepted a bool array of shape ({n},)")
    return SendDecision(a, g, f)


class LyapunovPolicy:
    """The paper's drift-plus-penalty rule (eq. final_problem), exactly as
    :meth:`wncs_mj.wireless.LyapunovScheduler.schedule`, on the :class:`SensorView`
    alone: it sends where a = 1 is feasible (the battery pays) and either a = 0 breaks
    the error bound (``predicted_error > delta``) or a = 1 has the lower objective
    (:func:`wncs_mj.wireless.scheduler.decision_terms`); Gamma_t is the best Gamma for
    the chosen a; ``error_forced`` marks the sends the error bound forced (those it would
    not make with E_hat := 0)."""

    needs_error_model = True

    def __init__(self, config: SchedulerConfig | RowWeights) -> None:
        if not isinstance(config, (SchedulerConfig, RowWeights)):
            raise ConfigError(f"config={config!r} is not a SchedulerConfig (or RowWeights)")
        self.config = config

    @classmethod
    def stacked(cls, policies: list["LyapunovPolicy"], rows: list[int]) -> "LyapunovPolicy":
        """One policy deciding ``rows[k]`` consecutive simulations as ``policies[k]`` would
        (V and delta per simulation, :class:`wncs_mj.wireless.scheduler.RowWeights`)."""
        if any(isinstance(p.config, RowWeights) for p in policies):
            raise ConfigError("LyapunovPolicy.stacked: the policies must have one V and delta each")
        return cls(RowWeights.of([p.config for p in policies], rows))  # type: ignore[misc]

    def decide(self, view: SensorView) -> SendDecision:
        if view.predicted_error is None:
            raise ConfigError("sensor policy 'lyapunov' reads predicted_error: the controller has no "
                              "error model")
        t = decision_terms(view.queue, view.battery_j, view.aoi, view.sc_power_w, view.sensing_j,
                           view.predicted_error, self.config)
        prefer1 = t.gain > 0.0  # f0 - f1 > 0, exactly (scheduler module doc)
        a = t.ok1 & (~t.ok0 | prefer1)
        unbounded = t.ok1 & prefer1  # without the error bound a = 0 is always allowed
        return SendDecision(a, np.where(a, 1.0, t.gamma0), a & ~unbounded)


def lyapunov_policy(plant: Any, config: Any) -> LyapunovPolicy:
    """The built-in ``lyapunov`` sensor policy with ``config``'s V and delta."""
    return LyapunovPolicy(SchedulerConfig(V=config.V, delta=config.delta))


SENSOR_POLICIES.register("lyapunov", lyapunov_policy, builtin=True)
