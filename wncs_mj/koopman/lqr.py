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
from wncs_mj.koopman.models import KoopmanModel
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
def _active_sets(n: int) -> tuple[torch.Tensor, ...]:
    """The 3^n active sets of an n-dimensional box, made once per n (box_qp runs per
    Gauss-Newton iteration): (at_low, at_high, free) (P, n) bool masks, the fixed mask as
    float64 (P, n), the both-free mask (P, n, n) and diag(fixed) (P, n, n), float64.
    Read-only: callers must not write into them."""
    p = torch.tensor(list(itertools.product((0, 1, 2), repeat=n)), dtype=torch.long)
    fixed = p > 0
    free = ~fixed
    fixed_d = fixed.double()
    both_free = (free[:, :, None] & free[:, None, :]).double()
    return p == 1, p == 2, free, fixed_d, both_free, torch.diag_embed(fixed_d)


def box_qp(A: torch.Tensor, c: torch.Tensor, H: torch.Tensor, low: torch.Tensor,
           high: torch.Tensor) -> torch.Tensor:
    """Exact argmin over low <= u <= high of (A u - c)' H (A u - c), batched.

    Args:
        A: (N, m, n) per-row linear map (m latent controls, n controls).
        c: (N, m) targets; H: (m, m) positive definite weight.
        low, high: (n,) box.

    Returns:
        u (N, n) in the box (dtype of ``c``). With M = A' H A positive definite the
        problem is a strictly convex QP; every one of the 3^n active sets (each
        coordinate free, at its low or at its high bound) is solved on its free
        coordinates and the feasible candidate of least cost is the minimiser (the
        optimum's own active set is among them, and no feasible point costs less).
    """
    n = A.shape[-1]
    if n > MAX_QP_DIM:
        raise ConfigError(f"box_qp: control dimension {n} > {MAX_QP_DIM} (3^n active sets); accepted <= {MAX_QP_DIM}")
    dt = c.dtype
    A, c, H = A.double(), c.double(), H.double()
    lo, hi = low.double(), high.double()
    M = A.transpose(1, 2) @ H @ A                                  # (N, n, n)
    b = (A.transpose(1, 2) @ (H @ c.unsqueeze(-1))).squeeze(-1)    # (N, n)
    at_low, at_high, free, fixed_d, both_free, fixed_diag = _active_sets(n)
    u_fix = torch.where(at_low, lo, torch.where(at_high, hi, torch.zeros_like(lo)))  # (P, n)
    # Free rows: M_FF u_F = b_F - M_F,fixed u_fixed; fixed rows: u_i = u_fix_i.
    Mr = M[:, None] * both_free[None] + fixed_diag[None]          # (N, P, n, n)
    rhs = torch.where(free[None], b[:, None] - (M[:, None] @ (fixed_d * u_fix)[None, :, :, None]).squeeze(-1),
                      u_fix[None])                                # (N, P, n)
    u = torch.linalg.solve(Mr, rhs)
    tol = 1e-9 * (1.0 + torch.maximum(lo.abs(), hi.abs()))
    ok = ((u >= lo - tol) & (u <= hi + tol)).all(dim=-1)          # (N, P)
    u = torch.clamp(u, lo, hi)
    f = ((u.unsqueeze(-2) @ M[:, None]).squeeze(-2) * u).sum(-1) - 2.0 * (b[:, None] * u).sum(-1)
    f = torch.where(ok, f, torch.full_like(f, math.inf))
    best = f.argmin(dim=1)
    best_u = u[torch.arange(u.shape[0]), best]
    return best_u.to(dt)


def control_jacobian(encode: Callable[[torch.Tensor], torch.Tensor], u: torch.Tensor) -> torch.Tensor:
    """d encode(u) / du per row by reverse-mode autograd: u (N, n) -> (N, m, n)
    (:func:`control_jacobian_and_value` without the value).

    ``encode`` maps (N, n) -> (N, m) row by row (row i of the output depends only on row
    i of the input), so row i of the gradient of sum_rows encode(u)[:, k] is row i's
    k-th Jacobian row: one forward pass and m backward passes (measured faster here than
    forward-mode JVPs or vmap(jacfwd) for g_mu's 2 -> 128 -> 128 -> 128 -> 2 MLP).
    """
    return control_jacobian_and_value(encode, u)[0]


def control_jacobian_and_value(encode: Callable[[torch.Tensor], torch.Tensor],
                               u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(d encode(u) / du (N, m, n), encode(u) (N, m), detached): the forward pass the
    Jacobian is taken through is the value (the same kernels as a pass without grad, the
    same bits), so the Gauss-Newton residual needs no second pass."""
    with torch.enable_grad():
        uu = u.detach().requires_grad_(True)
        y = encode(uu)
        m = y.shape[-1]
        rows = [torch.autograd.grad(y[:, k].sum(), uu, retain_graph=k < m - 1)[0] for k in range(m)]
    return torch.stack(rows, dim=1), y.detach()


def project_gauss_newton(encode: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], w_star: torch.Tensor,
                         H: torch.Tensor, low: torch.Tensor, high: torch.Tensor, u0: torch.Tensor,
                         max_iterations: int = GN_MAX_ITERATIONS) -> torch.Tensor:
    """Local argmin over low <= u <= high of (encode(u) - w*)' H (encode(u) - w*), batched.

    Projected Gauss-Newton from u0. Per iteration: the Jacobian J at u (autograd,
    :func:`control_jacobian_and_value`) and the residual r from the same forward pass;
    the Gauss-Newton model (r + J du)' H (r + J du) + lambda |du|^2 (damped normal equations, lambda =
    GN_DAMPING times the mean diagonal of J'HJ) minimised exactly over the box
    (:func:`box_qp`: every face's normal equations), giving v; then backtracking along
    u + alpha (v - u), alpha = 1, 1/2, ... (inside the box: it is convex) until the
    objective decreases. A row stops when no step decreases it, its step is below
    GN_STEP_TOL, or its objective fell by less than GN_REL_DECREASE of itself; at most
    ``max_iterations`` iterations. The objective never exceeds its value at clip(u0).

    Args:
        encode: ``encode(u, rows)``: controls u (k, n) of the simulations ``rows`` (k,)
            (indices into the N) -> their latent controls (k, m), row by row (g_mu).
        w_star: (N, m) targets; H: (m, m) positive definite weight.
        low, high: (n,) box; u0: (N, n) or (n,) start (clipped to the box).

    Returns:
        u (N, n) in the box.
    """
    N, n = w_star.shape[0], low.shape[0]
    u = torch.clamp(u0.expand(N, n).clone(), low, high)
    with torch.no_grad():
        f = quadratic_form(encode(u, torch.arange(N)) - w_star, H)
    H_aug = torch.block_diag(H, torch.eye(n, dtype=H.dtype))
    eye = torch.eye(n, dtype=u.dtype)
    running = torch.ones(N, dtype=torch.bool)
    for _ in range(int(max_iterations)):
        idx = torch.nonzero(running).squeeze(-1)
        if idx.numel() == 0:
            break
        ur, wr, fr = u[idx], w_star[idx], f[idx]

        def enc(v: torch.Tensor, rows: torch.Tensor = idx) -> torch.Tensor:
            return encode(v, rows)

        J, y = control_jacobian_and_value(enc, ur)           # (k, m, n), (k, m)
        with torch.no_grad():
            r = y - wr
            M = J.transpose(1, 2) @ H @ J
            damp = GN_DAMPING * (torch.diagonal(M, dim1=1, dim2=2).mean(-1) + 1e-12)
            sq = damp.sqrt()[:, None, None]
            # min over v in the box of (J v - (J u - r))' H (.) + damp |v - u|^2
            A = torch.cat([J, sq * eye], dim=1)              # (k, m + n, n)
            c = torch.cat([(J @ ur.unsqueeze(-1)).squeeze(-1) - r, sq[:, :, 0] * ur], dim=1)
            v = box_qp(A, c, H_aug, low, high)
            direction = v - ur
            accepted = torch.zeros(idx.numel(), dtype=torch.bool)
            u_new, f_new = ur.clone(), fr.clone()
            alpha = 1.0
            for _ in range(GN_MAX_BACKTRACKS):
                todo = ~accepted
                if not todo.any():
                    break
                u_try = torch.clamp(ur + alpha * direction, low, high)
                f_try = quadratic_form(enc(u_try) - wr, H)
                ok = todo & (f_try < fr)
                u_new = torch.where(ok[:, None], u_try, u_new)
                f_new = torch.where(ok, f_try, f_new)
                accepted |= ok
                alpha *= 0.5
            moved = (u_new - ur).abs().amax(dim=-1)
            u[idx] = u_new
            f[idx] = f_new
            running[idx] = accepted & (moved > GN_STEP_TOL) & (fr - f_new > GN_REL_DECREASE * fr)
    return u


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
        return self._w_eq - (z - self._z0) @ self._K.T

    @torch.no_grad()
    def decode(self, w: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The admissible control for latent control w (N, q') at z (N, q) -> u (N, D').

        ``network``: clip(decode_control(w, x(z))). ``projection``: argmin over the box
        of (encode_control(u, x(z)) - w)' H (...) (module docstring): exact box QP for
        the control-affine kinds (DKUC, DKAC), projected Gauss-Newton from ``u_hold``
        for the proposed model.
        """
        if self.config.decode == "network":
            return torch.clamp(self.model.decode_control_at(w, z), self._low, self._high)
        x = self.model.control_state(z)
        if self.model.kind in ("dkuc", "dkac"):  # w = G(x) u: linear in u, columns G(x) e_j
            n = self.model.control_dim
            eye = torch.eye(n, dtype=w.dtype)
            A = torch.stack([self.model.encode_control(eye[j].expand(w.shape[0], n), x)
                             for j in range(n)], dim=-1)
            return box_qp(A, w, self._H, self._low, self._high)

        def encode(u: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
            return self.model.encode_control_fast(u, None if x is None else x[rows])

        return project_gauss_newton(encode, w, self._H, self._low, self._high, self._u_hold)

    @torch.no_grad()
    def action(self, z: torch.Tensor) -> torch.Tensor:
        """Decoded, clipped control u (N, D') for latent states z (N, q)."""
        return self.decode(self.latent_action(z), z)

    @torch.no_grad()
    def step_belief(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Roll the latent belief one step under sent controls: z (N, q), u (N, D') -> z'."""
        return self.model.belief_step(z, u)

    @torch.no_grad()
    def act_step(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of the closed latent loop: z (N, q) -> (u (N, D'), z' (N, q)).

        Exactly ``u = action(z)`` then ``z' = step_belief(z, u)`` (the model's
        :meth:`~wncs_mj.koopman.models.KoopmanModel.control_step`: same operations, same
        bits, DKAC's gain evaluated once). The decoded action is clipped *before* it is
        re-encoded, so every step needs its decode and re-encode and the N_c decodes
        cannot be batched into one call. Under ``decode="projection"``: u = decode(w, z)
        then z' = step_belief(z, u).
        """
        if self.config.decode == "network":
            return self.model.control_step(z, self.latent_action(z), self._low, self._high)
        u = self.decode(self.latent_action(z), z)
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
