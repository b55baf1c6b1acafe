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

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_choice, check_int

__all__ = ["ACTUATOR_POLICIES", "ActuatorCache"]

ACTUATOR_POLICIES: tuple[str, ...] = ("cache", "b1", "b2")


class ActuatorCache:
    """N actuators that apply, cache or replace the controller's planned actions.

    Args:
        policy: one of ``ACTUATOR_POLICIES``.
        n_sims: N >= 1.
        horizon_nc: N_c >= 1, length of each planned sequence.
        control_dim: D' >= 1.
    """

    def __init__(self, policy: str, n_sims: int, horizon_nc: int, control_dim: int) -> None:
        check_choice("policy", policy, ACTUATOR_POLICIES)
        for name, v in (("n_sims", n_sims), ("horizon_nc", horizon_nc), ("control_dim", control_dim)):
            check_int(name, v, 1)
        self.policy = policy
        self.n_sims = int(n_sims)
        self.horizon_nc = int(horizon_nc)
        self.control_dim = int(control_dim)
        self.reset()

    def reset(self) -> None:
        """Empty cache, clock t = 0."""
        self.step_index = 0
        self._cache = np.zeros((self.n_sims, self.horizon_nc, self.control_dim))
        self._last_received = np.zeros((self.n_sims, self.control_dim))
        # step of the last delivery t' (-1: never)
        self.last_delivery_step = np.full(self.n_sims, -1, dtype=np.int64)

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
        if created.shape != (self.n_sims,) or np.any(arrived & (created > t)):
            raise ConfigError(f"created has shape {created.shape} or lies after step {t}; "
                              f"accepted: ({self.n_sims},) steps <= {t}")
        age_new = t - created
        d = arrived & (created > self.last_delivery_step) & (age_new < self.horizon_nc)
        rows = np.arange(self.n_sims)
        self.last_delivery_step[d] = created[d]
        if self.policy == "cache":
            self._cache[d] = planned[d]
            age = t - self.last_delivery_step  # 0 where delivered now
            valid = (self.last_delivery_step >= 0) & (age < self.horizon_nc)
            idx = np.clip(age, 0, self.horizon_nc - 1)
            from_cache = self._cache[rows, idx]
            u = np.where(valid[:, None], from_cache, 0.0)
        else:
            now = planned[rows, np.clip(age_new, 0, self.horizon_nc - 1)]
            self._last_received[d] = now[d]
            if self.policy == "b1":
                u = np.where(d[:, None], now, 0.0)
            else:  # b2
                u = self._last_received.copy()
        self.step_index = t + 1
        return u, d
