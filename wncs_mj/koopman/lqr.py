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

Planning N_c actions rolls the closed latent loop: u_k from z_k as above, then
z_{k+1} = K_x z_k + K_u g_mu(u_k) -- the *clipped* action re-encoded, exactly what the
controller's belief does when that action is sent.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import torch

from wncs_mj.errors import ConfigError, NotStabilisableError
from wncs_mj.koopman.models import KoopmanModel
from wncs_mj.validation import check_choice, check_finite

FEEDFORWARDS: tuple[str, ...] = ("equilibrium", "plain")


@dataclass(frozen=True)
class LQRConfig:
    """Latent LQR design.

    Attributes:
        eps: weight of the learned latent coordinates in Q_hat (> 0 keeps Q_hat definite).
        feedforward: "equilibrium" (w_eq from least squares) or "plain" (paper's form).
        control_scale: multiplies R (R_hat = control_scale * R); 1 is the paper's choice.
    """

    eps: float = 1e-3
    feedforward: str = "equilibrium"
    control_scale: float = 1.0

    def __post_init__(self) -> None:
        check_finite("eps", self.eps, low=0.0, low_open=True)
        check_choice("feedforward", self.feedforward, FEEDFORWARDS)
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
        K, P, _ = control.dlqr(A, B, Q, R)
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


class LatentLQR:
    """Batched latent-LQR policy for one model (torch, float32, no grad).

    Args:
        model: a trained :class:`KoopmanModel`.
        target_state: (D,) x0 in SI units.
        Q: (D, D) state weight; R: (D', D') control weight (the paper's B).
        control_low, control_high: (D',) limits the decoded u is clipped to.
        config: :class:`LQRConfig`.

    Attributes (numpy): ``K`` (q', q), ``P`` (q, q), ``z0`` (q,), ``w_eq`` (q',)
    (zeros for ``plain``), ``closed_loop_radius`` (spectral radius of K_x - K_u K).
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

    @torch.no_grad()
    def latent_action(self, z: torch.Tensor) -> torch.Tensor:
        """w = w_eq - K_lqr (z - z0): z (N, q) -> w (N, q')."""
        return self._w_eq - (z - self._z0) @ self._K.T

    @torch.no_grad()
    def action(self, z: torch.Tensor) -> torch.Tensor:
        """Decoded, clipped control u (N, D') for latent states z (N, q)."""
        u = self.model.decode_control_at(self.latent_action(z), z)
        return torch.clamp(u, self._low, self._high)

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
        cannot be batched into one call.
        """
        return self.model.control_step(z, self.latent_action(z), self._low, self._high)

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
