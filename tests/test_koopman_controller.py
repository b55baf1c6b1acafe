"""KoopmanLQRController: the latent belief and the controller interface."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wncs_mj.control.koopman_lqr import KoopmanLQRController
from wncs_mj.errors import ConfigError
from wncs_mj.koopman.models import KoopmanConfig, KoopmanModel
from wncs_mj.plants import load_plant


@pytest.fixture(scope="module")
def plant():
    return load_plant("double_pendulum_cubic")


def model(kind: str, seed: int = 0) -> KoopmanModel:
    return KoopmanModel(KoopmanConfig(kind, 4, 2, latent_dim=3, hidden=(16,)),
                        np.zeros(4), np.full(4, 0.05), seed=seed)


@pytest.mark.parametrize("kind", ["proposed", "dkuc", "dkac"])
def test_belief_is_kept_in_latent_space(plant, kind) -> None:
    m = model(kind)
    c = KoopmanLQRController(m, plant, None, nc=4)
    assert c.name == kind
    x = plant.sample_initial_states(np.random.default_rng(0), 3)
    c.reset(x)
    np.testing.assert_allclose(c.observe(x, np.zeros(3, bool)), x, atol=1e-6)
    u = c.plan()
    assert u.shape == (3, 4, 2)
    assert np.all(u >= -1.0) and np.all(u <= 1.0)  # cubic: clipped to its monotone range
    z_before = c.latent_state
    c.advance(u[:, 0])
    with torch.no_grad():
        zt = torch.as_tensor(z_before, dtype=torch.float32)
        xz = m.decode_state(zt) if kind == "dkac" else None
        z_ref = m.latent_step(zt, m.encode_control(torch.as_tensor(u[:, 0], dtype=torch.float32), xz))
    np.testing.assert_allclose(c.latent_state, z_ref.double().numpy(), rtol=1e-5, atol=1e-6)
    # the plan is the closed latent loop: its second action is the first action after advancing
    c2 = KoopmanLQRController(m, plant, None, nc=4)
    c2.reset(x)
    c2.advance(u[:, 0])
    np.testing.assert_allclose(c2.plan(1)[:, 0], u[:, 1], rtol=1e-5, atol=1e-6)
    # delivered rows are re-encoded from the measured state, others keep rolling
    x_new = x + 0.01
    delivered = np.array([True, False, True])
    xt = c.observe(x_new, delivered)
    np.testing.assert_allclose(xt[delivered], x_new[delivered], atol=1e-6)
    np.testing.assert_allclose(xt[~delivered], m.decode_state(z_ref).double().numpy()[~delivered], atol=1e-6)


def test_interface_errors(plant) -> None:
    c = KoopmanLQRController(model("proposed"), plant, None)
    with pytest.raises(ConfigError, match="reset"):
        c.plan(3)
    c.reset(np.zeros((2, 4)))
    with pytest.raises(ConfigError, match="shape"):
        c.observe(np.zeros((3, 4)), np.ones(3, bool))
    with pytest.raises(ConfigError, match="u_sent"):
        c.advance(np.zeros((2, 3)))
    with pytest.raises(ConfigError, match="error model"):
        _ = c.error_model
    with pytest.raises(ConfigError, match="nc"):
        KoopmanLQRController(model("proposed"), plant, None, nc=0)
