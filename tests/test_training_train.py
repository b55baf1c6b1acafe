"""wncs train / fit-error: resume equals an uninterrupted run, bad input is refused cleanly."""

from __future__ import annotations

import types

import numpy as np
import pytest
import torch

from training.presets import TrainConfig, preset
from training.train import train, window_index
from wncs_mj.cli import main
from wncs_mj.errors import CheckpointError, ConfigError, DatasetError

A = np.array([[1.0, 0.02], [0.2, 1.0]])
B = np.array([[0.0], [0.02]])


def plant2(name: str = "lin2") -> types.SimpleNamespace:
    return types.SimpleNamespace(name=name, file_sha256="c" * 64, state_dim=2, control_dim=1, xml_path="")


def data(n: int = 60, t: int = 20) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = np.empty((n, t + 1, 2))
    x[:, 0] = rng.uniform(-1, 1, (n, 2))
    u = rng.uniform(-1, 1, (n, t, 1))
    for k in range(t):
        x[:, k + 1] = x[:, k] @ A.T + u[:, k] @ B.T
    return x, u


TINY = TrainConfig(horizon=5, epochs=4, samples_per_epoch=600, batch_size=200, val_horizon=10,
                   hidden=(16,), latent_dim=3, patience=100)


def test_resume_gives_the_uninterrupted_result(tmp_path) -> None:
    x, u = data()
    full = train(plant2(), "proposed", TINY, tmp_path / "a", x, u, "e" * 64, progress=False)

    class Stop(Exception):
        pass

    def interrupt(epoch, model, val):
        if epoch == 2:
            raise Stop

    with pytest.raises(Stop):
        train(plant2(), "proposed", TINY, tmp_path / "b", x, u, "e" * 64, progress=False, on_epoch=interrupt)
    resumed = train(plant2(), "proposed", TINY, tmp_path / "b", x, u, "e" * 64, resume=True, progress=False)
    assert resumed.history == full.history
    assert resumed.best_epoch == full.best_epoch
    a = torch.load(full.directory / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(resumed.directory / "model.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # a different seed really gives a different run (the comparison above can fail)
    other = train(plant2(), "proposed", TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "seed": 1}),
                  tmp_path / "c", x, u, "e" * 64, progress=False)
    assert other.history["train_loss"] != full.history["train_loss"]


def test_resume_refuses_other_data_or_missing_state(tmp_path) -> None:
    x, u = data()
    with pytest.raises(CheckpointError, match="nothing to resume"):
        train(plant2(), "dkuc", TINY, tmp_path, x, u, "e" * 64, resume=True, progress=False)
    train(plant2(), "dkuc", TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "epochs": 1}), tmp_path, x, u,
          "e" * 64, progress=False)
    with pytest.raises(CheckpointError, match="data_sha256"):
        train(plant2(), "dkuc", TINY, tmp_path, x, u, "f" * 64, resume=True, progress=False)


def test_window_index_skips_non_finite_steps() -> None:
    x, u = data(n=2, t=10)
    x[0, 6] = np.nan
    idx = window_index(x, u, 3)
    starts0 = set(idx[idx[:, 0] == 0, 1].tolist())
    assert starts0 == {0, 1, 2, 7}  # windows [s, s+3] avoiding state 6
    assert set(idx[idx[:, 0] == 1, 1].tolist()) == set(range(8))


def test_bad_train_config_and_data() -> None:
    with pytest.raises(ConfigError, match="horizon"):
        TrainConfig(horizon=0)
    with pytest.raises(ConfigError, match="epochs"):
        TrainConfig(epochs=-3)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("huge")
    x, u = data()
    with pytest.raises(DatasetError, match="do not match"):
        train(plant2(), "dkuc", TINY, "/nonexistent/never", x[..., :1], u, "e" * 64, progress=False)
    with pytest.raises(DatasetError, match="no training window"):
        train(plant2(), "dkuc", TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "horizon": 50}),
              "/nonexistent/never", x, u, "e" * 64, progress=False)


@pytest.mark.parametrize("flag", [["--horizon", "0"], ["--epochs", "0"], ["--epochs", "-2"]])
def test_cli_non_positive_horizon_or_epochs(tmp_path, capsys, flag) -> None:
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"), *flag])
    assert rc == 2
    err = capsys.readouterr().err
    assert "error" in err and flag[0] in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_cli_data_from_another_plant_is_refused(tmp_path, capsys) -> None:
    from training.collect import collect, save_dataset
    from wncs_mj.plants import load_plant

    ds = collect(load_plant("cartpole"), 20, 12, seed=0, progress=False)
    save_dataset(tmp_path / "cartpole.npz", ds)
    rc = main(["train", "--plant", "double_pendulum_tanh", "--model", "proposed", "--out", str(tmp_path / "o"),
               "--data", str(tmp_path / "cartpole.npz"), "--no-progress"])
    assert rc == 2
    assert "cartpole" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_fit_error_missing_or_corrupt_checkpoint(tmp_path, capsys) -> None:
    assert main(["fit-error", "--checkpoint", str(tmp_path / "missing")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "meta.json").write_text("{]")
    assert main(["fit-error", "--checkpoint", str(tmp_path / "bad")]) == 2
    assert "corrupt" in capsys.readouterr().err
    assert main(["fit-error", "--checkpoint", str(tmp_path / "bad"), "--samples", "0"]) == 2
