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

import matplotlib.pyplot as plt
import numpy as np

from eval.experiments import base, battery_usage_k, power_sweep

NAME = "totalcost_k"
TITLE = "Log total cost vs SNR threshold, per Rician factor"
RISE_FACTOR = 1.5
"""The cost 'rises' at high SNR when it exceeds RISE_FACTOR x its mean at SNR <= 25 dB."""


Config = battery_usage_k.Config
"""The SNR x kappa sweep of battery_usage_k (the same runs, cached once; two views)."""

checkpoints_read = power_sweep.checkpoints_read


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep SNR x kappa (shared with battery_usage_k); write the CSV and the figure."""
    res = base.new_result(NAME, TITLE, config)
    rows = power_sweep.sweep(config, "kappa", config.kappas, out_dir, progress, NAME, cache)
    rows = [{k: r[k] for k in ("kappa", "snr_db", "total_cost", "log10_total_cost", "true_cost",
                               "stabilised_fraction", "diverged_fraction", "nonaffine_share",
                               "sc_transmissions", "battery_empty_fraction",
                               "battery_min_j", "least_power_w")} for r in rows]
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
    res.notes.append(power_sweep.path_loss_note(config)
                     + " This loss was chosen so that the per-packet power at the lowest kappa and "
                       "highest SNR equals the battery, so the paper's battery mechanism can show.")

    fig, (ax1, ax2) = plt.subplots(1, 2, layout="constrained", figsize=(10, 3.6))
    for k in config.kappas:
        snr, lc = power_sweep.series(rows, "kappa", k, "log10_total_cost")
        ax1.plot(snr, lc, marker="o", label=f"kappa = {k:g}")
        snr, em = power_sweep.series(rows, "kappa", k, "battery_empty_fraction")
        ax2.plot(snr, em, marker="o", label=f"kappa = {k:g}")
    ax1.set_xlabel("SNR threshold (dB)")
    ax1.set_ylabel("log10 total cost")
    ax1.legend(fontsize=8)
    ax1.set_title(f"outage {config.outage:g}, path loss {config.path_loss_db:g} dB", fontsize=9)
    ax2.set_xlabel("SNR threshold (dB)")
    ax2.set_ylabel("share of sims with an empty battery")
    ax2.set_ylim(-0.02, 1.02)
    ax2.legend(fontsize=8)
    return base.finish(res, out_dir, {NAME: fig})
