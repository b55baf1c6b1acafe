"""``wncs fit-error``: fit the polynomial prediction-error model E_hat(||x_last||, beta).

    wncs fit-error --checkpoint checkpoints/double_pendulum_tanh/proposed [--samples 100000] [--max-beta 30]

Sampling (paper Sec. V-A, "10^5 prediction error values ... beta limited to 30"): draw
ceil(n / max_beta) states x_last from the plant's initial-state sampler; the controller
plans max_beta - 1 actions from x_last (reset at x_last, then ``plan``); the controller's own
open-loop belief under those actions (``advance`` without delivered states) gives x_hat,
MuJoCo (``plant.rollout``) the true x under the same actions; each trajectory gives one
sample E = ||x_hat_k - x_k|| after every k = 1..max_beta - 1 prediction steps, labelled with
the AoI of that belief, beta = k + 1 (the paper's beta_t = 1 + (1 - a_t) beta_{t-1}: beta = 1
is a delivered state, whose error is 0), so the loop's query E_hat(||x_last||, beta_t) with
beta_t = beta_{t-1} + 1 for a skipped step is the paper's constraint, no step off. Samples whose true rollout is
non-finite are dropped (counted). The polynomial of degree 1, 2 or 3 with the least
held-out error is kept (``wncs_mj.koopman.error_model.fit_error_model``) and written to
``error_model.json`` in the checkpoint directory, with a figure ``error_fit.png``
comparing the real and the approximated error for beta = 5, 10, 15, 20 (the paper's
figure poly_error_vs_real_error).

``sample_prediction_errors`` uses only the controller interface, so the oracle
controller's error model is fitted the same way.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.koopman.checkpoint import ERROR_MODEL_FILE, atomic_savefig, atomic_write_json, read_meta
from wncs_mj.koopman.error_model import PredictionErrorModel, fit_error_model

FIGURE_FILE = "error_fit.png"
FIGURE_BETAS: tuple[int, ...] = (5, 10, 15, 20)


def sample_prediction_errors(
    controller: Any,
    plant: Any,
    n: int,
    max_beta: int,
    rng: np.random.Generator,
    chunk: int = 5000,
    progress: bool = False,
    with_saturation: bool = False,
) -> tuple[np.ndarray, ...]:
    """Draw ``n`` prediction-error samples for ``controller`` on ``plant``.

    Args:
        controller: implements reset / observe / plan / advance (docs/interfaces.md).
        plant: the plant (sample_initial_states, rollout).
        n: number of samples (>= 1); max_beta: largest AoI (>= 2; max_beta - 1 prediction steps).
        rng: the generator of the initial states; same seed -> same samples.
        chunk: simulations per batch.
        with_saturation: also return ``saturated`` (M,) bool: every planned action
            component sat at ``plant.control_low/high`` or at the monotone branch's
            limits ``plant.monotone_control_low/high`` over all beta - 1 prediction
            steps (the whole window driven by the same bang input).

    From ceil(n / (max_beta - 1)) states x_last, each trajectory gives one sample per
    AoI beta = 2..max_beta (after beta - 1 prediction steps), so M >= n before dropping.

    Returns:
        (x_norm (M,), beta (M,), error (M,)): ||x_last - x0|| (x0 = 0 for the shipped
        plants, so this is the paper's ||x_last||), the AoI beta in 2..max_beta, and
        ||x_hat - x|| after beta - 1 prediction steps; samples with a non-finite true state
        are dropped; with ``with_saturation`` a fourth array ``saturated`` (M,) bool.
    """
    from tqdm import tqdm

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n={n!r}: the number of samples must be a positive integer")
    if isinstance(max_beta, bool) or not isinstance(max_beta, (int, np.integer)) or max_beta < 2:
        raise ConfigError(f"max_beta={max_beta!r}: the largest AoI must be an integer >= 2")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng={rng!r}: expected a numpy.random.Generator")
    max_beta = int(max_beta)
    steps = max_beta - 1
    n_traj = -(-int(n) // steps)
    x_last = plant.sample_initial_states(rng, n_traj)
    D = plant.state_dim
    err = np.empty((n_traj, steps))
    sat = np.zeros((n_traj, steps), dtype=bool)
    # the limits a plan can sit at: the admissible range, and the monotone branch of h
    # (where a controller clips to it)
    limits = [(np.asarray(getattr(plant, f"{k}_low"), float), np.asarray(getattr(plant, f"{k}_high"), float))
              for k in ("control", "monotone_control") if hasattr(plant, f"{k}_low")]
    with tqdm(total=n_traj, desc="prediction errors", unit="traj", disable=not progress) as bar:
        for s in range(0, n_traj, chunk):
            xs = x_last[s : s + chunk]
            m = xs.shape[0]
            controller.reset(xs)
            u = np.asarray(controller.plan(steps), dtype=np.float64)  # (m, steps, D')
            x_hat = np.empty((m, steps, D))
            none = np.zeros(m, dtype=bool)
            for k in range(steps):
                controller.advance(u[:, k])
                x_hat[:, k] = controller.observe(xs, none)
            x_true = plant.rollout(xs, u)[:, 1:]
            at_limit = np.all(np.any([(np.abs(u - lo) <= 1e-9 * np.maximum(hi - lo, 1.0))
                                      | (np.abs(u - hi) <= 1e-9 * np.maximum(hi - lo, 1.0))
                                      for lo, hi in limits], axis=0), axis=2)  # (m, steps)
            sat[s : s + m] = np.logical_and.accumulate(at_limit, axis=1)
            with np.errstate(invalid="ignore", over="ignore"):
                err[s : s + m] = np.linalg.norm(x_hat - x_true, axis=2)
            bar.update(m)
    x_norm = np.repeat(np.linalg.norm(x_last - plant.target_state, axis=1), steps)
    beta = np.tile(np.arange(2, max_beta + 1, dtype=np.float64), n_traj)
    err = err.reshape(-1)
    keep = np.isfinite(err) & np.isfinite(x_norm)
    if with_saturation:
        return x_norm[keep], beta[keep], err[keep], sat.reshape(-1)[keep]
    return x_norm[keep], beta[keep], err[keep]


def plot_error_fit(
    path: Path, model: PredictionErrorModel, x_norm: np.ndarray, beta: np.ndarray, error: np.ndarray, title: str
) -> None:
    """Real vs approximated error against ||x_last|| for beta in FIGURE_BETAS (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(FIGURE_BETAS), figsize=(14, 3.4), sharey=True)
    r_grid = np.linspace(float(x_norm.min()), float(x_norm.max()), 100) if x_norm.size else np.zeros(1)
    for ax, b in zip(axes, FIGURE_BETAS):
        sel = beta == b
        ax.scatter(x_norm[sel], error[sel], s=4, alpha=0.4, label="real E")
        ax.plot(r_grid, model.predict(r_grid, np.full_like(r_grid, b)), "r", lw=2,
                label=f"approx. (degree {model.degree})")
        ax.set_title(f"AoI beta = {b}")
        ax.set_xlabel("||x_last||")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("prediction error ||x_hat - x||")
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)


def fit_and_store(
    checkpoint: str | Path,
    plant: Any,
    controller: Any,
    samples: int,
    max_beta: int,
    seed: int,
    progress: bool = True,
) -> PredictionErrorModel:
    """Sample, fit (degrees 1-3), write ``error_model.json`` + ``error_fit.png``; return the model."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    x_norm, beta, error = sample_prediction_errors(controller, plant, samples, max_beta, rng, progress=progress)
    if x_norm.size < 20:
        raise ConfigError(
            f"only {x_norm.size} of {samples} prediction-error samples were finite; "
            "the model's planned actions make the plant diverge"
        )
    model = fit_error_model(x_norm, beta, error, degrees=(1, 2, 3), rng=rng, holdout_fraction=0.2)
    checkpoint = Path(checkpoint)
    atomic_write_json(checkpoint / ERROR_MODEL_FILE, {
        "model": model.to_dict(),
        "controller": getattr(controller, "name", type(controller).__name__),
        "samples_requested": int(samples),
        "samples_finite": int(x_norm.size),
        "max_beta": int(max_beta),
        "seed": int(seed),
        "x_last_sampler": "plant.sample_initial_states",
        "error": "||x_hat - x|| at AoI beta, i.e. after beta - 1 steps of open-loop prediction under the planned actions",
        "error_mean": float(np.mean(error)),
        "error_max": float(np.max(error)),
        "seconds": time.perf_counter() - t0,
    })
    plot_error_fit(checkpoint / FIGURE_FILE, model, x_norm, beta, error,
                   f"{plant.name} / {getattr(controller, 'name', '')}: real vs polynomial error "
                   f"(degree {model.degree})")
    return model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint directory (e.g. checkpoints/<plant>/<model>)")
    parser.add_argument("--samples", type=int, default=100_000, help="prediction-error samples (paper 1e5)")
    parser.add_argument("--max-beta", type=int, default=30, help="largest AoI beta (paper 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampling and the held-out split")
    parser.add_argument("--plant", default=None, help="plant name or MJCF path (default: the one in meta.json)")
    parser.add_argument("--nc", type=int, default=10, help="planning horizon N_c of the controller")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import torch

    from wncs_mj.control.koopman_lqr import KoopmanLQRController
    from wncs_mj.plants import load_plant, registered_plants

    for name in ("samples", "max_beta", "nc", "threads"):
        v = getattr(args, name)
        if v < 1:
            raise ConfigError(f"--{name.replace('_', '-')}={v}: must be a positive integer")
    if args.seed < 0:
        raise ConfigError(f"--seed={args.seed}: must be >= 0")
    torch.set_num_threads(args.threads)
    meta = read_meta(args.checkpoint)
    if args.plant:
        spec = args.plant
    elif meta["plant"] in registered_plants():
        spec = meta["plant"]
    else:  # a user's own MJCF: the path it was trained from
        spec = meta.get("plant_xml") or meta["plant"]
    plant = load_plant(spec)
    controller = KoopmanLQRController.from_checkpoint(args.checkpoint, plant, nc=args.nc, require_error_model=False)
    model = fit_and_store(args.checkpoint, plant, controller, args.samples, args.max_beta, args.seed,
                          progress=not args.no_progress)
    rmse = ", ".join(f"deg {d}: {v:.3g}" for d, v in sorted(model.holdout_rmse.items()))
    print(f"{plant.name}/{controller.name}: chose degree {model.degree} (held-out RMSE {rmse}) -> "
          f"{Path(args.checkpoint) / ERROR_MODEL_FILE}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps({"usage": "wncs fit-error --checkpoint DIR"}))
