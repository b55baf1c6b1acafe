"""The oracle controller: MuJoCo linearisation against the paper's ODE, LQR decay."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg as sl

from wncs_mj.control import build_controller
from wncs_mj.koopman.error_model import sample_prediction_errors
from wncs_mj.control.oracle import (
    OracleController,
    closed_loop_spectral_radius,
    linearise,
)
from wncs_mj.control.bounds import monotone_control_limits
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.plants import load_plant, registered_plants

DT = 0.02


def _zoh(Ac: np.ndarray, Bc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = Bc.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = Ac
    M[:n, n:] = Bc
    E = sl.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def _pendulum_small_angle(dh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Paper's spring double pendulum at small angles (second equation sign-corrected).

    theta1'' = (m g s / j - k s^2 / (4 j)) theta1 + k s^2 / (4 j) theta2 + h(u1) / j + c
    theta2'' = (m g s / j - k s^2 / (4 j)) theta2 + k s^2 / (4 j) theta1 + h(u2) / j - c
    """
    m, g, s, j, k = 2.0, 10.0, 0.5, 0.5, 2.0
    a = (m * g * s - k * s**2 / 4) / j
    c = k * s**2 / (4 * j)
    Ac = np.array([[0, 1, 0, 0], [a, 0, c, 0], [0, 0, 0, 1], [c, 0, a, 0]], dtype=float)
    Bc = np.zeros((4, 2))
    Bc[1, 0] = dh[0] / j
    Bc[3, 1] = dh[1] / j
    return _zoh(Ac, Bc, DT)


@pytest.mark.parametrize("name", ["double_pendulum_cubic", "double_pendulum_tanh"])
def test_pendulum_linearisation_matches_paper_ode(name: str) -> None:
    plant = load_plant(name)
    lin = linearise(plant)
    # holding torque cancels the compressed spring: h(u1) = -k s (l' - b) / 2 = -0.05
    assert plant.transmission.apply(lin.u_hold) == pytest.approx([-0.05, 0.05], abs=1e-6)
    A_ref, B_ref = _pendulum_small_angle(plant.transmission.derivative(lin.u_hold))
    np.testing.assert_allclose(lin.A, A_ref, atol=2e-5)
    np.testing.assert_allclose(lin.B, B_ref, atol=2e-6)
    # the unstable mode: e^{sqrt(19.75 + 0.25) dt} = e^{sqrt(20) 0.02}
    assert np.max(np.abs(np.linalg.eigvals(lin.A))) == pytest.approx(np.exp(np.sqrt(20.0) * DT), rel=1e-4)


def test_cartpole_linearisation_matches_gym_equations() -> None:
    plant = load_plant("cartpole")
    lin = linearise(plant)
    M, mp, l, g, fmag = 1.1, 0.1, 0.5, 9.8, 10.0
    den = l * (4.0 / 3.0 - mp / M)
    # theta'' = (g theta - F / M) / den,  x'' = F / M - mp l theta'' / M
    Ac = np.zeros((4, 4))
    Ac[0, 1] = Ac[2, 3] = 1.0
    Ac[3, 2] = g / den
    Ac[1, 2] = -mp * l / M * (g / den)
    Bc = np.zeros((4, 1))
    Bc[3, 0] = -fmag / (M * den)
    Bc[1, 0] = fmag / M + mp * l / M * fmag / (M * den)
    A_ref, B_ref = _zoh(Ac, Bc, DT)
    np.testing.assert_allclose(lin.A, A_ref, atol=5e-5)
    np.testing.assert_allclose(lin.B, B_ref, atol=5e-5)


def _euler_substepped_copy(tmp_path: Path) -> Path:
    src = registered_plants()["double_pendulum_cubic"].read_text()
    assert 'timestep="0.02"' in src and 'integrator="RK4"' in src
    text = src.replace('timestep="0.02"', 'timestep="0.005"').replace('integrator="RK4"', 'integrator="Euler"')
    path = tmp_path / "pendulum_euler.xml"
    path.write_text(text)
    return path


def test_mjd_transition_route_equals_rollout_route_with_substeps(tmp_path: Path) -> None:
    plant = load_plant(_euler_substepped_copy(tmp_path))
    assert plant.n_substeps == 4
    assert int(plant.model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_EULER)
    mjd = linearise(plant, method="mjd")
    fd = linearise(plant, method="rollout")
    assert mjd.substeps == 4
    np.testing.assert_allclose(mjd.A, fd.A, atol=1e-6)
    np.testing.assert_allclose(mjd.B, fd.B, atol=1e-7)
    # and both agree with the paper's ODE to the Euler discretisation error (dt 5 ms)
    A_ref, _ = _pendulum_small_angle(plant.transmission.derivative(mjd.u_hold))
    np.testing.assert_allclose(mjd.A, A_ref, atol=5e-3)


def test_mjd_route_refuses_rk4() -> None:
    with pytest.raises(ConfigError, match="rollout"):
        linearise(load_plant("cartpole"), method="mjd")


def test_monotone_limits_for_the_cubic() -> None:
    lo, hi = monotone_control_limits(load_plant("double_pendulum_cubic"))
    np.testing.assert_allclose(lo, [-1, -1], atol=1e-3)
    np.testing.assert_allclose(hi, [1, 1], atol=1e-3)


@pytest.mark.parametrize("name", sorted(registered_plants()))
def test_lqr_closed_loop_decays_on_the_true_plant(name: str) -> None:
    plant = load_plant(name)
    ctrl = OracleController(plant)
    assert closed_loop_spectral_radius(ctrl) < 1.0
    rng = np.random.default_rng(1)
    x = plant.sample_initial_states(rng, 16)
    ctrl.reset(x)
    dev = [np.abs(x - plant.target_state).max()]
    for _ in range(300):
        ctrl.observe(x, np.ones(16, bool))
        u = ctrl.plan(5)[:, 0]
        x = plant.step(x, u)
        ctrl.advance(u)
        dev.append(np.abs(x - plant.target_state).max())
    assert dev[-1] < 1e-2 * dev[0]
    assert max(dev[150:]) < 0.05 * dev[0]


def test_plan_rolls_the_closed_linear_loop_and_observe_keeps_undelivered() -> None:
    plant = load_plant("double_pendulum_cubic")
    ctrl = OracleController(plant)
    rng = np.random.default_rng(2)
    x = plant.sample_initial_states(rng, 5)
    ctrl.reset(x)
    plan = ctrl.plan(7)
    assert plan.shape == (5, 7, 2)
    xb = x.copy()
    for k in range(7):
        u = np.clip(ctrl.lin.u_hold - (xb - ctrl.lin.x0) @ ctrl.K.T, -1, 1)
        np.testing.assert_allclose(plan[:, k], u, atol=1e-12)
        dc = plant.transmission.apply(plan[:, k]) - plant.transmission.apply(ctrl.lin.u_hold)
        xb = ctrl.lin.x0 + (xb - ctrl.lin.x0) @ ctrl.lin.A.T + dc @ ctrl.lin.B_force.T
    ctrl.advance(plan[:, 0])
    x_pred = ctrl.predict_step(x, plan[:, 0])
    new = x + 0.01
    delivered = np.array([True, False, True, False, False])
    belief = ctrl.observe(new, delivered)
    np.testing.assert_array_equal(belief[delivered], new[delivered])
    np.testing.assert_allclose(belief[~delivered], x_pred[~delivered])


def test_error_model_grows_with_age_and_fits_its_samples() -> None:
    plant = load_plant("double_pendulum_cubic")
    ctrl = OracleController.build(plant, rng=np.random.default_rng(3), n_samples=1500)
    em = ctrl.error_model
    r = np.full(3, 0.02)
    e = em.predict(r, np.array([1.0, 10.0, 30.0]))
    assert e[0] < e[1] < e[2]
    x_norm, beta, error = sample_prediction_errors(ctrl, plant, 600, 30, np.random.default_rng(4))
    # x_last spans decades out to the divergence bound and the oracle's error grows about
    # like ||x||^2..^3 there: the monotone cubic, fitted relative to the local error scale,
    # is within a factor 10 of the measured mean error in the box's decade of ||x||; a decade
    # below, where the measured error is ~1e-7, it stays below 1e-5 (far below any delta)
    # though relatively it over-estimates (a cubic with no constant term cannot follow
    # ||x||^3 over four decades and stay monotone)
    pred = em.predict(x_norm, beta)
    band = (x_norm >= 1e-2) & (x_norm < 1e-1) & (beta >= 5)
    assert band.sum() >= 20
    assert 0.1 < pred[band].mean() / error[band].mean() < 10
    near = (x_norm >= 1e-3) & (x_norm < 1e-2)
    assert near.sum() >= 20 and np.all(pred[near] < 1e-5) and np.all(error[near] < 1e-5)
    # physics exact to first order, h exact: one-step errors (AoI 2) are second order in ||x||
    assert np.max(error[beta == 2]) < 1e-3


def test_build_controller_errors(tmp_path: Path) -> None:
    plant = load_plant("cartpole")
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="unknown method"):
        build_controller("lqg", plant, tmp_path, 10, rng)
    with pytest.raises(ConfigError, match="nc"):
        build_controller("oracle", plant, tmp_path, 0, rng)
    with pytest.raises(CheckpointError, match=str(tmp_path / "proposed")):
        build_controller("proposed", plant, tmp_path, 10, rng)
    same = [build_controller("oracle", plant, None, 10, np.random.default_rng(5)).error_model.coefficients
            for _ in range(2)]
    assert same[0] == same[1]
