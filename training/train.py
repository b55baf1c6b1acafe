"""``wncs train``: fit a deep Koopman model (proposed, dkuc, dkac) to a plant's rollouts.

    wncs train --plant double_pendulum_tanh --model proposed --out checkpoints/double_pendulum_tanh \
        [--data FILE.npz] [--preset quick|paper] [--horizon NP] [--epochs E] [--seed S] [--resume]

Data. ``--data`` loads a dataset (training.collect format; refused if it was collected on
another plant). Without it the preset's ``n_trajectories x n_steps`` are collected with
``wncs_apps.training.collect.collect``. Training windows are all (trajectory, start) pairs whose
N_p + 1 states are finite; a share ``val_fraction`` of the trajectories is held out.

Loss (per window of N_p steps, open-loop from the window's first state):

* ``latent`` -- the paper's eq. loss_function: sum over k = 1..N_p of
  MSE(g_x(x_k), z_hat_k), z_hat_k rolled by the latent dynamics;
* ``control`` -- the paper's control reconstruction MSE(u, g_rho(g_mu(u))) (proposed only;
  the baselines' decoders are exact inverses, w = u for DKUC and u = v / g(x) for DKAC);
* ``state`` -- an extra term, sum over k of MSE on the *normalised* state x_n,k. The
  state is inside z, so this only re-weights the state part of the latent loss: with
  q = D + 20 the paper's latent MSE gives the D state coordinates a weight D/q, and the
  encoder can lower the latent term by shrinking g_phi instead of predicting the state.
  The baselines get the same latent + state terms, so the comparison differs only in how
  the control enters.

Optimiser Adam (lr 1e-3, batch 1000, paper). Early stopping on the held-out open-loop
state error over ``val_horizon`` steps (mean squared normalised error); the best model is
written atomically to ``<out>/<model>/`` with metadata (plant name and MJCF sha256,
model kind and config, training config, data sha256, loss curves). ``resume.pt`` (model,
optimiser, RNG state, curves) is written every epoch so ``--resume`` continues an
interrupted run exactly. A figure ``training.png`` shows the curves and the held-out
prediction error against the horizon.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch

from wncs_mj.errors import CheckpointError, ConfigError, DatasetError
from wncs_mj.validation import check_choice
from wncs_mj.koopman.checkpoint import (
    META_FILE,
    MODEL_FILE,
    RESUME_FILE,
    atomic_savefig,
    atomic_torch_save,
    save_checkpoint,
    sha256_file,
)
from wncs_mj.koopman.models import MODEL_KINDS, KoopmanConfig, KoopmanModel
from wncs_apps.training.presets import PRESETS, TrainConfig, preset
from wncs_mj.validation import check_fits_in_memory, check_output_path, check_plant_spec, dataset_bytes

FIGURE_FILE = "training.png"


# ----------------------------------------------------------------------------- data
def dataset_sha256(states: np.ndarray, actions: np.ndarray) -> str:
    """sha256 over the float64 bytes of states then actions (for in-memory datasets)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(states, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(actions, dtype=np.float64).tobytes())
    return h.hexdigest()


def check_dataset(states: np.ndarray, actions: np.ndarray, plant: Any) -> None:
    """DatasetError unless states (N, T+1, D) and actions (N, T, D') fit ``plant``."""
    if states.ndim != 3 or actions.ndim != 3:
        raise DatasetError(f"states {states.shape} / actions {actions.shape}: expected (N, T+1, D) / (N, T, D')")
    N, T1, D = states.shape
    if actions.shape[:2] != (N, T1 - 1):
        raise DatasetError(f"states {states.shape} and actions {actions.shape} disagree on N or T")
    if D != plant.state_dim or actions.shape[2] != plant.control_dim:
        raise DatasetError(
            f"dataset dims D={D}, D'={actions.shape[2]} do not match plant {plant.name!r} "
            f"({plant.state_dim}, {plant.control_dim})"
        )


def refuse_no_finite_data(states: np.ndarray, actions: np.ndarray) -> None:
    """DatasetError when no state (or no action) of the data is finite: the fix is new data,
    not a shorter horizon."""
    for name, arr in (("state", states), ("action", actions)):
        if not np.isfinite(arr).all(axis=2).any():
            raise DatasetError(f"the data holds no finite {name}: every one of its {arr.shape[0]} trajectories is "
                               f"NaN/Inf throughout; accepted is data with finite {name}s (recollect it: "
                               "wncs collect)")


FLOAT32_MAX = float(np.finfo(np.float32).max)
"""Training runs in float32: a finite float64 entry beyond this becomes inf there."""


def check_data_range(states: np.ndarray, actions: np.ndarray, plant: Any, accept_out_of_range: bool,
                     source: str) -> None:
    """DatasetError when the data cannot train a model of ``plant``, naming what and how
    many: an entry beyond float32 (it would be inf in training); with
    ``accept_out_of_range`` False, actions outside the plant's control range
    [control_low, control_high] (the loop never applies them, so the model would be fitted
    where it is never used). ``source`` names the data in the message."""
    refuse_no_finite_data(states, actions)
    for name, arr in (("state", states), ("action", actions)):
        big = np.isfinite(arr) & (np.abs(arr) > FLOAT32_MAX)
        if big.any():
            raise DatasetError(f"{source}: {int(big.sum())} {name} entries exceed float32's range "
                               f"({FLOAT32_MAX:.3g}; largest {float(np.abs(arr[big]).max()):.3g}), where "
                               "training computes: accepted finite values within it")
    lo, hi = np.asarray(plant.control_low, float), np.asarray(plant.control_high, float)
    slack = 1e-9 * (hi - lo)
    with np.errstate(invalid="ignore"):
        beyond = np.isfinite(actions) & ((actions < lo - slack) | (actions > hi + slack))
    if beyond.any() and not accept_out_of_range:
        j = int(np.flatnonzero(beyond.any(axis=(0, 1)))[0])
        worst = float(np.abs(actions[..., j][beyond[..., j]]).max())
        raise DatasetError(
            f"{source}: {int(beyond.sum())} of {actions.size} action entries lie outside plant "
            f"{plant.name!r}'s control range (entry {plant.control_names[j]!r}: [{lo[j]:g}, {hi[j]:g}], "
            f"largest |u| {worst:.4g}); the loop never applies them, so the model would be fitted where "
            "it is not used: accepted is data inside the range (wncs collect draws there), or "
            "--accept-out-of-range to train on it anyway")


def window_index(states: np.ndarray, actions: np.ndarray, length: int) -> np.ndarray:
    """(M, 2) int64 (trajectory, start) of every window of ``length`` steps with finite data."""
    N, T1, _ = states.shape
    T = T1 - 1
    if T < length:
        return np.zeros((0, 2), dtype=np.int64)
    ok_x = np.all(np.isfinite(states), axis=2)  # (N, T+1)
    ok_u = np.all(np.isfinite(actions), axis=2)  # (N, T)
    ok_step = ok_x[:, :-1] & ok_u  # step t usable: x_t, u_t finite
    # window [s, s+length] needs ok_step[s:s+length] and ok_x[s+length]
    c = np.concatenate([np.zeros((N, 1), dtype=np.int64), np.cumsum(~ok_step, axis=1)], axis=1)
    bad_steps = c[:, length:] - c[:, : T - length + 1]  # (N, T-length+1)
    good = (bad_steps == 0) & ok_x[:, length:]
    traj, start = np.nonzero(good)
    return np.stack([traj, start], axis=1).astype(np.int64)


def dropped_windows(states: np.ndarray, actions: np.ndarray, length: int) -> tuple[int, int]:
    """(windows of ``length`` steps dropped for NaN/Inf data, all windows of that length)."""
    N, T1, _ = states.shape
    total = N * max(0, T1 - length)
    return total - int(window_index(states, actions, length).shape[0]), total


def gather_windows(
    states: torch.Tensor, actions: torch.Tensor, idx: torch.Tensor, length: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows x (B, length+1, D), u (B, length, D') for idx (B, 2) (trajectory, start)."""
    steps = idx[:, 1:2] + torch.arange(length + 1, device=idx.device)
    x = states[idx[:, 0:1], steps]
    u = actions[idx[:, 0:1], steps[:, :-1]]
    return x, u


def split_trajectories(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) trajectory indices; at least one of each when n >= 2."""
    if n < 2:
        raise DatasetError(f"dataset has {n} trajectories; need at least 2 (train and validation)")
    perm = np.random.default_rng(seed).permutation(n)
    n_val = min(max(1, int(round(val_fraction * n))), n - 1)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


@torch.no_grad()
def prediction_error_curve(
    model: KoopmanModel, x: torch.Tensor, u: torch.Tensor
) -> tuple[float, np.ndarray, np.ndarray]:
    """Open-loop prediction over windows x (B, H+1, D), u (B, H, D').

    Returns (metric, mse_norm (H,), err_norm (H,)): metric = mean over steps and states of
    the squared normalised error; mse_norm[k] its value at step k+1; err_norm[k] the mean
    Euclidean error ||x_hat - x|| (SI units) at step k+1.
    """
    x_hat = model.predict(x[:, 0], u)[:, 1:]
    diff_n = (x_hat - x[:, 1:]) / model.state_std
    mse = (diff_n**2).mean(dim=(0, 2))
    err = torch.linalg.vector_norm(x_hat - x[:, 1:], dim=2).mean(dim=0)
    mse_np = mse.double().cpu().numpy()
    metric = float(np.mean(mse_np)) if np.all(np.isfinite(mse_np)) else math.inf
    return metric, mse_np, err.double().cpu().numpy()


# ----------------------------------------------------------------------------- training
@dataclasses.dataclass
class TrainResult:
    """What a finished run wrote.

    ``stopped_early``: patience ended the run (``config.patience`` epochs without a better
    held-out error); False when the epoch cap did. ``train_seconds``: wall time of the
    epochs (training and validation), summed over resumed sessions.
    """

    directory: Path
    best_epoch: int
    best_val: float
    epochs_run: int
    history: dict[str, list[float]]
    stopped_early: bool = False
    train_seconds: float = 0.0


# ----------------------------------------------------------------------------- device and threads
DEVICES = ("auto", "cpu", "cuda")
"""Accepted ``--device`` values: ``auto`` is CUDA when torch sees it, else the CPU."""

CUBLAS_WORKSPACE = ":4096:8"
"""``CUBLAS_WORKSPACE_CONFIG`` that makes cuBLAS deterministic (CUDA docs, "Reproducibility")."""


def resolve_device(name: str | torch.device) -> torch.device:
    """``auto`` / ``cpu`` / ``cuda`` -> a torch.device; ConfigError for ``cuda`` when absent."""
    if isinstance(name, torch.device):
        name = name.type
    check_choice("--device", name, DEVICES)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        build = "built without CUDA" if torch.version.cuda is None else f"CUDA {torch.version.cuda}, no device visible"
        raise ConfigError(f"--device cuda: torch {torch.__version__} sees no CUDA device ({build}); "
                          "accepted here: cpu, auto")
    return torch.device(name)


def available_cores() -> int:
    """CPU cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def device_description(device: torch.device) -> dict[str, Any]:
    """What the checkpoint meta records about the device a run trained on."""
    info: dict[str, Any] = {"device": device.type, "torch_version": torch.__version__,
                            "torch_threads": torch.get_num_threads()}
    if device.type == "cuda":
        info.update(device_name=torch.cuda.get_device_name(device), cuda_version=torch.version.cuda,
                    cublas_workspace_config=os.environ.get("CUBLAS_WORKSPACE_CONFIG"))
    return info


@contextlib.contextmanager
def deterministic_on(device: torch.device) -> Iterator[None]:
    """On CUDA: deterministic algorithms and cuBLAS workspace for the block, restored after.

    On the CPU nothing changes (the CPU kernels used here are already deterministic for a
    given thread count). ``CUBLAS_WORKSPACE_CONFIG`` is set only when absent; it takes
    effect if no cuBLAS handle exists yet in this process (the CLI trains in a fresh one).
    """
    if device.type != "cuda":
        yield
        return
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    previous = (torch.are_deterministic_algorithms_enabled(),
                torch.is_deterministic_algorithms_warn_only_enabled(), torch.backends.cudnn.benchmark)
    torch.use_deterministic_algorithms(True)
    torch.backends.cudnn.benchmark = False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous[0], warn_only=previous[1])
        torch.backends.cudnn.benchmark = previous[2]


# ----------------------------------------------------------------------------- windows
@dataclasses.dataclass(frozen=True)
class Windows:
    """A dataset cut into training and validation windows, on the training device.

    Attributes:
        states, actions: (N, T+1, D) / (N, T, D') float32, non-finite entries set to 0
            (windows never cover them).
        train_idx: (M, 2) int64 (trajectory, start) of the training windows of N_p steps.
        x_val, u_val: (V, val_h+1, D) / (V, val_h, D') held-out windows.
        val_h: held-out prediction horizon (steps), at most ``config.val_horizon``.
        mean, std: (D,) float64 normalisation of the training trajectories' finite states.
    """

    states: torch.Tensor
    actions: torch.Tensor
    train_idx: torch.Tensor
    x_val: torch.Tensor
    u_val: torch.Tensor
    val_h: int
    mean: np.ndarray
    std: np.ndarray


def prepare_windows(states: np.ndarray, actions: np.ndarray, config: TrainConfig,
                    device: torch.device) -> Windows:
    """Split trajectories (seeded by ``config.seed``), index finite windows, normalise.

    ``states`` (N, T+1, D) and ``actions`` (N, T, D') are float64 SI values. DatasetError
    when no training or validation window of finite data exists.
    """
    train_traj, val_traj = split_trajectories(states.shape[0], config.val_fraction, config.seed)
    Np = config.horizon
    idx_all = window_index(states, actions, Np)
    train_idx = idx_all[np.isin(idx_all[:, 0], train_traj)]
    if train_idx.shape[0] == 0:
        refuse_no_finite_data(states, actions)
        raise DatasetError(
            f"no training window of {Np + 1} finite states (trajectories have {states.shape[1]} states); "
            "lower --horizon or collect longer trajectories"
        )
    val_h = min(config.val_horizon, states.shape[1] - 1)
    val_idx = window_index(states[val_traj], actions[val_traj], val_h)
    while val_idx.shape[0] == 0 and val_h > 1:
        val_h = max(1, val_h // 2)
        val_idx = window_index(states[val_traj], actions[val_traj], val_h)
    if val_idx.shape[0] == 0:
        raise DatasetError("no finite validation window in the held-out trajectories")
    sel = np.random.default_rng(config.seed + 1).permutation(val_idx.shape[0])[: config.val_windows]
    val_idx = val_idx[np.sort(sel)]

    tr_states = states[train_traj].reshape(-1, states.shape[2])
    tr_states = tr_states[np.all(np.isfinite(tr_states), axis=1)]
    mean, std = tr_states.mean(axis=0), tr_states.std(axis=0)

    S = torch.as_tensor(np.nan_to_num(states), dtype=torch.float32).to(device)
    U = torch.as_tensor(np.nan_to_num(actions), dtype=torch.float32).to(device)
    val_traj_t = torch.as_tensor(val_traj, device=device)
    x_val, u_val = gather_windows(S[val_traj_t], U[val_traj_t], torch.as_tensor(val_idx, device=device), val_h)
    return Windows(S, U, torch.as_tensor(train_idx, device=device), x_val, u_val, val_h, mean, std)


# ----------------------------------------------------------------------------- run state and resume
@dataclasses.dataclass
class RunState:
    """Everything an epoch changes; ``resume.pt`` holds exactly this.

    ``generator`` is a CPU generator on every device (the batch order is the same on
    CPU and GPU); ``best_state`` is a CPU copy of the best model's state_dict.
    """

    model: KoopmanModel
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    history: dict[str, list[float]]
    best_val: float = math.inf
    best_epoch: int = 0
    epoch: int = 0
    bad_epochs: int = 0
    best_state: dict[str, torch.Tensor] | None = None
    train_seconds: float = 0.0
    """Wall time (s) spent in epochs so far, over every session of the run (resumes add up)."""


def new_run_state(mcfg: KoopmanConfig, windows: Windows, config: TrainConfig, device: torch.device) -> RunState:
    """Fresh model (initialised on the CPU from ``config.seed``, then moved), Adam, generator."""
    model = KoopmanModel(mcfg, windows.mean, windows.std, seed=config.seed).to(device)
    return RunState(
        model=model,
        optimizer=torch.optim.Adam(model.parameters(), lr=config.lr),
        generator=torch.Generator().manual_seed(config.seed),
        history={"train_loss": [], "val_error": [], "latent": [], "state": [], "control": []},
    )


def save_resume(path: Path, run_key: dict[str, Any], state: RunState) -> None:
    """Write ``resume.pt`` atomically (tensors as they are; loading maps them to any device)."""
    atomic_torch_save(path, {
        "run_key": json.dumps(run_key),
        "model": state.model.state_dict(),
        "optimizer": state.optimizer.state_dict(),
        "generator": state.generator.get_state().clone(),
        "history": json.dumps(state.history),
        "best_val": state.best_val,
        "best_epoch": state.best_epoch,
        "epoch": state.epoch,
        "bad_epochs": state.bad_epochs,
        "train_seconds": state.train_seconds,
        "best_state": state.best_state if state.best_state is not None else state.model.state_dict(),
    })


def _key_differences(saved: dict[str, Any], now: dict[str, Any], prefix: str = "") -> list[str]:
    """``name: saved -> now`` for every field that differs (nested ``config`` fields by name)."""
    out = []
    for k in sorted(set(saved) | set(now)):
        a, b = saved.get(k), now.get(k)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += _key_differences(a, b, f"{prefix}{k}.")
        else:
            show = (lambda v: f"{str(v)[:12]}..." if isinstance(v, str) and len(v) > 16 else repr(v))
            out.append(f"{prefix}{k}: {show(a)} then, {show(b)} now")
    return out


def load_resume(path: Path, run_key: dict[str, Any], state: RunState) -> None:
    """Restore ``state`` in place from ``resume.pt``.

    CheckpointError if the file is absent, corrupt, or was made for another run key
    (plant, kind, data, settings other than epochs and patience). The file may come from
    another device: tensors load on the CPU and are copied to the model's device.
    """
    if not path.is_file():
        try:
            finished = bool(json.loads((path.parent / META_FILE).read_text()).get("finished"))
            has_meta = True
        except (OSError, ValueError, AttributeError):
            finished, has_meta = False, False
        if finished:
            why = (" (the checkpoint there is finished; its resume state is not kept): accepted is --force to "
                   "train it again, or another --out")
        elif has_meta:
            why = (" (the run stopped before its first epoch's state was written, e.g. on a full disk): accepted "
                   "is the run without --resume, which starts again over its unfinished checkpoint")
        else:
            why = ": accepted is a run without --resume"
        raise CheckpointError(f"--resume: nothing to resume, {path} does not exist{why}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        saved_key = json.loads(blob["run_key"])
    except Exception as exc:
        raise CheckpointError(f"--resume: corrupt {path}: {exc}") from None
    if saved_key != run_key:
        raise CheckpointError(f"--resume: {path} was made with different settings: "
                              + "; ".join(_key_differences(saved_key, run_key))
                              + " (accepted: the same settings as the interrupted run, or drop --resume)")
    state.model.load_state_dict(blob["model"])
    state.optimizer.load_state_dict(blob["optimizer"])
    state.generator.set_state(blob["generator"])
    state.history = json.loads(blob["history"])
    state.best_val, state.best_epoch = float(blob["best_val"]), int(blob["best_epoch"])
    state.epoch, state.bad_epochs = int(blob["epoch"]), int(blob["bad_epochs"])
    state.train_seconds = float(blob.get("train_seconds", 0.0))  # absent in resume files before it
    state.best_state = {k: v.to("cpu", copy=True) for k, v in blob["best_state"].items()}


# ----------------------------------------------------------------------------- epoch loop
def train_epoch(state: RunState, windows: Windows, config: TrainConfig) -> dict[str, float]:
    """One epoch of Adam steps on ``samples_per_epoch`` windows; returns the mean loss parts."""
    model, opt = state.model, state.optimizer
    idx = windows.train_idx
    n_train = idx.shape[0]
    per_epoch = min(config.samples_per_epoch, n_train)
    n_batches = max(1, math.ceil(per_epoch / config.batch_size))
    model.train()
    perm = torch.randperm(n_train, generator=state.generator)[:per_epoch].to(idx.device)
    sums = {"total": 0.0, "latent": 0.0, "state": 0.0, "control": 0.0}
    for b in range(n_batches):
        batch = idx[perm[b * config.batch_size : (b + 1) * config.batch_size]]
        x, u = gather_windows(windows.states, windows.actions, batch, config.horizon)
        loss, parts = model.loss(x, u, config.latent_weight, config.state_weight, config.control_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        for k in sums:
            sums[k] += parts.get(k, 0.0) / n_batches
    model.eval()
    return sums


def stopped_by_patience(state: RunState, config: TrainConfig) -> bool:
    """True once ``config.patience`` epochs in a row brought no better held-out error."""
    return state.epoch > 0 and state.bad_epochs >= config.patience


def run_epochs(
    state: RunState,
    windows: Windows,
    config: TrainConfig,
    directory: Path,
    run_key: dict[str, Any],
    meta_base: dict[str, Any],
    progress: bool,
    on_epoch: Callable[[int, KoopmanModel, float], None] | None,
    desc: str,
) -> None:
    """Epochs until ``config.epochs`` or ``config.patience`` epochs without improvement.

    After each epoch: the held-out error, ``on_epoch(epoch, model, val_err)``, the curves,
    the best checkpoint (when it improved, ``finished=False``) and ``resume.pt``.
    """
    from wncs_mj.progress import progress as tqdm

    mcfg = state.model.config
    stopped = state.epoch >= config.epochs or stopped_by_patience(state, config)
    bar = tqdm(total=config.epochs, initial=state.epoch, disable=not progress, desc=desc,
               unit="epoch", dynamic_ncols=True)
    while not stopped and state.epoch < config.epochs:
        t0 = time.perf_counter()
        sums = train_epoch(state, windows, config)
        val_err, _, _ = prediction_error_curve(state.model, windows.x_val, windows.u_val)
        state.epoch += 1
        state.train_seconds += time.perf_counter() - t0
        if on_epoch is not None:
            on_epoch(state.epoch, state.model, val_err)
        h = state.history
        for key, part in (("train_loss", "total"), ("latent", "latent"), ("state", "state"), ("control", "control")):
            h[key].append(sums[part])
        h["val_error"].append(val_err if math.isfinite(val_err) else float("nan"))
        improved = val_err < state.best_val
        if improved:
            state.best_val, state.best_epoch, state.bad_epochs = val_err, state.epoch, 0
            state.best_state = {k: v.detach().to("cpu", copy=True) for k, v in state.model.state_dict().items()}
        else:
            state.bad_epochs += 1
        # the resume state first (it holds the best weights too): a write that fails after
        # it (a full disk) leaves this epoch resumable, and each write keeps the old file
        # until the new one is complete
        save_resume(directory / RESUME_FILE, run_key, state)
        if improved:
            best_model = KoopmanModel(mcfg, windows.mean, windows.std)
            best_model.load_state_dict(state.best_state)
            save_checkpoint(directory, best_model, dict(
                meta_base, best_epoch=state.best_epoch, best_val_error=state.best_val, epochs_run=state.epoch,
                history=h, finished=False, train_seconds=state.train_seconds))
        bar.update(1)
        bar.set_postfix(loss=f"{sums['total']:.3g}", val=f"{val_err:.3g}", best=state.best_epoch)
        if stopped_by_patience(state, config):
            stopped = True
    bar.close()


# ----------------------------------------------------------------------------- training
def _plot(directory: Path, history: dict[str, list[float]], err_curve: np.ndarray, kind: str, plant_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ep = np.arange(1, len(history["train_loss"]) + 1)
    axes[0].semilogy(ep, history["train_loss"], label="training loss")
    axes[0].semilogy(ep, history["val_error"], label="held-out state MSE (normalised)")
    axes[0].set_xlabel("epoch")
    axes[0].set_title(f"{plant_name} / {kind}")
    axes[0].legend()
    axes[0].grid(True, which="both", alpha=0.3)
    axes[1].plot(np.arange(1, len(err_curve) + 1), err_curve)
    axes[1].set_xlabel("prediction horizon (steps)")
    axes[1].set_ylabel("mean ||x_hat - x|| (held out)")
    axes[1].set_title("open-loop prediction error, best model")
    axes[1].grid(True, alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, directory / FIGURE_FILE)
    plt.close(fig)


def train(
    plant: Any,
    kind: str,
    config: TrainConfig,
    out_dir: str | os.PathLike[str],
    states: np.ndarray,
    actions: np.ndarray,
    data_sha256: str,
    data_meta: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
    on_epoch: Callable[[int, KoopmanModel, float], None] | None = None,
    device: str | torch.device = "cpu",
    force: bool = False,
) -> TrainResult:
    """Train one model on (states (N, T+1, D), actions (N, T, D')) and write ``out_dir/<kind>/``.

    The checkpoint directory is only written once the first epoch has finished (so a bad
    argument never leaves a half-written checkpoint). With ``resume`` the run continues
    from ``resume.pt`` (CheckpointError if absent or made for other data/settings; the
    epoch budget may differ). ``device`` is ``auto``, ``cpu`` or ``cuda`` (see
    :func:`resolve_device`); the checkpoint is written with CPU tensors either way, and a
    resume may continue on another device (then not bit-identical to an uninterrupted run).
    A finished checkpoint in ``out_dir/<kind>/`` is refused unless ``force``
    (:func:`check_checkpoint_target`); with it, the files of the old model
    (:data:`STALE_WITH_NEW_MODEL`) are removed before the first epoch writes.
    """
    if kind not in MODEL_KINDS:
        raise ConfigError(f"model kind {kind!r} is not one of {', '.join(MODEL_KINDS)}")
    dev = resolve_device(device)
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    check_dataset(states, actions, plant)
    directory = Path(out_dir) / kind
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"--out {out_dir}: {directory} exists and is not a directory")
    check_checkpoint_target(directory, resume, force)

    with deterministic_on(dev):
        windows = prepare_windows(states, actions, config, dev)
        mcfg = KoopmanConfig(
            kind=kind,
            state_dim=plant.state_dim,
            control_dim=plant.control_dim,
            latent_dim=config.latent_dim,
            hidden=config.hidden,
            latent_decay_init=config.latent_decay_init,
        )
        state = new_run_state(mcfg, windows, config, dev)
        run_key = {
            "plant_sha256": plant.file_sha256,
            "kind": kind,
            "data_sha256": data_sha256,
            "config": {k: v for k, v in config.to_dict().items() if k not in ("epochs", "patience")},
        }
        if resume:
            load_resume(directory / RESUME_FILE, run_key, state)
        elif force:
            for name in STALE_WITH_NEW_MODEL:
                (directory / name).unlink(missing_ok=True)
        meta_base = {
            "plant": plant.name,
            "plant_sha256": plant.file_sha256,
            "plant_xml": repo_relative(getattr(plant, "xml_path", "")),
            "data_sha256": data_sha256,
            "data_meta": data_meta or {},
            "n_trajectories": int(states.shape[0]),
            "n_train_windows": int(windows.train_idx.shape[0]),
            "n_val_windows": int(windows.x_val.shape[0]),
            "val_horizon": int(windows.val_h),
            "train_config": config.to_dict(),
            "training_device": device_description(dev),
            "loss": "sum_k MSE(z_k, z_hat_k) * latent_weight + sum_k MSE(x_n,k, x_hat_n,k) * state_weight"
            + (" + MSE(u, g_rho(g_mu(u))) * control_weight" if kind == "proposed" else ""),
        }
        run_epochs(state, windows, config, directory, run_key, meta_base, progress, on_epoch,
                   desc=f"{plant.name}/{kind}")
        if state.best_state is None:
            raise ConfigError("training produced no finite validation error; nothing was saved")
        best_model = KoopmanModel(mcfg, windows.mean, windows.std)
        best_model.load_state_dict(state.best_state)
        best_model.eval()
        _, mse_curve, err_curve = prediction_error_curve(
            best_model, windows.x_val.cpu(), windows.u_val.cpu())
    stopped_early = stopped_by_patience(state, config)
    save_checkpoint(directory, best_model, dict(
        meta_base, best_epoch=state.best_epoch, best_val_error=state.best_val, epochs_run=state.epoch,
        history=state.history, finished=True, val_mse_by_step=mse_curve.tolist(),
        val_error_by_step=err_curve.tolist(), stopped_early=stopped_early,
        train_seconds=state.train_seconds,
    ))
    _plot(directory, state.history, err_curve, kind, plant.name)
    return TrainResult(directory, state.best_epoch, state.best_val, state.epoch, state.history,
                       stopped_early, state.train_seconds)


# ----------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", required=True, help="registered plant name or path to an MJCF file")
    parser.add_argument("--model", required=True, choices=MODEL_KINDS, help="model kind")
    parser.add_argument("--data", default=None, help="dataset .npz (default: collect with the preset)")
    parser.add_argument("--out", required=True, help="output folder; the checkpoint goes to OUT/<model>/")
    parser.add_argument("--preset", default="quick", choices=sorted(PRESETS), help="training preset")
    parser.add_argument("--horizon", type=int, default=None, help="prediction horizon N_p of the loss")
    parser.add_argument("--epochs", type=int, default=None, help="maximum epochs")
    parser.add_argument("--seed", type=int, default=None, help="seed (init, split, shuffling)")
    parser.add_argument("--corner-fraction", type=float, default=None,
                        help="collection only (no --data): share of trajectories with actions uniform "
                             "over the whole input box, corners included (default 0: the default draws)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted run in OUT/<model>/")
    parser.add_argument("--force", action="store_true",
                        help="replace a finished checkpoint in OUT/<model>/ (its error model and error figure, "
                             "which belong to the old model, are removed); without it a finished one is refused")
    parser.add_argument("--device", default="auto", choices=DEVICES,
                        help="auto: CUDA when torch sees it, else the CPU (default auto)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: the cores this process may use, "
                             f"{available_cores()} here); the CPU result bits depend on this number")
    parser.add_argument("--save-data", default=None, help="also write the collected dataset to this .npz")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--accept-out-of-range", action="store_true",
                        help="train on data whose actions lie outside the plant's control range (default: "
                             "refused, naming how many)")
    parser.add_argument("--strict", action="store_true",
                        help="refuse data with NaN/Inf windows (default: drop them and say how many)")


def repo_relative(path: str | os.PathLike[str]) -> str:
    """``path`` relative to the repository (``models/cartpole.xml``) where it lies inside
    it, else as given: a checkpoint records no machine's absolute path for a shipped plant."""
    from wncs_mj import REPO_ROOT

    if not str(path):
        return ""
    p = Path(path)
    try:
        return p.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(p)


STALE_WITH_NEW_MODEL: tuple[str, ...] = ("error_model.json", "error_fit.png")
"""What a checkpoint folder holds that belongs to one model.pt: removed when ``--force``
retrains it (``wncs fit-error`` writes them anew for the new model)."""


def check_checkpoint_target(directory: Path, resume: bool, force: bool) -> None:
    """Refuse to train into a finished checkpoint unless ``force`` (or ``resume``).

    Raises:
        ConfigError: ``directory`` holds a finished checkpoint (one line naming it, its
            held-out error and the two ways on), or both ``resume`` and ``force``.
    """
    if resume and force:
        raise ConfigError("--resume and --force together: accepted one (--resume continues the run, "
                          "--force starts it again over a finished checkpoint)")
    meta_path = directory / META_FILE
    if resume or force or not meta_path.is_file():
        return
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return  # not a readable checkpoint: the run replaces it as before
    if isinstance(meta, dict) and meta.get("finished"):
        raise ConfigError(f"{directory} holds a finished checkpoint (best epoch {meta.get('best_epoch')}, held-out "
                          f"error {meta.get('best_val_error', float('nan')):.4g}): accepted --force to replace it "
                          "(its error model goes with it), or another --out")


def _positive(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise ConfigError(f"{name}={value}: must be a positive integer")


LOCK_FILE = ".train-{model}.lock"
"""``OUT/.train-<model>.lock``: held while ``wncs train`` writes ``OUT/<model>/``."""


def run(args: argparse.Namespace) -> int:
    """Entry point of ``wncs train``: holds :data:`LOCK_FILE` in ``--out`` (a second
    ``wncs train`` of the same model into that folder is refused in one line)."""
    from wncs_mj.atomic import exclusive_lock

    check_output_path("--out", Path(args.out) / args.model, directory=True)
    out = Path(args.out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with exclusive_lock(out / LOCK_FILE.format(model=args.model),
                            f"--out {str(out)!r}: another wncs train of {args.model} is writing there"):
            return _run(args)
    finally:
        if created and not any(out.iterdir()):  # refused before writing: leave no folder
            out.rmdir()


def _run(args: argparse.Namespace) -> int:
    from wncs_mj.plants import load_plant

    _positive("--horizon", args.horizon)
    _positive("--epochs", args.epochs)
    _positive("--threads", args.threads)
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed={args.seed}: must be >= 0")
    check_output_path("--out", Path(args.out) / args.model, directory=True)
    check_checkpoint_target(Path(args.out) / args.model, args.resume, getattr(args, "force", False))
    if args.save_data:
        check_output_path("--save-data", args.save_data, suffix=".npz", create_parents=False)
    check_plant_spec("--plant", args.plant)
    device = resolve_device(args.device)
    plant = load_plant(args.plant)
    config = preset(args.preset, plant.name, horizon=args.horizon, epochs=args.epochs, seed=args.seed,
                    corner_fraction=args.corner_fraction)
    if args.data is not None and config.corner_fraction > 0.0:
        raise ConfigError(f"--corner-fraction {config.corner_fraction} applies to collection only; "
                          f"accepted with --data: none (collect with wncs collect --corner-fraction)")
    if args.data is None:
        from wncs_apps.training.collect import CollectConfig, collect_bytes

        cc = CollectConfig(n_trajectories=config.n_trajectories, n_steps=config.n_steps,
                           corner_fraction=config.corner_fraction)
        check_fits_in_memory(
            f"preset {args.preset}: {config.n_trajectories} trajectories x {config.n_steps} steps "
            f"(collected, plus float32 training copies)",
            collect_bytes(cc, plant) + dataset_bytes(config.n_trajectories, config.n_steps,
                                                     plant.state_dim, plant.control_dim) // 2)
    torch.set_num_threads(args.threads if args.threads is not None else available_cores())
    if args.data is not None:
        from wncs_apps.training.collect import load_dataset

        ds = load_dataset(args.data, plant=plant)
        data_sha = sha256_file(args.data)
    else:
        from wncs_apps.training.collect import collect

        ds = collect(plant, config.n_trajectories, config.n_steps, config.collect_seed, progress=not args.no_progress,
                     corner_fraction=config.corner_fraction)
        data_sha = dataset_sha256(ds.states, ds.actions)
        if args.save_data:
            from wncs_apps.training.collect import save_dataset

            save_dataset(args.save_data, ds)
    check_data_range(ds.states, ds.actions, plant, getattr(args, "accept_out_of_range", False),
                     args.data or "the collected data")
    meta = ds.meta if isinstance(ds.meta, dict) else json.loads(ds.meta)
    dropped, total = dropped_windows(ds.states, ds.actions, config.horizon)
    if dropped:
        line = (f"{dropped} of {total} training windows of {config.horizon} steps hold NaN/Inf data "
                f"({args.data or 'the collected data'})")
        if getattr(args, "strict", False):
            raise DatasetError(f"--strict: {line}; accepted is data without NaN/Inf, or drop --strict "
                               "to train on the finite windows")
        print(f"{line}: dropped", file=sys.stderr)
    res = train(plant, args.model, config, args.out, ds.states, ds.actions, data_sha, meta,
                resume=args.resume, progress=not args.no_progress, device=device,
                force=getattr(args, "force", False))
    print(f"{plant.name}/{args.model}: best epoch {res.best_epoch}/{res.epochs_run}, "
          f"held-out state MSE {res.best_val:.4g} on {device.type} ({torch.get_num_threads()} CPU threads) "
          f"-> {res.directory}")
    if not res.stopped_early:
        print(f"{plant.name}/{args.model}: stopped at the epoch cap {res.epochs_run} before patience "
              f"({config.patience} epochs without improvement) ran out, best epoch {res.best_epoch}: "
              f"it may still be improving; raise --epochs")
    return 0
