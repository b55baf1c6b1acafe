"""Fig. poly_error_vs_real_error: degree selection of the prediction-error polynomial,
and the real against the approximated prediction error for AoI beta = 5, 10, 15, 20.

Paper Sec. V-B-1: degrees 1, 2, 3 are compared by E - E_hat over AoI 1..30 on the
double pendulum; degree 2 is "the most accurate" and is used. Here: fresh samples from
``training.fit_error.sample_prediction_errors`` with the shipped checkpoint's
controller (open-loop prediction under the planned actions against MuJoCo), the
held-out RMSE of each degree (``fit_error_model`` on the fresh samples), and the
shipped error model's E_hat beside the measured E at the chosen AoI values.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from eval.experiments import base
from wncs_mj.control.registry import METHODS

NAME = "poly_error_vs_real_error"
TITLE = "Prediction-error polynomial: degree selection and real vs approximated error"


@dataclass(frozen=True)
class Config:
    """Attributes:
        plant: plant of the checkpoint (the paper: "double pendulum").
        method: whose controller/checkpoint is sampled (``proposed``; ``oracle`` for
            checkpoint-free tests).
        samples: number of fresh (||x||, beta, E) samples (paper: 1e5).
        max_beta: largest AoI sampled (paper: 30).
        betas: AoI values of the real-vs-approximated panels.
        degrees: polynomial degrees compared on held-out samples.
        holdout_fraction: share of the samples held out for the degree comparison.
        nc: planning horizon passed to the controller factory.
        seed: root seed of the sampling and the split.
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: the shipped
            ``checkpoints/``).
    """

    plant: str = "double_pendulum_cubic"
    method: str = "proposed"
    samples: int = 100_000
    max_beta: int = 30
    betas: tuple[int, ...] = (5, 10, 15, 20)
    degrees: tuple[int, ...] = (1, 2, 3)
    holdout_fraction: float = 0.2
    nc: int = 10
    seed: int = 0
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_choice("method", self.method, METHODS)
        base.check_positive_int("samples", self.samples, 10)
        base.check_positive_int("max_beta", self.max_beta, 1)
        base.check_positive_int("nc", self.nc, 1)
        base.check_positive_int("seed", self.seed, 0)
        base.check_nonempty_tuple("betas", self.betas)
        for b in self.betas:
            if isinstance(b, bool) or not isinstance(b, int) or not 2 <= b <= self.max_beta:
                raise base.ConfigError(f"betas entry {b!r}: accepted integers in 2..max_beta={self.max_beta} (AoI 1 is a delivered state, error 0)")
        base.check_nonempty_tuple("degrees", self.degrees)
        for d in self.degrees:
            base.check_choice("degrees entry", d, (1, 2, 3))
        base.check_finite("holdout_fraction", self.holdout_fraction, 0.0, 0.9, low_open=True)


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    return [config.plant], [config.method], base.root_path(config.checkpoints_root)


def _as_arrays(samples: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_norm, beta, error) from what ``sample_prediction_errors`` returns."""
    if isinstance(samples, dict):
        return (np.asarray(samples["x_norm"], float), np.asarray(samples["beta"], float),
                np.asarray(samples["error"], float))
    if hasattr(samples, "x_norm"):
        return (np.asarray(samples.x_norm, float), np.asarray(samples.beta, float),
                np.asarray(samples.error, float))
    x_norm, beta, error = samples[:3]
    return np.asarray(x_norm, float), np.asarray(beta, float), np.asarray(error, float)


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sample, compare degrees, write the CSVs and the figure (see module docstring)."""
    from training.fit_error import sample_prediction_errors
    from wncs_mj.control.base import build_controller
    from wncs_mj.koopman.error_model import fit_error_model
    from wncs_mj.plants import load_plant

    plant = load_plant(config.plant)
    rng = np.random.default_rng(config.seed)
    controller = build_controller(config.method, plant,
                                  base.plant_checkpoints_or_default(config.checkpoints_root, config.plant),
                                  config.nc, rng)
    shipped = controller.error_model
    x_norm, beta, error = _as_arrays(
        sample_prediction_errors(controller, plant, config.samples, config.max_beta, rng,
                                 progress=progress))
    ok = np.isfinite(x_norm) & np.isfinite(beta) & np.isfinite(error)
    x_norm, beta, error = x_norm[ok], beta[ok], error[ok]
    refit = fit_error_model(x_norm, beta, error, degrees=config.degrees,
                            rng=np.random.default_rng(config.seed + 1),
                            holdout_fraction=config.holdout_fraction)

    res = base.new_result(NAME, TITLE, config)
    deg_rows = [{"degree": int(d), "holdout_rmse": float(refit.holdout_rmse[d]),
                 "holdout_r2": float(refit.holdout_r2[d])} for d in sorted(refit.holdout_rmse)]
    approx_all = np.asarray(shipped.predict(x_norm, beta), float)
    rows: list[base.Row] = []
    per_beta: dict[int, dict[str, float]] = {}
    for b in config.betas:
        sel = np.rint(beta) == b
        if not sel.any():
            continue
        approx = approx_all[sel]
        for xn, real, ap in zip(x_norm[sel], error[sel], approx):
            rows.append({"beta": int(b), "x_norm": float(xn), "real_error": float(real),
                         "approx_error": float(ap)})
        per_beta[b] = {"real_mean": float(error[sel].mean()), "approx_mean": float(approx.mean()),
                       "abs_diff_mean": float(np.abs(error[sel] - approx).mean()), "n": int(sel.sum())}
    if not rows:
        raise base.ConfigError(f"betas={config.betas}: no samples drawn at these AoI values; "
                               f"increase samples={config.samples}")
    res.tables = {NAME: rows, "degrees": deg_rows}

    best = min(refit.holdout_rmse, key=refit.holdout_rmse.get)
    s = res.summary
    s["chosen_degree"] = int(refit.degree)
    s["best_holdout_degree"] = int(best)
    s["shipped_degree"] = int(getattr(shipped, "degree", -1))
    for d, v in refit.holdout_rmse.items():
        s[f"degree={d}/holdout_rmse"] = float(v)
    for b, v in per_beta.items():
        for k, val in v.items():
            s[f"beta={b}/{k}"] = val
    s["samples"] = int(x_norm.size)
    overall = float(np.mean(np.abs(error - approx_all)))
    s["mean_abs_diff"] = overall
    s["mean_real_error"] = float(error.mean())

    rmse = refit.holdout_rmse
    if 2 in rmse:
        rel = (rmse[2] - min(rmse.values())) / max(min(rmse.values()), 1e-300)
        if best == 2:
            res.verdicts.append(f"holds: degree 2 has the lowest held-out RMSE ({base.fmt(rmse[2])}; "
                                + ", ".join(f"degree {d}: {base.fmt(v)}" for d, v in sorted(rmse.items())) + ").")
        else:
            res.verdicts.append(
                f"does not hold: degree {best} has the lowest held-out RMSE ({base.fmt(rmse[best])}), "
                f"degree 2 is {100 * rel:.1f}% worse ({base.fmt(rmse[2])}); fit_error_model keeps the "
                f"lowest degree within 1% of the best, here degree {refit.degree}.")
    real_means = [per_beta[b]["real_mean"] for b in sorted(per_beta)]
    if base.monotone(real_means):
        res.verdicts.append("holds: the mean real prediction error grows with AoI ("
                            + ", ".join(f"beta={b}: {base.fmt(per_beta[b]['real_mean'])}" for b in sorted(per_beta)) + ").")
    else:
        res.verdicts.append("does not hold: the mean real prediction error does not grow monotonically "
                            "with AoI (" + ", ".join(f"beta={b}: {base.fmt(per_beta[b]['real_mean'])}"
                                                     for b in sorted(per_beta)) + ").")
    ratio = overall / max(float(error.mean()), 1e-300)
    word = "holds" if ratio < 0.25 else "does not hold"
    res.verdicts.append(f"{word}: the shipped model's mean |E - E_hat| is {base.fmt(overall)}, "
                        f"{100 * ratio:.0f}% of the mean error {base.fmt(float(error.mean()))} "
                        "(we call 'significantly low' below 25%).")
    res.notes.append(f"{x_norm.size} fresh samples, AoI 1..{config.max_beta}, {config.method} controller on "
                     f"{config.plant}; E_hat is the shipped error model (degree {s['shipped_degree']}).")

    n_panels = len(per_beta) + 1
    fig, axes = plt.subplots(1, n_panels, layout="constrained", figsize=(3.2 * n_panels, 3.2))
    ax0 = axes[0]
    ax0.bar([str(r["degree"]) for r in deg_rows], [r["holdout_rmse"] for r in deg_rows], color="C0")
    ax0.set_xlabel("polynomial degree")
    ax0.set_ylabel("held-out RMSE of E_hat")
    ax0.set_title("degree selection")
    for ax, b in zip(axes[1:], sorted(per_beta)):
        sel = np.rint(beta) == b
        order = np.argsort(x_norm[sel])
        ax.scatter(x_norm[sel], error[sel], s=4, alpha=0.5, label="real E")
        ax.plot(x_norm[sel][order], approx_all[sel][order], color="C3", label="approx. E_hat")
        ax.set_title(f"AoI beta = {b}")
        ax.set_xlabel("||x_last||")
    axes[1].set_ylabel("prediction error ||x_hat - x||")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"{config.plant}, {config.method}")
    return base.finish(res, out_dir, {NAME: fig})
