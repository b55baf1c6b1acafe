"""One control loop stepped from outside: the body of the batched closed loop.

A :class:`LoopStepper` holds one method's loop over n simulations (plant, controller,
links, sensor, actuator, the pre-drawn randomness, the trace being filled). Each control
step is two calls, so that whoever decides the SC transmissions can sit between them:

1. :meth:`LoopStepper.begin_step` returns the scheduler's inputs for step t
   (:class:`ScheduleInputs`: queue, battery, AoI, the skip error, which simulations run);
2. :meth:`LoopStepper.end_step` takes the decisions (a_t, Gamma_t, which transmissions the
   error bound forced; on a shared channel, which packets collided) and runs the rest.

The single-loop evaluation (:func:`wncs_mj.loop.closed_loop.run_evaluation`) puts the
per-loop :class:`wncs_mj.wireless.LyapunovScheduler` between the two calls; the
multi-loop evaluation (:mod:`wncs_mj.loop.multi_loop`) puts one medium access over every
loop's inputs there (:mod:`wncs_mj.wireless.link`).

A step t, in the order :meth:`LoopStepper.end_step` runs it (vectorised over n):

1. Scheduler: a_t, Gamma_t from Q_t, p_b,t, beta_{t-1}, p_SC, p_s and the skip error
   (:meth:`LoopStepper.begin_step`); under ``perfect_comms`` not consulted.
2. SC link (:class:`wncs_mj.wireless.link.ScLink`): fading, collisions, delays;
   ``delivered`` is whether a (fresh) state reaches the controller now.
3. Sensor (:class:`wncs_mj.wireless.Sensor`): battery pays what was sent, AoI, queue.
4. Controller: x_tilde_t = observe(x_t, delivered) (a late sample: ``observe_delayed``,
   re-predicted under the actions the belief advanced with since); plan N_c actions.
5. CA link (:class:`wncs_mj.wireless.link.CaLink`): fading, the forced-failure window,
   delays; the packet arriving now.
6. Actuator (:class:`wncs_mj.wireless.ActuatorCache`, policy cache | b1 | b2): u_applied.
7. Plant: J_t = stage_cost(x_tilde_t, u_applied_t) (paper eq. our_stabilitycost);
   x_{t+1} = plant.step(x_t, u_applied_t) + n_t (h applied only inside the plant); the
   controller advances its belief with u (CA feedback, below).
8. Trace: step t's values (those of frozen simulations masked out).

CA feedback (``EvaluationConfig.ca_feedback``; the paper does not say how the controller
learns what was applied): ``none``, the action it sent, plan[:, 0] (a lost command goes
unnoticed until the next delivery; what the paper implies); ``piggyback``, each SC
packet carries the actions applied since the last delivery: with or without SC delay
this changes nothing (the delivered x_s already reflects every action before s, and
the re-prediction to now needs actions after s, which no packet sampled at s carries;
a test checks the traces equal ``none``'s); ``ack`` (default), the actuator
acknowledges every command on the reverse CA link within the step, in the *same*
fading block (reciprocal channel), so a missing ack is exactly a lost command and the
belief advances with u_applied (under CA delay: a zero-delay report of the applied
action). An ack on an independently fading link is not modelled.

Error-forced transmissions: ``Trace.error_forced`` marks steps where the scheduler sent
(a_t = 1) but, solved again with the error constraint removed (E_hat := 0), would not
have: the constraint (1 - a) E_hat <= delta forced the transmission.

Plans: a packet carries N_c planned actions, but an actuator applies entry k of the plan
sent at t only at step t + k, when the k packets after it are all lost (``cache``; ``b1``
and ``b2`` apply entry 0 only). The CA link's fading and forced window are drawn before
the run, so :meth:`wncs_mj.wireless.ActuatorCache.entries_read` knows, per step, how many
leading entries any simulation can apply (N_c on a link with delays). A controller that
says ``plans_prefix_stable`` (its ``plan(h)`` is the first h entries of ``plan(N_c)`` bit
for bit: the latent LQR and the oracle roll a feedback policy forward) is asked for those
entries only and the rest of the packet is NaN; the applied actions and every trace value
are the same bits as planning all N_c (a test checks), and under perfect communication or
a reliable CA link the controller computes one entry per step instead of N_c. A controller
without the flag (e.g. a receding-horizon one, whose first action depends on the horizon)
is asked for N_c.

Divergence: a simulation whose state leaves the plant's divergence bound (or turns
non-finite, e.g. from non-finite actions) is frozen: not stepped again, its values
masked in the trace, its tail cost charged (:func:`tail_costs`). A frozen simulation
costs no physics; its belief is set to the target once (a delivered x0, keeping it
finite) and then follows its own plan, so it no longer invalidates the controller's plan cache
(a latent-LQR controller still encodes the frozen rows beside each step's delivered
ones: its encoder's float32 rounding depends on the batch, and this keeps the live
simulations' bits). Once every simulation is frozen nothing runs and nothing more is
written: :meth:`LoopStepper.skip_frozen` moves to a later step, and the finished trace
stores only the steps before it (:mod:`wncs_mj.loop.trace`, "Stored steps").

Trace storage: the trace grows with the run (:func:`wncs_mj.loop.trace.storage_steps`),
so a run whose simulations all freeze early touches memory for the steps it ran only, not
for T (a step's column of an (N, T) array would touch one page in every row).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from wncs_mj.control import Controller
from wncs_mj.errors import ConfigError
from wncs_mj.loop.config import EvaluationConfig
from wncs_mj.loop.trace import Trace, storage_steps
from wncs_mj.plants import Plant
from wncs_mj.wireless import ActuatorCache, Sensor, SensorConfig
from wncs_mj.wireless.link import CaLink, ScAdmission, ScLink, ScOutcome, StepColumns
from wncs_mj.wireless.sensor_policy import SensorView, read_only

__all__ = ["LoopStepper", "ScheduleInputs", "NONAFFINE_TOLERANCE", "nonaffine_controls", "tail_costs"]

OVERLAP_PHYSICS: bool = False
"""Run each step's physics in a worker thread while the stage cost is computed and the
controller advances its belief (the only controller work that step's physics does not
wait for: the plan that gives u_t comes first, and the next step's observation needs
x_{t+1}). Same values either way; off by default: it can hide at most the belief update
and the stage cost (about 100 us a step at N = 100), and the hand-off costs more: the
worker needs the GIL to start and to finish the step, measured on the quiet 2-core
machine at about 160 us a step even with the interpreter's switch interval cut to 20 us,
and under the default 5 ms interval the physics waited for the main thread's GIL
(bench/evaluate.py ``--overlap`` measures the loop both ways and checks the traces;
README, Benchmarks, "Sixth pass")."""

_POOL: list[ThreadPoolExecutor] = []


def _physics_pool() -> ThreadPoolExecutor:
    """The one-worker pool :data:`OVERLAP_PHYSICS` steps the physics on (made once)."""
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="wncs-physics"))
    return _POOL[0]


@dataclass(frozen=True)
class ScheduleInputs:
    """What the scheduler needs for step t, each (n,).

    Attributes:
        queue: Q_t. battery_j: p_b,t (J). aoi_prev: beta_{t-1} (steps).
        error_if_skip: E_hat(||x_last - x0||, beta_{t-1} + 1) (state units; +inf where
            the error model gave NaN, which forces a transmission; NaN everywhere where
            the controller has no error model).
        active: the simulation is still running (not diverged and frozen).
        x_last_norm: ||x_last - x0||, the newest received state's deviation.
        has_error_model: False where the controller has no error model.
    """

    queue: np.ndarray
    battery_j: np.ndarray
    aoi_prev: np.ndarray
    error_if_skip: np.ndarray
    active: np.ndarray
    x_last_norm: np.ndarray | None = None
    has_error_model: bool = True


class LoopStepper:
    """One method's closed loop over n simulations, stepped by :meth:`begin_step` /
    :meth:`end_step` (module docstring).

    Args:
        config: the evaluation's settings (steps, sensor, actuator, links' options).
        plant: the plant.
        controller: a ready controller for ``plant`` (reset here to the initial states).
        sc_power_w, ca_power_w: transmit powers (W); ``sc_power_w`` is also the battery
            energy of one SC transmission (J). Each of the three powers a number or (n,)
            one per simulation (stacked evaluations).
        reference_power_w: gamma0 N0 W L (W): a link succeeds iff p |h|^2 >= this.
        x_init: (n, D) initial states. sc_gain, ca_gain: (n, T) fading power gains.
        noise: (n, T, D) plant noise (state units).
        label: the method's name, used in error messages.
        sc_delay, ca_delay: (n, T) int >= 0, the delay (steps) of the packet each link
            would send at step t (:class:`wncs_mj.loop.closed_loop.Randomness`); None:
            no delay on that link, today's zero-delay step exactly.
        ca_failures: (start, count) (n,) ints, the forced CA failure window of each
            simulation, instead of ``config``'s one (stacked evaluations).
    """

    def __init__(self, config: EvaluationConfig, plant: Plant, controller: Controller,
                 sc_power_w: float | np.ndarray, ca_power_w: float | np.ndarray,
                 reference_power_w: float | np.ndarray,
                 x_init: np.ndarray, sc_gain: np.ndarray, ca_gain: np.ndarray,
                 noise: np.ndarray, label: str, *, sc_delay: np.ndarray | None = None,
                 ca_delay: np.ndarray | None = None,
                 ca_failures: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.config, self.plant, self.ctrl, self.label = config, plant, controller, label
        self.noise = noise
        self._noise_at = StepColumns(noise)  # noise[:, t], read step by step
        n, T, D, Du = int(x_init.shape[0]), config.steps, plant.state_dim, plant.control_dim
        self.n, self.T, self.Du = n, T, Du
        for name, arr in (("sc_gain", sc_gain), ("ca_gain", ca_gain)):
            if np.shape(arr) != (n, T):
                raise ConfigError(f"{name} has shape {np.shape(arr)}; accepted: ({n}, {T}) fading power gains")
        self.x0 = np.asarray(plant.target_state, dtype=np.float64)
        self._x0_rows = np.tile(self.x0, (n, 1))  # (n, D): numpy's loop over (n, D) - (D,) runs row by row
        # every entry of a stored step is written (its column, by _record); the trace grows
        # as the run goes on (module docstring, "Trace storage")
        self.trace = Trace.empty(n, storage_steps(T), D, Du, prefilled=False)
        self._stored: int | None = None  # steps stored, once every simulation froze (skip_frozen)
        self.sc_link = ScLink(sc_power_w, reference_power_w, sc_gain, sc_delay, config.perfect_comms, D)
        self.ca_link = CaLink(ca_power_w, reference_power_w, ca_gain, ca_delay, config.perfect_comms,
                              (config.ca_failure_start, config.force_ca_failures) if ca_failures is None
                              else ca_failures, config.nc, Du)
        self.sensor = Sensor(SensorConfig(battery_j=config.battery_j, sensing_j=config.sensing_j,
                                          recharge_steps=config.recharge_steps), n)
        self.actuator = ActuatorCache(config.actuator, n, config.nc, Du)
        # a controller whose plan(h) is the first h entries of plan(N_c) (a feedback
        # policy rolled forward) is asked only for the entries an actuator can apply:
        # the rest of the N_c in the packet are NaN and never read (module doc, "Plans")
        self._prefix_plans = bool(getattr(controller, "plans_prefix_stable", False))
        self._entries_from, self._entries = 0, np.zeros(0, dtype=np.int64)
        self.x = np.array(x_init, dtype=np.float64, copy=True)
        self._batch_with = bool(getattr(controller, "accepts_batch_with", False))
        set_replan = getattr(controller, "set_replan", None)  # latent LQR: EvaluationConfig.replan
        if set_replan is not None:
            set_replan(config.replan)
        self.ctrl.reset(self.x.copy())
        self.x_last = self.x.copy()
        tr = self.trace
        tr.x_true[:, 0] = self.x
        tr.battery_j[:, 0] = self.sensor.battery_j
        tr.queue[:, 0] = self.sensor.queue
        self.active = ~plant.is_diverged(self.x)
        tr.diverged_at[~self.active] = 0
        self._settled = np.zeros(n, dtype=bool)  # frozen and the belief set to the target
        self.ack = config.ca_feedback == "ack"
        self.h = plant.transmission.apply
        self.h0 = np.asarray(plant.transmission.derivative(np.zeros(Du)), float)
        self.u_low = np.asarray(plant.control_low, float)
        self.u_high = np.asarray(plant.control_high, float)
        self.t = 0
        self._derived_to = 0  # steps [0, this) have error_true and nonaffine (:meth:`recorded`)
        self._ran: np.ndarray | None = None
        self._err_skip: np.ndarray | None = None
        if self.sc_link.delay is not None:  # the actions a late state is re-predicted under
            self._u_hist = np.zeros((n, max(self.sc_link.slots - 1, 1), Du))

    def begin_step(self) -> ScheduleInputs:
        """The scheduler's inputs for the current step t (call :meth:`end_step` next).

        ``error_if_skip`` = E_hat(||x_last - x0||, beta_{t-1} + 1): the error at the AoI
        the belief would have if this step is skipped (the error models are fitted on
        AoI-labelled samples: after beta - 1 prediction steps), x_last the newest state
        the controller received (at t = 0 the initial state). The norm is of the
        deviation from the target, what the error models are fitted on; every shipped
        plant has x0 = 0, where it is the paper's ||x_{t - beta_t}||. The scheduler sees
        the controller's AoI and x_last (it is told of each arrival at once), not the
        packets in flight: while one is in flight the AoI keeps growing.
        """
        if self._ran is not None:
            raise ConfigError(f"{self.label}: begin_step called twice without end_step")
        if self.t >= self.T:
            raise ConfigError(f"{self.label}: all {self.T} steps already run")
        self._ran = self.active.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            # np.linalg.norm(d, axis=1) as it computes it (sqrt of the row sums of d * d),
            # without its argument handling
            d = self.x_last - self._x0_rows
            x_norm = np.sqrt(np.add.reduce(d * d, axis=1))
        model = self.ctrl.error_model
        if model is None:  # a controller without one: only a policy that does not read it
            self._err_skip = np.full(self.n, np.nan)
        else:
            err = np.asarray(model.predict(x_norm, self.sensor.aoi + 1.0), dtype=np.float64)
            if err.shape != (self.n,):
                raise ConfigError(f"{self.label}: error_model.predict returned shape {err.shape}; accepted "
                                  f"({self.n},) errors (state units)")
            self._err_skip = np.where(np.isnan(err), np.inf, err)
        return ScheduleInputs(queue=self.sensor.queue, battery_j=self.sensor.battery_j,
                              aoi_prev=self.sensor.aoi.copy(), error_if_skip=self._err_skip,
                              active=self._ran, x_last_norm=x_norm, has_error_model=model is not None)

    def sensor_view(self, inp: ScheduleInputs, sc_power_w: np.ndarray) -> SensorView:
        """The read-only :class:`wncs_mj.wireless.sensor_policy.SensorView` of step t
        (after :meth:`begin_step`; ``sc_power_w`` (n,) the SC power of each simulation)."""
        return SensorView(step=self.t, aoi=read_only(inp.aoi_prev.astype(np.int64)),
                          battery_j=read_only(inp.battery_j), sc_power_w=sc_power_w,
                          predicted_error=read_only(inp.error_if_skip) if inp.has_error_model else None,
                          delta=float(self.config.delta), x_last_norm=read_only(inp.x_last_norm),
                          queue=read_only(inp.queue), sensing_j=float(self.config.sensing_j),
                          active=read_only(inp.active))

    def end_step(self, a: np.ndarray | None, gamma: np.ndarray | None,
                 error_forced: np.ndarray | None, *, collided: np.ndarray | None = None) -> None:
        """Run the rest of step t with the scheduler's decisions, each (n,): SC link,
        sensor, controller, CA link, actuator, plant, trace.

        Args:
            a: bool, SC transmission scheduled; gamma: Gamma_t in [a, 1];
                error_forced: bool, the error bound forced the transmission. Entries of
                simulations that no longer run are ignored. All three ``None`` under
                ``perfect_comms`` (every state and command delivered, a = Gamma = 1).
            collided: bool or None, the SC packet was sent (the battery pays) but lost
                to another sender on a shared channel (:mod:`wncs_mj.wireless.link`).
        """
        ran, err_skip = self._ran, self._err_skip
        if ran is None or err_skip is None:
            raise ConfigError(f"{self.label}: end_step called before begin_step")
        if not ran.any():  # every simulation frozen: nothing runs, the step is recorded
            self.skip_frozen(self.t + 1)
            return
        plant, ctrl, sensor, t = self.plant, self.ctrl, self.sensor, self.t
        x, x0 = self.x, self.x0
        # every simulation runs (the common case): the frozen rows' masks below are all
        # False, and the arrays they would select from are used as they are
        everyone = bool(ran.all())
        frozen = None if everyone else ~ran
        # frozen simulations get the target as a delivered state once, at their first
        # frozen step, so the belief stays finite (none of their values is recorded);
        # after that nothing new reaches them and the controller's plan cache holds
        if frozen is not None:
            reset = frozen & ~self._settled
            self._settled |= frozen
        # scheduler's decisions, as the SC link admits them (perfect comms: a = Gamma = 1)
        sent = self.sc_link.admit(a, gamma, error_forced, ran, sensor.battery_j, self.label)
        # SC link: fading, collisions, delays (module wncs_mj.wireless.link)
        sc = self.sc_link.transmit(t, sent.a, x, ran, lost=collided)
        # sensor: battery pays what was sent, AoI from the delivered sample's age, queue
        sensor.step(sent.a, sc.delivered, sent.gamma, sent.energy_j, age=sc.age)
        # controller: belief from the delivered state (frozen simulations get the target
        # as a delivered state so the belief stays finite; none of their values is
        # recorded), a late state re-predicted under the actions the belief advanced with
        if frozen is None:
            x_obs, told = sc.sample, sc.delivered
        else:
            x_obs, told = np.where(frozen[:, None], x0, sc.sample), sc.delivered | reset
        # (a controller whose encoder rounds by batch encodes the frozen rows alongside)
        extra = {"batch_with": frozen} if self._batch_with and frozen is not None else {}
        if sc.age is None:
            x_tilde = ctrl.observe(x_obs, told, **extra)
        else:
            lags = sc.age if frozen is None else np.where(frozen, 0, sc.age)
            x_tilde = ctrl.observe_delayed(x_obs, told, lags, self._actions_since(t, lags), **extra)
        self.x_last = np.where(sc.delivered[:, None], sc.sample, self.x_last)
        nc = self.config.nc
        h = self._plan_entries(t) if self._prefix_plans else nc
        plan = np.asarray(ctrl.plan(h), dtype=np.float64)
        if plan.shape != (self.n, h, self.Du):
            raise ConfigError(f"controller {self.label!r} planned shape {plan.shape}: expected "
                              f"({self.n}, {h}, {self.Du})")
        if h < nc:  # entries no actuator applies (never read: NaN would show if they were)
            plan = np.concatenate([plan, np.full((self.n, nc - h, self.Du), np.nan)], axis=1)
        # CA link, then the actuator (non-finite actions diverge the simulation below)
        ca = self.ca_link.transmit(t, plan, ran)
        u_app, ca_ok = self.actuator.apply_delayed(ca.plan, ca.arrived, ca.created)
        # plant: stage cost J_t = stage_cost(x_tilde_t, u_t), x_{t+1} = step(x_t, u_t) + n_t
        # (OVERLAP_PHYSICS: the physics in a worker thread while the belief advances;
        # MuJoCo's rollout releases the GIL)
        pending = _physics_pool().submit(self._advance_plant, ran, u_app, everyone) if OVERLAP_PHYSICS else None
        with np.errstate(over="ignore", invalid="ignore"):
            cost = plant.stage_cost(x_tilde, u_app)
        x_new = self._advance_plant(ran, u_app, everyone) if pending is None else None
        # the belief advances with the action it sent (ca_feedback none / piggyback) or
        # with the applied one (ack: the reverse CA link shares the command's fading block)
        u_belief = u_app if self.ack else plan[:, 0]
        if frozen is not None:  # a frozen belief follows its own plan (the cache holds)
            u_belief = np.where(frozen[:, None], plan[:, 0], u_belief)
        u_belief = np.where(np.isfinite(u_belief), u_belief, 0.0)
        ctrl.advance(u_belief)
        if sc.age is not None:
            self._u_hist[:, t % self._u_hist.shape[1]] = u_belief
        if pending is not None:
            x_new = pending.result()
        newly = plant.is_diverged(x_new)
        if frozen is not None:
            newly &= ran
        self.trace.diverged_at[newly] = t + 1
        self.active = ran & ~newly
        self._record(t, everyone, ran, x_new, x_tilde, plan, u_app, sent, sc, ca_ok, ca.sent_delay, cost, err_skip)
        self.x = x_new
        self.t = t + 1
        self._ran = self._err_skip = None

    def _plan_entries(self, t: int, chunk: int = 64) -> int:
        """How many leading entries of the plan sent at step t an actuator can apply
        (:meth:`wncs_mj.wireless.ActuatorCache.entries_read`), worked out for ``chunk``
        steps at a time from the CA arrivals of those steps and the N_c - 1 after them (a
        run stopped early never reads the rest)."""
        k = t - self._entries_from
        if not 0 <= k < self._entries.shape[0]:
            stop = min(self.T, t + chunk)
            window = self.ca_link.arrivals(t, min(self.T, stop + self.config.nc - 1))
            self._entries = self.actuator.entries_read(window, stop - t)[: stop - t]
            self._entries_from, k = t, 0
        return int(self._entries[k])

    def _advance_plant(self, ran: np.ndarray, u_app: np.ndarray, everyone: bool) -> np.ndarray:
        """x_{t+1} of the simulations that run with finite actions (NaN where a
        controller produced non-finite ones; frozen rows unchanged); ``everyone``: every
        simulation runs (``ran`` all True)."""
        x, t = self.x, self.t
        noise = self._noise_at[t]
        if everyone and np.isfinite(u_app).all():  # the common case: every simulation steps
            return self.plant.step(x, u_app) + noise
        step_ok = ran & np.all(np.isfinite(u_app), axis=1)
        if step_ok.all():  # the common case: every simulation steps, no masked copies
            return self.plant.step(x, u_app) + noise
        x_new = x.copy()
        if step_ok.any():
            x_new[step_ok] = self.plant.step(x[step_ok], u_app[step_ok]) + noise[step_ok]
        x_new[ran & ~step_ok] = np.nan
        return x_new

    def _record(self, t: int, everyone: bool, ran: np.ndarray, x_new: np.ndarray, x_tilde: np.ndarray, plan: np.ndarray,
                u_app: np.ndarray, sent: ScAdmission, sc: ScOutcome, ca_ok: np.ndarray,
                ca_sent: np.ndarray, cost: np.ndarray, err_skip: np.ndarray) -> None:
        """Step t into the trace: values of simulations that no longer run are masked out
        (fill); where ``everyone`` runs the mask selects everything, no copy made.
        ``error_true`` and ``nonaffine`` follow from recorded values and are filled per
        block (:meth:`recorded`)."""
        if t >= self.trace.stored_steps:  # full: grow (module docstring, "Trace storage")
            self.trace = self.trace.resized(storage_steps(self.T, self.trace.stored_steps))
        tr, sensor, nan = self.trace, self.sensor, np.nan

        def ran_only(values: np.ndarray, fill: float | bool | np.ndarray = nan) -> np.ndarray:
            if everyone:
                return values
            return np.where(ran.reshape(ran.shape + (1,) * (np.ndim(values) - 1)), values, fill)

        tr.x_true[:, t + 1] = x_new
        tr.x_tilde[:, t] = ran_only(x_tilde)
        tr.u_planned[:, t] = ran_only(plan[:, 0])
        tr.u_applied[:, t] = ran_only(u_app)
        tr.scheduled[:, t] = ran_only(sent.a, False)
        tr.sc_delivered[:, t] = ran_only(sc.delivered, False)
        tr.ca_delivered[:, t] = ran_only(ca_ok, False)
        tr.aoi[:, t] = ran_only(sensor.aoi)
        tr.battery_j[:, t + 1] = ran_only(sensor.battery_j, tr.battery_j[:, t])
        tr.queue[:, t + 1] = ran_only(sensor.queue, tr.queue[:, t])
        tr.gamma[:, t] = ran_only(sent.gamma)
        tr.sc_power_w[:, t] = ran_only(np.where(sent.a, sent.energy_j, 0.0))
        tr.cost[:, t] = ran_only(cost)
        tr.error_estimate[:, t] = ran_only(err_skip)
        tr.error_forced[:, t] = sent.error_forced
        tr.sc_delay[:, t] = sc.sent_delay
        tr.ca_delay[:, t] = ca_sent
        if sc.stale is not None:
            tr.sc_stale[:, t] = sc.stale

    def recorded(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """:meth:`Trace.slice_steps` of steps [start, stop) (already run), with the
        derived per-step values filled first (:meth:`_derive`)."""
        if not 0 <= start <= stop <= self.t:
            raise ConfigError(f"{self.label}: recorded({start}, {stop}) at step {self.t}: expected "
                              f"0 <= start <= stop <= {self.t}")
        self._derive(stop)
        return self._stored_trace().slice_steps(start, stop)

    def _stored_trace(self) -> Trace:
        """Once every simulation froze, the trace of the steps before that (horizon T:
        the steps after hold the masked and held values); else the trace being filled
        (its steps up to the current one written, all T once the run is over)."""
        if self._stored is not None:
            return self.trace.resized(self._stored, horizon_steps=self.T)
        return self.trace

    def _derive(self, stop: int) -> None:
        """Fill ``error_true`` (||x_tilde_t - x_t||) and ``nonaffine``
        (:func:`nonaffine_controls` of u_applied) for the steps recorded since the last
        call, up to ``stop``, in one vectorised pass per array: elementwise the same
        operations on the same values as per step (NaN and False where a simulation did
        not run: its x_tilde and u_applied are NaN there)."""
        a, tr = self._derived_to, self.trace
        if self._stored is not None:
            stop = min(stop, self._stored)
        if stop <= a:
            return
        with np.errstate(over="ignore", invalid="ignore"):
            tr.error_true[:, a:stop] = np.linalg.norm(tr.x_tilde[:, a:stop] - tr.x_true[:, a:stop], axis=2)
        u = tr.u_applied[:, a:stop]
        tr.nonaffine[:, a:stop] = nonaffine_controls(u.reshape(-1, self.Du), self.h, self.h0, self.u_low,
                                                     self.u_high).reshape(u.shape)
        self._derived_to = stop

    def skip_frozen(self, stop: int) -> None:
        """Move over steps t .. stop - 1 of a batch in which every simulation is frozen,
        to step ``stop``, with no scheduler, link, controller or physics run and nothing
        written: the trace stores the steps before the first skipped one, and the
        skipped steps hold exactly the masked and held values :meth:`end_step` would
        record for frozen simulations (:meth:`Trace.padded` writes them out;
        :mod:`wncs_mj.loop.trace`, "Stored steps").

        Raises:
            ConfigError: a simulation is still running, or ``stop`` is not in
                (t, T].
        """
        t = self.t
        if self.active.any():
            raise ConfigError(f"{self.label}: skip_frozen with {int(self.active.sum())} simulations running")
        if not t < stop <= self.T:
            raise ConfigError(f"{self.label}: skip_frozen(stop={stop}) at step {t}: expected {t} < stop <= {self.T}")
        self._derive(t)
        if self._stored is None:
            self._stored = t
        self.t = stop
        self._ran = self._err_skip = None

    def _actions_since(self, t: int, lags: np.ndarray) -> np.ndarray:
        """(n, max lag, D'): row i holds the belief's actions of steps t - lags[i] ..
        t - 1 first (what ``observe_delayed`` re-predicts under; the rest is unused)."""
        hist = self._u_hist
        j = np.arange(int(lags.max(initial=0)))
        idx = (t - lags[:, None] + j[None, :]) % hist.shape[1]
        return hist[np.arange(self.n)[:, None], idx]

    def finish(self) -> Trace:
        """The filled trace (with the diverged simulations' tail costs), after all T steps:
        all T steps stored, or, where every simulation froze at step S < T, the S before
        it (horizon T; :mod:`wncs_mj.loop.trace`, "Stored steps")."""
        if self.t != self.T:
            raise ConfigError(f"{self.label}: finish after {self.t} of {self.T} steps")
        self._derive(self.T)
        trace = self._stored_trace()
        trace.tail_cost[:] = tail_costs(self.plant, trace)
        return trace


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
    u = 0 (the cost charged per step after divergence); 0 where it never diverged.

    One batched ``stage_cost`` over the diverged simulations (a row's cost is its own
    einsum, the same bits as one call per simulation)."""
    out = np.zeros(trace.sims)
    du = trace.u_applied.shape[2]
    div = np.flatnonzero(trace.diverged_at >= 0)
    if div.size == 0:
        return out
    last = _last_finite_state(trace.x_true, div, trace.diverged_at[div])
    has = last >= 0
    if has.any():
        xs = trace.x_true[div[has], last[has]]
        with np.errstate(over="ignore", invalid="ignore"):
            c = np.asarray(plant.stage_cost(xs, np.zeros((int(has.sum()), du))), dtype=np.float64)
        out[div[has]] = np.where(np.isfinite(c), c, np.inf)
    out[div[~has]] = np.inf
    return out


def _last_finite_state(x_true: np.ndarray, rows: np.ndarray, upto: np.ndarray, near: int = 8) -> np.ndarray:
    """(k,) for each simulation ``rows[i]`` the largest index t <= ``upto[i]`` at which
    ``x_true[rows[i], t]`` is finite in every entry, -1 where none is.

    Looks back ``near`` steps from ``upto`` first (a diverged state is mostly finite
    itself, or one step past a finite one), then scans the rows not resolved there in
    full, so it reads O(k) states rather than the whole (k, T + 1, D) history."""
    last = np.full(rows.size, -1, dtype=np.int64)
    todo = np.arange(rows.size)
    for back in range(near):
        idx = upto[todo] - back
        ok = idx >= 0
        found = np.zeros(todo.size, dtype=bool)
        found[ok] = np.all(np.isfinite(x_true[rows[todo[ok]], idx[ok]]), axis=1)
        last[todo[found]] = idx[found]
        todo = todo[~found & ok]
        if todo.size == 0:
            return last
    xs = x_true[rows[todo]]  # (k', T + 1, D): the rows whose last finite state lies further back
    finite = np.all(np.isfinite(xs), axis=2) & (np.arange(xs.shape[1])[None, :] <= upto[todo][:, None])
    back_idx = xs.shape[1] - 1 - np.argmax(finite[:, ::-1], axis=1)
    last[todo] = np.where(finite.any(axis=1), back_idx, -1)
    return last
