"""Fig. battery_usage_snr: SC transmit power against the SNR threshold for several
prediction-error thresholds delta.

Paper Sec. V-B-5: cubic double pendulum, outage threshold 1e-3, delta in
{0.05, 0.08, 0.1, 0.4}, SNR threshold 5..40 dB; "power initially remains very low and
nearly constant ... up to around 20 dB ... beyond 25 dB the power consumption begins
to increase". Which quantity: the figure's y-axis is "battery power usage for SC
transmission"; we plot the battery energy spent on SC transmissions per simulation
(sum_t a_t p_SC, J) and, beside it, the per-packet power p_SC (W). See
:mod:`wncs_apps.eval.experiments.power_sweep` for definitions and the path loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt

from wncs_apps.eval.experiments import base, power_sweep
from wncs_apps.eval.paper_numbers import guard_every_run_diverged

NAME = "battery_usage_snr"
TITLE = "SC transmission energy and per-packet power vs SNR threshold, per delta"


@dataclass(frozen=True)
class Config(power_sweep.SweepConfig):
    """The SNR x delta sweep; attributes as :class:`power_sweep.SweepConfig` plus
    ``deltas``, the paper's prediction-error thresholds delta (state units), and
    ``delta_multiples``: multiples of the delta on the model's own error scale
    (:func:`base.model_scale_deltas`, reference run at 20 dB and the paper's delta =
    ``delta``), swept as well (empty: none)."""

    SWEEP = "deltas"
    SWEEP_LOW_OPEN = True

    deltas: tuple[float, ...] = (0.05, 0.08, 0.1, 0.4)
    delta_multiples: tuple[float, ...] = (1.0, 4.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        for k in self.delta_multiples:
            base.check_finite("delta_multiples entry", k, 0.0, low_open=True)


checkpoints_read = power_sweep.checkpoints_read


def _side_by_side(rows: list[base.Row], deltas: tuple[float, ...]) -> list[base.Row]:
    """One row per SNR threshold: SC energy per simulation (J), transmissions,
    ``error_bound_share`` and ``nonaffine_share`` at each delta (the paper's and the
    model-scale ones), side by side (columns ``<quantity>@delta=<value>``)."""
    out: list[base.Row] = []
    for snr in sorted({r["snr_db"] for r in rows}):
        row: base.Row = {"plant": rows[0]["plant"], "u_max": rows[0]["u_max"], "snr_db": snr}
        for d in deltas:
            r = next(x for x in rows if x["snr_db"] == snr and x["delta"] == d)
            row.update(base.delta_columns(r, d, {"sc_energy_j": "sc_energy_j", "sc_tx": "sc_transmissions",
                                                 "error_bound": "error_bound_share",
                                                 "nonaffine": "nonaffine_share"}))
        out.append(row)
    return out


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep SNR x delta on the plant and each mapped input range; write the CSV and the
    figures."""
    return power_sweep.run_mapped(NAME, TITLE, config, out_dir, progress, cache, _analyse, _figure)


def _analyse(res: base.ExperimentResult, config: Config, subject: power_sweep.Subject,
             cache: base.EvaluationCache, progress: bool) -> None:
    """Sweep one subject and fill ``res`` (:data:`power_sweep.Analyse`)."""
    deltas = tuple(config.deltas)
    if config.delta_multiples:
        ref = power_sweep.settings(config, 20.0, config.kappa, config.delta, subject)
        model, e, xm = base.model_scale_deltas(ref, config.method, config.delta_multiples, cache, progress)
        deltas += tuple(d for d in model if d not in deltas)
        res.summary["model_delta/base"] = e
        res.summary["model_delta/x_norm_median"] = xm
        res.notes.append(f"{base.DELTA_RULE}; reference run at 20 dB, delta {config.delta:g}: median ||x|| "
                         f"{base.fmt(xm, 3)}, E_hat = {base.fmt(e, 3)}; model-scale deltas "
                         + ", ".join(base.fmt(d, 3) for d in model) + " (in the CSV and the verdicts; the "
                         "figure keeps the paper's deltas).")
    rows = power_sweep.sweep(config, "delta", deltas, subject, progress, NAME, cache)
    res.tables = {NAME: rows, "delta_side_by_side": _side_by_side(rows, deltas)}
    if config.delta_multiples:
        for d in model:
            sub = sorted((r for r in rows if r["delta"] == d), key=lambda r: r["snr_db"])
            binds = [r for r in sub if r["error_bound_share"] > 0]
            ref = {r["snr_db"]: r for r in rows if r["delta"] == max(config.deltas)}
            more = [r for r in sub if r["snr_db"] in ref and r["sc_transmissions"] - ref[r["snr_db"]]["sc_transmissions"]
                    > 2 * math.hypot(r["sc_transmissions_se"], ref[r["snr_db"]]["sc_transmissions_se"])]
            res.verdicts.append(
                f"{'holds' if len(binds) == len(sub) else 'does not hold'}: at the model-scale delta "
                f"{base.fmt(d, 3)} the error constraint binds at {len(binds)} of {len(sub)} SNR values (share of "
                "steps it forced a transmission: " + ", ".join(
                    f"{r['snr_db']:g} dB: {base.fmt(100 * r['error_bound_share'], 3)}%" for r in sub)
                + f"), and it sends more than at the paper's delta {max(config.deltas):g} beyond 2 standard errors "
                f"at {len(more)} of {len(sub)} SNR values (transmissions per simulation at "
                f"{sub[0]['snr_db']:g} dB: {base.fmt(sub[0]['sc_transmissions'])} +- "
                f"{base.fmt(sub[0]['sc_transmissions_se'], 2)} against "
                f"{base.fmt(ref[sub[0]['snr_db']]['sc_transmissions'])} +- "
                f"{base.fmt(ref[sub[0]['snr_db']]['sc_transmissions_se'], 2)}).")
    f = base.fmt
    s = res.summary
    for r in rows:
        k = f"delta={r['delta']:g}/snr={r['snr_db']:g}"
        s[f"{k}/sc_energy_j"] = r["sc_energy_j"]
        s[f"{k}/sc_packet_power_w"] = r["sc_packet_power_w"]
    s["path_loss_db"] = config.path_loss_db
    s["least_power_w_paper_parameters"] = power_sweep.least_power_w(20.0, 10.0, 1e-3, 0.0)
    lo, hi = min(config.snr_dbs), max(config.snr_dbs)
    mid = max((x for x in config.snr_dbs if x <= 20.0), default=lo)
    grow, flat = [], []
    for d in deltas:
        snr, e = power_sweep.series(rows, "delta", d, "sc_energy_j")
        _, empty = power_sweep.series(rows, "delta", d, "battery_empty_fraction")
        free = [x for x, em in zip(e, empty) if em == 0]
        capped = [x for x, em in zip(e, empty) if em > 0]
        # grows until the battery caps it: rising where no battery ran empty, and every
        # capped point at least the largest uncapped one
        grow.append(e[-1] > e[0] and (len(free) < 2 or base.monotone(free))
                    and all(c >= max(free, default=0.0) for c in capped))
        flat.append(e[snr.index(mid)] <= 0.1 * e[-1] if e[-1] > 0 else False)
    res.verdicts.append(
        f"{'holds' if all(grow) else 'does not hold'}: the SC energy per simulation grows with the SNR "
        f"threshold (until the battery caps it) for {sum(grow)} of {len(grow)} delta values ("
        + "; ".join(f"delta {d:g}: {f(power_sweep.series(rows, 'delta', d, 'sc_energy_j')[1][0])} J at {lo:g} dB "
                    f"-> {f(power_sweep.series(rows, 'delta', d, 'sc_energy_j')[1][-1])} J at {hi:g} dB"
                    for d in deltas) + ").")
    res.verdicts.append(
        f"{'holds' if all(flat) else 'does not hold'}: up to {mid:g} dB the energy stays below 10% of "
        f"its {hi:g} dB value for {sum(flat)} of {len(flat)} delta values (the per-packet power is "
        f"gamma0 N0 W L / F^-1(O~), proportional to 10^(SNR/10), so on a linear axis it looks flat and "
        f"then rises; the battery caps the energy at {config.battery_j:g} J).")
    spread = []
    for snr in config.snr_dbs:
        e = [r["sc_energy_j"] for r in rows if r["snr_db"] == snr]
        spread.append((max(e) - min(e)) / max(max(e), 1e-300))
    s["delta_spread_max"] = max(spread)
    tx = {d: power_sweep.series(rows, "delta", d, "sc_transmissions")[1][0] for d in deltas}
    eb = {d: power_sweep.series(rows, "delta", d, "error_bound_share")[1][0] for d in deltas}
    res.verdicts.append(
        f"delta changes the SC energy by at most {f(100 * max(spread), 3)}% at any SNR (transmissions per "
        "simulation at the lowest SNR: " + ", ".join(f"delta {f(d, 3)}: {f(v)} (E_hat > delta forced "
                                                     f"{f(100 * eb[d], 3)}% of steps)" for d, v in tx.items())
        + "); where this is small the scheduler's transmissions are set by its queue and V, not by "
          "the prediction-error constraint.")
    empty = [r for r in rows if r["battery_empty_fraction"] > 0]
    if empty:
        first = min(empty, key=lambda r: r["snr_db"])
        res.verdicts.append(f"the battery ran empty in some simulations from {first['snr_db']:g} dB "
                            f"(delta {first['delta']:g}), capping the energy spent; stabilised fraction "
                            f"there {f(first['stabilised_fraction'], 3)}, true-state cost "
                            f"{f(first['true_cost'])}.")
    caveat = power_sweep.stability_caveat(rows, config)
    if caveat:
        res.verdicts.append(caveat)
    guard_every_run_diverged(res.verdicts, [r["bounded_fraction"] for r in rows])
    res.notes.append(power_sweep.path_loss_note(config))
    res.notes.append(f"{config.method} on {subject.name}, outage {config.outage:g}, kappa {config.kappa:g}, "
                     f"V = {config.V}, {config.sims} sims x {config.steps} steps, battery "
                     f"{config.battery_j:g} J, no recharge.")


def _figure(rows: list[base.Row], config: Config, plant: str) -> "plt.Figure":
    """The figure of one subject's rows."""
    return power_sweep.power_figure(rows, config, "delta", tuple(config.deltas), r"$\delta$", plant)


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return power_sweep.figures_per_subject(NAME, tables[NAME], config, _figure)
