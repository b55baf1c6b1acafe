"""One control loop stepped from outside: the body of the batched closed loop.

A :class:`LoopStepper` holds one method's loop over n simulations (plant, controller,
sensor, actuator, the pre-drawn randomness, the trace being filled). Each control step
is two calls, so that whoever decides the SC transmissions can sit between them:

1. :meth:`LoopStepper.begin_step` returns the scheduler's inputs for step t
   (:class:`ScheduleInputs`: queue, battery, AoI, the skip error, which simulations run);
2. :meth:`LoopStepper.end_step` takes the decisions (a_t, Gamma_t, which transmissions the
   error bound forced) and runs the rest of step t: SC link, sensor, controller, CA link,
   actuator, cost, physics, the trace.

The single-loop evaluation (:func:`wncs_mj.loop.closed_loop.run_evaluation`) puts the
per-loop :class:`wncs_mj.wireless.LyapunovScheduler` between the two calls; the
multi-loop evaluation (:mod:`wncs_mj.loop.multi_loop`) puts one joint scheduler over
every loop's inputs there. The step's order, conventions and randomness are documented
in :mod:`wncs_mj.loop.closed_loop`, the packet delays too (the keyword-only ``sc_delay``
/ ``ca_delay`` arrays; a link without them runs the zero-delay step unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from wncs_mj.control import Controller
from wncs_mj.errors import ConfigError
from wncs_mj.loop.config import EvaluationConfig
from wncs_mj.loop.trace import Trace
from wncs_mj.plants import Plant
from wncs_mj.wireless import ActuatorCache, Sensor, SensorConfig

__all__ = ["LoopStepper", "ScheduleInputs", "NONAFFINE_TOLERANCE", "nonaffine_controls", "tail_costs"]


@dataclass(frozen=True)
class ScheduleInputs:
    """What the scheduler needs for step t, each (n,).

    Attributes:
        queue: Q_t. battery_j: p_b,t (J). aoi_prev: beta_{t-1} (steps).
        error_if_skip: E_hat(||x_last - x0||, beta_{t-1} + 1) (state units; +inf where
            the error model gave NaN, which forces a transmission).
        active: the simulation is still running (not diverged and frozen).
    """

    queue: np.ndarray
    battery_j: np.ndarray
    aoi_prev: np.ndarray
    error_if_skip: np.ndarray
    active: np.ndarray


class LoopStepper:
    """One method's closed loop over n simulations, stepped by :meth:`begin_step` /
    :meth:`end_step` (module docstring).

    Args:
        config: the evaluation's settings (steps, sensor, actuator, links' options).
        plant: the plant.
        controller: a ready controller for ``plant`` (reset here to the initial states).
        sc_power_w, ca_power_w: transmit powers (W); ``sc_power_w`` is also the battery
            energy of one SC transmission (J).
        reference_power_w: gamma0 N0 W L (W): a link succeeds iff p |h|^2 >= this.
        x_init: (n, D) initial states. sc_gain, ca_gain: (n, T) fading power gains.
        noise: (n, T, D) plant noise (state units).
        label: the method's name, used in error messages.
        sc_delay, ca_delay: (n, T) int >= 0, the delay (steps) of the packet each link
            would send at step t (:class:`wncs_mj.loop.closed_loop.Randomness`); None:
            no delay on that link, today's zero-delay step exactly.
    """

    def __init__(self, config: EvaluationConfig, plant: Plant, controller: Controller,
                 sc_power_w: float, ca_power_w: float, reference_power_w: float,
                 x_init: np.ndarray, sc_gain: np.ndarray, ca_gain: np.ndarray,
                 noise: np.ndarray, label: str, *, sc_delay: np.ndarray | None = None,
                 ca_delay: np.ndarray | None = None) -> None:
        self.config, self.plant, self.ctrl, self.label = config, plant, controller, label
        self.sc_gain, self.ca_gain, self.noise = sc_gain, ca_gain, noise
        self.p_sc, self.p_ca, self.ref = float(sc_power_w), float(ca_power_w), float(reference_power_w)
        n, T, D, Du = int(x_init.shape[0]), config.steps, plant.state_dim, plant.control_dim
        self.n, self.T, self.Du = n, T, Du
        self.x0 = np.asarray(plant.target_state, dtype=np.float64)
        self.trace = Trace.empty(n, T, D, Du)
        self.sensor = Sensor(SensorConfig(battery_j=config.battery_j, sensing_j=config.sensing_j,
                                          recharge_steps=config.recharge_steps), n)
        self.actuator = ActuatorCache(config.actuator, n, config.nc, Du)
        self.forced_ca = np.zeros(T, dtype=bool)
        if config.force_ca_failures > 0:
            self.forced_ca[config.ca_failure_start:config.ca_failure_start + config.force_ca_failures] = True
        self.x = np.array(x_init, dtype=np.float64, copy=True)
        self.ctrl.reset(self.x.copy())
        self.x_last = self.x.copy()
        tr = self.trace
        tr.x_true[:, 0] = self.x
        tr.battery_j[:, 0] = self.sensor.battery_j
        tr.queue[:, 0] = self.sensor.queue
        self.active = ~plant.is_diverged(self.x)
        tr.diverged_at[~self.active] = 0
        self.ack = config.ca_feedback == "ack"
        self.h = plant.transmission.apply
        self.h0 = np.asarray(plant.transmission.derivative(np.zeros(Du)), float)
        self.u_low = np.asarray(plant.control_low, float)
        self.u_high = np.asarray(plant.control_high, float)
        self.t = 0
        self._ran: np.ndarray | None = None
        self._err_skip: np.ndarray | None = None
        self.sc_delay = _check_delays("sc_delay", sc_delay, n, T)
        self.ca_delay = _check_delays("ca_delay", ca_delay, n, T)
        if self.sc_delay is not None:
            self._sc_ring = _Ring(n, int(self.sc_delay.max(initial=0)) + 1, (D,))
            self._sc_superseded = np.zeros((n, self._sc_ring.slots), dtype=np.int64)
            self._sc_newest = np.full(n, -1, dtype=np.int64)  # the reset state: sample of step -1
            self._u_hist = np.zeros((n, max(self._sc_ring.slots - 1, 1), Du))
        if self.ca_delay is not None:
            lag = min(int(self.ca_delay.max(initial=0)), config.nc - 1)
            self._ca_ring = _Ring(n, lag + 1, (config.nc, Du))

    def begin_step(self) -> ScheduleInputs:
        """The scheduler's inputs for the current step t (call :meth:`end_step` next)."""
        if self._ran is not None:
            raise ConfigError(f"{self.label}: begin_step called twice without end_step")
        if self.t >= self.T:
            raise ConfigError(f"{self.label}: all {self.T} steps already run")
        self._ran = self.active.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            x_norm = np.linalg.norm(self.x_last - self.x0, axis=1)
        err = np.asarray(self.ctrl.error_model.predict(x_norm, self.sensor.aoi + 1.0), dtype=np.float64)
        self._err_skip = np.where(np.isnan(err), np.inf, err)
        return ScheduleInputs(queue=self.sensor.queue, battery_j=self.sensor.battery_j,
                              aoi_prev=self.sensor.aoi.copy(), error_if_skip=self._err_skip,
                              active=self._ran)

    def end_step(self, a: np.ndarray | None, gamma: np.ndarray | None,
                 error_forced: np.ndarray | None) -> None:
        """Run the rest of step t with the scheduler's decisions, each (n,).

        Args:
            a: bool, SC transmission scheduled; gamma: Gamma_t in [a, 1];
                error_forced: bool, the error bound forced the transmission. Entries of
                simulations that no longer run are ignored. All three ``None`` under
                ``perfect_comms`` (every state and command delivered, a = Gamma = 1).
        """
        ran, err_skip = self._ran, self._err_skip
        if ran is None or err_skip is None:
            raise ConfigError(f"{self.label}: end_step called before begin_step")
        config, plant, ctrl, sensor, tr, t = self.config, self.plant, self.ctrl, self.sensor, self.trace, self.t
        n, x, x0 = self.n, self.x, self.x0
        nan = np.nan
        p_sc = self.p_sc
        if config.perfect_comms:
            a = np.ones(n, dtype=bool)
            gamma = np.ones(n)
            delivered = a.copy()
            sc_cost = np.minimum(p_sc, sensor.battery_j)
            forced_tx = np.zeros(n, dtype=bool)
        else:
            if a is None or gamma is None or error_forced is None:
                raise ConfigError(f"{self.label}: end_step needs a, gamma and error_forced "
                                  "unless perfect_comms")
            forced_tx = error_forced & ran
            a = a & ran
            gamma = np.where(ran, gamma, 0.0)
            delivered = a & (p_sc * self.sc_gain[:, t] >= self.ref)
            sc_cost = np.full(n, p_sc)
        # Frozen simulations: hand the controller the target as a delivered state so
        # its belief stays finite; none of their values below is recorded.
        frozen = ~ran
        if self.sc_delay is None:
            sc_sent = np.where(delivered & ran, 0, -1)
            sensor.step(a, delivered, gamma, sc_cost)
            x_obs = np.where(frozen[:, None], x0, x)
            x_tilde = ctrl.observe(x_obs, delivered | frozen)
            self.x_last = np.where(delivered[:, None], x, self.x_last)
        else:
            sc_sent = np.where(delivered & ran, self.sc_delay[:, t], -1)
            delivered, age, x_sample, sc_stale = self._sc_arrivals(delivered & ran, t)
            delivered &= ran
            sensor.step(a, delivered, gamma, sc_cost, age=age)
            lags = np.where(frozen, 0, age)
            x_obs = np.where(frozen[:, None], x0, x_sample)
            x_tilde = ctrl.observe_delayed(x_obs, delivered | frozen, lags, self._actions_since(t, lags))
            self.x_last = np.where(delivered[:, None], x_sample, self.x_last)
        plan = np.asarray(ctrl.plan(config.nc), dtype=np.float64)
        if plan.shape != (n, config.nc, self.Du):
            raise ConfigError(f"controller {self.label!r} planned shape {plan.shape}: expected "
                              f"({n}, {config.nc}, {self.Du})")
        if config.perfect_comms:
            ca_ok = ~np.full(n, self.forced_ca[t])
        else:
            ca_ok = (self.p_ca * self.ca_gain[:, t] >= self.ref) & ~self.forced_ca[t]
        if self.ca_delay is None:
            ca_sent = np.where(ca_ok & ran, 0, -1)
            u_app = self.actuator.apply(plan, ca_ok)  # non-finite actions diverge the sim below
        else:
            d_ca = self.ca_delay[:, t]
            ca_ok = ca_ok & (d_ca < config.nc)  # a packet N_c or more steps late is useless
            ca_sent = np.where(ca_ok & ran, d_ca, -1)
            self._ca_ring.put(ca_ok, (t + d_ca) % self._ca_ring.slots, plan, t)
            created, plan_in = self._ca_ring.take(t % self._ca_ring.slots)
            u_app, ca_ok = self.actuator.apply_delayed(plan_in, created >= 0, created)
        with np.errstate(over="ignore", invalid="ignore"):
            cost = plant.stage_cost(x_tilde, u_app)

        step_ok = ran & np.all(np.isfinite(u_app), axis=1)
        if step_ok.all():  # the common case: every simulation steps, no masked copies
            x_new = plant.step(x, u_app) + self.noise[:, t]
        else:
            x_new = x.copy()
            if step_ok.any():
                x_new[step_ok] = plant.step(x[step_ok], u_app[step_ok]) + self.noise[step_ok, t]
            x_new[ran & ~step_ok] = np.nan  # a controller produced non-finite actions
        u_belief = u_app if self.ack else plan[:, 0]
        u_belief = np.where(np.isfinite(u_belief), u_belief, 0.0)
        ctrl.advance(u_belief)
        if self.sc_delay is not None:  # the actions a late state is re-predicted under
            self._u_hist[:, t % self._u_hist.shape[1]] = u_belief
        newly = ran & plant.is_diverged(x_new)
        tr.diverged_at[newly] = t + 1
        self.active = ran & ~newly

        # record step t: values of simulations that no longer run are masked out (fill);
        # where every simulation runs the mask selects everything, so no copy is made
        everyone = bool(ran.all())

        def ran_only(values: np.ndarray, fill: float | bool | np.ndarray = nan) -> np.ndarray:
            if everyone:
                return values
            return np.where(ran.reshape(ran.shape + (1,) * (np.ndim(values) - 1)), values, fill)

        with np.errstate(over="ignore", invalid="ignore"):
            err_true = np.linalg.norm(x_tilde - x, axis=1)
        tr.x_true[:, t + 1] = x_new
        tr.x_tilde[:, t] = ran_only(x_tilde)
        tr.u_planned[:, t] = ran_only(plan[:, 0])
        tr.u_applied[:, t] = ran_only(u_app)
        tr.scheduled[:, t] = ran_only(a, False)
        tr.sc_delivered[:, t] = ran_only(delivered, False)
        tr.ca_delivered[:, t] = ran_only(ca_ok, False)
        tr.aoi[:, t] = ran_only(sensor.aoi)
        tr.battery_j[:, t + 1] = ran_only(sensor.battery_j, tr.battery_j[:, t])
        tr.queue[:, t + 1] = ran_only(sensor.queue, tr.queue[:, t])
        tr.gamma[:, t] = ran_only(gamma)
        tr.sc_power_w[:, t] = ran_only(np.where(a, sc_cost, 0.0))
        tr.cost[:, t] = ran_only(cost)
        tr.error_estimate[:, t] = ran_only(err_skip)
        tr.error_forced[:, t] = forced_tx
        tr.nonaffine[:, t] = ran_only(nonaffine_controls(u_app, self.h, self.h0, self.u_low, self.u_high), False)
        tr.error_true[:, t] = ran_only(err_true)
        tr.sc_delay[:, t] = sc_sent
        tr.ca_delay[:, t] = ca_sent
        if self.sc_delay is not None:
            tr.sc_stale[:, t] = np.where(ran, sc_stale, 0)

        self.x = x_new
        self.t = t + 1
        self._ran = self._err_skip = None

    def _sc_arrivals(self, sent: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """SC delays: send x_t where ``sent`` (n,) bool (arriving at t + d_t), then
        receive step t's arrivals.

        Returns (n,) each: a fresh sample arrived (newer than every sample received
        before), its age t - s (0 where none), (n, D) the sample x_s (rows where fresh),
        and how many arrivals were discarded as stale.
        """
        ring, now = self._sc_ring, t % self._sc_ring.slots
        slot = (t + self.sc_delay[:, t]) % ring.slots
        # a packet already in the slot arrives with this newer one and loses to it
        rows = np.flatnonzero(sent)
        self._sc_superseded[rows, slot[rows]] += ring.time[rows, slot[rows]] >= 0
        ring.put(sent, slot, self.x, t)
        s_time, x_sample = ring.take(now)
        fresh = (s_time >= 0) & (s_time > self._sc_newest)
        stale = self._sc_superseded[:, now] + ((s_time >= 0) & ~fresh)
        self._sc_superseded[:, now] = 0
        self._sc_newest = np.where(fresh, s_time, self._sc_newest)
        return fresh, np.where(fresh, t - s_time, 0), x_sample, stale

    def _actions_since(self, t: int, lags: np.ndarray) -> np.ndarray:
        """(n, max lag, D'): row i holds the belief's actions of steps t - lags[i] ..
        t - 1 first (what ``observe_delayed`` re-predicts under; the rest is unused)."""
        hist = self._u_hist
        j = np.arange(int(lags.max(initial=0)))
        idx = (t - lags[:, None] + j[None, :]) % hist.shape[1]
        return hist[np.arange(self.n)[:, None], idx]

    def finish(self) -> Trace:
        """The filled trace (with the diverged simulations' tail costs), after all T steps."""
        if self.t != self.T:
            raise ConfigError(f"{self.label}: finish after {self.t} of {self.T} steps")
        self.trace.tail_cost[:] = tail_costs(self.plant, self.trace)
        return self.trace


class _Ring:
    """In-flight packets of one link, n simulations x ``slots`` arrival slots: the packet
    arriving at step tau sits in slot tau % slots (slots = the largest delay + 1, so the
    pending arrivals t .. t + slots - 1 never share one); a later packet for the same
    slot replaces the earlier (it is newer)."""

    def __init__(self, n: int, slots: int, shape: tuple[int, ...]) -> None:
        self.slots = slots
        self.time = np.full((n, slots), -1, dtype=np.int64)  # the packet's send step; -1 empty
        self.data = np.zeros((n, slots) + shape)

    def put(self, send: np.ndarray, slot: np.ndarray, data: np.ndarray, t: int) -> None:
        """Rows where ``send`` (n,) bool put ``data`` (n, ...) sent at t into ``slot`` (n,)."""
        rows = np.flatnonzero(send)
        self.time[rows, slot[rows]] = t
        self.data[rows, slot[rows]] = data[rows]

    def take(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """Empty ``slot``: ((n,) send steps, -1 where nothing arrives; (n, ...) the data)."""
        time, data = self.time[:, slot].copy(), self.data[:, slot].copy()
        self.time[:, slot] = -1
        return time, data


def _check_delays(name: str, delays: np.ndarray | None, n: int, steps: int) -> np.ndarray | None:
    """``delays`` as an (n, T) int64 array of values >= 0 (None stays None)."""
    if delays is None:
        return None
    arr = np.asarray(delays)
    if arr.shape != (n, steps) or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 0):
        raise ConfigError(f"{name} has shape {arr.shape} dtype {arr.dtype}; accepted: ({n}, {steps}) "
                          "integers >= 0 (steps), or None for no delay")
    return arr.astype(np.int64)


NONAFFINE_TOLERANCE: float = 0.05
"""``nonaffine``: |h(u) - h'(0) u| > this share of |h'(0) u|."""


def nonaffine_controls(u: np.ndarray, h: Callable[[np.ndarray], np.ndarray], h0: np.ndarray,
                       low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(N, D') bool: |h(u_c) - h'(0) u_c| > 5% of |h'(0) u_c|, u_c = clip(u, low, high).

    Args:
        u: (N, D') applied controls (before h; non-finite entries give False).
        h: the transmission; h0: (D',) its slope at 0; low, high: (D',) admissible range.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        uc = np.clip(np.where(np.isfinite(u), u, 0.0), low, high)
        lin = h0 * uc
        return np.abs(np.asarray(h(uc)) - lin) > NONAFFINE_TOLERANCE * np.abs(lin)


def tail_costs(plant: Plant, trace: Trace) -> np.ndarray:
    """(N,) the stage cost of each diverged simulation's last finite true state with
    u = 0 (the cost charged per step after divergence); 0 where it never diverged."""
    out = np.zeros(trace.sims)
    du = trace.u_applied.shape[2]
    for i in np.flatnonzero(trace.diverged_at >= 0):
        xs = trace.x_true[i, :int(trace.diverged_at[i]) + 1]
        finite = np.flatnonzero(np.all(np.isfinite(xs), axis=1))
        if finite.size:
            with np.errstate(over="ignore", invalid="ignore"):
                c = float(np.asarray(plant.stage_cost(xs[finite[-1]][None], np.zeros((1, du))))[0])
            out[i] = c if np.isfinite(c) else np.inf
        else:
            out[i] = np.inf
    return out
