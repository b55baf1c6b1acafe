"""Fig. battery_usage_k: SC transmit power against the SNR threshold for several Rician
factors kappa.

Paper Sec. V-B-6: cubic double pendulum, outage threshold 1e-3; "lower Rician factors
such as kappa = 3 require significantly more transmission power than ... kappa = 10
in each SNR", reaching "up to 1 W". Quantities as in battery_usage_snr: per-packet
power p_SC (W) and battery energy on SC transmissions per simulation (J); see
:mod:`wncs_apps.eval.experiments.power_sweep`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt

from wncs_apps.eval.experiments import base, power_sweep
from wncs_apps.eval.paper_numbers import guard_every_run_diverged

NAME = "battery_usage_k"
TITLE = "SC per-packet power and transmission energy vs SNR threshold, per Rician factor"


@dataclass(frozen=True)
class Config(power_sweep.SweepConfig):
    """The SNR x kappa sweep; attributes as :class:`power_sweep.SweepConfig` plus
    ``kappas``, the Rician factors."""

    SWEEP = "kappas"
    SWEEP_LOW_OPEN = False

    kappas: tuple[float, ...] = (3.0, 5.0, 10.0)


checkpoints_read = power_sweep.checkpoints_read


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep SNR x kappa on the plant and each mapped input range; write the CSV and the
    figures."""
    return power_sweep.run_mapped(NAME, TITLE, config, out_dir, progress, cache, _analyse, _figure)


def _analyse(res: base.ExperimentResult, config: Config, subject: power_sweep.Subject,
             cache: base.EvaluationCache, progress: bool) -> None:
    """Sweep one subject and fill ``res`` (:data:`power_sweep.Analyse`)."""
    rows = power_sweep.sweep(config, "kappa", config.kappas, subject, progress, NAME, cache)
    res.tables = {NAME: rows}
    f = base.fmt
    s = res.summary
    for r in rows:
        k = f"kappa={r['kappa']:g}/snr={r['snr_db']:g}"
        s[f"{k}/sc_packet_power_w"] = r["sc_packet_power_w"]
        s[f"{k}/sc_energy_j"] = r["sc_energy_j"]
    measured = [r["sc_packet_power_w"] for r in rows if r["sc_packet_power_w"] == r["sc_packet_power_w"]]
    s["max_sc_power_w"] = max(measured) if measured else float("nan")
    s["max_least_power_w"] = max(r["least_power_w"] for r in rows)
    s["path_loss_db"] = config.path_loss_db
    ks = sorted(config.kappas)
    ordered = 0
    for snr in config.snr_dbs:
        p = [next(r["least_power_w"] for r in rows if r["kappa"] == k and r["snr_db"] == snr) for k in ks]
        ordered += base.monotone(p, increasing=False) and p[0] > p[-1]
    ok = ordered == len(config.snr_dbs)
    lo_k, hi_k = ks[0], ks[-1]
    snr_hi = max(config.snr_dbs)
    p_lo = next(r["least_power_w"] for r in rows if r["kappa"] == lo_k and r["snr_db"] == snr_hi)
    p_hi = next(r["least_power_w"] for r in rows if r["kappa"] == hi_k and r["snr_db"] == snr_hi)
    res.verdicts.append(
        f"{'holds' if ok else 'does not hold'}: a lower kappa needs more per-packet power at "
        f"{ordered} of {len(config.snr_dbs)} SNR values (at {snr_hi:g} dB: kappa {lo_k:g} {f(p_lo)} W, "
        f"kappa {hi_k:g} {f(p_hi)} W, ratio {f(p_lo / p_hi, 3)}).")
    mism = max((abs(r["sc_packet_power_w"] / r["least_power_w"] - 1) for r in rows
                if r["sc_packet_power_w"] == r["sc_packet_power_w"]), default=float("nan"))
    res.verdicts.append(f"the loop's per-packet power matches the channel formula within "
                        f"{f(100 * mism, 2)}% (largest relative gap over the sweep).")
    res.verdicts.append(
        f"'up to 1 W': the largest per-packet power here is {f(s['max_least_power_w'])} W, only because "
        f"of the {config.path_loss_db:g} dB path loss we chose; with the paper's stated parameters "
        f"it is {f(power_sweep.least_power_w(snr_hi, lo_k, config.outage, 0.0))} W at {snr_hi:g} dB, "
        f"kappa {lo_k:g}, so the paper's absolute powers cannot come from its stated parameters.")
    caveat = power_sweep.stability_caveat(rows, config)
    if caveat:
        res.verdicts.append(caveat)
    guard_every_run_diverged(res.verdicts, [r["bounded_fraction"] for r in rows])
    res.notes.append(power_sweep.path_loss_note(config))
    res.notes.append(f"{config.method} on {subject.name}, outage {config.outage:g}, delta {config.delta:g}, "
                     f"V = {config.V}, {config.sims} sims x {config.steps} steps, battery "
                     f"{config.battery_j:g} J, no recharge.")


def _figure(rows: list[base.Row], config: Config, plant: str) -> "plt.Figure":
    """The figure of one subject's rows."""
    return power_sweep.power_figure(rows, config, "kappa", tuple(config.kappas), r"$\kappa$", plant)


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return power_sweep.figures_per_subject(NAME, tables[NAME], config, _figure)
