"""Fig. totalcost_k: log total cost against the SNR threshold for several Rician factors.

Paper Sec. V-B-6: the total cost "remains relatively flat at lower SNR values (5 to
25) for all kappa", rises at 35-40 dB for kappa = 3 and 5 because the per-packet power
(up to 1 W = the battery) empties the battery after a few transmissions, and stays low
for kappa = 10. The mechanism only exists when a packet costs a sizeable share of the
battery: the path loss here is chosen so that it can (see the notes), and the
verdict says whether the battery ran out and whether the cost rose.
"""

from __future__ import annotations

from pathlib import Path

from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base, battery_usage_k, power_sweep
from wncs_apps.eval.paper_numbers import guard_every_run_diverged

NAME = "totalcost_k"
TITLE = "Log total cost vs SNR threshold, per Rician factor"
RISE_FACTOR = 1.5
"""The cost 'rises' at high SNR when it exceeds RISE_FACTOR x its mean at SNR <= 25 dB."""


Config = battery_usage_k.Config
"""The SNR x kappa sweep of battery_usage_k (the same runs, cached once; two views)."""

checkpoints_read = power_sweep.checkpoints_read


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep SNR x kappa (shared with battery_usage_k) on the plant and each mapped input
    range; write the CSV and the figures."""
    return power_sweep.run_mapped(NAME, TITLE, config, out_dir, progress, cache, _analyse, _figure)


def _analyse(res: base.ExperimentResult, config: Config, subject: power_sweep.Subject,
             cache: base.EvaluationCache, progress: bool) -> None:
    """Sweep one subject and fill ``res`` (:data:`power_sweep.Analyse`)."""
    rows = power_sweep.sweep(config, "kappa", config.kappas, subject, progress, NAME, cache)
    rows = [{k: r[k] for k in ("plant", "u_max", "path_loss_db", "kappa", "snr_db", "total_cost", "log10_total_cost", "true_cost",
                               "bounded_fraction", "stabilised_fraction", "sc_transmissions", "battery_empty_fraction",
                               "battery_min_j", "least_power_w", "diverged_fraction", "nonaffine_share",
                               *figures.pcols("total_cost"))} for r in rows]
    res.tables = {NAME: rows}
    f = base.fmt
    s = res.summary
    for r in rows:
        s[f"kappa={r['kappa']:g}/snr={r['snr_db']:g}/total_cost"] = r["total_cost"]
    s["path_loss_db"] = config.path_loss_db
    low_snr = [x for x in config.snr_dbs if x <= 25.0] or [min(config.snr_dbs)]
    snr_hi = max(config.snr_dbs)
    rises: dict[float, bool] = {}
    parts = []
    for k in sorted(config.kappas):
        snr, tc = power_sweep.series(rows, "kappa", k, "total_cost")
        _, empty = power_sweep.series(rows, "kappa", k, "battery_empty_fraction")
        ref = float(np.mean([c for x, c in zip(snr, tc) if x in low_snr]))
        rises[k] = tc[-1] > RISE_FACTOR * ref
        s[f"kappa={k:g}/rise_ratio"] = tc[-1] / ref if ref > 0 else float("nan")
        parts.append(f"kappa {k:g}: {f(ref)} at <= 25 dB -> {f(tc[-1])} at {snr_hi:g} dB, battery empty in "
                     f"{f(100 * empty[-1], 3)}% of sims")
    ks = sorted(config.kappas)
    low_k = [k for k in ks if k < 10] or ks[:1]
    high_k = [k for k in ks if k >= 10]
    ok = all(rises[k] for k in low_k) and not any(rises[k] for k in high_k)
    res.verdicts.append(
        f"{'holds' if ok else 'does not hold'}: the total cost rises at high SNR (over {RISE_FACTOR}x its "
        f"<= 25 dB mean) for "
        + (("kappa " + ", ".join(f"{k:g}" for k in ks if rises[k])) if any(rises.values()) else "no kappa")
        + " (paper: 3 and 5, not 10). " + "; ".join(parts) + ".")
    true_parts = []
    true_rises: dict[float, bool] = {}
    for k in ks:
        snr, tr = power_sweep.series(rows, "kappa", k, "true_cost")
        ref = float(np.mean([c for x, c in zip(snr, tr) if x in low_snr]))
        true_rises[k] = tr[-1] > RISE_FACTOR * ref
        s[f"kappa={k:g}/true_rise_ratio"] = tr[-1] / ref if ref > 0 else float("nan")
        true_parts.append(f"kappa {k:g}: {f(ref)} -> {f(tr[-1])}")
    ok = all(true_rises[k] for k in low_k) and not any(true_rises[k] for k in high_k)
    res.verdicts.append(
        f"{'holds' if ok else 'does not hold'} on the true state: the cost on the true plant (not the "
        f"controller's belief) rises at {snr_hi:g} dB for "
        + (("kappa " + ", ".join(f"{k:g}" for k in ks if true_rises[k])) if any(true_rises.values()) else "no kappa")
        + " (paper: 3 and 5, not 10); from SNR <= 25 dB: " + "; ".join(true_parts)
        + ". With an empty battery the belief is pure prediction, so J on the belief can stay low "
          "while the true plant drifts, and the lambda sum a_t term vanishes.")
    flat = []
    for k in ks:
        snr, tc = power_sweep.series(rows, "kappa", k, "total_cost")
        v = [c for x, c in zip(snr, tc) if x in low_snr]
        flat.append(max(v) <= RISE_FACTOR * min(v))
    res.verdicts.append(f"{'holds' if all(flat) else 'does not hold'}: at SNR <= 25 dB the cost is flat "
                        f"(max <= {RISE_FACTOR}x min) for {sum(flat)} of {len(flat)} kappa values.")
    caveat = power_sweep.stability_caveat(rows, config)
    if caveat:
        res.verdicts.append(caveat)
    guard_every_run_diverged(res.verdicts, [r["bounded_fraction"] for r in rows])
    res.notes.append(power_sweep.path_loss_note(config)
                     + " This loss was chosen so that the per-packet power at the lowest kappa and "
                       "highest SNR equals the battery, so the paper's battery mechanism can show.")


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return power_sweep.figures_per_subject(NAME, tables[NAME], config, _figure)


def _figure(rows: list[base.Row], config: Config, plant: str) -> "plt.Figure":
    """(a) the paper's total cost (J on the belief + lambda a_t; log): mean and 10th-90th
    percentile band; (b) the cost on the true state (mean, log); (c) the stabilised,
    battery-empty and diverged fractions as steps, per Rician factor; of one plant's rows."""
    from wncs_apps.eval import figures as F

    fig, axes = F.figure(3, width=5.2, height=3.6)
    snr_all = sorted({r["snr_db"] for r in rows})
    step = float(np.min(np.diff(snr_all))) if len(snr_all) > 1 else 1.0
    ks = tuple(config.kappas)
    offs = F.offsets(len(ks), 0.35 * step)
    lo_k, _, hi_k = F.pcols("total_cost")
    outcomes: list[dict[str, Any]] = []
    for j, k in enumerate(ks):
        c, mk, name = f"C{j}", F.MARKERS[j % len(F.MARKERS)], rf"$\kappa$ = {k:g}"
        snr, tc = power_sweep.series(rows, "kappa", k, "total_cost")
        lo = power_sweep.series(rows, "kappa", k, lo_k)[1] if lo_k in rows[0] else None
        hi = power_sweep.series(rows, "kappa", k, hi_k)[1] if hi_k in rows[0] else None
        F.band(axes[0], snr, tc, lo, hi, label=name, color=c, marker=mk, dx=offs[j])
        F.band(axes[1], snr, power_sweep.series(rows, "kappa", k, "true_cost")[1], label=name, color=c,
               marker=mk, dx=offs[j])
        outcomes.append({"name": name, "color": c, "marker": mk, "dx": offs[j], "x": snr,
                         "stabilised": power_sweep.series(rows, "kappa", k, "stabilised_fraction")[1],
                         "diverged": (power_sweep.series(rows, "kappa", k, "diverged_fraction")[1]
                                      if "diverged_fraction" in rows[0] else None),
                         "empty": power_sweep.series(rows, "kappa", k, "battery_empty_fraction")[1]})
    xl = "SNR threshold $\\gamma_0$ (dB)"
    for ax in axes[:2]:
        ax.set_yscale("log")
    F.label(axes[0], xl, "total cost (-, log)",
            "(a) paper's total cost, J on the belief + lambda a_t\nline: mean; band: 10th-90th percentile")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    F.label(axes[1], xl, "cost on the true state (-, log)", "(b) (1/T) sum J_t on the true state x_t, mean")
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    every = F.outcome_panel(axes[2], snr_all, outcomes, xl)
    axes[2].set_title("(c) " + axes[2].get_title(), fontsize=9)
    diverging = every or any(float(r.get("diverged_fraction", 0)) > 0 for r in rows)
    cost_note = ""
    if diverging:  # a diverged simulation's cost is the cost of divergence, not of control
        how = ("a diverged run pays its last finite state's stage cost for the rest of T"
               if config.evaluation.divergence_cost == "hold" else
               "a diverged run is averaged over the steps it ran")
        cost_note = ("\n(a), (b): " + ("every simulation diverged, so these costs are what divergence costs"
                                       if every else "some simulations diverged; their costs are what divergence costs")
                     + f" (divergence_cost {config.evaluation.divergence_cost}: {how})")
    fig.suptitle(f"{config.method} on {plant}, outage {config.outage:g}, path loss "
                 f"{config.path_loss_db:g} dB, battery {config.battery_j:g} J, {config.sims} sims x "
                 f"{config.steps} steps" + cost_note, fontsize=9)
    return fig
