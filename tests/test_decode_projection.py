"""Projection decoding (``decode="projection"``): the box QP, projected Gauss-Newton, the
controller and the evaluation's ``decode`` setting."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from wncs_mj import CHECKPOINTS_DIR
from wncs_apps.cli import main
from wncs_mj.control.base import DECODE_CHOICES
from wncs_mj.errors import ConfigError
from wncs_mj.koopman.lqr import (DECODE_MODES, LQRConfig, box_qp, control_jacobian,
                                 project_gauss_newton, quadratic_form)
from wncs_mj.loop import EvaluationConfig

CUBIC = CHECKPOINTS_DIR / "double_pendulum_cubic"


def random_problem(rng: np.random.Generator, n_rows: int, m: int, n: int) -> tuple[torch.Tensor, ...]:
    A = torch.as_tensor(rng.normal(size=(n_rows, m, n)), dtype=torch.float64)
    c = torch.as_tensor(rng.normal(scale=3.0, size=(n_rows, m)), dtype=torch.float64)
    L = rng.normal(size=(m, m))
    H = torch.as_tensor(L @ L.T + 0.1 * np.eye(m), dtype=torch.float64)
    return A, c, H


def brute_force(A: torch.Tensor, c: torch.Tensor, H: torch.Tensor, low: np.ndarray,
                high: np.ndarray, points: int = 201) -> np.ndarray:
    """The least objective over a fine grid of the box, per row."""
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(low, high)]
    grid = torch.as_tensor(np.array(list(itertools.product(*axes))), dtype=torch.float64)  # (G, n)
    r = torch.einsum("imn,gn->igm", A, grid) - c[:, None, :]
    f = torch.einsum("igm,mk,igk->ig", r, H, r)
    return f.min(dim=1).values.numpy()


def test_decode_choices_agree_and_are_validated() -> None:
    assert DECODE_CHOICES == DECODE_MODES == ("network", "projection")
    assert LQRConfig().decode == "network" and EvaluationConfig().decode == "network"
    with pytest.raises(ConfigError, match="decode"):
        LQRConfig(decode="exact")
    with pytest.raises(ConfigError, match="network, projection"):
        EvaluationConfig(decode="exact")
    assert EvaluationConfig(decode="projection").to_dict()["decode"] == "projection"


@pytest.mark.parametrize("n", [1, 2])
def test_box_qp_is_exact_and_in_the_box(n: int) -> None:
    rng = np.random.default_rng(n)
    A, c, H = random_problem(rng, 40, 2, n)
    low, high = -np.ones(n), 1.5 * np.ones(n)
    u = box_qp(A, c, H, torch.as_tensor(low), torch.as_tensor(high))
    assert u.shape == (40, n)
    assert torch.all(u >= torch.as_tensor(low)) and torch.all(u <= torch.as_tensor(high))
    f = quadratic_form(torch.einsum("imn,in->im", A, u) - c, H).numpy()
    ref = brute_force(A, c, H, low, high)
    assert np.all(f <= ref + 1e-9)           # no grid point beats it
    assert np.all(f >= ref - 0.05 * (1 + ref))  # and the grid comes close to it


def test_box_qp_reproduces_an_interior_target() -> None:
    rng = np.random.default_rng(3)
    A, _, H = random_problem(rng, 30, 2, 2)
    u_true = torch.as_tensor(rng.uniform(-0.9, 0.9, size=(30, 2)))
    c = torch.einsum("imn,in->im", A, u_true)
    u = box_qp(A, c, H, -torch.ones(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64))
    np.testing.assert_allclose(u.numpy(), u_true.numpy(), atol=1e-9)


def test_box_qp_refuses_large_control_dimensions() -> None:
    with pytest.raises(ConfigError, match="control dimension 7"):
        box_qp(torch.zeros(1, 7, 7), torch.zeros(1, 7), torch.eye(7), -torch.ones(7), torch.ones(7))


def test_gauss_newton_on_an_affine_map_gives_the_box_qp_solution() -> None:
    rng = np.random.default_rng(5)
    A, c, H = random_problem(rng, 50, 2, 2)
    A, c, H = A.float(), c.float(), H.float()
    offset = torch.as_tensor(rng.normal(size=(50, 2)), dtype=torch.float32)
    low, high = -torch.ones(2), 2.0 * torch.ones(2)

    def encode(u: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        return torch.einsum("imn,in->im", A[rows], u) + offset[rows]

    every = torch.arange(50)
    u_gn = project_gauss_newton(encode, c, H, low, high, torch.zeros(2))
    u_qp = box_qp(A.double(), (c - offset).double(), H.double(), low.double(), high.double())
    f_gn = quadratic_form(encode(u_gn, every) - c, H)
    f_qp = quadratic_form(encode(u_qp.float(), every) - c, H)
    assert torch.all(u_gn >= low) and torch.all(u_gn <= high)
    np.testing.assert_allclose(f_gn.numpy(), f_qp.numpy(), rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(u_gn.numpy(), u_qp.numpy(), atol=2e-3)


def test_control_jacobian_matches_finite_differences() -> None:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(2, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3)).double()
    u = torch.randn(7, 2, dtype=torch.float64)
    J = control_jacobian(net, u)
    assert J.shape == (7, 3, 2)
    h = 1e-6
    for j in range(2):
        e = torch.zeros(2, dtype=torch.float64)
        e[j] = h
        with torch.no_grad():
            fd = (net(u + e) - net(u - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j].numpy(), fd.numpy(), rtol=1e-5, atol=1e-7)


@pytest.fixture(scope="module")
def cubic_controllers() -> dict[str, object]:
    from wncs_mj.control.koopman_lqr import KoopmanLQRController
    from wncs_mj.plants import load_plant

    plant = load_plant("double_pendulum_cubic")
    bounds = (plant.control_low, plant.control_high)
    return {(m, d): KoopmanLQRController.from_checkpoint(CUBIC / m, plant, clip_bounds=bounds, decode=d)
            for m in ("proposed", "dkac", "dkuc") for d in DECODE_MODES} | {"plant": plant}


def test_projection_reproduces_targets_in_the_learned_image(cubic_controllers: dict) -> None:
    """An interior w* = g_mu(u_true) near the holding control is decoded to a u with
    g_mu(u) ~= w* (the local solve from u_hold finds it)."""
    ctl = cubic_controllers[("proposed", "projection")]
    lqr, model = ctl.lqr, ctl.model
    rng = np.random.default_rng(0)
    u_true = torch.as_tensor(lqr.u_hold + rng.uniform(-0.3, 0.3, size=(64, 2)), dtype=torch.float32)
    with torch.no_grad():
        w = model.encode_control(u_true)
    z = model.encode_state(torch.as_tensor(np.tile(ctl.plant.target_state, (64, 1)), dtype=torch.float32))
    u = lqr.decode(w, z)
    with torch.no_grad():
        r = model.encode_control(u) - w
    scale = float(w.abs().max())
    assert float(r.abs().max()) < 1e-3 * scale


def test_projection_never_increases_the_objective(cubic_controllers: dict) -> None:
    """From random latent states the projection's objective is <= its start's (u_hold)
    and, for every kind, <= the network decode's (both in the box)."""
    plant = cubic_controllers["plant"]
    rng = np.random.default_rng(1)
    x = plant.target_state + rng.normal(scale=0.05, size=(80, plant.state_dim))
    for kind in ("proposed", "dkac", "dkuc"):
        ctl = cubic_controllers[(kind, "projection")]
        net = cubic_controllers[(kind, "network")]
        lqr, model = ctl.lqr, ctl.model
        z = model.encode_state(torch.as_tensor(x, dtype=torch.float32))
        w = lqr.latent_action(z)
        u = lqr.decode(w, z)
        lo, hi = torch.as_tensor(plant.control_low, dtype=torch.float32), torch.as_tensor(
            plant.control_high, dtype=torch.float32)
        assert torch.all(u >= lo) and torch.all(u <= hi)
        xs = model.control_state(z)
        with torch.no_grad():
            def obj(v: torch.Tensor) -> torch.Tensor:
                return quadratic_form(model.encode_control(v, xs) - w, lqr._H)
            f_proj = obj(u)
            f_hold = obj(torch.as_tensor(np.tile(lqr.u_hold, (80, 1)), dtype=torch.float32))
            f_net = obj(net.lqr.decode(w, z))
        assert torch.all(f_proj <= f_hold * (1 + 1e-6) + 1e-9), kind
        if kind != "proposed":  # exact QP: the global minimum, so never above the network's
            assert torch.all(f_proj <= f_net * (1 + 1e-5) + 1e-9), kind


def test_network_decode_is_unchanged(cubic_controllers: dict) -> None:
    """decode="network" plans exactly what the model's control_step gives (bit for bit)."""
    plant = cubic_controllers["plant"]
    x = plant.target_state + np.random.default_rng(2).normal(scale=0.05, size=(10, plant.state_dim))
    for kind in ("proposed", "dkac", "dkuc"):
        ctl = cubic_controllers[(kind, "network")]
        ctl.reset(x)
        z = torch.as_tensor(ctl.latent_state, dtype=torch.float32)
        u_ref, _ = ctl.model.control_step(z, ctl.lqr.latent_action(z), ctl.lqr._low, ctl.lqr._high)
        assert torch.equal(torch.as_tensor(ctl.plan(1)[:, 0], dtype=torch.float32), u_ref)


def test_evaluate_accepts_and_records_decode(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plant", "double_pendulum_cubic", "--methods", "dkuc,proposed",
               "--sims", "2", "--steps", "5", "--no-progress", "--decode", "projection",
               "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["decode"] == "projection"
    assert set(doc["methods"]) == {"dkuc", "proposed"}


def test_forward_mode_jacobian_matches_autograd_and_keeps_the_value_bits() -> None:
    """run_mlp_ops_with_jacobian: the value is run_mlp_ops's bit for bit, the Jacobian
    autograd's (ReLU MLP, 2 -> 16 -> 16 -> 3)."""
    from wncs_mj.koopman.models import jacobian_by_autograd, mlp, mlp_ops, run_mlp_ops, run_mlp_ops_with_jacobian

    net = mlp(2, (16, 16), 3, torch.Generator().manual_seed(0))
    ops = mlp_ops(net)
    u = torch.randn(9, 2, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        y, J = run_mlp_ops_with_jacobian(ops, u)
        assert torch.equal(y, run_mlp_ops(ops, u.clone()))
    y_ref, J_ref = jacobian_by_autograd(net, u)
    assert J.shape == (9, 3, 2)
    np.testing.assert_allclose(J.numpy(), J_ref.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(y.numpy(), y_ref.numpy(), rtol=1e-6, atol=1e-7)


def test_each_kinds_control_jacobian_matches_autograd(cubic_controllers: dict) -> None:
    """encode_control_jacobian (forward mode for g_mu, I for DKUC, diag(g(x)) for DKAC)
    equals autograd through encode_control_fast, at random controls and states."""
    from wncs_mj.koopman.models import jacobian_by_autograd

    plant = cubic_controllers["plant"]
    rng = np.random.default_rng(3)
    u = torch.as_tensor(rng.uniform(-1.5, 1.5, size=(12, 2)), dtype=torch.float32)
    x = torch.as_tensor(plant.target_state + rng.normal(scale=0.1, size=(12, plant.state_dim)), dtype=torch.float32)
    for kind in ("proposed", "dkac", "dkuc"):
        model = cubic_controllers[(kind, "projection")].model
        xs = None if kind == "proposed" else x
        y, J = model.encode_control_jacobian(u, xs)
        y_ref, J_ref = jacobian_by_autograd(lambda v: model.encode_control_fast(v, xs), u)
        np.testing.assert_allclose(J.numpy(), J_ref.numpy(), rtol=1e-5, atol=1e-6, err_msg=kind)
        np.testing.assert_allclose(y.numpy(), y_ref.numpy(), rtol=1e-6, atol=1e-7, err_msg=kind)


def test_gauss_newton_stops_rows_the_model_says_are_converged() -> None:
    """At the exact minimiser of an affine map the predicted decrease is zero: the solve
    returns the start untouched and evaluates nothing beyond the first pass."""
    A = torch.tensor([[[2.0, 0.5], [0.0, 1.0]]]).expand(4, 2, 2)
    u_true = torch.tensor([[0.2, -0.3], [0.5, 0.5], [-0.9, 0.1], [0.0, 0.0]])
    c = torch.einsum("imn,in->im", A, u_true)
    calls = []

    def encode(u: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        calls.append(rows.numel())
        return torch.einsum("imn,in->im", A[rows], u)

    u = project_gauss_newton(encode, c, torch.eye(2), -torch.ones(2), torch.ones(2), u_true)
    assert torch.equal(u, u_true)
    assert calls == [4]  # the first pass (value and Jacobian) only
