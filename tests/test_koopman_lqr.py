"""Latent LQR: DARE agreement, closed-loop decay, stabilisability, feed-forward, planning."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch

from wncs_mj.errors import ConfigError, NotStabilisableError
from wncs_mj.koopman.lqr import LatentLQR, LQRConfig, check_stabilisable, dlqr_gain, latent_weights
from wncs_mj.koopman.models import KoopmanConfig, KoopmanModel

DT = 0.02
# inverted-pendulum-like unstable pair (x = [theta, dtheta])
A_PEND = np.array([[1.0, DT], [10.0 * DT, 1.0]])
B_PEND = np.array([[0.0], [DT]])


def linear_model(A: np.ndarray, B: np.ndarray) -> KoopmanModel:
    """A DKUC model with no learned coordinates whose latent pair is exactly (A, B)."""
    cfg = KoopmanConfig("dkuc", A.shape[0], B.shape[1], latent_dim=0, hidden=(4,))
    m = KoopmanModel(cfg)
    with torch.no_grad():
        m.K_x.weight.copy_(torch.as_tensor(A, dtype=torch.float32))
        m.K_u.weight.copy_(torch.as_tensor(B, dtype=torch.float32))
    return m.eval()


def test_dlqr_matches_scipy_dare_and_closed_loop_decays() -> None:
    Q = np.diag([20.0, 0.1])
    R = np.array([[0.01]])
    K, P = dlqr_gain(A_PEND, B_PEND, Q, R)
    P_ref = scipy.linalg.solve_discrete_are(A_PEND, B_PEND, Q, R)
    K_ref = np.linalg.solve(R + B_PEND.T @ P_ref @ B_PEND, B_PEND.T @ P_ref @ A_PEND)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8)
    assert np.max(np.abs(np.linalg.eigvals(A_PEND))) > 1.0  # open loop unstable
    x = np.array([0.3, -0.2])
    norms = []
    for _ in range(2000):
        x = (A_PEND - B_PEND @ K) @ x
        norms.append(np.linalg.norm(x))
    assert norms[-1] < 1e-8 and norms[-1] < norms[100] < norms[0]
    # the optimal cost-to-go is x' P x: it must equal the summed stage costs
    x = np.array([0.3, -0.2])
    cost = 0.0
    for _ in range(5000):
        u = -K @ x
        cost += x @ Q @ x + u @ R @ u
        x = (A_PEND - B_PEND @ K) @ x
    np.testing.assert_allclose(cost, np.array([0.3, -0.2]) @ P @ np.array([0.3, -0.2]), rtol=1e-8)


def test_unstabilisable_pair_raises() -> None:
    A = np.diag([1.2, 0.5])
    B = np.array([[0.0], [1.0]])  # the unstable mode gets no input
    with pytest.raises(NotStabilisableError, match="not stabilisable"):
        check_stabilisable(A, B)
    with pytest.raises(NotStabilisableError):
        dlqr_gain(A, B, np.eye(2), np.eye(1))
    # an uncontrollable but *stable* mode is fine
    K, _ = dlqr_gain(np.diag([0.5, 1.2]), B, np.eye(2), np.eye(1))
    assert np.all(np.isfinite(K))
    assert np.max(np.abs(np.linalg.eigvals(np.diag([0.5, 1.2]) - B @ K))) < 1.0


def test_non_finite_pair_raises() -> None:
    with pytest.raises(NotStabilisableError):
        check_stabilisable(np.array([[np.nan]]), np.array([[1.0]]))


def test_latent_lqr_on_model_equals_plain_lqr_and_plans_closed_loop() -> None:
    m = linear_model(A_PEND, B_PEND)
    Q, R = np.diag([20.0, 0.1]), np.array([[0.01]])
    lqr = LatentLQR(m, np.zeros(2), Q, R, np.array([-100.0]), np.array([100.0]), LQRConfig(eps=1e-3))
    K_ref, _ = dlqr_gain(A_PEND, B_PEND, Q, R)
    np.testing.assert_allclose(lqr.K, K_ref, rtol=1e-5)
    np.testing.assert_allclose(lqr.w_eq, 0.0, atol=1e-12)
    x0 = np.array([[0.1, 0.0], [-0.05, 0.2]])
    u_plan = lqr.plan(m.encode_state(torch.as_tensor(x0, dtype=torch.float32)), 30).double().numpy()
    x = x0.copy()
    for k in range(30):
        u = -x @ K_ref.T
        np.testing.assert_allclose(u_plan[:, k], u, rtol=1e-3, atol=1e-5)
        x = x @ A_PEND.T + u @ B_PEND.T


def test_planned_actions_are_clipped() -> None:
    m = linear_model(A_PEND, B_PEND)
    lqr = LatentLQR(m, np.zeros(2), np.diag([20.0, 0.1]), np.array([[0.01]]), np.array([-0.5]), np.array([0.5]))
    u = lqr.plan(m.encode_state(torch.tensor([[0.5, 0.0]])), 20).numpy()
    assert u.min() >= -0.5 and u.max() <= 0.5
    assert np.isclose(u[0, 0, 0], -0.5)  # far from the target the gain saturates


def test_equilibrium_feedforward_removes_offset() -> None:
    # x' = 0.9 x + u: the target x0 = [1, -2] needs w_eq = 0.1 x0
    A, B = 0.9 * np.eye(2), np.eye(2)
    m = linear_model(A, B)
    x_target = np.array([1.0, -2.0])
    common = (m, x_target, np.eye(2), 0.1 * np.eye(2), np.full(2, -10.0), np.full(2, 10.0))
    eq = LatentLQR(*common, LQRConfig(feedforward="equilibrium"))
    plain = LatentLQR(*common, LQRConfig(feedforward="plain"))
    np.testing.assert_allclose(eq.w_eq, 0.1 * x_target, rtol=1e-5)
    assert eq.equilibrium_residual < 1e-5
    z = m.encode_state(torch.zeros(1, 2))
    z_eq, z_pl = z.clone(), z.clone()
    for _ in range(300):
        z_eq = eq.step_belief(z_eq, eq.action(z_eq))
        z_pl = plain.step_belief(z_pl, plain.action(z_pl))
    x_eq = m.decode_state(z_eq).numpy()[0]
    x_pl = m.decode_state(z_pl).numpy()[0]
    np.testing.assert_allclose(x_eq, x_target, atol=1e-4)
    assert np.linalg.norm(x_pl - x_target) > 0.1  # the paper's plain form keeps an offset


def test_latent_weights_express_q_in_normalised_coordinates() -> None:
    cfg = KoopmanConfig("proposed", 2, 1, latent_dim=3, hidden=(8,))
    std = np.array([0.5, 4.0])
    m = KoopmanModel(cfg, np.zeros(2), std)
    Q = np.diag([20.0, 0.1])
    Q_hat, R_hat = latent_weights(m, Q, np.array([[0.01]]), eps=1e-3)
    x = np.array([0.3, -1.0])
    z_part = x / std
    np.testing.assert_allclose(z_part @ Q_hat[:2, :2] @ z_part, x @ Q @ x, rtol=1e-6)
    np.testing.assert_allclose(np.diag(Q_hat)[2:], 1e-3)
    np.testing.assert_allclose(R_hat, [[0.01]])


def test_lqr_config_validation() -> None:
    with pytest.raises(ConfigError, match="feedforward"):
        LQRConfig(feedforward="bogus")
    with pytest.raises(ConfigError, match="eps"):
        LQRConfig(eps=0.0)
    m = linear_model(A_PEND, B_PEND)
    lqr = LatentLQR(m, np.zeros(2), np.eye(2), np.eye(1), -np.ones(1), np.ones(1))
    with pytest.raises(ConfigError, match="horizon"):
        lqr.plan(torch.zeros(1, 2), 0)
