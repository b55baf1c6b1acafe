"""Actuator with a cache of planned actions (paper eq. ``action_in_actuator``).

Policies, vectorised over N simulations:

- ``"cache"`` (the paper's): every delivered CA packet carries N_c planned actions
  u_{t'}^{t'}, ..., u_{t'}^{t'+N_c-1}; they replace the cache. On a CA failure at step
  t the actuator applies the cached u_{t'}^t = planned_at_t'[t - t'] if t - t' < N_c,
  else zero.
- ``"b1"``: zero control on a failure.
- ``"b2"``: repeat the last received action on a failure.

Before the first delivery the cache is empty: a failure applies zero in every policy.

Late packets (CA delays, :meth:`ActuatorCache.apply_delayed`): each packet carries its
creation step t'; the actuator keeps the newest plan by creation time (an older packet
arriving later is ignored) and indexes it by tau - t' (b1, b2: the taken packet's entry
for now, plan[tau - t']).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_choice, check_int

__all__ = ["ACTUATOR_POLICIES", "ActuatorCache", "ActuatorPolicy", "CachePolicy", "HoldLastPolicy",
           "ZeroPolicy", "actuator_policy"]


class ActuatorPolicy:
    """What N actuators apply at step tau, given the packet taken now (subclasses, one per
    name of :data:`ACTUATOR_POLICIES`; state lives in the :class:`ActuatorCache`)."""

    name: ClassVar[str] = ""

    def apply(self, act: "ActuatorCache", planned: np.ndarray, taken: np.ndarray, age_new: np.ndarray) -> np.ndarray:
        """(N, D') applied actions; ``taken`` (N,) the arriving packet replaces the plan
        held (``act.last_delivery_step`` already updated), ``age_new`` (N,) tau - t' of
        the arriving packet."""
        raise NotImplementedError  # pragma: no cover


class CachePolicy(ActuatorPolicy):
    """The paper's: the newest plan held, plan[tau - t'] while tau - t' < N_c, else zero."""

    name = "cache"

    def apply(self, act: "ActuatorCache", planned: np.ndarray, taken: np.ndarray, age_new: np.ndarray) -> np.ndarray:
        np.copyto(act._cache, planned, where=taken[:, None, None])
        age = act.step_index - act.last_delivery_step  # 0 where delivered now
        valid = (act.last_delivery_step >= 0) & (age < act.horizon_nc)
        from_cache = act._cache[act._rows, act._entry_index(age)]
        return np.where(valid[:, None], from_cache, 0.0)


class _EntryPolicy(ActuatorPolicy):
    """Policies that use only the taken packet's entry for now, plan[tau - t']."""

    def apply(self, act: "ActuatorCache", planned: np.ndarray, taken: np.ndarray, age_new: np.ndarray) -> np.ndarray:
        now = planned[act._rows, act._entry_index(age_new)]
        np.copyto(act._last_received, now, where=taken[:, None])
        return self.without_packet(act, now, taken)

    def without_packet(self, act: "ActuatorCache", now: np.ndarray, taken: np.ndarray) -> np.ndarray:
        """(N, D'): the entry ``now`` where ``taken``, the policy's fallback elsewhere."""
        raise NotImplementedError  # pragma: no cover


class ZeroPolicy(_EntryPolicy):
    """B1: zero control on steps without a packet."""

    name = "b1"

    def without_packet(self, act: "ActuatorCache", now: np.ndarray, taken: np.ndarray) -> np.ndarray:
        return np.where(taken[:, None], now, 0.0)


class HoldLastPolicy(_EntryPolicy):
    """B2: the last action applied from a received packet, held."""

    name = "b2"

    def without_packet(self, act: "ActuatorCache", now: np.ndarray, taken: np.ndarray) -> np.ndarray:
        return act._last_received.copy()


_POLICIES: dict[str, type[ActuatorPolicy]] = {c.name: c for c in (CachePolicy, ZeroPolicy, HoldLastPolicy)}

ACTUATOR_POLICIES: tuple[str, ...] = tuple(_POLICIES)
"""Actuator behaviour on a CA failure: planned cache (paper), B1 zero, B2 hold last."""


def actuator_policy(name: str) -> ActuatorPolicy:
    """The policy ``name`` (one of :data:`ACTUATOR_POLICIES`)."""
    check_choice("policy", name, ACTUATOR_POLICIES)
    return _POLICIES[name]()


class ActuatorCache:
    """N actuators that apply, cache or replace the controller's planned actions.

    Args:
        policy: one of ``ACTUATOR_POLICIES``.
        n_sims: N >= 1.
        horizon_nc: N_c >= 1, length of each planned sequence.
        control_dim: D' >= 1.
    """

    def __init__(self, policy: str, n_sims: int, horizon_nc: int, control_dim: int) -> None:
        self._policy = actuator_policy(policy)
        for name, v in (("n_sims", n_sims), ("horizon_nc", horizon_nc), ("control_dim", control_dim)):
            check_int(name, v, 1)
        self.policy = policy
        self.n_sims = int(n_sims)
        self.horizon_nc = int(horizon_nc)
        self.control_dim = int(control_dim)
        self._rows = np.arange(self.n_sims)
        self.reset()

    def _entry_index(self, age: np.ndarray) -> np.ndarray:
        """(N,) int: ``age`` (steps since a plan's creation) clipped into 0 .. N_c - 1,
        the entry of the plan that age selects."""
        return np.minimum(np.maximum(age, 0), self.horizon_nc - 1)

    def reset(self) -> None:
        """Empty cache, clock t = 0."""
        self.step_index = 0
        self._cache = np.zeros((self.n_sims, self.horizon_nc, self.control_dim))
        self._last_received = np.zeros((self.n_sims, self.control_dim))
        # step of the last delivery t' (-1: never)
        self.last_delivery_step = np.full(self.n_sims, -1, dtype=np.int64)

    def entries_read(self, arrivals: np.ndarray | None, steps: int) -> np.ndarray:
        """(T,) int in 1 .. N_c: of the plan sent at step t, how many leading entries any
        of the N actuators can ever apply. ``arrivals`` (N, T) bool: which packets arrive
        at once over T consecutive steps (:meth:`wncs_mj.wireless.link.CaLink.arrivals`;
        a window's packets are counted against the later packets inside it only); None
        (a link with delays): N_c at every one of the ``steps`` steps. ``cache`` applies entry k of
        the packet delivered at t at step t + k when the k packets after it are all lost
        (k < N_c); ``b1`` and ``b2`` apply a packet's entry for now only. At least 1:
        entry 0 is the sent action (recorded, and what a belief without acks advances
        with)."""
        if arrivals is None:
            return np.full(int(steps), self.horizon_nc, dtype=np.int64)
        lost = ~np.asarray(arrivals, dtype=bool)
        T = lost.shape[1]
        out = np.ones(T, dtype=np.int64)
        if self.policy != "cache" or self.horizon_nc == 1 or not lost.any():
            return out
        # runs of lost packets, per row: [first, last]; the packet before a run (step
        # first - 1, arrived) has its entries 1 .. run length applied (at most N_c - 1)
        starts = lost.copy()
        starts[:, 1:] &= ~lost[:, :-1]
        ends = lost.copy()
        ends[:, :-1] &= ~lost[:, 1:]
        first = np.flatnonzero(starts) % T  # row-major: the k-th start and k-th end are one run
        last = np.flatnonzero(ends) % T
        before = first - 1
        keep = before >= 0  # a run from step 0 follows no packet
        np.maximum.at(out, before[keep], 1 + np.minimum(last[keep] - first[keep] + 1, self.horizon_nc - 1))
        return out

    def apply(self, planned: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        """The action applied at the current step; advances the clock by one.

        Args:
            planned: (N, N_c, D') actions the controller sent this step, [:, 0] is now.
            delivered: (N,) bool, the CA packet arrived.
        Returns:
            (N, D') applied actions u_tilde_t (u before the transmission h).
        """
        now = np.full(self.n_sims, self.step_index, dtype=np.int64)
        return self.apply_delayed(planned, delivered, now)[0]

    def apply_delayed(self, planned: np.ndarray, arrived: np.ndarray,
                      created: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The action applied at the current step tau when command packets arrive late;
        advances the clock by one.

        A packet created at t' (its [:, 0] planned for step t') is taken iff it is newer
        than the plan the actuator holds and tau - t' < N_c; then ``cache`` applies
        plan[tau - t'] of the newest plan held (zero once tau - t' >= N_c), ``b1`` the
        taken packet's plan[tau - t'] (zero if none was taken), ``b2`` that entry, held
        until the next one. With created = tau this is :meth:`apply`.

        Args:
            planned: (N, N_c, D') the newest packet arriving this step (rows where arrived).
            arrived: (N,) bool, a command packet arrived.
            created: (N,) int, the step t' <= tau the arriving packet was planned at.
        Returns:
            ((N, D') applied actions before h, (N,) bool the arriving packet was taken).
        """
        planned = np.asarray(planned, dtype=float)
        shape = (self.n_sims, self.horizon_nc, self.control_dim)
        if planned.shape != shape:
            raise ConfigError(f"planned has shape {planned.shape}; accepted: {shape} (N, N_c, D')")
        arrived = np.asarray(arrived)
        if arrived.shape != (self.n_sims,) or arrived.dtype != np.bool_:
            raise ConfigError(f"delivered has shape {arrived.shape} dtype {arrived.dtype}; accepted: bool ({self.n_sims},)")
        t = self.step_index
        created = np.asarray(created, dtype=np.int64)
        if created.shape != (self.n_sims,) or (arrived & (created > t)).any():
            raise ConfigError(f"created has shape {created.shape} or lies after step {t}; "
                              f"accepted: ({self.n_sims},) steps <= {t}")
        age_new = t - created
        d = arrived & (created > self.last_delivery_step) & (age_new < self.horizon_nc)
        np.copyto(self.last_delivery_step, created, where=d)
        u = self._policy.apply(self, planned, d, age_new)
        self.step_index = t + 1
        return u, d
