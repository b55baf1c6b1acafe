"""Physics of the MJCF plants against the paper's and gym's equations, and Plant semantics."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_discrete_are

from wncs_mj.errors import ConfigError
from wncs_mj.plants import TRANSMISSIONS, force_command, load_plant, registered_plants

# Paper, table of simulation parameters.
M, J, G, S, K_SPRING, L_REST, B_PIVOT = 2.0, 0.5, 10.0, 0.5, 2.0, 0.5, 0.4
J_MJ = J + 1e-6  # the MJCF adds a 1e-6 kg m^2 centroidal inertia
PENDULUMS = ("double_pendulum_tanh", "double_pendulum_cubic")


@pytest.fixture(scope="module")
def plants():
    return {name: load_plant(name) for name in registered_plants()}


def paper_ode(x: np.ndarray, c: np.ndarray, sign_corrected: bool = True, j: float = J) -> list:
    """The paper's double-pendulum ODE; c = h(u). sign_corrected flips the typo'd term."""
    th1, w1, th2, w2 = x
    a1 = ((M * G * S / j - K_SPRING * S**2 / (4 * j)) * np.sin(th1)
          + K_SPRING * S / (2 * j) * (L_REST - B_PIVOT) + c[0] / j
          + K_SPRING * S**2 / (4 * j) * np.sin(th2))
    sgn = -1.0 if sign_corrected else 1.0
    a2 = ((M * G * S / j + sgn * K_SPRING * S**2 / (4 * j)) * np.sin(th2)
          - K_SPRING * S / (2 * j) * (L_REST - B_PIVOT) + c[1] / j
          + K_SPRING * S**2 / (4 * j) * np.sin(th1))
    return [w1, a1, w2, a2]


def exact_pendulum_ode(x: np.ndarray, c: np.ndarray) -> list:
    """Exact geometry of the spring (no small-angle step) with the MJCF's inertia."""
    th1, w1, th2, w2 = x
    p1 = np.array([B_PIVOT / 2 + S / 2 * np.sin(th1), S / 2 * np.cos(th1)])
    p2 = np.array([-B_PIVOT / 2 + S / 2 * np.sin(th2), S / 2 * np.cos(th2)])
    d = p1 - p2
    length = np.linalg.norm(d)
    f1 = K_SPRING * (L_REST - length) * d / length  # on pendulum 1, pushes apart when compressed
    t1 = S / 2 * np.cos(th1) * f1[0] - S / 2 * np.sin(th1) * f1[1]
    t2 = -(S / 2 * np.cos(th2) * f1[0] - S / 2 * np.sin(th2) * f1[1])
    return [w1, (M * G * S * np.sin(th1) + t1 + c[0]) / J_MJ,
            w2, (M * G * S * np.sin(th2) + t2 + c[1]) / J_MJ]


def gym_cartpole_ode(x: np.ndarray, force: float) -> list:
    """Gym CartPole-v1 equations of motion (continuous time)."""
    g, mc, mp, l = 9.8, 1.0, 0.1, 0.5
    _, dx, th, dth = x
    total = mc + mp
    temp = (force + mp * l * dth**2 * np.sin(th)) / total
    thacc = (g * np.sin(th) - np.cos(th) * temp) / (l * (4.0 / 3.0 - mp * np.cos(th) ** 2 / total))
    xacc = temp - mp * l * thacc * np.cos(th) / total
    return [dx, xacc, dth, thacc]


def integrate(ode, x0: np.ndarray, commands: np.ndarray, dt: float) -> np.ndarray:
    """Zero-order-hold integration with DOP853 at tight tolerance: (T+1, D)."""
    out = [np.asarray(x0, float)]
    x = out[0]
    for c in commands:
        sol = solve_ivp(lambda t, y: ode(y, c), (0.0, dt), x, method="DOP853",
                        rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


# ---------------------------------------------------------------------- layout
def test_state_and_control_layout(plants):
    for name in PENDULUMS:
        p = plants[name]
        assert p.state_names == ("theta1", "dtheta1", "theta2", "dtheta2")
        assert p.control_names == ("u1", "u2")
        assert p.state_dim == 4 and p.control_dim == 2
    cp = plants["cartpole"]
    assert cp.state_names == ("x", "dx", "theta", "dtheta")
    assert cp.control_dim == 1
    assert plants["double_pendulum_tanh"].transmission.name == "tanh"
    assert plants["double_pendulum_cubic"].transmission.name == "cubic"
    assert cp.transmission.name == "identity"
    for p in plants.values():
        assert p.control_period_s == pytest.approx(0.02)
        assert len(p.file_sha256) == 64


def test_state_maps_follow_joint_names(plants):
    p = plants["double_pendulum_tanh"]
    d = mujoco.MjData(p.model)
    x = np.array([0.1, 0.2, 0.3, 0.4])
    p.write_state(d, x)
    j2 = p.model.joint("theta2")
    assert d.qpos[j2.qposadr[0]] == 0.3 and d.qvel[j2.dofadr[0]] == 0.4
    np.testing.assert_array_equal(p.read_state(d), x)


def test_paper_weights_declared(plants):
    p = plants["double_pendulum_cubic"]
    np.testing.assert_array_equal(p.state_weights, np.diag([20, 0.01, 5, 0.01]))
    np.testing.assert_array_equal(p.control_weights, 0.001 * np.eye(2))
    np.testing.assert_array_equal(p.target_state, np.zeros(4))


# ---------------------------------------------------------------------- accelerations
@pytest.mark.parametrize("seed", range(3))
def test_pendulum_accelerations_match_paper_ode(plants, seed):
    """At small angles MuJoCo's qacc equals the paper's first ODE and the sign-corrected
    second (the paper's printed second equation is off by 2 k s^2/(4 j) sin(theta2))."""
    p = plants["double_pendulum_tanh"]
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(p.model)
    x = np.array([1e-3, 0.0, -1e-3, 0.0]) * rng.uniform(0.5, 1.0, 4) + [0, 0.01, 0, -0.01]
    u = rng.uniform(-0.5, 0.5, 2)
    p.write_state(d, x)
    d.ctrl[:] = force_command(p, u)
    mujoco.mj_forward(p.model, d)
    qacc = np.array([d.qacc[p.model.joint(n).dofadr[0]] for n in ("theta1", "theta2")])
    ref = np.array(paper_ode(x, np.tanh(u), j=J_MJ))[[1, 3]]
    typo = np.array(paper_ode(x, np.tanh(u), sign_corrected=False, j=J_MJ))[[1, 3]]
    # Small-angle model error is O(theta^2) relative; 4 digits at 1e-3 rad.
    np.testing.assert_allclose(qacc, ref, rtol=1e-4, atol=1e-6)
    assert abs(typo[1] - qacc[1]) > 100 * abs(ref[1] - qacc[1]) + 1e-5


def test_pendulum_trajectory_matches_paper_ode_small_angles(plants):
    """0.2 s from |theta| <= 2e-3 near the holding torque: within 2e-5 rad(/s)
    of the paper's (sign-corrected) ODE solved by DOP853 at rtol 1e-12."""
    for name in PENDULUMS:
        p = plants[name]
        rng = np.random.default_rng(1)
        x0 = rng.uniform(-2e-3, 2e-3, (3, 4))
        u = p.holding_control + rng.uniform(-0.02, 0.02, (3, 10, 2))
        sim = p.rollout(x0, u)
        for i in range(3):
            ref = integrate(lambda y, c: paper_ode(y, c, j=J_MJ), x0[i],
                            p.transmission.apply(u[i]), 0.02)
            np.testing.assert_allclose(sim[i], ref, atol=2e-5)


def test_pendulum_trajectory_matches_exact_ode_large_motion(plants):
    """1 s of random torques (rates reach rad/s): RK4 at the 0.02 s control period stays
    within 1e-3 of the trajectory's largest entry of the exact-geometry ODE (measured:
    ~2e-4 at the end of the second, ~1e-7 after 0.2 s; Euler at 0.02 s is ~1e-2)."""
    p = plants["double_pendulum_cubic"]
    rng = np.random.default_rng(2)
    x0 = rng.uniform(-0.03, 0.03, (2, 4))
    u = rng.uniform(-2, 2, (2, 50, 2))
    sim = p.rollout(x0, u)
    assert np.abs(sim).max() > 1.0  # genuinely large motion
    for i in range(2):
        ref = integrate(exact_pendulum_ode, x0[i], p.transmission.apply(u[i]), 0.02)
        assert np.abs(sim[i] - ref).max() < 1e-3 * np.abs(ref).max()
        np.testing.assert_allclose(sim[i, :11], ref[:11], atol=1e-6)


def test_cartpole_matches_gym_equations(plants):
    """1 s with random forces against gym's equations solved accurately (not gym's Euler)."""
    p = plants["cartpole"]
    rng = np.random.default_rng(3)
    x0 = rng.uniform(-0.05, 0.05, (3, 4))
    u = rng.uniform(-1, 1, (3, 50, 1))
    sim = p.rollout(x0, u)
    for i in range(3):
        ref = integrate(lambda y, c: gym_cartpole_ode(y, 10.0 * c[0]), x0[i], u[i], 0.02)
        np.testing.assert_allclose(sim[i], ref, atol=1e-5)


# ---------------------------------------------------------------------- transmission
@pytest.mark.parametrize("name", list(registered_plants()))
def test_generalised_force_is_h_of_u(plants, name):
    p = plants[name]
    gear = {"cartpole": 10.0}.get(name, 1.0)
    rng = np.random.default_rng(4)
    d = mujoco.MjData(p.model)
    for _ in range(5):
        u = rng.uniform(p.control_low, p.control_high)
        d.ctrl[:] = force_command(p, u)
        mujoco.mj_forward(p.model, d)
        for k, jname in enumerate(("x",) if name == "cartpole" else ("theta1", "theta2")):
            got = d.qfrc_actuator[p.model.joint(jname).dofadr[0]]
            assert got == pytest.approx(gear * p.transmission.apply(u[k]), abs=1e-12)


def test_transmission_formulas_and_clipping(plants):
    u = np.linspace(-2, 2, 41)
    np.testing.assert_allclose(TRANSMISSIONS["cubic"].apply(u), u - u**3 / 3)
    np.testing.assert_allclose(TRANSMISSIONS["tanh"].apply(u), np.tanh(u))
    for t in TRANSMISSIONS.values():
        v = np.linspace(-0.99, 0.99, 21)
        np.testing.assert_allclose(t.apply(t.inverse(0.66 * v)), 0.66 * v, atol=1e-12)
        fd = (t.apply(u + 1e-6) - t.apply(u - 1e-6)) / 2e-6
        np.testing.assert_allclose(t.derivative(u), fd, atol=1e-6)
    with pytest.raises(ValueError):
        TRANSMISSIONS["cubic"].inverse(np.array([0.7]))
    cubic = plants["double_pendulum_cubic"]
    # Beyond the limits the command is clipped first: h(clip(5)) = h(2) = -2/3.
    np.testing.assert_allclose(force_command(cubic, np.array([5.0, -5.0])), [-2 / 3, 2 / 3])
    np.testing.assert_array_equal(cubic.monotone_control_high, [1.0, 1.0])


# ---------------------------------------------------------------------- holding control
def test_holding_control_balances_the_compressed_spring(plants):
    """Spring torque at upright is k' s/2 (l' - b) = 0.05 Nm (positive on theta1)."""
    for name in PENDULUMS:
        p = plants[name]
        c = p.transmission.apply(p.holding_control)
        np.testing.assert_allclose(c, [-0.05, 0.05], atol=1e-12)
        traj = p.rollout(p.target_state[None], np.tile(p.holding_control, (1, 250, 1)))
        assert np.abs(traj - p.target_state).max() < 1e-9
        # Without the holding torque the spring pushes it over.
        fall = p.rollout(p.target_state[None], np.zeros((1, 100, 2)))
        assert p.is_diverged(fall[0]).any()
    np.testing.assert_array_equal(plants["cartpole"].holding_control, [0.0])


# ---------------------------------------------------------------------- energy
def test_unforced_pendulum_energy_is_conserved(plants):
    """Kinetic + gravity + spring energy drifts < 5e-5 of the energy scale over 10 s of
    large swings (measured: 4.4e-4 J against |E0| + m g s 2 = 38.6 J, i.e. 1.1e-5)."""
    p = plants["double_pendulum_tanh"]
    x0 = np.array([[0.5, 0.0, -0.3, 1.0]])
    traj = p.rollout(x0, np.zeros((1, 500, 2)))[0]  # h(0) = 0: unforced
    d = mujoco.MjData(p.model)
    energies = []
    for x in traj:
        p.write_state(d, x)
        mujoco.mj_forward(p.model, d)
        kin = 0.5 * J_MJ * (x[1] ** 2 + x[3] ** 2)
        grav = M * G * S * (np.cos(x[0]) + np.cos(x[2]))
        spring = 0.5 * K_SPRING * (d.ten_length[p.model.tendon("spring").id] - L_REST) ** 2
        energies.append(kin + grav + spring)
    energies = np.array(energies)
    assert np.abs(traj[:, [0, 2]]).max() > 1.0  # it swings
    assert np.abs(energies - energies[0]).max() < 5e-5 * (np.abs(energies[0]) + 2 * M * G * S)


# ---------------------------------------------------------------------- batched paths
@pytest.mark.parametrize("name", list(registered_plants()))
def test_rollout_equals_step_path_and_mj_step(plants, name):
    p = plants[name]
    rng = np.random.default_rng(5)
    x0 = p.sample_initial_states(rng, 7)
    u = rng.uniform(p.control_low, p.control_high, (7, 20, p.control_dim))
    batched = p.rollout(x0, u)
    stepped = [x0]
    for t in range(20):
        stepped.append(p.step(stepped[-1], u[:, t]))
    np.testing.assert_array_equal(batched, np.stack(stepped, axis=1))
    d = mujoco.MjData(p.model)
    for i in range(7):
        mujoco.mj_resetData(p.model, d)
        p.write_state(d, x0[i])
        for t in range(20):
            d.ctrl[:] = force_command(p, u[i, t])
            for _ in range(p.n_substeps):
                mujoco.mj_step(p.model, d)
            np.testing.assert_array_equal(p.read_state(d), batched[i, t + 1])


def test_rollout_single_thread_equals_threaded(plants):
    p1 = load_plant("cartpole", nthread=1)
    p = plants["cartpole"]
    rng = np.random.default_rng(6)
    x0 = p.sample_initial_states(rng, 33)
    u = rng.uniform(-1, 1, (33, 15, 1))
    np.testing.assert_array_equal(p1.rollout(x0, u), p.rollout(x0, u))


# ---------------------------------------------------------------------- LQR catches the box
def _linearise(p):
    D, Du, eps = p.state_dim, p.control_dim, 1e-6
    x0, u0 = p.target_state, p.holding_control
    f = p.step(np.concatenate([x0 + eps * np.eye(D), x0 - eps * np.eye(D)]),
               np.tile(u0, (2 * D, 1)))
    a = ((f[:D] - f[D:]) / (2 * eps)).T
    f = p.step(np.tile(x0, (2 * Du, 1)), np.concatenate([u0 + eps * np.eye(Du),
                                                          u0 - eps * np.eye(Du)]))
    b = ((f[:Du] - f[Du:]) / (2 * eps)).T
    return a, b


@pytest.mark.parametrize("name", list(registered_plants()))
def test_oracle_lqr_catches_initial_box_corners(plants, name):
    """The discrete LQR of the linearisation (declared Q, R), saturated at the monotone
    control limits, stabilises every corner of the initial-state box in 10 s."""
    p = plants[name]
    a, b = _linearise(p)
    P = solve_discrete_are(a, b, p.state_weights, p.control_weights)
    k = np.linalg.solve(p.control_weights + b.T @ P @ b, b.T @ P @ a)
    assert np.abs(np.linalg.eigvals(a - b @ k)).max() < 1.0
    x = np.array(list(itertools.product(*zip(p.initial_state_low, p.initial_state_high))))
    traj = [x]
    for _ in range(500):
        u = np.clip(p.holding_control - (x - p.target_state) @ k.T,
                    p.monotone_control_low, p.monotone_control_high)
        x = p.step(x, u)
        traj.append(x)
    traj = np.stack(traj, axis=1)
    assert p.is_stabilised(traj).all()
    # And without control every corner falls: the box is not trivially safe.
    if name != "cartpole":
        free = p.rollout(traj[:, 0], np.tile(p.holding_control, (len(traj), 100, 1)))
        assert p.is_diverged(free).any(axis=1).all()


# ---------------------------------------------------------------------- criteria
def test_is_diverged_and_is_stabilised_semantics(plants):
    p = plants["double_pendulum_tanh"]
    still = np.zeros((3, 101, 4))
    assert p.is_stabilised(still).all()
    bad = still.copy()
    bad[0, 5, 1] = np.nan                          # non-finite at one step
    bad[1, 3, 0] = p.divergence_bound[0] * 1.01    # beyond the bound once, then back
    bad[2, -5:, 2] = p.settle_tolerance[2] * 2     # unsettled in the last 10%
    assert p.is_diverged(bad).any(axis=1).tolist() == [True, True, False]
    assert p.is_stabilised(bad).tolist() == [False, False, False]
    ok = still.copy()
    ok[0, :80, 0] = 0.2                           # far but within bound before the last 10%
    assert p.is_stabilised(ok)[0]
    x = np.array([[0.1, 0, 0, 0]])
    assert p.stage_cost(x, np.array([[1.0, 0.0]]))[0] == pytest.approx(20 * 0.01 + 0.001)


def _einsum_stage_cost(p, x, u):
    """The stage cost as the einsum writes it (what ``Plant.stage_cost`` must equal bit for bit)."""
    e = np.asarray(x, float) - p.target_state
    with np.errstate(all="ignore"):
        return (np.einsum("...i,ij,...j->...", e, p.state_weights, e)
                + np.einsum("...i,ij,...j->...", u, p.control_weights, u))


@pytest.mark.parametrize("name", ["double_pendulum_cubic", "cartpole"])
def test_stage_cost_is_the_einsum_bit_for_bit(plants, name):
    """The column-wise path for diagonal weights gives the einsum's bits (NaN sign bits
    included) over batch shapes, memory layouts, magnitudes and non-finite entries, and
    a full (non-diagonal) Q goes through the einsum."""
    p = plants[name]
    rng = np.random.default_rng(3)
    d, du = p.state_dim, p.control_dim
    for shape in [(1,), (7,), (100,), (1000,), (13, 50)]:
        for scale in [1e-300, 1e-3, 1.0, 1e3, 1e160]:
            x = rng.standard_normal(shape + (d,)) * scale * rng.uniform(0, 1, shape + (1,)) ** 3
            u = rng.standard_normal(shape + (du,)) * scale
            variants = [(x, u), (np.asfortranarray(x), np.asfortranarray(u)), (x[::-1], u[::-1]),
                        (np.repeat(x, 2, axis=-1)[..., ::2], np.repeat(u, 3, axis=0)[::3])]
            xb, ub = x.copy(), u.copy()
            xb[rng.uniform(size=xb.shape) < 0.05] = np.inf
            xb[rng.uniform(size=xb.shape) < 0.05] = np.nan
            ub[rng.uniform(size=ub.shape) < 0.05] = -np.inf
            variants.append((xb, ub))
            for xv, uv in variants:
                with np.errstate(all="ignore"):
                    got = np.asarray(p.stage_cost(xv, uv))
                want = np.asarray(_einsum_stage_cost(p, xv, uv))
                np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
    x = rng.standard_normal((500, d))  # a batch the column-wise path takes
    u = rng.standard_normal((500, du))
    assert p.stage_cost(x[0], u[0]) == _einsum_stage_cost(p, x[0], u[0])  # one state: the einsum
    saved = p.state_weights
    try:
        p.state_weights = saved + 0.01 * np.ones((d, d))  # full Q (values changed: worked out again)
        np.testing.assert_array_equal(p.stage_cost(x, u), _einsum_stage_cost(p, x, u))
    finally:
        p.state_weights = saved
    np.testing.assert_array_equal(p.stage_cost(x, u), _einsum_stage_cost(p, x, u))


def test_sampler_is_seeded_and_in_box(plants):
    p = plants["double_pendulum_cubic"]
    a = p.sample_initial_states(np.random.default_rng(7), 1000)
    b = p.sample_initial_states(np.random.default_rng(7), 1000)
    np.testing.assert_array_equal(a, b)
    assert (a >= p.initial_state_low).all() and (a <= p.initial_state_high).all()
    assert a.std(axis=0).min() > 0.01



def test_step_fast_path_matches_rollout_across_batch_sizes(plants, tmp_path: Path):
    """Plant.step's preallocated fast path (inline and pool): bit-identical to rollout for
    changing N, repeated calls (buffers reused), a single-thread plant and a sub-stepping
    user MJCF; inputs untouched and outputs never aliased between calls."""
    path = tmp_path / "user_arm.xml"
    path.write_text(USER_MJCF)
    cases = [plants["double_pendulum_cubic"], load_plant("cartpole", nthread=1), load_plant(path)]
    assert cases[2].n_substeps == 4
    rng = np.random.default_rng(9)
    for p in cases:
        for n in (1, 3, 100, 1200, 3, 1, 100):  # 1200: the thread-pool path
            x = p.sample_initial_states(rng, n)
            u = rng.uniform(p.control_low, p.control_high, (n, p.control_dim))
            x_copy, u_copy = x.copy(), u.copy()
            first = p.step(x, u)
            second = p.step(x, u)
            ref = p.rollout(x, u[:, None, :])[:, 1]
            np.testing.assert_array_equal(first, ref)
            np.testing.assert_array_equal(second, ref)
            assert first is not second and not np.shares_memory(first, second)
            np.testing.assert_array_equal(x, x_copy)
            np.testing.assert_array_equal(u, u_copy)
        assert p.step(np.empty((0, p.state_dim)), np.empty((0, p.control_dim))).shape == (0, p.state_dim)
    p = cases[0]
    with pytest.raises(ConfigError):
        p.step(np.zeros((2, p.state_dim)), np.zeros((3, p.control_dim)))
    with pytest.raises(ConfigError):
        p.step(np.full((1, p.state_dim), np.nan), np.zeros((1, p.control_dim)))


# ---------------------------------------------------------------------- user MJCF defaults
USER_MJCF = """
<mujoco model="user_arm">
  <option timestep="0.005"/>
  <worldbody>
    <body name="link">
      <joint name="shoulder" type="hinge" axis="0 1 0" ref="0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02" mass="1"/>
      <body name="slider_body">
        <joint name="ext" type="slide" axis="0 0 1"/>
        <geom type="sphere" pos="0 0 -0.3" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau" joint="shoulder" ctrlrange="-2 2"/>
    <motor name="push" joint="ext" gear="10" ctrllimited="false"/>
  </actuator>
</mujoco>
"""


def test_user_mjcf_gets_documented_defaults(tmp_path: Path):
    path = tmp_path / "user_arm.xml"
    path.write_text(USER_MJCF)
    p = load_plant(path)
    assert p.name == "user_arm" and p.transmission.name == "identity"
    assert p.state_names == ("shoulder", "dshoulder", "ext", "dext")
    assert p.n_substeps == 4  # 0.02 s / 0.005 s
    np.testing.assert_array_equal(p.target_state, np.zeros(4))
    # Per joint type: hinge 0.5 rad / slide 1.0 m, rates 5; each bound costs 1 in Q.
    np.testing.assert_array_equal(p.divergence_bound, [0.5, 5.0, 1.0, 5.0])
    np.testing.assert_allclose(p.state_weights, np.diag([4.0, 0.04, 1.0, 0.04]))
    # Control weights from the half-range of the limits: a full-range command costs 1.
    np.testing.assert_allclose(p.control_weights, np.diag([0.25, 1.0]))
    np.testing.assert_array_equal(p.control_low, [-2, -1])
    np.testing.assert_array_equal(p.control_high, [2, 1])
    np.testing.assert_allclose(p.initial_state_high - p.initial_state_low, 0.1)
    np.testing.assert_allclose(p.settle_tolerance, 0.02)
    assert set(p.provenance.values()) == {"default"}
    # Hanging at rest needs a pushing force on the slide against gravity: mj_inverse.
    d = mujoco.MjData(p.model)
    p.write_state(d, p.target_state)
    d.ctrl[:] = force_command(p, p.holding_control)
    mujoco.mj_forward(p.model, d)
    np.testing.assert_allclose(d.qacc, 0.0, atol=1e-9)
    assert p.holding_control[1] == pytest.approx(0.5 * 9.81 / 10)


def test_plant_pickles_and_rolls_out_the_same(plants):
    import pickle

    p = plants["double_pendulum_tanh"]
    q = pickle.loads(pickle.dumps(p))
    x0 = p.sample_initial_states(np.random.default_rng(8), 5)
    u = np.zeros((5, 10, 2))
    np.testing.assert_array_equal(q.rollout(x0, u), p.rollout(x0, u))
    assert q.file_sha256 == p.file_sha256 and q.state_names == p.state_names
