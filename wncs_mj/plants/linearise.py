"""A plant's linear model about its target, from MuJoCo's own step, and its LQR gain.

Linearisation (:func:`linearise`): ``mujoco.mjd_transitionFD`` (centred differences) at
the target x0 with the holding control's force command c_hold = h(u_hold) gives one
physics step  dx' = A_s dx + B_s dc  in MuJoCo's tangent order (qpos dofs, qvel).
A control period holds the command over n = control_period_s / timestep sub-steps,
and x0 is at rest under c_hold, so the period's map is  A = A_s^n,
B = (sum_k A_s^k) B_s.  It is then permuted into the plant's state order by joint name
and multiplied by the transmission's derivative at the holding control:
B_u = B diag(h'(u_hold)). MuJoCo's ``mjd_transitionFD`` refuses the RK4 integrator
(which the shipped plants use), so for those the same centred differences are taken of
the whole control period through :meth:`Plant.rollout` (sub-steps and h included).

It lives with the plants, below the controllers: the oracle
(:mod:`wncs_mj.control.oracle`) controls with it, and :meth:`Plant.settle_noise_floor`
reads the stationary spread of its LQR closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, Sequence

import mujoco
import numpy as np

from wncs_mj.errors import ConfigError, NotStabilisableError, PlantError


class LinearisablePlant(Protocol):
    """What the linearisation reads of a :class:`wncs_mj.plants.Plant` (structural, so this
    module needs no import of ``plant.py``, which imports it)."""

    name: str
    model: mujoco.MjModel
    state_dim: int
    control_dim: int
    control_names: tuple[str, ...]
    target_state: np.ndarray
    holding_control: np.ndarray
    n_substeps: int
    transmission: Any

    def tangent_indices(self) -> np.ndarray: ...

    def write_state(self, data: mujoco.MjData, x: np.ndarray) -> None: ...

    def force_command(self, u: np.ndarray) -> np.ndarray: ...

    def step(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray: ...


__all__ = ["Linearisation", "actuator_indices", "linearise", "lqr_gain", "unreachable_states"]


@dataclass(frozen=True)
class Linearisation:
    """The plant's discrete-time linear model about (x0, u_hold) over one control period.

    Attributes:
        A: (D, D) state matrix in the plant's state order.
        B: (D, D') input matrix with respect to u (before h), B = B_force h'(u_hold).
        B_force: (D, D') input matrix with respect to the force command c = h(u).
        x0: (D,) target state.
        u_hold: (D',) holding control (before h).
        substeps: physics steps per control period.
    """

    A: np.ndarray
    B: np.ndarray
    x0: np.ndarray
    u_hold: np.ndarray
    substeps: int
    B_force: np.ndarray | None = None


def actuator_indices(plant: LinearisablePlant) -> np.ndarray:
    """(D',) index of each plant control in MuJoCo's ctrl vector, by actuator name."""
    m = plant.model
    out = []
    for name in plant.control_names:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if i < 0:
            raise PlantError(f"control {name!r} of plant {plant.name!r} is no actuator in its MJCF")
        out.append(i)
    return np.asarray(out, dtype=np.int64)


_FD_INTEGRATORS = (int(mujoco.mjtIntegrator.mjINT_EULER),
                   int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
                   int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST))
"""Integrators ``mjd_transitionFD`` supports (MuJoCo refuses RK4)."""


def linearise(plant: LinearisablePlant, eps: float = 1e-6, method: str = "auto") -> Linearisation:
    """Finite-difference linearisation of one control period at (x0, u_hold).

    Two equivalent routes, both centred differences of MuJoCo's own step:

    - ``"mjd"``: ``mujoco.mjd_transitionFD`` for one physics step, composed over the
      period's sub-steps and mapped into the plant's state order by joint name, times
      the transmission's derivative h'(u_hold) (Euler and implicit integrators only:
      MuJoCo refuses RK4).
    - ``"rollout"``: perturb each state and control entry by +-eps and run the whole
      control period with :meth:`Plant.rollout` (any integrator, sub-steps and h
      included as the plant applies them).

    ``"auto"`` uses ``"mjd"`` when the integrator allows it, else ``"rollout"``.

    Args:
        plant: a :class:`wncs_mj.plants.Plant`.
        eps: finite-difference step (state and control units).
        method: ``"auto"``, ``"mjd"`` or ``"rollout"``.

    Returns:
        The :class:`Linearisation` in the plant's state order, B with respect to u.
    """
    if method not in ("auto", "mjd", "rollout"):
        raise ConfigError(f"method={method!r}: accepted are auto, mjd, rollout")
    m = plant.model
    if m.na != 0:
        raise PlantError(f"plant {plant.name!r} has actuator activations (na={m.na}); the oracle needs na = 0")
    if method == "auto":
        method = "mjd" if int(m.opt.integrator) in _FD_INTEGRATORS else "rollout"
    if method == "mjd" and int(m.opt.integrator) not in _FD_INTEGRATORS:
        raise ConfigError(f"plant {plant.name!r}: mjd_transitionFD does not support its integrator "
                          f"({mujoco.mjtIntegrator(int(m.opt.integrator)).name}); use method='rollout'")
    x0 = np.asarray(plant.target_state, dtype=np.float64)
    u_hold = np.asarray(plant.holding_control, dtype=np.float64)
    substeps = int(plant.n_substeps)
    if method == "rollout":
        A, B = _linearise_rollout(plant, x0, u_hold, eps)
        dh = np.asarray(plant.transmission.derivative(u_hold), dtype=np.float64)
        if np.any(dh == 0):
            raise PlantError(f"plant {plant.name!r}: h'(u_hold) = 0, the oracle cannot act at the target")
        return Linearisation(A=A, B=B, x0=x0.copy(), u_hold=u_hold.copy(), substeps=substeps,
                             B_force=B / dh[None, :])

    d = mujoco.MjData(m)
    tidx = plant.tangent_indices()
    aidx = actuator_indices(plant)
    mujoco.mj_resetData(m, d)
    plant.write_state(d, x0)
    ctrl = np.zeros(m.nu)
    ctrl[aidx] = plant.force_command(u_hold)
    d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    n_t = 2 * m.nv + m.na
    A_s = np.zeros((n_t, n_t))
    B_s = np.zeros((n_t, m.nu))
    mujoco.mjd_transitionFD(m, d, eps, True, A_s, B_s, None, None)
    A_T = np.eye(n_t)
    S = np.zeros((n_t, n_t))  # sum_{k<n} A_s^k
    for _ in range(substeps):
        S = S + A_T
        A_T = A_s @ A_T
    B_T = S @ B_s
    A = A_T[np.ix_(tidx, tidx)]
    dh = np.asarray(plant.transmission.derivative(u_hold), dtype=np.float64)
    B_force = B_T[np.ix_(tidx, aidx)]
    return Linearisation(A=A, B=B_force * dh[None, :], x0=x0.copy(), u_hold=u_hold.copy(),
                         substeps=substeps, B_force=B_force)


def _linearise_rollout(plant: LinearisablePlant, x0: np.ndarray, u_hold: np.ndarray,
                       eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Centred differences of one control period, all perturbations in one rollout."""
    D, Du = plant.state_dim, plant.control_dim
    n = 2 * (D + Du)
    xs = np.tile(x0, (n, 1))
    us = np.tile(u_hold, (n, 1))
    for i in range(D):
        xs[2 * i, i] += eps
        xs[2 * i + 1, i] -= eps
    for j in range(Du):
        us[2 * (D + j), j] += eps
        us[2 * (D + j) + 1, j] -= eps
    nxt = plant.step(xs, us)
    diff = (nxt[0::2] - nxt[1::2]) / (2.0 * eps)  # (D + Du, D)
    return diff[:D].T.copy(), diff[D:].T.copy()


def unreachable_states(A: np.ndarray, B: np.ndarray, names: Sequence[str], tol: float = 1e-8) -> list[str]:
    """The state entries (by name) of the modes with |eigenvalue| >= 1 that no input
    reaches (the PBH test: w with w^H (A - lambda I) = 0 and w^H B = 0), in state order;
    [] when (A (D, D), B (D, D')) is stabilisable."""
    from scipy.linalg import null_space

    D = A.shape[0]
    hit = np.zeros(D, dtype=bool)
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0 - 1e-9:
            continue
        M = np.vstack([(A - lam * np.eye(D)).conj().T, B.conj().T])
        W = null_space(M, rcond=tol)
        for w in W.T:
            mag = np.abs(w)
            hit |= mag > 0.1 * mag.max(initial=0.0)
    return [names[i] for i in np.flatnonzero(hit)]


def lqr_gain(lin: Linearisation, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(D', D) discrete LQR gain of ``lin`` with python-control's ``dlqr``.

    Raises:
        NotStabilisableError: the pair admits no stabilising gain.
    """
    from wncs_mj.cache import dlqr  # python-control's, kept on disk

    try:
        K, _, eig = dlqr(lin.A, lin.B, Q, R)
    except Exception as exc:  # python-control raises several types here
        raise NotStabilisableError(f"dlqr failed on the oracle's linearisation: {exc}") from exc
    K = np.asarray(K, dtype=np.float64)
    if not np.all(np.abs(np.asarray(eig)) < 1.0):
        raise NotStabilisableError(f"oracle LQR closed loop not stable: |eig| = {np.abs(eig)}")
    return K
