"""Fig. poly_error_vs_real_error: degree selection of the prediction-error polynomial,
and the real against the approximated prediction error for AoI beta = 5, 10, 15, 20.

Paper Sec. V-B-1: degrees 1, 2, 3 are compared by E - E_hat over AoI 1..30 on the
double pendulum; degree 2 is "the most accurate" and is used. Here: fresh samples from
``wncs_mj.koopman.error_model.sample_prediction_errors`` with the shipped checkpoint's
controller (open-loop prediction under the planned actions against MuJoCo), the
held-out RMSE of each degree (``fit_error_model`` on the fresh samples), and the
shipped error model's E_hat beside the measured E at the chosen AoI values.

The fit's weighting is an open choice (the paper fits by plain least squares; ours weights
each sample by its ||x|| bin's inverse mean squared error by default, so that E_hat
follows the small errors near the target that the scheduler compares with delta as well as
the large ones near the divergence bound): the degree claim and the "significantly low"
claim are judged under each of ``fit_weightings`` on a model refitted on these samples
(the paper's procedure), each verdict labelled by its weighting; the shipped model's
comparison stays beside them as a statement.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base
from wncs_apps.eval.paper_numbers import label_verdict
from wncs_mj.control.registry import METHODS
from wncs_mj.koopman.error_model import WEIGHTINGS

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
        fit_weightings: the error-fit weightings the claims are judged under
            (:data:`wncs_mj.koopman.error_model.WEIGHTINGS`: ``relative``, ours, and
            ``plain``, the paper's least squares); the first is the one the degree table
            and the figure show.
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
    fit_weightings: tuple[str, ...] = WEIGHTINGS

    def __post_init__(self) -> None:
        base.check_choice("method", self.method, METHODS)
        base.check_nonempty_tuple("fit_weightings", self.fit_weightings)
        for w in self.fit_weightings:
            base.check_choice("fit_weightings entry", w, WEIGHTINGS)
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


def _fit_split(x_norm: np.ndarray, beta: np.ndarray, error: np.ndarray, degrees: tuple[int, ...],
               seed: int, holdout_fraction: float, weighting: str = "relative") -> Any:
    """:func:`wncs_mj.koopman.error_model.fit_error_model` on the fit/held-out split drawn
    with ``seed`` under ``weighting`` (one executor task)."""
    from wncs_mj.koopman.error_model import fit_error_model

    return fit_error_model(x_norm, beta, error, degrees=degrees, rng=np.random.default_rng(seed),
                           holdout_fraction=holdout_fraction, weighting=weighting)


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sample, compare degrees, write the CSVs and the figure (see module docstring)."""
    from wncs_mj.control.base import build_controller
    from wncs_mj.koopman.error_model import fit_error_model, sample_prediction_errors
    from wncs_mj.plants import load_plant

    plant = load_plant(config.plant)
    rng = np.random.default_rng(config.seed)
    controller = build_controller(config.method, plant,
                                  base.plant_checkpoints_or_default(config.checkpoints_root, config.plant),
                                  config.nc, rng)
    shipped = controller.error_model
    shipped_error_mean = _fit_time_error_mean(
        base.plant_checkpoints(base.root_path(config.checkpoints_root), config.plant), config.method)
    samples = sample_prediction_errors(controller, plant, config.samples, config.max_beta, rng,
                                       progress=progress, with_saturation=True)
    x_norm, beta, error = _as_arrays(samples)
    saturated = (np.asarray(samples[3], bool) if isinstance(samples, tuple) and len(samples) > 3
                 else np.zeros(x_norm.shape, bool))
    ok = np.isfinite(x_norm) & np.isfinite(beta) & np.isfinite(error)
    x_norm, beta, error, saturated = x_norm[ok], beta[ok], error[ok], saturated[ok]
    # The verdict rests on one split (seed + 1); the spread of the RMSE gap over SPLITS other
    # random splits shows whether a gap of a few percent is more than the split's luck. The
    # fits are independent: through the run's executor (under Ray, on its workers).
    from wncs_apps.eval.executor import LocalExecutor

    executor = cache.executor if cache is not None and cache.executor is not None else LocalExecutor()
    split_seeds = [config.seed + 1] + [config.seed + 100 + i for i in range(SPLITS)]
    fitted = executor.map(_fit_split, [(x_norm, beta, error, tuple(config.degrees), s, config.holdout_fraction, w)
                                       for w in config.fit_weightings for s in split_seeds])
    by_weighting = {w: fitted[i * len(split_seeds):(i + 1) * len(split_seeds)]
                    for i, w in enumerate(config.fit_weightings)}
    refit, *others = by_weighting[config.fit_weightings[0]]
    gaps: dict[int, list[float]] = {int(d): [] for d in refit.holdout_rmse}
    for other in others:
        best_i = min(other.holdout_rmse.values())
        for d, v in other.holdout_rmse.items():
            gaps[int(d)].append(100.0 * (v / best_i - 1.0))
    tolerance = inspect.signature(fit_error_model).parameters["rmse_tolerance"].default

    res = base.new_result(NAME, TITLE, config)
    best_rmse = min(refit.holdout_rmse.values())
    deg_rows = [{"degree": int(d), "holdout_rmse": float(refit.holdout_rmse[d]),
                 "holdout_r2": float(refit.holdout_r2[d]),
                 "holdout_r2_weighted": float(refit.holdout_r2_weighted.get(d, float("nan"))),
                 "holdout_score": float(refit.holdout_score.get(d, float("nan"))),
                 "gap_to_best_pct": 100.0 * (float(refit.holdout_rmse[d]) / best_rmse - 1.0),
                 **figures.percentile_columns("gap_to_best_pct_splits", gaps[int(d)]),
                 "selection_tolerance_pct": 100.0 * float(tolerance)}
                for d in sorted(refit.holdout_rmse)]
    approx_all = np.asarray(shipped.predict(x_norm, beta), float)
    rows: list[base.Row] = []
    per_beta: dict[int, dict[str, float]] = {}
    for b in config.betas:
        sel = np.rint(beta) == b
        if not sel.any():
            continue
        approx = approx_all[sel]
        for xn, real, ap, st in zip(x_norm[sel], error[sel], approx, saturated[sel]):
            rows.append({"beta": int(b), "x_norm": float(xn), "real_error": float(real),
                         "approx_error": float(ap), "plan_saturated": int(st)})
        per_beta[b] = {"real_mean": float(error[sel].mean()), "approx_mean": float(approx.mean()),
                       "abs_diff_mean": float(np.abs(error[sel] - approx).mean()), "n": int(sel.sum()),
                       "plan_saturated_share": float(saturated[sel].mean())}
    if not rows:
        raise base.ConfigError(f"betas={config.betas}: no samples drawn at these AoI values; "
                               f"increase samples={config.samples}")
    beta_rows = group_rows(beta, error, approx_all, saturated, sorted(per_beta),
                           np.asarray(refit.predict(x_norm, beta), float))
    res.tables = {NAME: rows, "degrees": deg_rows, "per_beta": beta_rows}

    best = min(refit.holdout_rmse, key=refit.holdout_rmse.get)
    s = res.summary
    s["chosen_degree"] = int(refit.degree)
    s["best_holdout_degree"] = int(best)
    s["shipped_degree"] = int(getattr(shipped, "degree", -1))
    for d, v in refit.holdout_rmse.items():
        s[f"degree={d}/holdout_rmse"] = float(v)
        s[f"degree={d}/holdout_r2"] = float(refit.holdout_r2[d])
        s[f"degree={d}/holdout_r2_weighted"] = float(refit.holdout_r2_weighted.get(d, float("nan")))
    for b, v in per_beta.items():
        for k, val in v.items():
            s[f"beta={b}/{k}"] = val
    for r in beta_rows:
        if r["group"] != "all":
            for k in ("n", "real_mean", "approx_mean", "abs_diff_mean"):
                s[f"beta={r['beta']}/{r['group']}/{k}"] = r[k]
    s["samples"] = int(x_norm.size)
    overall = float(np.mean(np.abs(error - approx_all)))
    s["mean_abs_diff"] = overall
    s["mean_real_error"] = float(error.mean())

    r2_text = ("held-out R^2 under the fit's " + refit.weighting + " weighting / plain squared error: "
               + ", ".join(f"degree {d}: {base.fmt(refit.holdout_r2_weighted.get(d, float('nan')), 3)} / "
                           f"{base.fmt(refit.holdout_r2[d], 3)}" for d in sorted(refit.holdout_r2)))
    fit_rows: list[base.Row] = []
    for w, (fit_w, *_) in by_weighting.items():
        label = f"fit weighting {w}"
        rmse = fit_w.holdout_rmse
        best_w = min(rmse, key=rmse.get)
        r2_w = ("held-out R^2 under the fit's weighting / plain squared error: "
                + ", ".join(f"degree {d}: {base.fmt(fit_w.holdout_r2_weighted.get(d, float('nan')), 3)} / "
                            f"{base.fmt(fit_w.holdout_r2[d], 3)}" for d in sorted(fit_w.holdout_r2)))
        for d in sorted(rmse):
            s[f"{w}/degree={d}/holdout_rmse"] = float(rmse[d])
        if 2 in rmse:
            rel = (rmse[2] - min(rmse.values())) / max(min(rmse.values()), 1e-300)
            if best_w == 2:
                v = (f"holds: degree 2 has the lowest held-out RMSE ({base.fmt(rmse[2])}; "
                     + ", ".join(f"degree {d}: {base.fmt(x)}" for d, x in sorted(rmse.items())) + f"; {r2_w}).")
            else:
                v = (f"does not hold: degree {best_w} has the lowest held-out RMSE ({base.fmt(rmse[best_w])}), "
                     f"degree 2 is {100 * rel:.1f}% worse ({base.fmt(rmse[2])}); fit_error_model keeps the "
                     f"lowest degree within 1% of the best, here degree {fit_w.degree} ({r2_w}).")
            res.verdicts.append(label_verdict(v, label))
        refit_w = np.asarray(fit_w.predict(x_norm, beta), float)
        gaps_w = {}
        for b in sorted(per_beta):
            sel = np.rint(beta) == b
            real, ap = float(error[sel].mean()), float(refit_w[sel].mean())
            gaps_w[b] = abs(real - ap) / max(real, 1e-300)
            fit_rows.append({"fit_weighting": w, "beta": int(b), "degree": int(fit_w.degree), "real_mean": real,
                             "refit_mean": ap, "mean_gap_rel": gaps_w[b]})
            s[f"{w}/beta={b}/mean_gap_rel"] = gaps_w[b]
        worst_w = max(gaps_w.values())
        word = "holds" if worst_w < LOW_DIFFERENCE else "does not hold"
        res.verdicts.append(label_verdict(
            f"{word}: per AoI the mean E_hat of the model fitted on these samples (degree {fit_w.degree}) is "
            f"within {100 * worst_w:.1f}% of the mean real error |E - E_hat| (the paper's figure; we call "
            f"'significantly low' below {100 * LOW_DIFFERENCE:.0f}%): "
            + ", ".join(f"beta={b}: {100 * g:.1f}%" for b, g in gaps_w.items()) + ".", label))
    res.tables["fit_weightings"] = fit_rows
    real_means = [per_beta[b]["real_mean"] for b in sorted(per_beta)]
    if base.monotone(real_means):
        res.verdicts.append("holds: the mean real prediction error grows with AoI ("
                            + ", ".join(f"beta={b}: {base.fmt(per_beta[b]['real_mean'])}" for b in sorted(per_beta)) + ").")
    else:
        res.verdicts.append("does not hold: the mean real prediction error does not grow monotonically "
                            "with AoI (" + ", ".join(f"beta={b}: {base.fmt(per_beta[b]['real_mean'])}"
                                                     for b in sorted(per_beta)) + ").")
    ratio = overall / max(float(error.mean()), 1e-300)
    # The paper's figure: per AoI, the real error beside E_hat; judged on their means there.
    gaps = {b: abs(v["real_mean"] - v["approx_mean"]) / max(v["real_mean"], 1e-300)
            for b, v in sorted(per_beta.items())}
    worst = max(gaps.values())
    res.verdicts.append(
        f"the shipped model (the loop's; {getattr(shipped, 'weighting', '') or 'unrecorded'} weighting, fitted "
        f"under its own sampling): per AoI its mean E_hat is within {100 * worst:.0f}% of the mean real "
        f"error: " + ", ".join(
            f"beta={b}: E {base.fmt(v['real_mean'])}, E_hat {base.fmt(v['approx_mean'])}"
            for b, v in sorted(per_beta.items())) + ".")
    res.verdicts.append(
        f"per sample (beside it): the shipped model's mean |E - E_hat| is {base.fmt(overall)}, "
        f"{100 * ratio:.0f}% of the mean error {base.fmt(float(error.mean()))}; the scatter about "
        "E_hat is wide even where the means agree; the model refitted on these samples (degree "
        f"{refit.degree}, {refit.weighting} weighting) has mean E_hat " + ", ".join(
            f"beta={r['beta']}: {base.fmt(r['refit_mean'])}" for r in beta_rows if r["group"] == "all")
        + (f" (the shipped model was fitted on other errors than these: its recorded fit-time "
           f"mean error is {base.fmt(shipped_error_mean)}, these samples' {base.fmt(float(error.mean()))}, "
           "so it was fitted under other controller settings or another sampling)"
           if math.isfinite(shipped_error_mean)
           and not 0.5 <= shipped_error_mean / max(float(error.mean()), 1e-300) <= 2.0 else
           f" (the shipped model's recorded fit-time mean error is {base.fmt(shipped_error_mean)}, "
           f"these samples' {base.fmt(float(error.mean()))})") + ".")
    sat_rows = [r for r in beta_rows if r["group"] == "saturated" and r["n"] > 0]
    uns_rows = {r["beta"]: r for r in beta_rows if r["group"] == "unsaturated"}
    if sat_rows:
        res.verdicts.append(
            "saturated plans (every planned input at a control limit for the whole window; the "
            "paper's plants have no such saturation) as their own group, per AoI share, mean E and "
            "mean E_hat, beside the unsaturated ones: " + "; ".join(
                f"beta={r['beta']}: {base.fmt(100 * r['share'], 3)}%, E {base.fmt(r['real_mean'])} "
                f"(E_hat {base.fmt(r['approx_mean'])}) against unsaturated E "
                f"{base.fmt(uns_rows[r['beta']]['real_mean'])} (E_hat "
                f"{base.fmt(uns_rows[r['beta']]['approx_mean'])})" for r in sat_rows) + ".")
    res.notes.append(f"{x_norm.size} fresh samples, AoI 1..{config.max_beta}, {config.method} controller on "
                     f"{config.plant}; E_hat is the shipped error model (degree {s['shipped_degree']}). "
                     f"The degree comparison refits on these samples with {refit.weighting} weighting "
                     "(holdout_score: held-out RMSE under it; holdout_r2_weighted / holdout_r2: held-out "
                     "R^2 under it / under plain squared error, each against the best constant).")

    res.notes.append("The horizontal bands of real errors are samples whose planned actions sit at the "
                     "control limit for the whole prediction window (column plan_saturated): the same "
                     "bang input for every such x_last, so the error is the model's open-loop error "
                     "under that input and barely depends on ||x_last||; one band per sign pattern "
                     "of the inputs (share at each AoI: " + ", ".join(
                         f"beta={b}: {base.fmt(100 * v['plan_saturated_share'], 3)}%"
                         for b, v in sorted(per_beta.items())) + ").")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def _fit_time_error_mean(plant_folder: Path, method: str) -> float:
    """The mean error the shipped error model was fitted on (``error_mean`` of its
    ``error_model.json``; NaN where there is none, e.g. the oracle's)."""
    import json

    try:
        path = base.checkpoint_dir(plant_folder, method) / "error_model.json"
        return float(json.loads(path.read_text()).get("error_mean", float("nan")))
    except (OSError, ValueError, TypeError, AttributeError, base.ConfigError):
        return float("nan")


LOW_DIFFERENCE = 0.25
"""'Significantly low': the mean E_hat within this share of the mean real error per AoI."""


def group_rows(beta: np.ndarray, error: np.ndarray, approx: np.ndarray, saturated: np.ndarray,
               betas: list[int], refit: np.ndarray) -> list[base.Row]:
    """Per AoI in ``betas`` and group (``all``, ``unsaturated``, ``saturated``): sample count
    ``n``, ``share`` of the AoI's samples, ``real_mean`` (mean E), ``approx_mean`` (mean
    E_hat of the shipped model), ``mean_gap_rel`` (|mean E - mean E_hat| / mean E: the
    paper's figure), ``abs_diff_mean`` (mean |E - E_hat| per sample) and ``refit_mean``
    (mean E_hat of the model refitted on these samples). (N,) arrays; NaN for an empty group."""
    out: list[base.Row] = []
    for b in betas:
        at = np.rint(beta) == b
        for group, sel in (("all", at), ("unsaturated", at & ~saturated), ("saturated", at & saturated)):
            n = int(sel.sum())
            real = float(error[sel].mean()) if n else float("nan")
            ap = float(approx[sel].mean()) if n else float("nan")
            out.append({"beta": int(b), "group": group, "n": n,
                        "share": n / max(int(at.sum()), 1), "real_mean": real, "approx_mean": ap,
                        "mean_gap_rel": abs(real - ap) / real if n and real > 0 else float("nan"),
                        "abs_diff_mean": float(np.abs(error[sel] - approx[sel]).mean()) if n else float("nan"),
                        "refit_mean": float(refit[sel].mean()) if n else float("nan")})
    return out


SPLITS = 5
"""Extra random fit/held-out splits whose RMSE gaps give the degree comparison's spread."""
LOG_SPAN = 30.0
"""An axis whose positive values span more than this ratio is drawn logarithmic."""


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no sampling runs)."""
    return {NAME: _figure(tables[NAME], tables["degrees"], config)}


def _figure(rows: list[base.Row], deg_rows: list[base.Row], config: Config) -> "plt.Figure":
    """(a) held-out RMSE of each degree above the best one (%), with its spread over
    random splits and the selection tolerance; then, per AoI, the real error E against
    ||x_last|| (saturated plans in their own colour) and the shipped model's E_hat."""
    from wncs_apps.eval import figures as F

    betas = sorted({int(r["beta"]) for r in rows})
    fig, axes = F.figure(len(betas) + 1, width=3.3, height=3.3)
    ax0 = axes[0]
    deg = [int(r["degree"]) for r in deg_rows]
    rmse = np.array([float(r["holdout_rmse"]) for r in deg_rows])
    gap = np.array([float(r.get("gap_to_best_pct", 100 * (v / rmse.min() - 1))) for r, v in zip(deg_rows, rmse)])
    lo_k, _, hi_k = F.pcols("gap_to_best_pct_splits")
    if deg_rows and lo_k in deg_rows[0]:
        F.whiskers(ax0, deg, gap, [float(r[lo_k]) for r in deg_rows], [float(r[hi_k]) for r in deg_rows],
                   marker="o", color="C0", label=f"this split; bar: 10-90th pct over {SPLITS} splits")
    else:
        ax0.plot(deg, gap, ls="none", marker="o", color="C0", label="this split")
    tol = float(deg_rows[0].get("selection_tolerance_pct", np.nan)) if deg_rows else np.nan
    if np.isfinite(tol):
        ax0.axhline(tol, color="k", ls="--", lw=0.8, label=f"selection tolerance {tol:g}%")
    for d, g, v in zip(deg, gap, rmse):
        ax0.annotate(f"{g:.1f}%\nRMSE {v:.3g}", (d, g), textcoords="offset points", xytext=(8, 0),
                     fontsize=6.5, va="center")
    ax0.set_xticks(deg)
    ax0.set_xlim(min(deg) - 0.5, max(deg) + 0.9)
    F.label(ax0, "polynomial degree", "held-out RMSE above the best degree (%)",
            "(a) degree selection")
    ax0.legend(fontsize=6, loc="lower left")
    for ax, b in zip(axes[1:], betas):
        sub = [r for r in rows if int(r["beta"]) == b]
        xn = np.array([float(r["x_norm"]) for r in sub])
        real = np.array([float(r["real_error"]) for r in sub])
        ap = np.array([float(r["approx_error"]) for r in sub])
        sat = np.array([bool(int(r.get("plan_saturated", 0))) for r in sub])
        ax.scatter(xn[~sat], real[~sat], s=3, alpha=0.35, color="C0", label="real E")
        if sat.any():
            ax.scatter(xn[sat], real[sat], s=3, alpha=0.5, color="C1",
                       label=f"real E, plan at the control limit ({100 * sat.mean():.0f}%)")
        order = np.argsort(xn)
        ax.plot(xn[order], ap[order], color="C3", lw=1.8, label="approx. E_hat (shipped)")
        F.label(ax, r"$\|x_{last}\|$ (state units)", r"prediction error $\|\hat{x} - x\|$ (state units)",
                rf"AoI $\beta$ = {b} steps")
        for v, setter in ((xn, ax.set_xscale), (np.concatenate([real, ap]), ax.set_yscale)):
            pos = v[np.isfinite(v) & (v > 0)]
            if pos.size and pos.max() > LOG_SPAN * pos.min():  # spans decades: a log quantity
                setter("log")
        ax.legend(fontsize=6, loc="upper left", markerscale=3)
    fig.suptitle(f"{config.plant}, {config.method} controller: prediction error after beta - 1 "
                 "open-loop steps", fontsize=9)
    return fig
