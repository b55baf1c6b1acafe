"""``wncs fit-error``: fit the polynomial prediction-error model E_hat(||x_last||, beta).

    wncs fit-error --checkpoint checkpoints/double_pendulum_tanh/proposed [--samples 100000] [--max-beta 30]

Sampling (paper Sec. V-A, "10^5 prediction error values ... beta limited to 30"):
``wncs_mj.koopman.error_model.sample_prediction_errors`` draws ceil(n / (max_beta - 1))
states x_last by the rule of ``ErrorSamplingConfig`` (half in the initial-state box, half
out to the divergence bound with a log-uniform scale from 1e-4 of the bound), plans
max_beta - 1 actions from each and compares the controller's open-loop belief with MuJoCo
under the same actions; each trajectory gives one sample E = ||x_hat - x|| per AoI
beta = 2..max_beta (the paper's beta_t = 1 + (1 - a_t) beta_{t-1}: beta = 1 is a delivered
state, whose error is 0), so the loop's query E_hat(||x_last||, beta_{t-1} + 1) is the
paper's constraint, no step off. Samples whose true rollout is non-finite are dropped
(counted). ``fit_error_model`` fits degrees 1, 2, 3 by least squares constrained (cvxpy,
Clarabel) to be non-decreasing in ||x|| and beta over the fitted range, keeps the degree
with the least held-out (relative-weighted) error, and carries the edge value beyond the
range; the model, its fitted range and the sampling rule are written to
``error_model.json`` in the checkpoint directory, with a figure ``error_fit.png``
comparing the real and the approximated error for beta = 5, 10, 15, 20 (the paper's
figure poly_error_vs_real_error), log ||x_last|| axis.

The planned actions are the controller's as the loop will run it: ``--clip``, ``--decode``
and ``--feedforward`` (defaults: the loop's, ``range``, ``network``, ``equilibrium``) are recorded in
``error_model.json`` as ``controller_settings``, and ``wncs evaluate`` says when it serves
a model under other settings. (Before these options the fit clipped to the monotone
branch, knowledge of h the paper's methods lack; such files read as ``clip: monotone``.)
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from wncs_mj.control.base import clip_limits
from wncs_mj.errors import ConfigError
from wncs_mj.loop.config import CLIP_CHOICES, DECODE_CHOICES, FEEDFORWARDS, EvaluationConfig
from wncs_mj.plants import Plant, load_plant, registered_plants
from wncs_mj.validation import check_fits_in_memory, check_output_path, check_plant_spec
from wncs_mj.koopman.checkpoint import ERROR_MODEL_FILE, atomic_savefig, atomic_write_json, read_meta
from wncs_mj.koopman.error_model import (
    WEIGHTINGS,
    ErrorSamplingConfig,
    PredictionErrorModel,
    fit_error_model,
    sample_prediction_errors,
)

FIGURE_FILE = "error_fit.png"
FIGURE_BETAS: tuple[int, ...] = (5, 10, 15, 20)


def sample_bytes(n: int, max_beta: int, state_dim: int = 8, chunk: int = 5000) -> int:
    """Peak bytes of :func:`wncs_mj.koopman.error_model.sample_prediction_errors`: about eight float64 arrays of the
    M = ceil(n / (max_beta - 1)) (max_beta - 1) samples (errors, norms, AoI, the finite
    mask and the filtered copies) plus the initial states and one chunk's beliefs."""
    steps = max(int(max_beta) - 1, 1)
    n_traj = -(-int(n) // steps)
    return 8 * (8 * n_traj * steps + n_traj * state_dim + 2 * min(chunk, n_traj) * steps * state_dim)


def plot_error_fit(
    path: Path, model: PredictionErrorModel, x_norm: np.ndarray, beta: np.ndarray, error: np.ndarray, title: str
) -> None:
    """Real vs approximated error against ||x_last|| for beta in FIGURE_BETAS (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(FIGURE_BETAS), figsize=(14, 3.4), sharey=True)
    lo = float(np.min(x_norm[x_norm > 0])) if np.any(x_norm > 0) else 1e-6
    hi = max(float(np.max(x_norm)), lo * 10) if x_norm.size else 1.0
    r_grid = np.geomspace(lo, 2 * hi, 200)  # out to twice the sampled range: the edge value carried
    for ax, b in zip(axes, FIGURE_BETAS):
        sel = beta == b
        ax.scatter(x_norm[sel], error[sel], s=4, alpha=0.4, label="real E")
        ax.plot(r_grid, model.predict(r_grid, np.full_like(r_grid, b)), "r", lw=2,
                label=f"approx. (degree {model.degree})")
        ax.set_title(f"AoI beta = {b}")
        ax.set_xlabel("||x_last||")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("prediction error ||x_hat - x||")
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)


MIN_X_LAST_STATES = 20
"""Fewest last-delivered states x_last a fit may rest on: its fitted range in ||x|| is
the span of their norms, so one or a few would claim a range the data does not hold."""


def fit_and_store(
    checkpoint: str | Path,
    plant: Any,
    controller: Any,
    samples: int,
    max_beta: int,
    seed: int,
    progress: bool = True,
    sampling: ErrorSamplingConfig = ErrorSamplingConfig(),
    weighting: str = "relative",
    controller_settings: dict[str, Any] | None = None,
) -> PredictionErrorModel:
    """Sample, fit (degrees 1-3), write ``error_model.json`` + ``error_fit.png``; return the model.

    ``sampling``: how x_last is drawn; ``weighting``: "relative" or "plain"
    (``wncs_mj.koopman.error_model``); ``controller_settings``: the loop settings
    ``controller`` was built with (clip, decode, feedforward, nc), recorded as ``controller_settings``
    so the loop can say when it serves the model under others
    (:func:`wncs_mj.control.koopman_lqr.error_model_settings`).
    """
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    x_norm, beta, error = sample_prediction_errors(controller, plant, samples, max_beta, rng, progress=progress,
                                                   sampling=sampling)
    if x_norm.size < 20:
        raise ConfigError(
            f"only {x_norm.size} of {samples} prediction-error samples were finite; "
            "the model's planned actions make the plant diverge"
        )
    model = fit_error_model(x_norm, beta, error, degrees=(1, 2, 3), rng=rng, holdout_fraction=0.2,
                            weighting=weighting)
    checkpoint = Path(checkpoint)
    atomic_write_json(checkpoint / ERROR_MODEL_FILE, {
        "model": model.to_dict(),
        "controller": getattr(controller, "name", type(controller).__name__),
        # the model.pt it was fitted for: a retrained model beside it is refused, not served
        **({"model_sha256": controller.checkpoint_sha256}
           if getattr(controller, "checkpoint_sha256", None) else {}),
        **({"controller_settings": dict(controller_settings)} if controller_settings else {}),
        "samples_requested": int(samples),
        "samples_finite": int(x_norm.size),
        "max_beta": int(max_beta),
        "seed": int(seed),
        "x_last_sampling": sampling.to_dict(),
        "x_norm_sampled": [float(np.min(x_norm)), float(np.max(x_norm))],
        "fitted_range": {"x_norm": list(model.x_norm_range), "beta": list(model.beta_range),
                         "beyond": "edge value carried upward"},
        "fit": "constrained least squares (cvxpy, Clarabel): dE/dr >= 0, dE/dbeta >= 0 on a grid "
               "over the fitted range",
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
    parser.add_argument("--box-share", type=float, default=ErrorSamplingConfig.box_share,
                        help="share of x_last drawn in the initial-state box (the rest out to the divergence bound)")
    parser.add_argument("--scale-min", type=float, default=ErrorSamplingConfig.scale_min,
                        help="smallest log-uniform scale of x_last relative to the divergence bound")
    parser.add_argument("--fit-weighting", "--weighting", dest="weighting", choices=WEIGHTINGS, default="relative",
                        help="least-squares weights: relative (each sample by 1 / its ||x|| bin's mean squared "
                             "error, the default: the fit follows the small errors near the target as well as "
                             "the large ones near the bound) or plain (the paper's unweighted least squares); "
                             "recorded in error_model.json (--weighting: the old spelling)")
    parser.add_argument("--plant", default=None, help="plant name or MJCF path (default: the one in meta.json)")
    parser.add_argument("--nc", type=int, default=10, help="planning horizon N_c of the controller")
    parser.add_argument("--clip", choices=CLIP_CHOICES, default=EvaluationConfig.clip,
                        help="what the controller clips its planned u to while sampling: the loop's --clip "
                             "the model will serve (default %(default)s, the loop's default; monotone uses "
                             "knowledge of h none of the paper's methods has)")
    parser.add_argument("--decode", choices=DECODE_CHOICES, default=EvaluationConfig.decode,
                        help="how the controller decodes its latent control while sampling: the loop's "
                             "--decode the model will serve (default %(default)s)")
    parser.add_argument("--feedforward", choices=FEEDFORWARDS, default=EvaluationConfig.feedforward,
                        help="the latent LQR's feed-forward while sampling: the loop's --feedforward the "
                             "model will serve (default %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def plant_of_checkpoint(meta: dict, spec: str | os.PathLike[str] | None = None) -> Plant:
    """The plant a checkpoint was trained on: the MJCF file it was trained from where that
    file is here and still has the recorded identity, else the registered plant of that
    name (shipped checkpoints record another machine's path). A user's file may share a
    registered plant's name (dm_control's ``cartpole.xml``): the identity decides.
    ``spec``: the ``--plant-spec`` side-car to load it with (None: its default).
    """
    from wncs_mj import REPO_ROOT

    xml = meta.get("plant_xml")
    if xml and not Path(xml).is_absolute():  # recorded relative to the repository
        xml = str(REPO_ROOT / xml)
    if xml and Path(xml).is_file():
        plant = load_plant(xml, spec=spec)
        if plant.file_sha256 == meta.get("plant_sha256") or spec is not None:
            return plant
    if meta["plant"] in registered_plants():
        return load_plant(meta["plant"], spec=spec)
    return load_plant(xml or meta["plant"], spec=spec)


def run(args: argparse.Namespace) -> int:
    import torch

    from wncs_mj.control.koopman_lqr import KoopmanLQRController

    for name in ("samples", "max_beta", "nc", "threads"):
        v = getattr(args, name)
        if v < 1:
            raise ConfigError(f"--{name.replace('_', '-')}={v}: must be a positive integer")
    if args.seed < 0:
        raise ConfigError(f"--seed={args.seed}: must be >= 0")
    if Path(args.checkpoint).exists():  # a missing one is read_meta's "no checkpoint" below
        check_output_path("--checkpoint", Path(args.checkpoint) / ERROR_MODEL_FILE, create_parents=False)
    x_lasts = -(-args.samples // max(args.max_beta - 1, 1))
    if args.max_beta < 2 or x_lasts < MIN_X_LAST_STATES:
        raise ConfigError(
            f"--samples {args.samples} with --max-beta {args.max_beta}: {x_lasts} last-delivered state(s) "
            f"x_last, {args.max_beta - 1} AoI values each, cannot span a range of ||x||; accepted "
            f"--max-beta >= 2 and --samples >= {MIN_X_LAST_STATES * max(args.max_beta - 1, 1)} "
            f"({MIN_X_LAST_STATES} x_last states)")
    if args.plant:
        check_plant_spec("--plant", args.plant)
    check_fits_in_memory(f"--samples {args.samples} with --max-beta {args.max_beta} (the sample arrays)",
                         sample_bytes(args.samples, args.max_beta))
    sampling = ErrorSamplingConfig(box_share=args.box_share, scale_min=args.scale_min)
    torch.set_num_threads(args.threads)
    meta = read_meta(args.checkpoint)
    plant = load_plant(args.plant) if args.plant else plant_of_checkpoint(meta, getattr(args, "plant_spec", None))
    controller = KoopmanLQRController.from_checkpoint(args.checkpoint, plant, nc=args.nc, require_error_model=False,
                                                     clip_bounds=clip_limits(plant, args.clip), decode=args.decode,
                                                     feedforward=args.feedforward)
    model = fit_and_store(args.checkpoint, plant, controller, args.samples, args.max_beta, args.seed,
                          progress=not args.no_progress, sampling=sampling, weighting=args.weighting,
                          controller_settings={"clip": args.clip, "decode": args.decode,
                                               "feedforward": args.feedforward, "nc": args.nc})
    rmse = ", ".join(f"deg {d}: {v:.3g}" for d, v in sorted(model.holdout_rmse.items()))
    r2 = ", ".join(f"deg {d}: {model.holdout_r2_weighted[d]:.3g} ({model.weighting}) / "
                   f"{model.holdout_r2[d]:.3g} (plain)" for d in sorted(model.holdout_r2))
    print(f"{plant.name}/{controller.name}: chose degree {model.degree} (held-out RMSE {rmse}; "
          f"held-out R^2 under the fit's weighting / plain squared error {r2}) -> "
          f"{Path(args.checkpoint) / ERROR_MODEL_FILE}")
    return 0


