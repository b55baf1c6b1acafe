"""The fast planning path gives the planned actions of the straightforward implementation.

``LatentLQR.plan`` / ``act_step`` (one DKAC gain evaluation per step) and the controller's
plan cache (advance reuses the planned z_1; a plan after an advance without delivery
reuses the shifted plan and rolls one new step) are speed changes only. Checked here on
every shipped checkpoint (3 plants x proposed, dkac, dkuc) against a reference with no
caching and no fused steps: per plan step ``u = clip(decode_control(w_eq - K (z - z0),
x(z)))`` then ``z' = K_x z + K_u encode_control(u, x(z))``, the belief re-encoded on
delivery and rolled by ``step_belief`` on advance, on the loop's own arithmetic (the
captured networks, ``batch_linear``: a one-output layer runs as two, so the cart-pole's
rows do not round by batch size, which the module calls' kernels do). Tolerance 1e-9 relative (in practice
the bits are equal). A row's bits do not depend on its batch (``MIN_BATCH_ROWS``): the
reference encodes every row and keeps the delivered ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from wncs_mj.control.koopman_lqr import KoopmanLQRController
from wncs_mj.koopman.models import batch_linear
from wncs_mj.plants import load_plant

ROOT = Path(__file__).resolve().parents[1] / "checkpoints"
PLANTS = ("double_pendulum_tanh", "double_pendulum_cubic", "cartpole")
KINDS = ("proposed", "dkac", "dkuc")
RTOL = 1e-9


@pytest.fixture(scope="module")
def plants():
    return {name: load_plant(name) for name in PLANTS}


@torch.no_grad()
def reference_action(lqr, z: torch.Tensor) -> torch.Tensor:
    m = lqr.model
    w = lqr._w_eq - batch_linear(z - lqr._z0, lqr._K)
    x = m.decode_state(z) if m.kind == "dkac" else None
    return torch.clamp(m._decode(w, x, True), lqr._low, lqr._high)


@torch.no_grad()
def reference_step(lqr, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    m = lqr.model
    x = m.decode_state(z) if m.kind == "dkac" else None
    return batch_linear(z, m.K_x.weight) + batch_linear(m._encode(u, x, True), m.K_u.weight)


@torch.no_grad()
def reference_plan(lqr, z: torch.Tensor, horizon: int) -> torch.Tensor:
    us = []
    for _ in range(horizon):
        u = reference_action(lqr, z)
        us.append(u)
        z = reference_step(lqr, z, u)
    return torch.stack(us, dim=1)


class ReferenceController:
    """The original KoopmanLQRController belief/plan logic, no caching."""

    def __init__(self, ctrl: KoopmanLQRController) -> None:
        self.lqr, self.model = ctrl.lqr, ctrl.model
        self.z: torch.Tensor | None = None

    @torch.no_grad()
    def reset(self, x: np.ndarray) -> None:
        self.z = self.model.encode_belief(torch.as_tensor(x, dtype=torch.float32))

    @torch.no_grad()
    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        if delivered.any():
            idx = torch.as_tensor(np.flatnonzero(delivered))
            z = self.z.clone()
            # every row encoded, the delivered ones kept: a row's bits as in any batch of
            # MIN_BATCH_ROWS or more (the controller pads a smaller one)
            z[idx] = self.model.encode_belief(torch.as_tensor(x, dtype=torch.float32))[idx]
            self.z = z
        return self.model.decode_state(self.z).double().numpy()

    def plan(self, h: int) -> np.ndarray:
        return reference_plan(self.lqr, self.z, h).double().numpy()

    def advance(self, u: np.ndarray) -> None:
        self.z = reference_step(self.lqr, self.z, torch.as_tensor(u, dtype=torch.float32))


def _close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=0.0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("plant_name", PLANTS)
def test_lqr_plan_equals_reference(plants, plant_name: str, kind: str) -> None:
    plant = plants[plant_name]
    ctrl = KoopmanLQRController.from_checkpoint(ROOT / plant_name / kind, plant, nc=10,
                                                require_error_model=False)
    rng = np.random.default_rng(3)
    # inside the initial box and well beyond it (so clipping is active on some rows)
    x = np.concatenate([plant.sample_initial_states(rng, 20),
                        plant.target_state + rng.uniform(-0.5, 0.5, (20, plant.state_dim))])
    z = ctrl.model.encode_state(torch.as_tensor(x, dtype=torch.float32)).detach()
    for h in (1, 3, 10):
        new = ctrl.lqr.plan(z, h).double().numpy()
        _close(new, reference_plan(ctrl.lqr, z, h).double().numpy())
    us, zs = ctrl.lqr.rollout(z, 4)
    assert len(us) == 4 and len(zs) == 5 and zs[0] is z
    for k in range(4):
        _close(us[k].double().numpy(), reference_action(ctrl.lqr, zs[k]).double().numpy())
        _close(zs[k + 1].double().numpy(), reference_step(ctrl.lqr, zs[k], us[k]).double().numpy())
    lo, hi = plant.monotone_control_low, plant.monotone_control_high
    all_u = ctrl.lqr.plan(z, 10).double().numpy()
    assert np.all(all_u >= lo - 1e-7) and np.all(all_u <= hi + 1e-7)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("plant_name", PLANTS)
def test_controller_plan_cache_equals_reference(plants, plant_name: str, kind: str) -> None:
    """A closed-loop-like sequence: mostly no delivery (cache reused), some partial and
    full deliveries, an advance with another action, plans of changing horizon."""
    plant = plants[plant_name]
    ctrl = KoopmanLQRController.from_checkpoint(ROOT / plant_name / kind, plant, nc=10,
                                                require_error_model=False)
    ref = ReferenceController(ctrl)
    rng = np.random.default_rng(11)
    n = 16
    x = plant.sample_initial_states(rng, n)
    ctrl.reset(x)
    ref.reset(x)
    for t in range(40):
        x = x + rng.normal(0.0, 0.01, x.shape)
        if t % 10 == 9:
            delivered = np.ones(n, dtype=bool)
        elif t % 7 == 3:
            delivered = rng.random(n) < 0.3
        else:
            delivered = np.zeros(n, dtype=bool)
        _close(ctrl.observe(x, delivered), ref.observe(x, delivered))
        h = 10 if t % 5 else (1 if t % 2 else 12)
        plan = ctrl.plan(h)
        _close(plan, ref.plan(h))
        if t % 5 == 2:
            _close(ctrl.plan(10), ref.plan(10))  # a second, longer plan from the same belief
        u = plan[:, 0] if t != 17 else plan[:, 0] * 0.5  # one advance with another action
        ctrl.advance(u)
        ref.advance(u)
        _close(ctrl.latent_state, ref.z.double().numpy())
    ctrl.reset(x)  # reset drops the cache
    ref.reset(x)
    _close(ctrl.plan(10), ref.plan(10))
