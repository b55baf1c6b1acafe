"""Joint scheduling of K control loops that share one channel of C sensor (SC) packets a step.

Each of N simulations runs K loops; loop k has its own sensor (queue Q_k, battery
p_b,k, AoI beta_k), SC energy p_SC,k, sensing energy p_s,k and skip error E_k =
E_hat(||x_last,k||, beta_{t-1,k} + 1). The channel carries at most C SC packets per step.
Every scheduler returns a :class:`JointDecision` with sum_k a_k <= C in every row.

Lyapunov (drift-plus-penalty, :class:`LyapunovJointScheduler`). Each step solve

    (P)  minimise   sum_k f_k(a_k, G_k),
                    f_k(a, G) = V G + Q_k (a - G) - p_b,k (a p_SC,k + p_s,k) + beta_k (1 - a)
         over       a in {0, 1}^K,  a_k <= G_k <= 1
         subject to (1 - a_k) E_k <= delta,  a_k p_SC,k <= p_b,k   (each active loop k)
                    sum_k a_k <= C,

f_k being the single-loop objective of :mod:`wncs_mj.wireless.scheduler` (same V, delta).
Inactive loops (diverged or frozen) take no part: a_k = 0, G_k = 0, no capacity.

Derivation of the exact solution.

1. Separable in G. G_k enters only f_k, linearly, so for fixed a the minimum over G
   splits per loop: F_k(a_k) = min_G f_k(a_k, G) is f0_k (a = 0, G = gamma0_k) or f1_k
   (a = 1, G = 1), the single-loop terms (:func:`decision_terms`, shared code). With
   the gain g_k = f0_k - f1_k (the same exact difference the single-loop scheduler
   compares with 0), sum_k F_k(a_k) = sum_k f0_k - sum_{k : a_k = 1} g_k.
2. Each loop's own constraints leave it a set S_k of allowed a: forced {1} (E_k > delta,
   affordable), free {0, 1} (E_k <= delta, affordable), mute {0} (cannot pay,
   E_k <= delta), or none (cannot pay, E_k > delta: ``infeasible``, the single-loop
   fallback a = 0 with its best G; it cannot send, so it uses no capacity).
3. If the m forced loops fit (m <= C): every feasible point sends all of them, so (P)
   is: choose a set A of free loops, |A| <= C - m, maximising sum_{k in A} g_k. The
   optimum takes the free loops with g_k > 0 in decreasing g up to C - m of them: adding
   a loop with g > 0 while capacity remains lowers the objective; a loop with g <= 0 never
   lowers it (g = 0 goes to a = 0, the single-loop tie rule: no energy for nothing);
   and if an optimal A holds j but not a free i with g_i > g_j, swapping them lowers
   the objective, a contradiction (exchange argument for a separable objective with a
   cardinality constraint). Equal gains are broken by the lower loop index. When the
   capacity does not bind (m + #{free : g > 0} <= C, e.g. K = 1 and C >= 1) A is every
   free loop with g > 0: each loop gets exactly the single-loop decision, from the same
   floats, so a, gamma, objective and infeasible equal
   :meth:`LyapunovScheduler.schedule`'s bit for bit.
4. If m > C, (P) is infeasible. That is counted, not raised: every point within the
   capacity leaves at least m - C forced loops unsent, and sending any C forced loops
   attains that minimum. We send the C forced loops with the largest E_k (the loops
   furthest past delta first, ties: lower index); the capacity is then used up, so no
   free loop sends. The others are ``unserved``: a = 0 with their best G (gamma0, f0),
   the single-loop fallback.

So: forced loops first (by E_k descending), then free loops with g_k > 0 by g_k
descending, the first C of that order send. One stable lexsort along K per call
(O(N K log K)), no Python loop over N or K.

Baselines (:class:`RoundRobinScheduler`, :class:`RandomScheduler`,
:class:`GreedyAoIScheduler`) pick their C loops ignoring the error bound and the
objective: round-robin the loops (t C + j) mod K, j < C (with C = 1: t mod K, as in the
tail-based-control work); random the C active loops with the largest caller-drawn
``priority`` keys; greedy-AoI the C active loops with the largest beta_{t-1} (ties:
lower index). A picked loop that is inactive (round-robin only) or whose battery cannot
pay (p_SC > p_b) does not send, and its slot stays unused that step (a baseline does not
re-plan). Their gamma is the best G in [a, 1] for the chosen a (gamma0 at a = 0, 1 at a =
1), the rule of the Lyapunov scheduler, so the virtual queues stay comparable; objective
is f_k of the chosen point.

Flags, the same for every scheduler, on active loops only: ``infeasible`` = neither a
meets both constraints (E_k > delta and p_SC,k > p_b,k); ``unserved`` = the error bound
demanded a transmission that the battery could pay but that was not made (E_k > delta,
p_SC,k <= p_b,k, a_k = 0). The two are disjoint. For the Lyapunov scheduler ``unserved``
is exactly the forced loops that the capacity C could not grant; for a baseline it is
also every forced loop it did not pick.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_bool_array, check_choice, check_finite, check_float_array, check_int
from wncs_mj.wireless.scheduler import DecisionTerms, SchedulerConfig, decision_terms

__all__ = [
    "SCHEDULERS",
    "GreedyAoIScheduler",
    "JointDecision",
    "JointScheduler",
    "JointSchedulerConfig",
    "LyapunovJointScheduler",
    "RandomScheduler",
    "Resolver",
    "RoundRobinScheduler",
    "build_joint_scheduler",
]

SCHEDULERS: tuple[str, ...] = ("lyapunov", "round-robin", "random", "greedy-aoi")


@dataclass(frozen=True)
class JointSchedulerConfig:
    """Which joint scheduler, the channel capacity and the drift-plus-penalty weights.

    Attributes:
        name: one of :data:`SCHEDULERS`.
        channels: C, the most SC packets the shared channel carries per step (int >= 1).
        V: penalty weight V >= 0 on E[Gamma] (paper: 10); every scheduler uses it for
            gamma and objective.
        delta: prediction-error threshold delta > 0 (state-norm units; paper: 0.3).
    """

    name: str = "lyapunov"
    channels: int = 1
    V: float = 10.0
    delta: float = 0.3

    def __post_init__(self) -> None:
        check_choice("name", self.name, SCHEDULERS)
        check_int("channels", self.channels, 1)
        check_finite("V", self.V, low=0.0)
        check_finite("delta", self.delta, low=0.0, low_open=True)

    @property
    def scheduler_config(self) -> SchedulerConfig:
        """The single-loop :class:`SchedulerConfig` with the same V and delta."""
        return SchedulerConfig(V=self.V, delta=self.delta)


class JointDecision(NamedTuple):
    """Decision for N simulations of K loops, each (N, K).

    a: bool, loop k sends its SC packet (sum over K <= C in every row).
    gamma: Gamma_t in [a, 1] (0 for inactive loops).
    objective: f_k(a, Gamma) of the chosen point (beta - p_b p_s, i.e. f(0, 0), for
        inactive loops).
    infeasible: bool, neither a met both of the loop's own constraints (E > delta and
        p_SC > p_b); a = 0 was taken.
    unserved: bool, the error bound demanded a transmission the battery could pay, and
        none was made (for the Lyapunov scheduler: the capacity C could not grant it).
    demand: bool, the loops the scheduler would send without the capacity C (active and
        affordable; for lyapunov those forced by the error bound or with a positive gain,
        for a baseline every one): ``demand.sum(axis=1) > C`` where the capacity binds.
    """

    a: np.ndarray
    gamma: np.ndarray
    objective: np.ndarray
    infeasible: np.ndarray
    unserved: np.ndarray
    demand: np.ndarray


class _Inputs(NamedTuple):
    """Validated inputs, all (N, K): floats, ``active`` bool, ``priority`` None or floats."""

    queue: np.ndarray
    battery_j: np.ndarray
    aoi_prev: np.ndarray
    sc_power_w: np.ndarray
    sensing_j: np.ndarray
    error_if_skip: np.ndarray
    active: np.ndarray
    step: int
    priority: np.ndarray | None


def _top(capacity: int, eligible: np.ndarray, *keys: np.ndarray) -> np.ndarray:
    """Per row, the (at most) ``capacity`` eligible entries first in the order of
    ``keys`` (each (N, K), primary first, larger first; ties: lower index). (N, K) bool."""
    n, k = eligible.shape
    if capacity >= k:
        return eligible.copy()
    sort_keys = tuple(-np.asarray(key, dtype=float) for key in reversed(keys)) + (~eligible,)
    order = np.lexsort(sort_keys, axis=-1)  # stable: equal keys keep the index order
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.broadcast_to(np.arange(k), order.shape), axis=-1)
    return eligible & (rank < capacity)


class JointScheduler:
    """One step of a joint scheduler (subclasses choose the loops, this class does the rest)."""

    name: ClassVar[str] = ""
    needs_priority: ClassVar[bool] = False

    def __init__(self, config: JointSchedulerConfig) -> None:
        if not isinstance(config, JointSchedulerConfig):
            raise ConfigError(f"config={config!r} is not a JointSchedulerConfig")
        if config.name != self.name:
            raise ConfigError(f"config.name={config.name!r} given to the {self.name!r} scheduler: "
                              f"accepted {self.name!r} (or use build_joint_scheduler)")
        self.config = config
        self._terms_config = config.scheduler_config

    @property
    def channels(self) -> int:
        """C, the most SC packets per step."""
        return int(self.config.channels)

    def schedule(
        self,
        queue: np.ndarray,
        battery_j: np.ndarray,
        aoi_prev: np.ndarray,
        sc_power_w: np.ndarray | float,
        sensing_j: np.ndarray | float,
        error_if_skip: np.ndarray,
        active: np.ndarray,
        step: int,
        priority: np.ndarray | None = None,
    ) -> JointDecision:
        """Decide which loops send at control step ``step``.

        Args:
            queue: (N, K) Q_t >= 0 (it fixes N and K).
            battery_j: (N, K) p_b,t >= 0 (J).
            aoi_prev: (N, K) beta_{t-1} >= 0 (steps; >= 1 in the loop).
            sc_power_w: scalar or broadcastable to (N, K), p_SC,t >= 0, the energy of one
                SC transmission (J).
            sensing_j: scalar or broadcastable to (N, K), p_s >= 0 (J).
            error_if_skip: (N, K) E_hat(||x_last||, beta_{t-1} + 1); +inf forces a send;
                NaN is refused on active loops, ignored on inactive ones.
            active: (N, K) bool; inactive loops never send, use no capacity, get
                a = False, gamma = 0 and no flags.
            step: the control step t (int >= 0); round-robin's position.
            priority: (N, K) random keys in [0, 1), drawn by the caller from each
                simulation's own stream; required by ``random``, optional (and only
                validated) elsewhere.

        Returns:
            :class:`JointDecision`, each field (N, K).

        Raises:
            ConfigError: a shape, dtype or value out of what is accepted (one line).
        """
        return self.schedule_with(queue, battery_j, aoi_prev, sc_power_w, sensing_j, error_if_skip, active, step,
                                  priority)[0]

    def schedule_with(
        self,
        queue: np.ndarray,
        battery_j: np.ndarray,
        aoi_prev: np.ndarray,
        sc_power_w: np.ndarray | float,
        sensing_j: np.ndarray | float,
        error_if_skip: np.ndarray,
        active: np.ndarray,
        step: int,
        priority: np.ndarray | None = None,
    ) -> tuple[JointDecision, "Resolver"]:
        """:meth:`schedule` and a :class:`Resolver` that gives the decision of any other
        choice of senders on the same inputs (what a medium access that overrides the
        scheduler's choice records: gamma, objective, unserved)."""
        x = self._validate(queue, battery_j, aoi_prev, sc_power_w, sensing_j, error_if_skip, active, step, priority)
        err = np.where(x.active, x.error_if_skip, 0.0)  # inactive entries may be anything
        terms = decision_terms(x.queue, x.battery_j, x.aoi_prev, x.sc_power_w, x.sensing_j, err, self._terms_config)
        demand = self._demand(x, terms) & x.active & terms.ok1
        a = self._choose(x, terms, demand) & demand
        resolve = Resolver(x, terms, demand)
        return resolve(a), resolve

    def _demand(self, x: _Inputs, terms: DecisionTerms) -> np.ndarray:
        """(N, K) bool, the loops this scheduler would send without the capacity (the
        baselines: every loop; inactive or unaffordable ones are dropped after)."""
        return np.ones(x.queue.shape, dtype=bool)

    def _choose(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> np.ndarray:
        """(N, K) bool, at most C per row, among ``demand`` (picks outside it are dropped
        after: a slot given to an inactive or unaffordable loop stays unused)."""
        raise NotImplementedError  # pragma: no cover

    def _validate(self, queue: Any, battery_j: Any, aoi_prev: Any, sc_power_w: Any, sensing_j: Any,
                  error_if_skip: Any, active: Any, step: Any, priority: Any) -> _Inputs:
        try:
            shape = tuple(np.shape(queue))
        except ValueError:  # ragged nested sequences
            shape = ()
        if len(shape) != 2 or shape[1] < 1:
            raise ConfigError(f"queue has shape {shape}; accepted: a 2-D array (N, K) with K >= 1")
        check_int("step", step, 0)
        act = check_bool_array("active", active, shape)
        err = check_float_array("error_if_skip", error_if_skip, shape, finite=False, allow_nan=True)
        if np.any(np.isnan(err) & act):
            idx = tuple(int(i) for i in np.argwhere(np.isnan(err) & act)[0])
            raise ConfigError(f"error_if_skip[{idx[0]}, {idx[1]}]=nan on an active loop: accepted numbers or +inf")
        if priority is None:
            if self.needs_priority:
                raise ConfigError(f"priority=None: the {self.name!r} scheduler needs (N, K) = {shape} keys in [0, 1)")
            prio = None
        else:
            prio = check_float_array("priority", priority, shape, low=0.0, high=1.0, high_open=True)
        return _Inputs(
            queue=check_float_array("queue", queue, shape, low=0.0),
            battery_j=check_float_array("battery_j", battery_j, shape, low=0.0),
            aoi_prev=check_float_array("aoi_prev", aoi_prev, shape, low=0.0),
            sc_power_w=check_float_array("sc_power_w", sc_power_w, shape, broadcast=True, low=0.0),
            sensing_j=check_float_array("sensing_j", sensing_j, shape, broadcast=True, low=0.0),
            error_if_skip=err,
            active=act,
            step=int(step),
            priority=prio,
        )


class Resolver:
    """The decision of a chosen set of senders on one step's validated inputs.

    Attributes:
        affordable: (N, K) bool, active loops whose battery pays one transmission.
        free_choice: (N, K) bool, the active affordable loops whose single-loop decision
            without the error bound (E := 0) is to send (gain > 0).
    """

    def __init__(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> None:
        self._x, self._terms, self._demand = x, terms, demand
        self.affordable = x.active & terms.ok1
        self.free_choice = self.affordable & (terms.gain > 0.0)

    def __call__(self, a: np.ndarray) -> JointDecision:
        """The :class:`JointDecision` that sends where ``a`` ((N, K) bool, within
        ``affordable``): gamma and objective of that point, the flags (class doc of
        :class:`JointDecision`)."""
        x, terms = self._x, self._terms
        d = terms.decision(a)
        return JointDecision(
            a=a,
            gamma=np.where(x.active, d.gamma, 0.0),
            objective=np.where(x.active, d.objective, x.aoi_prev - x.battery_j * x.sensing_j),
            infeasible=d.infeasible & x.active,
            unserved=x.active & ~terms.ok0 & terms.ok1 & ~a,
            demand=self._demand,
        )


class LyapunovJointScheduler(JointScheduler):
    """Exact joint drift-plus-penalty (module doc): forced loops first by E descending,
    then free loops with positive gain f0 - f1 by gain descending; ties: lower index."""

    name = "lyapunov"

    def _demand(self, x: _Inputs, terms: DecisionTerms) -> np.ndarray:
        return ~terms.ok0 | (terms.gain > 0.0)  # forced, or the single-loop prefer1, exactly

    def _choose(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> np.ndarray:
        forced = demand & ~terms.ok0
        return _top(self.channels, demand, forced, np.where(forced, x.error_if_skip, terms.gain))


class RoundRobinScheduler(JointScheduler):
    """Loops (t C + j) mod K, j < C (all loops if C >= K); a pick that is inactive or
    cannot pay leaves its slot unused."""

    name = "round-robin"

    def _choose(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> np.ndarray:
        k = x.queue.shape[1]
        picked = np.zeros(k, dtype=bool)
        picked[(x.step * self.channels + np.arange(min(self.channels, k))) % k] = True
        return np.broadcast_to(picked, x.queue.shape)


class RandomScheduler(JointScheduler):
    """The C active loops with the largest ``priority`` keys; a pick that cannot pay
    leaves its slot unused."""

    name = "random"
    needs_priority = True

    def _choose(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> np.ndarray:
        assert x.priority is not None  # _validate refuses None for this scheduler
        return _top(self.channels, x.active, x.priority)


class GreedyAoIScheduler(JointScheduler):
    """The C active loops with the largest AoI beta_{t-1} (ties: lower index); a pick that
    cannot pay leaves its slot unused."""

    name = "greedy-aoi"

    def _choose(self, x: _Inputs, terms: DecisionTerms, demand: np.ndarray) -> np.ndarray:
        return _top(self.channels, x.active, x.aoi_prev)


_CLASSES: dict[str, type[JointScheduler]] = {
    cls.name: cls for cls in (LyapunovJointScheduler, RoundRobinScheduler, RandomScheduler, GreedyAoIScheduler)
}
assert tuple(_CLASSES) == SCHEDULERS


def build_joint_scheduler(config: JointSchedulerConfig) -> JointScheduler:
    """The scheduler that ``config.name`` names, with ``config``."""
    if not isinstance(config, JointSchedulerConfig):
        raise ConfigError(f"config={config!r} is not a JointSchedulerConfig")
    return _CLASSES[config.name](config)
