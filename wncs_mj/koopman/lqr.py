"""LQR in the Koopman latent space (paper eqs. control_sub_problem_latent, lqr, optimal_u).

With the latent dynamics z' = K_x z + K_u w, the gain K_lqr solves the discrete algebraic
Riccati equation for

    Q_hat = blkdiag(S Q S, eps I_{q-D}),   R_hat = R,

where S = diag(state_std): the first D latent coordinates are the *normalised* state
x_n = (x - mean)/std, so (z - z0)' Q_hat (z - z0) equals (x - x0)' Q (x - x0) on the x part
(the learned coordinates get a small weight eps). R_hat = R is the paper's choice
(w' B_hat w ~ u' B u; exact for DKUC, where w = u).

Feed-forward. The target z0 = g_x(x0) need not be a latent equilibrium at zero input (the
spring pendulum's upright needs a holding torque), so by default the controller solves
(I - K_x) z0 = K_u w_eq by least squares and applies

    w = w_eq - K_lqr (z - z0),   u = clip(g_rho(w), control_low, control_high)

(``feedforward="equilibrium"``); ``feedforward="plain"`` is the paper's w = -K_lqr (z - z0).

Decoding (``decode``). ``network`` (default, the paper's): u = clip(g_rho(w*)). Where w*
lies outside the image g_mu(U) of the admissible box U, g_rho extrapolates (DESIGN.md,
"Decoding the latent control"). ``projection``: the admissible u whose latent control is
nearest w* in the LQR's one-step cost,

    u* = argmin_{u in U} (g_mu(u) - w*)' H (g_mu(u) - w*),   H = R_hat + K_u' P K_u

(P the DARE's solution), so it uses only what the model learned. For the proposed model
it is solved locally by projected Gauss-Newton from the holding control
clip(g_rho(w_eq)) (:func:`project_gauss_newton`: it stops at the learned fold rather
than jumping to another branch); for DKUC (w = u) and DKAC (w = g(x) * u) it is a box QP
in u, solved exactly (:func:`box_qp`).

Planning N_c actions rolls the closed latent loop: u_k from z_k as above, then
z_{k+1} = K_x z_k + K_u g_mu(u_k) -- the *clipped* action re-encoded, exactly what the
controller's belief does when that action is sent.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from wncs_mj.cache import dlqr
from wncs_mj.errors import ConfigError, NotStabilisableError
from wncs_mj.koopman.kinds import DECODE_MODES, FEEDFORWARDS  # how w* becomes u (module docstring)
from wncs_mj.koopman.models import KoopmanModel, batch_linear, jacobian_by_autograd
from wncs_mj.validation import check_choice, check_finite


GN_MAX_ITERATIONS: int = 20
"""At most this many projected Gauss-Newton iterations per decode."""

GN_MAX_BACKTRACKS: int = 6
"""Step halvings tried per Gauss-Newton iteration before a row stops."""

GN_DAMPING: float = 1e-6
"""Levenberg damping of the normal equations, relative to their mean diagonal."""

GN_STEP_TOL: float = 1e-6
"""A row stops when its accepted step moves u by less than this (control units)."""

GN_REL_DECREASE: float = 1e-4
"""... or decreases its objective by less than this fraction of it."""


@dataclass(frozen=True)
class LQRConfig:
    """Latent LQR design.

    Attributes:
        eps: weight of the learned latent coordinates in Q_hat (> 0 keeps Q_hat definite).
        feedforward: "equilibrium" (w_eq from least squares) or "plain" (paper's form).
        control_scale: multiplies R (R_hat = control_scale * R); 1 is the paper's choice.
        decode: "network" (u = clip(g_rho(w*)), the paper's) or "projection" (the
            admissible u nearest w* in the one-step cost; module docstring).
    """

    eps: float = 1e-3
    feedforward: str = "equilibrium"
    control_scale: float = 1.0
    decode: str = "network"

    def __post_init__(self) -> None:
        check_finite("eps", self.eps, low=0.0, low_open=True)
        check_choice("feedforward", self.feedforward, FEEDFORWARDS)
        check_choice("decode", self.decode, DECODE_MODES)
        check_finite("control_scale", self.control_scale, low=0.0, low_open=True)


def check_stabilisable(A: np.ndarray, B: np.ndarray, rtol: float = 1e-7) -> None:
    """PBH test: raise NotStabilisableError if some mode |lambda| >= 1 of A is uncontrollable.

    A (n, n), B (n, m). A mode is uncontrollable when [lambda I - A, B] loses rank,
    i.e. its smallest singular value is below rtol * (||A|| + ||B|| + 1).
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    n = A.shape[0]
    if A.shape != (n, n) or B.ndim != 2 or B.shape[0] != n:
        raise ConfigError(f"A must be (n, n) and B (n, m); got {A.shape} and {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise NotStabilisableError("latent matrices contain non-finite entries")
    scale = np.linalg.norm(A, 2) + np.linalg.norm(B, 2) + 1.0
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0 - 1e-9:
            continue
        M = np.hstack([lam * np.eye(n) - A, B.astype(complex)])
        smin = np.linalg.svd(M, compute_uv=False)[-1]
        if smin < rtol * scale:
            raise NotStabilisableError(
                f"(A, B) is not stabilisable: mode lambda={lam:.6g} (|lambda|={abs(lam):.6g} >= 1) "
                f"is uncontrollable (PBH smallest singular value {smin:.2e})"
            )


def dlqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain via python-control ``dlqr`` after a stabilisability check.

    Returns (K (m, n), P (n, n)) with u = -K x minimising sum x'Qx + u'Ru. Raises
    NotStabilisableError if the pair is not stabilisable, the Riccati solver fails, or
    the closed loop A - B K is not Schur (never returns NaN gains).
    """
    check_stabilisable(A, B)
    try:
        K, P, _ = dlqr(A, B, Q, R)  # python-control's, kept on disk (wncs_mj.cache)
    except Exception as exc:  # python-control / scipy raise several types
        raise NotStabilisableError(f"discrete Riccati equation has no stabilising solution: {exc}") from None
    K = np.asarray(K, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(P))):
        raise NotStabilisableError("LQR gain is not finite")
    rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ K))))
    if rho >= 1.0:
        raise NotStabilisableError(f"LQR closed loop is not stable (spectral radius {rho:.6g})")
    return K, P


def latent_weights(model: KoopmanModel, Q: np.ndarray, R: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """(Q_hat (q, q), R_hat (q', q')) for ``model`` from the plant's Q (D, D), R (D', D').

    Q_hat = blkdiag(S Q S, eps I), S = diag(state_std). R_hat = R if q' == D', else the
    proposed model's latent control gets R's mean diagonal times I (q').
    """
    D, q, qp = model.state_dim, model.q, model.q_control
    Q = np.asarray(Q, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    if Q.shape != (D, D) or R.shape != (model.control_dim, model.control_dim):
        raise ConfigError(f"Q must be ({D}, {D}) and R ({model.control_dim}, {model.control_dim}); got {Q.shape}, {R.shape}")
    S = np.diag(model.state_std.double().cpu().numpy())
    Q_hat = eps * np.eye(q)
    Q_hat[:D, :D] = S @ Q @ S
    R_hat = R.copy() if qp == model.control_dim else float(np.mean(np.diag(R))) * np.eye(qp)
    return Q_hat, R_hat


# ---------------------------------------------------------------- projection decoding

MAX_QP_DIM: int = 6
"""box_qp enumerates 3^D' active sets; larger control dimensions are refused."""


def quadratic_form(r: torch.Tensor, H: torch.Tensor) -> torch.Tensor:
    """r' H r per row: r (N, m), H (m, m) -> (N,)."""
    return ((r @ H) * r).sum(dim=-1)


@functools.lru_cache(maxsize=None)
def _active_sets(n: int) -> tuple[np.ndarray, ...]:
    """The 3^n active sets of an n-dimensional box, made once per n (box_qp runs per
    Gauss-Newton iteration): (at_low, at_high, free) (P, n) bool masks, the fixed mask as
    float64 (P, n), the both-free mask (P, n, n) and diag(fixed) (P, n, n), float64.
    Read-only (flagged so)."""
    p = np.array(list(itertools.product((0, 1, 2), repeat=n)), dtype=np.int64).reshape(-1, n)
    fixed = p > 0
    free = ~fixed
    fixed_d = fixed.astype(np.float64)
    both_free = (free[:, :, None] & free[:, None, :]).astype(np.float64)
    fixed_diag = fixed_d[:, :, None] * np.eye(n)
    out = (p == 1, p == 2, free, fixed_d, both_free, fixed_diag)
    for arr in out:
        arr.setflags(write=False)
    return out


def box_qp(A: torch.Tensor, c: torch.Tensor, H: torch.Tensor, low: torch.Tensor,
           high: torch.Tensor) -> torch.Tensor:
    """Exact argmin over low <= u <= high of (A u - c)' H (A u - c), batched.

    Args:
        A: (N, m, n) per-row linear map (m latent controls, n controls).
        c: (N, m) targets; H: (m, m) positive definite weight.
        low, high: (n,) box.

    Returns:
        u (N, n) in the box (dtype of ``c``): :func:`box_qp_normal` on the normal
        equations M = A' H A, b = A' H c (float64).
    """
    A64 = A.detach().double().numpy()
    c64 = c.detach().double().numpy()
    H64 = H.detach().double().numpy()
    AtH = A64.transpose(0, 2, 1) @ H64                             # (N, n, m)
    M = AtH @ A64                                                  # (N, n, n)
    b = (AtH @ c64[:, :, None])[:, :, 0]                           # (N, n)
    u = box_qp_normal(M, b, low.detach().double().numpy(), high.detach().double().numpy())
    return torch.from_numpy(u).to(c.dtype)


def _solve_small(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a batch (..., n, n), (..., n): Cramer's rule for n <= 2 (a few
    elementwise operations, where a batched LU spends most of its time in dispatch; the
    matrices here are the box QP's definite blocks and identity rows), LU otherwise."""
    n = A.shape[-1]
    if n == 1:
        return b / A[..., 0]
    if n == 2:
        a11, a12, a21, a22 = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
        det = a11 * a22 - a12 * a21
        return np.stack([(a22 * b[..., 0] - a12 * b[..., 1]) / det,
                         (a11 * b[..., 1] - a21 * b[..., 0]) / det], axis=-1)
    return np.linalg.solve(A, b[..., None])[..., 0]


def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M v per candidate: M (N, n, n), v (N, P, n) -> (N, P, n), as n broadcast
    multiply-adds (numpy's einsum, matmul and sums over an axis of length n <= 6 loop
    slowly over such small blocks)."""
    out = M[:, None, :, 0] * v[:, :, 0, None]
    for j in range(1, M.shape[-1]):
        out = out + M[:, None, :, j] * v[:, :, j, None]
    return out


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_i a_i b_i over the last axis (length n <= 6) as n multiply-adds."""
    out = a[..., 0] * b[..., 0]
    for i in range(1, a.shape[-1]):
        out = out + a[..., i] * b[..., i]
    return out


def box_qp_normal(M: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Exact argmin over low <= u <= high of u' M u - 2 b' u, batched (numpy, float64).

    Args:
        M: (N, n, n) positive definite; b: (N, n); low, high: (n,) box.

    Returns:
        u (N, n) in the box, float64. The problem is a strictly convex QP; every one of
        the 3^n active sets (each coordinate free, at its low or at its high bound) is
        solved on its free coordinates and the feasible candidate of least cost is the
        minimiser (the optimum's own active set is among them, and no feasible point
        costs less).
    """
    M = np.asarray(M, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = M.shape[-1]
    if n > MAX_QP_DIM:
        raise ConfigError(f"box_qp: control dimension {n} > {MAX_QP_DIM} (3^n active sets); accepted <= {MAX_QP_DIM}")
    lo, hi = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    at_low, at_high, free, fixed_d, both_free, fixed_diag = _active_sets(n)
    u_fix = np.where(at_low, lo, np.where(at_high, hi, 0.0))      # (P, n)
    # Free rows: M_FF u_F = b_F - M_F,fixed u_fixed; fixed rows: u_i = u_fix_i.
    Mr = M[:, None] * both_free[None] + fixed_diag[None]          # (N, P, n, n)
    rhs = np.where(free[None], b[:, None] - _matvec(M, np.broadcast_to(fixed_d * u_fix, (M.shape[0],) + u_fix.shape)),
                   u_fix[None])                                   # (N, P, n)
    u = _solve_small(Mr, rhs)
    tol = 1e-9 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    inside = (u >= lo - tol) & (u <= hi + tol)
    ok = inside[..., 0]
    for i in range(1, n):
        ok = ok & inside[..., i]                                  # (N, P)
    u = np.clip(u, lo, hi)
    f = _rowdot(_matvec(M, u) - 2.0 * b[:, None], u)
    f = np.where(ok, f, np.inf)
    return u[np.arange(u.shape[0]), f.argmin(axis=1)]


def control_jacobian(encode: Callable[[torch.Tensor], torch.Tensor], u: torch.Tensor) -> torch.Tensor:
    """d encode(u) / du per row by reverse-mode autograd: u (N, n) -> (N, m, n)
    (:func:`~wncs_mj.koopman.models.jacobian_by_autograd` without the value).

    ``encode`` maps (N, n) -> (N, m) row by row. The latent LQR's models give their own
    (:meth:`~wncs_mj.koopman.models.KoopmanModel.encode_control_jacobian`: forward mode
    for g_mu, closed forms for DKUC and DKAC).
    """
    return jacobian_by_autograd(encode, u)[1]


def project_gauss_newton(encode: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], w_star: torch.Tensor,
                         H: torch.Tensor, low: torch.Tensor, high: torch.Tensor, u0: torch.Tensor,
                         max_iterations: int = GN_MAX_ITERATIONS,
                         jacobian: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
                         | None = None) -> torch.Tensor:
    """Local argmin over low <= u <= high of (encode(u) - w*)' H (encode(u) - w*), batched.

    Projected Gauss-Newton from u0. Per iteration, with the residual r and the Jacobian J
    at u (``jacobian``: one pass gives both): the Gauss-Newton model
    (r + J d)' H (r + J d) + lambda |d|^2 (lambda = GN_DAMPING times the mean diagonal of
    J'HJ) is minimised exactly over the box (:func:`box_qp_normal` on M = J'HJ + lambda I,
    b = M u - J'H r), giving the step d. A row stops when the undamped model predicts a
    decrease below GN_REL_DECREASE of its objective, or d is below GN_STEP_TOL (so a
    converged row spends no backtracking passes on finding that out). Otherwise
    u + alpha d, alpha = 1, 1/2, ... (inside the box: it is convex; at most
    GN_MAX_BACKTRACKS tries, objective only) until the objective decreases; a row stops
    when no try decreases it, or the accepted one decreased it by less than
    GN_REL_DECREASE of itself; at most ``max_iterations`` iterations. Only the rows still
    running are carried (compacted each iteration); the bookkeeping is numpy float64,
    the networks torch. The objective never exceeds its value at clip(u0).

    Args:
        encode: ``encode(u, rows)``: controls u (k, n) of the simulations ``rows`` (k,)
            (indices into the N) -> their latent controls (k, m), row by row (g_mu).
        w_star: (N, m) targets; H: (m, m) positive definite weight.
        low, high: (n,) box; u0: (N, n) or (n,) start (clipped to the box).
        jacobian: ``jacobian(u, rows)`` -> (encode(u, rows) (k, m), its Jacobian (k, m, n));
            None: autograd through ``encode``.

    Returns:
        u (N, n) in the box.
    """
    N, n = w_star.shape[0], low.shape[0]
    if jacobian is None:
        def jacobian(v: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return jacobian_by_autograd(lambda t: encode(t, rows), v)
    dtype = w_star.dtype
    lo, hi = low.detach().double().numpy(), high.detach().double().numpy()
    H64 = H.detach().double().numpy()

    def to_torch(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a)).to(dtype)

    def objective(y_: torch.Tensor, w_: np.ndarray) -> np.ndarray:
        r_ = y_.detach().double().numpy() - w_
        return np.einsum("ki,ij,kj->k", r_, H64, r_)

    # The bookkeeping runs in numpy (float64; a few microseconds per call, where torch's
    # dispatch costs several times that on these small arrays); the networks in torch.
    u = np.clip(np.broadcast_to(u0.detach().double().numpy(), (N, n)), lo, hi).astype(np.float64)
    u = to_torch(u).double().numpy()                              # the start, rounded as the networks see it
    w_all = w_star.detach().double().numpy()
    rows = np.arange(N)                                           # the rows still running
    ua, wa = u.copy(), w_all
    y, J = jacobian(to_torch(ua), torch.from_numpy(rows))         # (k, m), (k, m, n)
    fa = objective(y, wa)
    eye = np.eye(n)
    for _ in range(int(max_iterations)):
        if rows.size == 0:
            break
        J64 = J.detach().double().numpy()
        r64 = y.detach().double().numpy() - wa
        JH = J64.transpose(0, 2, 1) @ H64                         # (k, n, m)
        JHJ = JH @ J64
        damp = GN_DAMPING * (np.trace(JHJ, axis1=1, axis2=2) / n + 1e-12)
        M = JHJ + damp[:, None, None] * eye
        # min over v in the box of (v - u)' M (v - u) + 2 g' (v - u), g = J'H r
        g = (JH @ r64[:, :, None])[:, :, 0]
        b = (M @ ua[:, :, None])[:, :, 0] - g
        step = box_qp_normal(M, b, lo, hi) - ua
        # the undamped model's decrease: -(2 g'd + d'J'HJ d)
        predicted = -np.einsum("ki,ki->k", 2.0 * g + (JHJ @ step[:, :, None])[:, :, 0], step)
        trial = np.flatnonzero((predicted > GN_REL_DECREASE * fa) & (np.abs(step).max(axis=1) > GN_STEP_TOL))
        u_new, f_new = ua.copy(), fa.copy()
        accepted = np.zeros(rows.size, dtype=bool)
        alpha = 1.0
        for _ in range(GN_MAX_BACKTRACKS):
            if trial.size == 0:
                break
            u_try = to_torch(np.clip(ua[trial] + alpha * step[trial], lo, hi))
            with torch.no_grad():
                f_try = objective(encode(u_try, torch.from_numpy(rows[trial])), wa[trial])
            ok = f_try < fa[trial]
            k = trial[ok]
            u_new[k], f_new[k] = u_try.double().numpy()[ok], f_try[ok]
            accepted[k] = True
            trial = trial[~ok]
            alpha *= 0.5
        going = accepted & (fa - f_new > GN_REL_DECREASE * fa)
        u[rows[~going]] = u_new[~going]
        rows, ua, wa, fa = rows[going], u_new[going], wa[going], f_new[going]
        if rows.size:
            y, J = jacobian(to_torch(ua), torch.from_numpy(rows))
    u[rows] = ua
    return to_torch(u)


class LatentLQR:
    """Batched latent-LQR policy for one model (torch, float32, no grad).

    Args:
        model: a trained :class:`KoopmanModel`.
        target_state: (D,) x0 in SI units.
        Q: (D, D) state weight; R: (D', D') control weight (the paper's B).
        control_low, control_high: (D',) limits the decoded u is clipped to.
        config: :class:`LQRConfig`.

    Attributes (numpy): ``K`` (q', q), ``P`` (q, q), ``z0`` (q,), ``w_eq`` (q',)
    (zeros for ``plain``), ``closed_loop_radius`` (spectral radius of K_x - K_u K),
    ``H`` (q', q') = R_hat + K_u' P K_u (the projection decode's weight), ``u_hold`` (D')
    = clip(g_rho(w_eq)) at z0 (where the proposed model's projection starts).
    """

    def __init__(
        self,
        model: KoopmanModel,
        target_state: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        control_low: np.ndarray,
        control_high: np.ndarray,
        config: LQRConfig = LQRConfig(),
    ) -> None:
        self.model = model
        self.config = config
        A, B = model.latent_matrices()
        Q_hat, R_hat = latent_weights(model, Q, R, config.eps)
        self.K, self.P = dlqr_gain(A, B, Q_hat, config.control_scale * R_hat)
        self.H = config.control_scale * R_hat + B.T @ self.P @ B
        self.closed_loop_radius = float(np.max(np.abs(np.linalg.eigvals(A - B @ self.K))))
        with torch.no_grad():
            x0 = torch.as_tensor(np.asarray(target_state, dtype=np.float64), dtype=torch.float32)
            z0 = model.encode_state(x0[None])[0].double().numpy()
        self.z0 = z0
        if config.feedforward == "equilibrium":
            rhs = (np.eye(model.q) - A) @ z0
            self.w_eq = np.linalg.lstsq(B, rhs, rcond=None)[0]
        else:
            self.w_eq = np.zeros(model.q_control)
        self.equilibrium_residual = float(np.linalg.norm((np.eye(model.q) - A) @ z0 - B @ self.w_eq))
        self._K = torch.as_tensor(self.K, dtype=torch.float32)
        self._z0 = torch.as_tensor(z0, dtype=torch.float32)
        self._w_eq = torch.as_tensor(self.w_eq, dtype=torch.float32)
        self._low = torch.as_tensor(np.asarray(control_low, dtype=np.float64), dtype=torch.float32)
        self._high = torch.as_tensor(np.asarray(control_high, dtype=np.float64), dtype=torch.float32)
        # The model's fast maps read its control MLPs as captured now, as the gain is.
        model.capture_fast_path()
        self._H = torch.as_tensor(self.H, dtype=torch.float32)
        with torch.no_grad():
            self.u_hold = torch.clamp(model.decode_control_at(self._w_eq[None], self._z0[None])[0],
                                      self._low, self._high).double().numpy()
        self._u_hold = torch.as_tensor(self.u_hold, dtype=torch.float32)

    @torch.no_grad()
    def latent_action(self, z: torch.Tensor) -> torch.Tensor:
        """w = w_eq - K_lqr (z - z0): z (N, q) -> w (N, q')."""
        return self._w_eq - batch_linear(z - self._z0, self._K)

    @torch.no_grad()
    def decode(self, w: torch.Tensor, z: torch.Tensor, u_start: torch.Tensor | None = None) -> torch.Tensor:
        """The admissible control for latent control w (N, q') at z (N, q) -> u (N, D').

        ``network``: clip(decode_control(w, x(z))). ``projection``: argmin over the box
        of (encode_control(u, x(z)) - w)' H (...) (module docstring): exact box QP for
        the control-affine kinds (DKUC, DKAC), projected Gauss-Newton from ``u_hold``
        for the proposed model, or from ``u_start`` (N, D') where given (a warm start:
        ``python bench/decode.py --warm-start`` measures why the loop does not use one).
        """
        if self.config.decode == "network":
            return torch.clamp(self.model.decode_control_at(w, z), self._low, self._high)
        x = self.model.control_state(z)
        if self.model.kind in ("dkuc", "dkac"):  # w = G(x) u: linear in u, G(x) its Jacobian
            A = self.model.encode_control_jacobian(self._u_hold.expand(w.shape[0], -1), x)[1]
            return box_qp(A, w, self._H, self._low, self._high)

        def encode(u: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
            return self.model.encode_control_fast(u, None if x is None else x[rows])

        def jacobian(u: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return self.model.encode_control_jacobian(u, None if x is None else x[rows])

        return project_gauss_newton(encode, w, self._H, self._low, self._high,
                                    self._u_hold if u_start is None else u_start, jacobian=jacobian)

    @torch.no_grad()
    def action(self, z: torch.Tensor) -> torch.Tensor:
        """Decoded, clipped control u (N, D') for latent states z (N, q)."""
        return self.decode(self.latent_action(z), z)

    @torch.no_grad()
    def step_belief(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Roll the latent belief one step under sent controls: z (N, q), u (N, D') -> z'."""
        return self.model.belief_step(z, u)

    @torch.no_grad()
    def act_step(self, z: torch.Tensor, u_start: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of the closed latent loop: z (N, q) -> (u (N, D'), z' (N, q)).

        Exactly ``u = action(z)`` then ``z' = step_belief(z, u)`` (the model's
        :meth:`~wncs_mj.koopman.models.KoopmanModel.control_step`: same operations, same
        bits, DKAC's gain evaluated once). The decoded action is clipped *before* it is
        re-encoded, so every step needs its decode and re-encode and the N_c decodes
        cannot be batched into one call. Under ``decode="projection"``: u = decode(w, z)
        then z' = step_belief(z, u) (``u_start`` as in :meth:`decode`; the network decode
        ignores it).
        """
        if self.config.decode == "network":
            return self.model.control_step(z, self.latent_action(z), self._low, self._high)
        u = self.decode(self.latent_action(z), z, u_start)
        return u, self.step_belief(z, u)

    @torch.no_grad()
    def rollout(self, z: torch.Tensor, horizon: int) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The closed latent loop from z (N, q): ([u_0..u_{h-1}] (N, D'), [z_0..z_h] (N, q))."""
        if not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ConfigError(f"plan horizon={horizon!r}: must be a positive integer")
        us: list[torch.Tensor] = []
        zs = [z]
        for _ in range(int(horizon)):
            u, z = self.act_step(z)
            us.append(u)
            zs.append(z)
        return us, zs

    @torch.no_grad()
    def plan(self, z: torch.Tensor, horizon: int) -> torch.Tensor:
        """Plan ``horizon`` actions by rolling the closed latent loop: z (N, q) -> u (N, horizon, D')."""
        us, _ = self.rollout(z, horizon)
        return torch.stack(us, dim=1)
