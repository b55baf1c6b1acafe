"""Deep Koopman models: shapes, exact maps, determinism, learning a linear system, checkpoints."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
import torch

from wncs_apps.training.presets import TrainConfig
from wncs_apps.training.train import train
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.koopman.checkpoint import load_checkpoint, save_checkpoint
from wncs_mj.koopman.models import MODEL_KINDS, KoopmanConfig, KoopmanModel

DT = 0.02
A_LIN = np.array([
    [1.0, DT, 0.0, 0.0],
    [0.1, 0.995, 0.0, 0.0],
    [0.0, 0.0, 1.0, DT],
    [0.0, 0.0, -0.1, 0.99],
])
B_LIN = np.array([[0.0, 0.0], [DT, 0.0], [0.0, 0.0], [0.005, DT]])


def fake_plant(name: str = "linear", sha: str = "a" * 64) -> types.SimpleNamespace:
    return types.SimpleNamespace(name=name, file_sha256=sha, state_dim=4, control_dim=2, xml_path="")


def linear_data(n: int, t: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.empty((n, t + 1, 4))
    x[:, 0] = rng.uniform(-1, 1, (n, 4))
    u = rng.uniform(-1, 1, (n, t, 2))
    for k in range(t):
        x[:, k + 1] = x[:, k] @ A_LIN.T + u[:, k] @ B_LIN.T
    return x, u


@pytest.mark.parametrize("kind", MODEL_KINDS)
def test_shapes_and_exact_maps(kind: str) -> None:
    cfg = KoopmanConfig(kind, 4, 2, latent_dim=6, hidden=(16, 16))
    m = KoopmanModel(cfg, np.array([0.1, 0.0, -0.2, 0.0]), np.array([0.5, 2.0, 0.5, 2.0]), seed=3)
    x = torch.randn(7, 4)
    u = torch.randn(7, 5, 2)
    z = m.encode_state(x)
    assert z.shape == (7, 10)
    torch.testing.assert_close(m.decode_state(z), x, rtol=1e-5, atol=1e-5)  # x is inside z
    w = m.encode_control(u[:, 0], x)
    assert w.shape == (7, cfg.q_control)
    assert m.latent_step(z, w).shape == (7, 10)
    x_hat = m.predict(x, u)
    assert x_hat.shape == (7, 6, 4)
    torch.testing.assert_close(x_hat[:, 0], x, rtol=1e-5, atol=1e-5)
    A, B = m.latent_matrices()
    assert A.shape == (10, 10) and B.shape == (10, cfg.q_control)
    # one step of predict is exactly the latent step's x part
    z1 = m.latent_step(z, m.encode_control(u[:, 0], x))
    torch.testing.assert_close(x_hat[:, 1], m.decode_state(z1))
    if kind != "proposed":  # baselines decode exactly
        torch.testing.assert_close(m.decode_control(w, x), u[:, 0], rtol=1e-5, atol=1e-5)


def test_dkac_gain_is_guarded_near_zero() -> None:
    cfg = KoopmanConfig("dkac", 4, 2, latent_dim=2, hidden=(8,), gain_floor=1e-2)
    m = KoopmanModel(cfg)
    with torch.no_grad():
        m.gain_net[-1].weight.zero_()
        m.gain_net[-1].bias.zero_()  # g(x) = 0 exactly
    x = torch.zeros(3, 4)
    g = m.gain(x)
    assert torch.all(g.abs() >= 1e-2)
    u = m.decode_control(torch.ones(3, 2), x)
    assert torch.all(torch.isfinite(u)) and torch.allclose(u, torch.full((3, 2), 100.0))


def test_same_seed_same_weights() -> None:
    cfg = KoopmanConfig("proposed", 4, 2, hidden=(16,))
    a, b, c = KoopmanModel(cfg, seed=1), KoopmanModel(cfg, seed=1), KoopmanModel(cfg, seed=2)
    for (k, va), vb, vc in zip(a.state_dict().items(), b.state_dict().values(), c.state_dict().values()):
        assert torch.equal(va, vb), k
    assert any(not torch.equal(va, vc) for va, vc in zip(a.state_dict().values(), c.state_dict().values()))


def test_latent_block_starts_decaying() -> None:
    m = KoopmanModel(KoopmanConfig("proposed", 4, 2, latent_dim=20, hidden=(8,)), seed=0)
    A, _ = m.latent_matrices()
    assert np.max(np.abs(np.linalg.eigvals(A[4:, 4:]))) < 0.7
    np.testing.assert_allclose(np.diag(A)[:4], 1.0, atol=0.05)


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="kind"):
        KoopmanConfig("koopman", 4, 2)
    with pytest.raises(ConfigError, match="hidden"):
        KoopmanConfig("proposed", 4, 2, hidden=(128, 0))
    with pytest.raises(ConfigError, match="state_dim"):
        KoopmanConfig("dkuc", 0, 2)
    with pytest.raises(ConfigError, match="unknown"):
        KoopmanConfig.from_dict({"kind": "dkuc", "state_dim": 4, "control_dim": 2, "width": 3})
    cfg = KoopmanConfig("proposed", 4, 2, hidden=(32, 32))
    assert KoopmanConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_proposed_learns_a_linear_system(tmp_path) -> None:
    """Multi-step prediction on held-out data from a linear plant is accurate."""
    torch.manual_seed(0)
    x, u = linear_data(300, 40, seed=0)
    cfg = TrainConfig(horizon=10, epochs=25, samples_per_epoch=20_000, val_horizon=30, hidden=(64, 64),
                      latent_dim=4, patience=100)
    res = train(fake_plant(), "proposed", cfg, tmp_path, x, u, "d" * 64, progress=False)
    model, meta = load_checkpoint(res.directory, fake_plant())
    x_test, u_test = linear_data(100, 30, seed=99)
    x_hat = model.predict_numpy(x_test[:, 0], u_test)
    rel = np.linalg.norm(x_hat - x_test, axis=2).mean() / np.linalg.norm(x_test, axis=2).mean()
    zero_model = np.linalg.norm(x_test[:, :1] - x_test, axis=2).mean() / np.linalg.norm(x_test, axis=2).mean()
    assert rel < 0.05, rel  # 30-step open-loop prediction within 5 %
    assert rel < 0.2 * zero_model
    assert meta["model_kind"] == "proposed" and meta["finished"]
    assert len(meta["history"]["val_error"]) == meta["epochs_run"]
    assert (res.directory / "training.png").stat().st_size > 1000


def _tiny_checkpoint(tmp_path):
    m = KoopmanModel(KoopmanConfig("dkuc", 4, 2, latent_dim=2, hidden=(8,)), seed=0)
    save_checkpoint(tmp_path, m, {"plant": "linear", "plant_sha256": "a" * 64})
    return m


def test_checkpoint_round_trip_and_other_plant_refused(tmp_path) -> None:
    m = _tiny_checkpoint(tmp_path)
    loaded, meta = load_checkpoint(tmp_path, fake_plant())
    x, u = torch.randn(3, 4), torch.randn(3, 6, 2)
    torch.testing.assert_close(loaded.predict(x, u), m.predict(x, u))
    with pytest.raises(CheckpointError, match="trained on plant 'linear'.*not on 'other'"):
        load_checkpoint(tmp_path, fake_plant(name="other"))
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(tmp_path, fake_plant(sha="b" * 64))  # same name, edited MJCF


def test_missing_and_corrupt_checkpoints(tmp_path) -> None:
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "nope", fake_plant())
    _tiny_checkpoint(tmp_path)
    data = bytearray((tmp_path / "model.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "model.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path, fake_plant())
    (tmp_path / "meta.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path, fake_plant())
    (tmp_path / "meta.json").unlink()
    with pytest.raises(CheckpointError, match="meta.json is missing"):
        load_checkpoint(tmp_path, fake_plant())
