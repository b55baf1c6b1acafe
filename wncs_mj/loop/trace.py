"""The per-method record of one batched closed-loop evaluation.

Shapes: N simulations, T steps, D state entries, D' controls. Step t's entries describe
what happened during control period t (from x_true[:, t] to x_true[:, t + 1]); the
``(N, T + 1)`` arrays hold the value *before* step t at index t and the final value at
index T.

A simulation that diverges is frozen: ``diverged_at[n]`` is the first index t with
``x_true[n, t]`` diverged (``plant.is_diverged``), steps ``t >= diverged_at`` are not
run, ``x_true`` keeps the diverged state, float per-step arrays hold NaN, booleans
False, and ``battery_j``/``queue`` keep their last value (:data:`MASKED`, :data:`HELD`).

Stored steps: once every simulation is frozen, no step after it holds anything but those
masked and held values, and the loop does not write them: a trace whose simulations were
all frozen from step S < T on stores S steps (``(N, S)`` and ``(N, S + 1)`` arrays,
``stored_steps`` = S) and says its horizon (``horizon_steps`` = T; ``steps`` is T either
way). :meth:`Trace.padded` writes the rest out, :meth:`Trace.slice_steps` fills the
steps it is asked for past S, and :func:`wncs_mj.loop.metrics.compute_metrics` reads a
stored trace as it stands, with the same numbers bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wncs_mj.errors import ConfigError

TRACE_FIELDS: tuple[str, ...] = (
    "x_true", "x_tilde", "u_planned", "u_applied", "scheduled", "sc_delivered",
    "ca_delivered", "aoi", "battery_j", "queue", "gamma", "sc_power_w", "cost",
    "error_estimate", "error_true", "error_forced", "nonaffine", "diverged_at", "tail_cost",
    "sc_delay", "sc_stale", "ca_delay",
)

MASKED: dict[str, float | bool | int] = {
    "x_tilde": np.nan, "u_planned": np.nan, "u_applied": np.nan, "scheduled": False,
    "sc_delivered": False, "ca_delivered": False, "aoi": np.nan, "gamma": np.nan,
    "sc_power_w": np.nan, "cost": np.nan, "error_estimate": np.nan, "error_true": np.nan,
    "error_forced": False, "nonaffine": False, "sc_delay": -1, "sc_stale": 0, "ca_delay": -1,
}
"""The value a per-step (N, T[, .]) array holds at a step the simulation did not run
(the held ``x_true``, ``battery_j`` and ``queue`` keep their last value instead)."""

HELD: tuple[str, ...] = ("x_true", "battery_j", "queue")
"""The ``(N, T + 1)`` arrays, which keep their last value where a simulation does not run."""


@dataclass
class Trace:
    """Arrays of one method's evaluation (see module docstring for conventions).

    Attributes:
        x_true: (N, T+1, D) true plant states.
        x_tilde: (N, T, D) the controller's belief used at step t.
        u_planned: (N, T, D') the action the controller sent for step t (plan[:, 0]).
        u_applied: (N, T, D') the action the actuator applied (before h).
        scheduled: (N, T) bool a_t, the scheduler's decision.
        sc_delivered: (N, T) bool, a state packet arrived at the controller at step t
            and was used: a sample newer than every one received before (with SC
            delays not necessarily the one sent at t; stale arrivals are in
            ``sc_stale``). Without SC delay: the packet sent at t was received.
        ca_delivered: (N, T) bool, a command packet arrived at the actuator at step t
            and was taken: newer (by creation step) than the plan it held (with CA
            delays not necessarily the one sent at t).
        aoi: (N, T) float AoI beta_t after step t's delivery (1 right after one).
        battery_j: (N, T+1) battery energy p_b in J.
        queue: (N, T+1) virtual queue Q_a.
        gamma: (N, T) auxiliary variable Gamma_t of the scheduler.
        sc_power_w: (N, T) SC transmit power used at step t (a_t p_SC, W).
        cost: (N, T) J_t on (x_tilde, u_applied).
        error_estimate: (N, T) E_hat(||x_last - x0||, beta_{t-1} + 1): the prediction
            error the scheduler expected if it skipped step t.
        error_true: (N, T) ||x_tilde - x_true|| at step t.
        error_forced: (N, T) bool, E_hat > delta forced the transmission at step t
            (a_t = 1, and the scheduler would have chosen a_t = 0 without the error
            constraint).
        nonaffine: (N, T, D') bool, the applied control is where h is not affine:
            |h(u) - h'(0) u| > 5% of |h'(0) u| (u clipped to the admissible range
            first, as the plant does).
        diverged_at: (N,) int, first diverged index into x_true, -1 if never.
        tail_cost: (N,) the stage cost charged per step after divergence: the stage
            cost of the last finite true state with u = 0 (0 if never diverged).
        sc_delay: (N, T) int, the delay (steps) of the state packet sent at step t
            that survived fading: it arrives at step t + sc_delay (if that step is
            run); -1 where no packet left the sensor (not scheduled, faded, not run).
        sc_stale: (N, T) int, state packets that arrived at step t and were
            discarded: older than the newest sample already received, or than another
            packet arriving in the same step (the newest wins).
        ca_delay: (N, T) int, the delay (steps) of the command packet sent at step t
            that survived fading and the forced-failure window and was not dropped
            (delay >= N_c); -1 otherwise.
        horizon_steps: T where the arrays stop before it (every simulation frozen from
            step ``stored_steps`` on; module docstring, "Stored steps"); None: they
            hold all T steps.
    """

    x_true: np.ndarray
    x_tilde: np.ndarray
    u_planned: np.ndarray
    u_applied: np.ndarray
    scheduled: np.ndarray
    sc_delivered: np.ndarray
    ca_delivered: np.ndarray
    aoi: np.ndarray
    battery_j: np.ndarray
    queue: np.ndarray
    gamma: np.ndarray
    sc_power_w: np.ndarray
    cost: np.ndarray
    error_estimate: np.ndarray
    error_true: np.ndarray
    error_forced: np.ndarray
    nonaffine: np.ndarray
    diverged_at: np.ndarray
    tail_cost: np.ndarray
    sc_delay: np.ndarray
    sc_stale: np.ndarray
    ca_delay: np.ndarray
    horizon_steps: int | None = None

    def __post_init__(self) -> None:
        if self.horizon_steps is not None and not self.stored_steps <= self.horizon_steps:
            raise ConfigError(f"horizon_steps={self.horizon_steps!r}: expected an int >= the "
                             f"{self.stored_steps} steps stored")

    @classmethod
    def empty(cls, n: int, t: int, d: int, d_u: int, *, prefilled: bool = True) -> "Trace":
        """Allocate a trace for N=n simulations, T=t steps (floats NaN, bools False).

        ``prefilled=False``: the arrays whose masked value is not zero (floats NaN,
        delays -1; :data:`MASKED`, and the held ``x_true``, ``battery_j``, ``queue``) are
        left uninitialised, for a writer that writes every entry of them
        (:class:`wncs_mj.loop.stepper.LoopStepper`: each step's column); the zero-valued
        ones are ``np.zeros`` either way (their pages are only touched when written).
        """
        alloc = (lambda shape, value, dtype=float: np.full(shape, value, dtype=dtype)) if prefilled else (
            lambda shape, value, dtype=float: np.empty(shape, dtype=dtype))
        nan = np.nan
        return cls(
            x_true=alloc((n, t + 1, d), nan),
            x_tilde=alloc((n, t, d), nan),
            u_planned=alloc((n, t, d_u), nan),
            u_applied=alloc((n, t, d_u), nan),
            scheduled=np.zeros((n, t), bool),
            sc_delivered=np.zeros((n, t), bool),
            ca_delivered=np.zeros((n, t), bool),
            aoi=alloc((n, t), nan),
            battery_j=alloc((n, t + 1), nan),
            queue=alloc((n, t + 1), nan),
            gamma=alloc((n, t), nan),
            sc_power_w=alloc((n, t), nan),
            cost=alloc((n, t), nan),
            error_estimate=alloc((n, t), nan),
            error_true=alloc((n, t), nan),
            error_forced=np.zeros((n, t), bool),
            nonaffine=np.zeros((n, t, d_u), bool),
            diverged_at=np.full(n, -1, dtype=np.int64),
            tail_cost=np.zeros(n),
            sc_delay=alloc((n, t), -1, np.int64),
            sc_stale=np.zeros((n, t), dtype=np.int64),
            ca_delay=alloc((n, t), -1, np.int64),
        )

    @property
    def sims(self) -> int:
        return int(self.x_true.shape[0])

    @property
    def steps(self) -> int:
        """T, the run's steps (stored or not)."""
        return self.stored_steps if self.horizon_steps is None else int(self.horizon_steps)

    @property
    def stored_steps(self) -> int:
        """S <= T: the steps the per-step arrays hold (module docstring, "Stored steps")."""
        return int(self.x_true.shape[1] - 1)

    def steps_run(self) -> np.ndarray:
        """(N,) int: control steps each simulation ran (T unless it diverged)."""
        return np.where(self.diverged_at < 0, self.steps, self.diverged_at).astype(np.int64)

    def ran_mask(self) -> np.ndarray:
        """(N, S) bool: step t was run for simulation n, over the S stored steps (no
        simulation ran a step past them)."""
        return np.arange(self.stored_steps)[None, :] < self.steps_run()[:, None]

    def _steps_of(self, name: str, start: int, stop: int) -> np.ndarray:
        """Field ``name``'s steps [start, stop) ([start, stop] for :data:`HELD`), the
        ones past the stored steps filled with their masked or held value (a view where
        every step asked for is stored)."""
        a = getattr(self, name)
        end = stop + 1 if name in HELD else stop
        if end <= a.shape[1]:
            return a[:, start:end]
        fill = a[:, -1:] if name in HELD else np.full((1, 1) + a.shape[2:], MASKED.get(name, 0), dtype=a.dtype)
        rest = np.broadcast_to(fill, (a.shape[0], end - max(start, a.shape[1])) + a.shape[2:])
        return np.concatenate([a[:, start:], rest], axis=1)

    def padded(self, steps: int | None = None) -> "Trace":
        """This trace with its per-step arrays written out to ``steps`` stored steps
        (default T; at least the ones stored, at most T): the masked and held values
        past the stored ones. Itself where nothing is missing."""
        steps = self.steps if steps is None else int(steps)
        if not self.stored_steps <= steps <= self.steps:
            raise ConfigError(f"padded(steps={steps!r}): expected {self.stored_steps} <= steps <= {self.steps}")
        if steps == self.stored_steps:
            return self
        return Trace(**{name: (getattr(self, name) if getattr(self, name).ndim == 1
                               else self._steps_of(name, 0, steps)) for name in TRACE_FIELDS},
                     horizon_steps=None if steps == self.steps else self.steps)

    def slice_steps(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Every array restricted to steps [start, stop) (0 <= start <= stop <= T):
        views of the stored steps, the masked and held values past them.

        ``(N, T+1)`` arrays give indices [start, stop] (the state before each step and
        after the last); the per-simulation ``diverged_at`` and ``tail_cost`` are
        passed whole.
        """
        if not 0 <= start <= stop <= self.steps:
            raise ConfigError(f"slice_steps({start}, {stop}): expected 0 <= start <= stop <= {self.steps}")
        return {name: (getattr(self, name) if getattr(self, name).ndim == 1 else self._steps_of(name, start, stop))
                for name in TRACE_FIELDS}

    def resized(self, steps: int, horizon_steps: int | None = None) -> "Trace":
        """This trace storing ``steps`` steps (horizon ``horizon_steps``; None: ``steps``):
        views of the first ones where ``steps`` is fewer than stored, else new arrays with
        the stored steps copied in and the rest as :meth:`empty` ``prefilled=False``
        leaves them (uninitialised, or zero where the masked value is zero), for a writer
        that writes every step it adds (:class:`wncs_mj.loop.stepper.LoopStepper` grows
        its trace this way as the run goes on)."""
        s = self.stored_steps
        if steps <= s:
            return Trace(**{name: (a if a.ndim == 1 else a[:, :steps + 1] if name in HELD else a[:, :steps])
                            for name, a in self.as_dict().items()}, horizon_steps=horizon_steps)
        x, u = self.x_true, self.u_applied
        out = Trace.empty(x.shape[0], steps, x.shape[2], u.shape[2], prefilled=False)
        for name, a in self.as_dict().items():
            if a.ndim == 1:
                setattr(out, name, a)
            else:
                getattr(out, name)[:, :a.shape[1]] = a
        out.horizon_steps = horizon_steps
        return out

    def select_sims(self, rows: slice | np.ndarray) -> "Trace":
        """The trace of simulations ``rows`` (a slice or index array into N)."""
        return Trace(**{name: a[rows] for name, a in self.as_dict().items()}, horizon_steps=self.horizon_steps)

    @classmethod
    def concatenate(cls, parts: "list[Trace]") -> "Trace":
        """The traces of consecutive simulation blocks of one run joined in block order
        (each padded to the most steps any of them stores first)."""
        stored = max(p.stored_steps for p in parts)
        parts = [p.padded(stored) for p in parts]
        return cls(**{name: np.concatenate([getattr(p, name) for p in parts], axis=0) for name in TRACE_FIELDS},
                   horizon_steps=parts[0].horizon_steps)

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every array by field name (the stored steps)."""
        return {name: getattr(self, name) for name in TRACE_FIELDS}


TRACE_FIRST_STEPS: int = 16
"""Steps a growing trace stores at first (T if fewer; :func:`storage_steps`)."""

TRACE_GROWTH: int = 8
"""How many times its steps a growing trace stores each time it fills up (:func:`storage_steps`)."""


def storage_steps(horizon: int, stored: int | None = None) -> int:
    """Steps a trace of ``horizon`` T that grows with its run stores (the loop's,
    :class:`wncs_mj.loop.stepper.LoopStepper`): at first (``stored`` None)
    min(T, :data:`TRACE_FIRST_STEPS`); once ``stored`` steps are full, :data:`TRACE_GROWTH`
    times as many, or T where that many again would reach it, so the growth to T copies
    at most T / :data:`TRACE_GROWTH` steps (or the first ones)."""
    if stored is None:
        return min(int(horizon), TRACE_FIRST_STEPS)
    grown = TRACE_GROWTH * int(stored)
    return int(horizon) if TRACE_GROWTH * grown >= horizon else grown


PLAN_COPIES: int = 5
"""(N, N_c, D') plan arrays a running loop holds at once: the controller's plan, its NaN
padding and their concatenation (``stepper``, "Plans"), the CA link's copy and the
actuator's cache."""


def evaluation_bytes(sims: int, steps: int, state_dim: int, control_dim: int,
                     n_methods: int, delayed_links: int = 0, nc: int = 0, running_loops: int = 1) -> int:
    """Bytes of the arrays one evaluation allocates: a :class:`Trace` per
    method (kept to the end), the steps of the trace the running loop grew from (its last
    growth holds both, :func:`storage_steps`), and the drawn randomness (initial states,
    two links' channel gains, plant noise, the delays of ``delayed_links`` links with
    non-zero delay), all linear in N and T; and the :data:`PLAN_COPIES` plans of N_c = ``nc``
    entries of each of the ``running_loops`` loops that run at once (the methods of one
    evaluation run one after another: 1; the K loops of ``--loops`` together: K)."""
    def trace_bytes(t: int) -> int:
        tr = Trace.empty(1, t, state_dim, control_dim)
        return sum(np.asarray(getattr(tr, f)).nbytes for f in TRACE_FIELDS)

    per_sim_step = trace_bytes(2) - trace_bytes(1)
    per_sim_fixed = trace_bytes(1) - per_sim_step
    randomness = 8 * (state_dim + steps * (2 + state_dim + int(delayed_links)))
    grown_from, stored = 0, storage_steps(steps)
    while stored < steps:
        grown_from, stored = stored, storage_steps(steps, stored)
    plans = PLAN_COPIES * 8 * int(nc) * int(control_dim) * int(running_loops)
    return int(sims) * (n_methods * (per_sim_fixed + per_sim_step * int(steps)) + per_sim_step * grown_from
                        + randomness + plans)
