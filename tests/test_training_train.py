"""wncs train / fit-error: resume equals an uninterrupted run, bad input is refused cleanly."""

from __future__ import annotations

import dataclasses
import json
import types

import numpy as np
import pytest
import torch

from wncs_apps.training.presets import TrainConfig, preset
from wncs_apps.training.train import train, window_index
from wncs_apps.cli import main
from wncs_mj import CHECKPOINTS_DIR as CHECKPOINTS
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
    # a changed setting is named, with its value then and now
    with pytest.raises(CheckpointError, match=r"config\.horizon: 5 then, 6 now"):
        train(plant2(), "dkuc", TrainConfig(**{**TINY.to_dict(), "horizon": 6}), tmp_path, x, u, "e" * 64,
              resume=True, progress=False)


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
    from wncs_apps.training.collect import collect, save_dataset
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


# ----------------------------------------------------------------------------- device and threads
def _state_dict(directory) -> dict[str, torch.Tensor]:
    return torch.load(directory / "model.pt", weights_only=True)["state_dict"]


def test_device_cpu_and_auto_without_cuda(tmp_path, monkeypatch) -> None:
    from wncs_apps.training.train import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(ConfigError, match="--device cuda: .*sees no CUDA device"):
        resolve_device("cuda")
    with pytest.raises(ConfigError, match="accepted are auto, cpu, cuda"):
        resolve_device("tpu")
    x, u = data()
    cfg = TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "epochs": 2})
    a = train(plant2(), "dkac", cfg, tmp_path / "cpu", x, u, "e" * 64, progress=False, device="cpu")
    b = train(plant2(), "dkac", cfg, tmp_path / "auto", x, u, "e" * 64, progress=False, device="auto")
    sa, sb = _state_dict(a.directory), _state_dict(b.directory)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    meta = json.loads((b.directory / "meta.json").read_text())
    assert meta["training_device"]["device"] == "cpu"
    assert meta["training_device"]["torch_threads"] == torch.get_num_threads()


def test_cli_cuda_absent_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"), "--device", "cuda"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--device cuda" in err and "cpu, auto" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_cli_threads_default_to_the_available_cores(tmp_path) -> None:
    from wncs_apps.training.collect import collect, save_dataset
    from wncs_apps.training.train import available_cores
    from wncs_mj.plants import load_plant

    ds = collect(load_plant("cartpole"), 20, 12, seed=0, progress=False)
    save_dataset(tmp_path / "d.npz", ds)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(max(1, available_cores() + 1))  # so the default really has to set it
        rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"),
                   "--data", str(tmp_path / "d.npz"), "--epochs", "1", "--horizon", "5", "--device", "cpu",
                   "--no-progress"])
        threads = json.loads((tmp_path / "o" / "dkuc" / "meta.json").read_text())["training_device"]["torch_threads"]
    finally:
        torch.set_num_threads(before)
    assert rc == 0
    assert threads == available_cores()


def _other_device() -> torch.device:
    return torch.device("cuda") if torch.cuda.is_available() else torch.device("cpu")


def test_checkpoint_loads_and_predicts_identically_on_the_device_torch_reports(tmp_path) -> None:
    from wncs_mj.koopman.checkpoint import load_checkpoint

    x, u = data()
    cfg = TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "epochs": 2})
    res = train(plant2(), "proposed", cfg, tmp_path, x, u, "e" * 64, progress=False, device="cpu")
    on_cpu, _ = load_checkpoint(res.directory, plant2(), device="cpu")
    dev = _other_device()
    other, _ = load_checkpoint(res.directory, plant2(), device=dev)
    assert other.state_mean.device.type == dev.type
    sa, sb = on_cpu.state_dict(), other.state_dict()
    assert all(torch.equal(sa[k], sb[k].cpu()) for k in sa)
    pa = on_cpu.predict_numpy(x[:8, 0], u[:8, :10])
    pb = other.predict_numpy(x[:8, 0], u[:8, :10])
    if dev.type == "cpu":
        np.testing.assert_array_equal(pa, pb)
    else:  # different kernels: the same weights, predictions to float32 rounding
        np.testing.assert_allclose(pa, pb, rtol=1e-5, atol=1e-6)
    # the comparison can fail: another seed predicts differently
    cfg1 = TrainConfig(**{**cfg.to_dict(), "hidden": (16,), "seed": 1})
    res1 = train(plant2(), "proposed", cfg1, tmp_path / "s1", x, u, "e" * 64, progress=False, device="cpu")
    m1, _ = load_checkpoint(res1.directory, plant2(), device="cpu")
    assert not np.array_equal(m1.predict_numpy(x[:8, 0], u[:8, :10]), pa)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device; torch sees none here")
def test_cuda_training_is_deterministic_and_loads_on_cpu(tmp_path) -> None:
    from wncs_mj.koopman.checkpoint import load_checkpoint

    x, u = data()
    a = train(plant2(), "dkac", TINY, tmp_path / "a", x, u, "e" * 64, progress=False, device="cuda")
    b = train(plant2(), "dkac", TINY, tmp_path / "b", x, u, "e" * 64, progress=False, device="cuda")
    sa, sb = _state_dict(a.directory), _state_dict(b.directory)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a.history == b.history
    meta = json.loads((a.directory / "meta.json").read_text())
    assert meta["training_device"]["device"] == "cuda"
    on_cpu, _ = load_checkpoint(a.directory, plant2(), device="cpu")
    on_gpu, _ = load_checkpoint(a.directory, plant2(), device="cuda")
    np.testing.assert_allclose(on_cpu.predict_numpy(x[:8, 0], u[:8, :10]),
                               on_gpu.predict_numpy(x[:8, 0], u[:8, :10]), rtol=1e-5, atol=1e-6)


def test_train_all_runs_one_process_per_pair(tmp_path, capsys) -> None:
    from wncs_apps.training.train_all import main as train_all_main

    rc = train_all_main(["--preset", "quick", "--out", str(tmp_path / "ck"), "--jobs", "2", "--threads", "1",
                         "--device", "cpu", "--plants", "cartpole", "--models", "dkuc,dkac", "--epochs", "1",
                         "--log-dir", str(tmp_path / "logs")])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert sorted(line.split()[1] for line in out.splitlines()) == ["cartpole/dkac", "cartpole/dkuc"]
    for m in ("dkuc", "dkac"):
        meta = json.loads((tmp_path / "ck" / "cartpole" / m / "meta.json").read_text())
        assert meta["finished"] and meta["epochs_run"] == 1
        assert meta["training_device"] == {**meta["training_device"], "device": "cpu", "torch_threads": 1}
        assert (tmp_path / "logs" / f"train_cartpole_{m}.log").is_file()


def test_train_all_resumes_and_refuses_bad_settings(tmp_path, capsys, monkeypatch) -> None:
    from wncs_apps.training.train_all import TrainAllConfig, main as train_all_main, train_command

    cfg = TrainAllConfig(("cartpole",), ("dkuc",), "quick", tmp_path, 1, 1, "cpu", 0, tmp_path / "logs")
    assert "--resume" not in train_command(cfg, "cartpole", "dkuc")
    (tmp_path / "cartpole" / "dkuc").mkdir(parents=True)
    (tmp_path / "cartpole" / "dkuc" / "resume.pt").write_bytes(b"")
    assert "--resume" in train_command(cfg, "cartpole", "dkuc")
    with pytest.raises(ConfigError, match="jobs=0"):
        TrainAllConfig(("cartpole",), ("dkuc",), "quick", tmp_path, 0, 1, "cpu", 0, tmp_path)
    with pytest.raises(ConfigError, match="model='koop'"):
        TrainAllConfig(("cartpole",), ("koop",), "quick", tmp_path, 1, 1, "cpu", 0, tmp_path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert train_all_main(["--out", str(tmp_path / "o"), "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert "--device cuda" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_dropped_windows_are_counted_and_strict_refuses_them(tmp_path, capsys) -> None:
    from wncs_apps.training.collect import collect, save_dataset
    from wncs_apps.training.train import dropped_windows
    from wncs_mj.plants import load_plant

    x, u = data(n=2, t=10)
    x[0, 6] = np.nan
    assert dropped_windows(x, u, 3) == (4, 16)  # trajectory 0 keeps starts {0, 1, 2, 7} of 8
    ds = collect(load_plant("cartpole"), 20, 12, seed=0, progress=False)
    ds.states[3, 5] = np.inf
    save_dataset(tmp_path / "bad.npz", ds)
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"),
               "--data", str(tmp_path / "bad.npz"), "--horizon", "4", "--strict", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "--strict" in err and "5 of 180 training windows" in err and "NaN/Inf" in err
    assert not (tmp_path / "o").exists()


def test_second_train_into_one_folder_refuses_in_one_line(tmp_path, capsys) -> None:
    import os

    from wncs_mj.atomic import exclusive_lock

    out = tmp_path / "o"
    out.mkdir()
    with exclusive_lock(out / ".train-dkuc.lock", "first train"):
        rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(out), "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert "another wncs train of dkuc is writing there" in err and f"pid {os.getpid()}" in err
        assert sorted(p.name for p in out.iterdir()) == [".train-dkuc.lock"]
    assert not (out / ".train-dkuc.lock").exists()


def test_patience_stops_the_run_and_meta_says_so(tmp_path) -> None:
    x, u = data()
    # patience 1 with a generous cap: the first epoch without a better held-out error ends it
    cfg = TrainConfig(**{**TINY.to_dict(), "hidden": (16,), "epochs": 200, "patience": 1, "lr": 0.05})
    res = train(plant2(), "dkuc", cfg, tmp_path, x, u, "e" * 64, progress=False)
    meta = json.loads((res.directory / "meta.json").read_text())
    assert res.stopped_early and meta["stopped_early"] is True
    assert res.epochs_run < 200 and res.epochs_run == res.best_epoch + 1
    assert meta["best_epoch"] < meta["epochs_run"]
    assert 0 < meta["train_seconds"] == res.train_seconds


def test_epoch_cap_is_recorded_and_reported(tmp_path, capsys) -> None:
    x, u = data()
    res = train(plant2(), "dkuc", TINY, tmp_path / "a", x, u, "e" * 64, progress=False)  # patience 100 > 4 epochs
    assert res.epochs_run == 4 and not res.stopped_early
    assert json.loads((res.directory / "meta.json").read_text())["stopped_early"] is False
    # the CLI says so in one line
    from wncs_apps.training.collect import collect, save_dataset
    from wncs_mj.plants import load_plant

    save_dataset(tmp_path / "d.npz", collect(load_plant("cartpole"), 20, 12, seed=0, progress=False))
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"), "--data",
               str(tmp_path / "d.npz"), "--epochs", "2", "--horizon", "5", "--device", "cpu", "--threads", "1",
               "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    assert [line for line in out.splitlines() if "epoch cap 2" in line and "raise --epochs" in line]
    meta = json.loads((tmp_path / "o" / "dkuc" / "meta.json").read_text())
    assert meta["stopped_early"] is False and meta["epochs_run"] == 2


def test_corner_fraction_is_refused_with_data(tmp_path, capsys) -> None:
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "o"), "--data",
               str(tmp_path / "d.npz"), "--corner-fraction", "0.5", "--no-progress"])
    assert rc == 2
    assert "--corner-fraction" in capsys.readouterr().err


def test_quick_preset_stops_by_patience_not_by_its_cap() -> None:
    q = preset("quick")
    # the cap is a generous maximum: far beyond where the shipped runs stop (best epoch + patience)
    assert q.epochs >= 300 and q.patience == 15


def test_a_finished_checkpoint_is_replaced_only_with_force_and_its_error_model_goes_with_it(tmp_path) -> None:
    from wncs_mj.control.koopman_lqr import load_error_model

    x, u = data()
    first = train(plant2(), "dkuc", TINY, tmp_path, x, u, "e" * 64, progress=False)
    meta = json.loads((first.directory / "meta.json").read_text())
    old_model = (first.directory / "model.pt").read_bytes()
    shipped = json.loads((CHECKPOINTS / "double_pendulum_tanh" / "dkuc" / "error_model.json").read_text())
    (first.directory / "error_model.json").write_text(json.dumps({**shipped, "model_sha256": meta["model_sha256"]}))
    (first.directory / "error_fit.png").write_bytes(b"png")
    with pytest.raises(ConfigError, match=r"holds a finished checkpoint .*accepted --force") as err:
        train(plant2(), "dkuc", TINY, tmp_path, x, u, "e" * 64, progress=False)
    assert "\n" not in str(err.value)
    assert (first.directory / "model.pt").read_bytes() == old_model  # refused before any write
    load_error_model(first.directory, meta["model_sha256"])  # fitted for this model: read
    with pytest.raises(CheckpointError, match=r"fitted for another model.pt .*refit with `wncs fit-error"):
        load_error_model(first.directory, "0" * 64)
    other = TrainConfig(**{**TINY.to_dict(), "seed": 7})
    train(plant2(), "dkuc", other, tmp_path, x, u, "e" * 64, progress=False, force=True)
    assert (first.directory / "model.pt").read_bytes() != old_model
    assert not (first.directory / "error_model.json").exists() and not (first.directory / "error_fit.png").exists()
    with pytest.raises(ConfigError, match="--resume and --force together"):
        train(plant2(), "dkuc", TINY, tmp_path, x, u, "e" * 64, progress=False, force=True, resume=True)


def test_data_outside_the_control_range_or_float32_or_all_nan_is_refused_before_training(tmp_path, capsys) -> None:
    from wncs_apps.training.collect import collect, save_dataset
    from wncs_mj.plants import load_plant

    ds = collect(load_plant("cartpole"), 20, 12, seed=0, progress=False)
    states, actions = ds.states.copy(), ds.actions.copy()
    cases = {"wide": (states, actions * 5, "lie outside plant 'cartpole''s control range (entry 'force': [-1, 1]"),
             "huge": (states, actions * 1e308, "exceed float32's range"),
             "nan": (states * np.nan, actions, "the data holds no finite state")}
    for name, (x, u, needle) in cases.items():
        save_dataset(tmp_path / f"{name}.npz", dataclasses.replace(ds, states=x, actions=u))
        rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / name),
                   "--data", str(tmp_path / f"{name}.npz"), "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and needle in err, (name, err)
        assert not (tmp_path / name).exists()
    rc = main(["train", "--plant", "cartpole", "--model", "dkuc", "--out", str(tmp_path / "wide"), "--epochs", "1",
               "--data", str(tmp_path / "wide.npz"), "--horizon", "4", "--accept-out-of-range", "--no-progress"])
    assert rc == 0 and (tmp_path / "wide" / "dkuc" / "model.pt").is_file()


def test_the_resume_state_is_written_before_the_checkpoint_each_epoch(tmp_path, monkeypatch) -> None:
    """A full disk at the checkpoint write leaves the epoch resumable: --resume then gives
    the uninterrupted result."""
    import errno

    from wncs_apps.training import train as train_mod

    x, u = data()
    whole = train(plant2(), "dkuc", TINY, tmp_path / "whole", x, u, "e" * 64, progress=False)
    real, calls = train_mod.save_checkpoint, {"n": 0}

    def full_on_second(directory, model, meta):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(directory))
        return real(directory, model, meta)

    monkeypatch.setattr(train_mod, "save_checkpoint", full_on_second)
    with pytest.raises(OSError):
        train(plant2(), "dkuc", TINY, tmp_path / "cut", x, u, "e" * 64, progress=False)
    monkeypatch.setattr(train_mod, "save_checkpoint", real)
    resumed = train(plant2(), "dkuc", TINY, tmp_path / "cut", x, u, "e" * 64, resume=True, progress=False)
    assert resumed.best_val == whole.best_val and resumed.history == whole.history
    # no resume state at all (the run stopped in its first epoch): the message says what to do
    (tmp_path / "cut" / "dkuc" / "resume.pt").unlink()
    with pytest.raises(CheckpointError, match="the checkpoint there is finished"):  # the resumed run finished
        train(plant2(), "dkuc", TINY, tmp_path / "cut", x, u, "e" * 64, resume=True, progress=False)
    meta = tmp_path / "cut" / "dkuc" / "meta.json"
    meta.write_text(json.dumps(dict(json.loads(meta.read_text()), finished=False)))
    with pytest.raises(CheckpointError, match="stopped before its first epoch's state was written"):
        train(plant2(), "dkuc", TINY, tmp_path / "cut", x, u, "e" * 64, resume=True, progress=False)
