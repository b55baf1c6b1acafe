"""The SNR sweep shared by battery_usage_snr, battery_usage_k and totalcost_k.

Not an experiment itself: it runs the proposed controller on the cubic pendulum at
each SNR threshold for each value of a second parameter (delta or kappa) and returns
one row per point. Runs are cached per evaluation config, so battery_usage_k and
totalcost_k (the same sweep, two views) compute it once.

Quantities (units): ``sc_packet_power_w`` is the per-packet SC transmit power p_SC
(W), the least power meeting the outage threshold through the path loss, measured
from the trace; ``least_power_w`` is the same from the channel formula and
``least_power_w_no_path_loss`` with the paper's own parameters (0 dB loss);
``sc_energy_j`` is the battery energy spent on SC transmissions per simulation,
sum_t a_t p_SC (J; the loop's battery is in J per step, as the paper's "1 W" battery);
``battery_empty_fraction`` is the share of simulations whose battery fell below one
packet's energy, after which the sensor cannot transmit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base
from wncs_mj.control.registry import METHODS
from wncs_mj.loop import EvaluationConfig


@dataclass(frozen=True)
class SweepConfig(base.EvaluationView):
    """Settings shared by the three power experiments; each subclass adds the swept
    tuple named by ``SWEEP`` (``deltas`` or ``kappas``).

    Attributes:
        evaluation: every run's loop settings (:class:`EvaluationConfig`; paper:
            outage 1e-3, kappa 10 where not swept, delta 0.3 where not swept, V = 10,
            battery 1 J, path loss 0 dB (the presets set one), 100 x 1000), read as
            ``config.outage`` etc.; plant, methods, checkpoints, snr_db and the swept
            parameter are set per run.
        plant, method: paper: cubic double pendulum, proposed.
        snr_dbs: SNR thresholds gamma0 (dB).
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
    """

    SWEEP: ClassVar[str] = ""
    SWEEP_LOW_OPEN: ClassVar[bool] = False
    """Whether the swept values must be strictly positive (deltas) or only >= 0 (kappas)."""

    evaluation: EvaluationConfig = EvaluationConfig()
    plant: str = "double_pendulum_cubic"
    method: str = "proposed"
    snr_dbs: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        values = getattr(self, self.SWEEP)
        base.check_choice("method", self.method, METHODS)
        base.check_nonempty_tuple(self.SWEEP, values)
        for v in values:
            base.check_finite(f"{self.SWEEP} entry", v, 0.0, low_open=self.SWEEP_LOW_OPEN)
        base.check_nonempty_tuple("snr_dbs", self.snr_dbs)
        for v in self.snr_dbs:
            base.check_finite("snr_dbs entry", v)


def checkpoints_read(config: SweepConfig) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) a power experiment reads, for its fingerprint."""
    return [config.plant], [config.method], base.root_path(config.checkpoints_root)


def least_power_w(snr_db: float, kappa: float, outage: float, path_loss_db: float) -> float:
    """The channel layer's least SC power (W) meeting ``outage`` at ``snr_db``."""
    from wncs_mj.wireless.channel import RicianChannel, RicianChannelConfig

    return RicianChannel(RicianChannelConfig(kappa=kappa, snr_threshold_db=snr_db,
                                             path_loss_db=path_loss_db,
                                             outage_threshold=outage)).least_power_w()


def settings(config: Any, snr: float, kappa: float, delta: float) -> dict[str, Any]:
    """The EvaluationConfig keywords of one power-sweep run."""
    return base.run_settings(
        config.evaluation, plant=config.plant, methods=(config.method,), snr_db=float(snr),
        kappa=float(kappa), delta=float(delta),
        checkpoints=base.plant_checkpoints_or_default(config.checkpoints_root, config.plant))


def sweep(config: Any, param: str, values: tuple[float, ...], out_dir: Path, progress: bool,
          desc: str, cache: base.EvaluationCache | None = None) -> list[base.Row]:
    """One row per (param value, SNR). ``config`` has plant, method, snr_dbs, outage,
    path_loss_db, kappa, delta, V, battery_j, sims, steps, seed, checkpoints_root."""
    from wncs_mj.progress import progress as tqdm

    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    rows: list[base.Row] = []
    jobs = [(v, snr) for v in values for snr in config.snr_dbs]
    for v, snr in tqdm(jobs, desc=desc, disable=not progress, leave=False):
        kappa = float(v) if param == "kappa" else float(config.kappa)
        delta = float(v) if param == "delta" else float(config.delta)
        out = base.evaluate(settings(config, snr, kappa, delta), cache, progress)[config.method]
        met = out["metrics"]
        energy = np.asarray(out["sc_energy_j_per_sim"], float)
        rows.append({
            param: float(v), "snr_db": float(snr),
            "sc_packet_power_w": out["sc_packet_power_w"],
            "least_power_w": least_power_w(snr, kappa, config.outage, config.path_loss_db),
            "least_power_w_no_path_loss": least_power_w(snr, kappa, config.outage, 0.0),
            "sc_energy_j": float(energy.mean()),
            "sc_energy_j_std": float(energy.std()),
            "sc_transmissions": met["sc_scheduled"],
            "sc_transmissions_se": base.mean_se(out["sc_count_per_sim"])[1],
            "battery_empty_fraction": out["battery_empty_fraction"],
            "battery_min_j": met["battery_min"],
            "total_cost": met["total_cost"],
            "log10_total_cost": base.safe_log10(met["total_cost"]),
            "true_cost": met["true_cost"],
            "bounded_fraction": met["bounded_fraction"],
            "stabilised_fraction": met["stabilised_fraction"],
            "diverged_fraction": met["diverged"] / out["sims"],
            **base.mechanism_columns(out),
            **figures.percentile_columns("sc_energy_j", energy),
            **figures.percentile_columns("total_cost", out["total_cost_per_sim"]),
        })
    return rows


def stability_caveat(rows: list[base.Row], config: Any) -> str | None:
    """A verdict sentence when the plant is not stabilised across the sweep (below 90% of
    simulations somewhere): the transmissions, energies and the model-scale delta then
    describe a falling plant, not the scheduler's steady state. None when it is."""
    worst = min(rows, key=lambda r: r["stabilised_fraction"])
    if worst["stabilised_fraction"] >= 0.9:
        return None
    best = max(r["stabilised_fraction"] for r in rows)
    div = [r["diverged_fraction"] for r in rows]
    return (f"caution, the plant falls in this sweep: stabilised {base.fmt(worst['stabilised_fraction'], 3)} to "
            f"{base.fmt(best, 3)} of {config.sims} simulations, diverged {base.fmt(min(div), 3)} to "
            f"{base.fmt(max(div), 3)} (clip {config.clip}, nonaffine_share up to "
            f"{base.fmt(max(r['nonaffine_share'] for r in rows), 3)}); the SNR shape of the per-packet power "
            "is the channel formula's, but transmission counts, energies and the model-scale delta come "
            "from diverging runs.")


def series(rows: list[base.Row], param: str, value: float, key: str) -> tuple[list[float], list[float]]:
    """(snr_dbs, values of ``key``) for one parameter value, sorted by SNR."""
    sub = sorted((r for r in rows if r[param] == value), key=lambda r: r["snr_db"])
    return [r["snr_db"] for r in sub], [r[key] for r in sub]


def path_loss_note(config: Any) -> str:
    """The sentence stating the path loss used and what it does to the powers."""
    p0 = least_power_w(20.0, 10.0, 1e-3, 0.0)
    pmax = max(least_power_w(max(config.snr_dbs), k, config.outage, config.path_loss_db)
               for k in getattr(config, "kappas", (config.kappa,)))
    return (f"path loss {config.path_loss_db:g} dB (the paper states none: with its own parameters, "
            f"N0 = -168 dBm/Hz, W = 2.4 GHz, 20 dB, kappa = 10, outage 1e-3, the least power is "
            f"{p0:.3g} W, far below its figures' ~1 W; with this loss the largest per-packet power in "
            f"this sweep is {pmax:.3g} W against a {config.battery_j:g} J battery).")


def power_figure(rows: list[base.Row], config: Any, param: str, values: tuple[float, ...],
                 symbol: str) -> "Any":
    """The figure of battery_usage_snr (param delta) and battery_usage_k (param kappa).

    (a) per-packet SC power p_SC (W, log): the channel formula (line), the loop's
    measurement (x) and, dashed, the paper's own parameters (0 dB path loss);
    (b) battery energy spent on SC transmissions per simulation (J, log): mean and
    10th-90th percentile band, the battery capacity p_b,0 (J), and the SNR from which
    some battery ran empty; (c) the stabilised, diverged and battery-empty fractions.
    Series that coincide get offset markers and a note saying by how much they differ.

    Args:
        rows: the sweep's rows (:func:`sweep`); param: ``"delta"`` or ``"kappa"``;
        values: the swept values in legend order; symbol: mathtext of the parameter.
    """
    from wncs_apps.eval import figures as F

    fig, axes = F.figure(3, width=5.4, height=3.6)
    ax1, ax2, ax3 = axes
    snr_all = sorted({r["snr_db"] for r in rows})
    step = float(np.min(np.diff(snr_all))) if len(snr_all) > 1 else 1.0
    offs = F.offsets(len(values), 0.35 * step)
    energies, powers = [], []
    outcomes: list[dict[str, Any]] = []
    for j, v in enumerate(values):
        c, mk, name = f"C{j}", F.MARKERS[j % len(F.MARKERS)], rf"{symbol} = {v:g}"
        snr, p = series(rows, param, v, "least_power_w")
        _, pm = series(rows, param, v, "sc_packet_power_w")
        _, p0 = series(rows, param, v, "least_power_w_no_path_loss")
        powers.append(p)
        x = np.asarray(snr) + offs[j]
        ax1.plot(x, p, color=c, marker=mk, ms=4, label=name + " (formula)")
        ax1.plot(x, pm, color=c, ls="none", marker="x", ms=6)
        ax1.plot(x, p0, color=c, ls="--", lw=0.9)
        _, e = series(rows, param, v, "sc_energy_j")
        lo_k, _, hi_k = F.pcols("sc_energy_j")
        lo = series(rows, param, v, lo_k)[1] if lo_k in rows[0] else None
        hi = series(rows, param, v, hi_k)[1] if hi_k in rows[0] else None
        energies.append(e)
        F.band(ax2, snr, e, lo, hi, label=name, color=c, marker=mk, dx=offs[j])
        outcomes.append({"name": name, "color": c, "marker": mk, "dx": offs[j], "x": snr,
                         "stabilised": series(rows, param, v, "stabilised_fraction")[1],
                         "diverged": series(rows, param, v, "diverged_fraction")[1],
                         "empty": series(rows, param, v, "battery_empty_fraction")[1]})
    ax1.plot([], [], color="k", ls="none", marker="x", label="measured in the loop")
    ax1.plot([], [], color="k", ls="--", lw=0.9, label="paper's parameters, 0 dB")
    ax1.set_yscale("log")
    F.label(ax1, "SNR threshold $\\gamma_0$ (dB)", "per-packet SC power $p_{SC}$ (W, log)",
            f"(a) SC transmit power, path loss {config.path_loss_db:g} dB")
    ax1.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax2.axhline(config.battery_j, color="k", lw=0.9, label=f"battery capacity $p_{{b,0}}$ = {config.battery_j:g} J")
    empty = [r["snr_db"] for r in rows if r["battery_empty_fraction"] > 0]
    if empty:
        ax2.axvspan(min(empty) - step / 2, max(snr_all) + step / 2, color="0.85", zorder=0,
                    label=f"some battery empty from {min(empty):g} dB")
    ax2.set_yscale("log")
    F.label(ax2, "SNR threshold $\\gamma_0$ (dB)", "SC energy per simulation $\\sum_t a_t p_{SC}$ (J, log)",
            "(b) battery energy spent on SC\nline: mean; band: 10th-90th percentile")
    ax2.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    for ax, ser, what in ((ax2, energies, "energies"), (ax1, powers, "powers")):
        spread = F.coincidence(ser)
        if np.isfinite(spread) and spread < F.COINCIDE_REL:
            F.note(ax, f"the {len(ser)} curves' {what} coincide (within {100 * spread:.2g}%);\n"
                       f"markers offset by up to {0.35 * step / 2:.2g} dB to show each", "lower right")
    F.outcome_panel(ax3, snr_all, outcomes, "SNR threshold $\\gamma_0$ (dB)")
    ax3.set_title("(c) " + ax3.get_title(), fontsize=9)
    fig.suptitle(f"{config.method} on {config.plant}, outage {config.outage:g}, {config.sims} sims x "
                 f"{config.steps} steps, no recharge; one packet draws $p_{{SC}}$ x 1 step from the battery",
                 fontsize=9)
    return fig
