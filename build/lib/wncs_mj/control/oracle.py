"""The oracle: LQR on MuJoCo's own linearisation of the plant at its target.

Not a learned model: it knows the true physics to first order, so it bounds what the
learned controllers can hope for, and it lets the closed loop be built and tested
without any checkpoint.

Linearisation (:func:`linearise`): ``mujoco.mjd_transitionFD`` (centred differences) at
the target x0 with the holding control's force command c_hold = h(u_hold) gives one
physics step  dx' = A_s dx + B_s dc  in MuJoCo's tangent order (qpos dofs, qvel).
A control period holds the command over n = control_period_s / timestep sub-steps,
and x0 is at rest under c_hold, so the period's map is  A = A_s^n,
B = (sum_k A_s^k) B_s.  It is then permuted into the plant's state order by joint name
and multiplied by the transmission's derivative at the holding control:
B_u = B diag(h'(u_hold)). MuJoCo's ``mjd_transitionFD`` refuses the RK4 integrator
(which the shipped plants use), so for those the same centred differences are taken of
the whole control period through :meth:`Plant.rollout` (sub-steps and h included); the
tests check that both routes agree on an Euler copy of the plant.

Control: K from python-control ``dlqr(A, B_u, Q, R)`` with the plant's Q and R;
u = clip(u_hold - K (x - x0)) to the constructor's ``clip_bounds``
(:mod:`wncs_mj.control.bounds`; by default the control limits narrowed to where h is
increasing: |u| <= 1 for the cubic, whose force folds back beyond).
A delayed state (``observe_delayed``, SC delays) is stepped forward with the same model.
Prediction (``advance``) and planning use the same linearised physics with the
transmission kept exact (the oracle knows h): x' = x0 + A (x - x0) + B (h(u) - h(u_hold)),
B with respect to the force command; the plan rolls that closed loop. (A model linear
in u would overestimate the cubic's torque wherever the LQR saturates.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import mujoco
import numpy as np

from wncs_mj.control.bounds import ClipBounds, check_clip_bounds
from wncs_mj.control.delayed import check_delayed
from wncs_mj.errors import ConfigError, NotStabilisableError, PlantError
from wncs_mj.plants import Plant

DEFAULT_ERROR_SAMPLES: int = 4000
"""Prediction-error samples drawn to fit the oracle's error model at construction.

The Koopman models use 1e5 (the paper); the oracle's error is smooth in (||x||, beta)
and a linear model is cheap to roll, so 4000 samples (134 trajectories x beta 1..30,
about 0.2 s here) fit the degree-1..3 polynomial to well under the scheduler's delta.
Not cached: the samples depend on the generator passed in, and the fit is fast.
"""

DEFAULT_MAX_BETA: int = 30
"""Largest AoI in the error-model samples (the paper's beta <= 30)."""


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


def actuator_indices(plant: Plant) -> np.ndarray:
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


def linearise(plant: Plant, eps: float = 1e-6, method: str = "auto") -> Linearisation:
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


def _linearise_rollout(plant: Plant, x0: np.ndarray, u_hold: np.ndarray,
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
    import control

    try:
        K, _, eig = control.dlqr(lin.A, lin.B, Q, R)
    except Exception as exc:  # python-control raises several types here
        raise NotStabilisableError(f"dlqr failed on the oracle's linearisation: {exc}") from exc
    K = np.asarray(K, dtype=np.float64)
    if not np.all(np.abs(np.asarray(eig)) < 1.0):
        raise NotStabilisableError(f"oracle LQR closed loop not stable: |eig| = {np.abs(eig)}")
    return K


class OracleController:
    """Batched LQR on the true linearisation (see module docstring).

    Args:
        plant: a :class:`wncs_mj.plants.Plant`.
        error_model: the scheduler's E_hat (an object with ``predict(x_norm, beta)``);
            ``None`` leaves it unset (use :meth:`build` to fit one).
        lin: a precomputed :class:`Linearisation` (default: :func:`linearise`).
        clip_bounds: (low (D',), high (D',)) the policy clips u to
            (:mod:`wncs_mj.control.bounds`; None: the plant's monotone control limits).
    """

    name = "oracle"
    checkpoint_sha256: str | None = None
    """The oracle reads no checkpoint."""

    def __init__(self, plant: Plant, error_model: Any = None, lin: Linearisation | None = None,
                 clip_bounds: ClipBounds | None = None) -> None:
        self.plant = plant
        self.lin = lin if lin is not None else linearise(plant)
        try:
            self.K = lqr_gain(self.lin, np.asarray(plant.state_weights), np.asarray(plant.control_weights))
        except NotStabilisableError as exc:
            states = unreachable_states(self.lin.A, self.lin.B, plant.state_names)
            if not states:
                raise
            names = set(plant.state_names)  # a velocity "d<joint>" names its joint
            stuck = list(dict.fromkeys(n[1:] if n.startswith("d") and n[1:] in names else n for n in states))
            raise NotStabilisableError(
                f"{exc}: no actuator reaches joint(s) {', '.join(stuck)} of plant {plant.name!r} (a mode with "
                f"|eigenvalue| >= 1 there is uncontrollable, e.g. an unactuated joint), so no LQR-based "
                f"method can stabilise it: accepted is a plant whose unstable or marginal joints are "
                f"actuated (remove or weld those joints in the MJCF)") from None
        self.error_model = error_model
        self._low, self._high = check_clip_bounds(clip_bounds, plant)
        if self.lin.B_force is not None:
            self._B_force = self.lin.B_force
        else:
            self._B_force = self.lin.B / np.asarray(plant.transmission.derivative(self.lin.u_hold))[None, :]
        self._plant_force = plant.force_command
        self._c_hold = plant.force_command(self.lin.u_hold)
        self._belief: np.ndarray | None = None

    @classmethod
    def build(cls, plant: Plant, rng: np.random.Generator, n_samples: int = DEFAULT_ERROR_SAMPLES,
              max_beta: int = DEFAULT_MAX_BETA, clip_bounds: ClipBounds | None = None) -> "OracleController":
        """Linearise, design the LQR, and fit its prediction-error model.

        The error model is fitted exactly as the Koopman models' (
        ``wncs_mj.koopman.error_model.sample_prediction_errors`` then
        ``wncs_mj.koopman.error_model.fit_error_model``) on ``n_samples`` samples drawn
        with ``rng``.
        """
        from wncs_mj.koopman.error_model import fit_error_model, sample_prediction_errors

        ctrl = cls(plant, clip_bounds=clip_bounds)
        x_norm, beta, error = sample_prediction_errors(ctrl, plant, n_samples, max_beta, rng)
        ctrl.error_model = fit_error_model(x_norm, beta, error, rng=rng)
        return ctrl

    # -- the Controller interface -------------------------------------------------
    def reset(self, x_initial: np.ndarray) -> None:
        x = np.asarray(x_initial, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.plant.state_dim:
            raise ConfigError(f"x_initial has shape {x.shape}: expected (N, {self.plant.state_dim})")
        self._belief = x.copy()

    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        b = self._require()
        delivered = np.asarray(delivered, dtype=bool)
        b[delivered] = np.asarray(x, dtype=np.float64)[delivered]
        return b.copy()

    def observe_delayed(self, x: np.ndarray, delivered: np.ndarray, lags: np.ndarray,
                        actions: np.ndarray) -> np.ndarray:
        """Belief := x (N, D) stepped lags[i] times with :meth:`predict_step` under
        actions[i, :lags[i]] (N, L, D') where delivered (N,); lag 0 is :meth:`observe`."""
        b = self.observe(x, delivered)
        d, lag, u, steps = check_delayed(b.shape[0], self.plant.control_dim, delivered, lags, actions)
        for j in range(steps):  # over lag steps, each vectorised over simulations
            m = d & (lag > j)
            with np.errstate(over="ignore", invalid="ignore"):
                b[m] = self.predict_step(b[m], u[m, j])
        self._belief = b
        return b.copy()

    def policy(self, x: np.ndarray) -> np.ndarray:
        """u = clip(u_hold - K (x - x0)) for states (..., D) -> (..., D').

        Clipped to the constructor's ``clip_bounds``."""
        u = self.lin.u_hold - (np.asarray(x) - self.lin.x0) @ self.K.T
        return np.clip(u, self._low, self._high)

    def predict_step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state x0 + A (x - x0) + B_force (h(u) - h(u_hold)), (..., D).

        The physics linearised, the (known) transmission exact: where the LQR saturates
        the cubic's h, a model linear in u would overestimate the torque.
        """
        dc = self._plant_force(u) - self._c_hold
        return self.lin.x0 + (np.asarray(x) - self.lin.x0) @ self.lin.A.T + dc @ self._B_force.T

    def plan(self, horizon: int) -> np.ndarray:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ConfigError(f"horizon={horizon!r}: expected an integer >= 1")
        x = self._require().copy()
        out = np.empty((x.shape[0], horizon, self.plant.control_dim))
        for k in range(horizon):
            u = self.policy(x)
            out[:, k] = u
            if k + 1 < horizon:
                x = self.predict_step(x, u)
        return out

    def advance(self, u_sent: np.ndarray) -> None:
        b = self._require()
        with np.errstate(over="ignore", invalid="ignore"):
            self._belief = self.predict_step(b, u_sent)

    def predict(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop prediction (B, D), (B, T, D') -> (B, T+1, D) with the linear model."""
        x = np.asarray(x0, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        out = np.empty((x.shape[0], u.shape[1] + 1, x.shape[1]))
        out[:, 0] = x
        for t in range(u.shape[1]):
            out[:, t + 1] = self.predict_step(out[:, t], u[:, t])
        return out

    def _require(self) -> np.ndarray:
        if self._belief is None:
            raise ConfigError("controller used before reset(x_initial)")
        return self._belief


def closed_loop_spectral_radius(ctrl: OracleController) -> float:
    """max |eig(A - B K)| of the oracle's linear closed loop (< 1 when stabilising)."""
    return float(np.max(np.abs(np.linalg.eigvals(ctrl.lin.A - ctrl.lin.B @ ctrl.K))))


__all__ = ["Linearisation", "OracleController", "linearise", "lqr_gain", "actuator_indices",
           "closed_loop_spectral_radius", "DEFAULT_ERROR_SAMPLES", "DEFAULT_MAX_BETA"]
