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
from typing import Any, Callable, ClassVar

import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base, nonaffine_map
from wncs_apps.eval.paper_numbers import label_verdict
from wncs_mj import CHECKPOINTS_DIR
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
        u_maxes: input ranges U_max of the cubic pendulum to repeat the whole sweep on,
            besides ``plant``: the paper gives none, and at the shipped +-2 every run of
            these sweeps diverges (the cubic headline, nonaffine_map), so a verdict on
            the power claims hangs on it. Each runs on nonaffine_map's plant variant and
            checkpoint set of that range (:func:`nonaffine_map.variant_plant`,
            :func:`nonaffine_map.variant_checkpoints`) and gets its own verdicts, figure
            (``<name>_u<tag>.png``), summary keys (``u<tag>/...``) and rows (``plant``,
            ``u_max`` columns). Empty: ``plant`` only.
        path_loss_dbs: path losses (dB) to repeat every subject's sweep at besides
            ``evaluation.path_loss_db``: the paper states none (its own parameters mean
            0 dB), and which power claims hold hangs on it. Each gets its own verdicts
            (labelled ``path loss X dB``), figure (``..._pl<tag>.png``), summary keys
            (``pl<tag>/...``) and rows (``path_loss_db`` column). Empty: the one path loss.
    """

    SWEEP: ClassVar[str] = ""
    SWEEP_LOW_OPEN: ClassVar[bool] = False
    """Whether the swept values must be strictly positive (deltas) or only >= 0 (kappas)."""

    evaluation: EvaluationConfig = EvaluationConfig()
    plant: str = "double_pendulum_cubic"
    method: str = "proposed"
    snr_dbs: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
    checkpoints_root: str | None = None
    u_maxes: tuple[float, ...] = ()
    path_loss_dbs: tuple[float, ...] = ()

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
        for u in self.u_maxes:
            base.check_finite("u_maxes entry", u, 0.0, low_open=True)
        if len(set(self.u_maxes)) != len(self.u_maxes):
            raise base.ConfigError(f"u_maxes={self.u_maxes!r}: every input range at most once")
        for p in self.path_loss_dbs:
            base.check_finite("path_loss_dbs entry (dB)", p, 0.0)
        if len(set(self.path_loss_dbs)) != len(self.path_loss_dbs):
            raise base.ConfigError(f"path_loss_dbs={self.path_loss_dbs!r}: every path loss at most once")


@dataclass(frozen=True)
class Subject:
    """One plant a power sweep runs on.

    Attributes:
        key: ``""`` for the configured ``plant``, else ``u<tag>`` (prefix of its summary
            keys, suffix of its figure).
        label: how its verdicts name it (``""``: not named, the sweep has one subject).
        plant: registered plant name or MJCF path.
        name: the plant's short name (the ``plant`` column: the file's stem for a path).
        checkpoints: ``EvaluationConfig.checkpoints`` (None: the shipped folder of ``plant``).
        u_max: the plant's input range (largest |control limit|).
        path_loss_db: the path loss it runs at (dB).
    """

    key: str
    label: str
    plant: str
    name: str
    checkpoints: Path | None
    u_max: float
    path_loss_db: float = 0.0


def _input_range(plant: str) -> float:
    """The largest |control limit| of a plant."""
    from wncs_mj.plants import load_plant

    p = load_plant(plant)
    return float(np.max(np.abs(np.concatenate([p.control_low, p.control_high]))))


def subject_names(config: SweepConfig) -> list[tuple[str, str, str]]:
    """(key, plant, name) of every subject, the configured plant first (see
    :class:`Subject`); loads no plant, so figures can be redrawn from stored rows."""
    plants = [config.plant] + [nonaffine_map.variant_plant(u) for u in config.u_maxes]
    keys = [""] + [f"u{nonaffine_map.u_tag(u)}" for u in config.u_maxes]
    return [(k, p, base.plant_label(p)) for k, p in zip(keys, plants)]


def path_losses(config: SweepConfig) -> tuple[float, ...]:
    """The path losses (dB) the sweeps run at: ``evaluation.path_loss_db``, then each other
    entry of ``path_loss_dbs``."""
    base_db = float(config.path_loss_db)
    return (base_db,) + tuple(float(p) for p in config.path_loss_dbs if float(p) != base_db)


def path_loss_key(config: SweepConfig, path_loss_db: float) -> str:
    """``""`` for the evaluation's own path loss, else ``pl<tag>`` (41.12 -> ``pl41p12``)."""
    return "" if path_loss_db == float(config.path_loss_db) else "pl" + f"{path_loss_db:g}".replace(".", "p")


def with_path_loss(config: Any, path_loss_db: float) -> Any:
    """``config`` with its evaluation's path loss set (the view one subject's analysis reads)."""
    import dataclasses

    if float(config.path_loss_db) == float(path_loss_db):
        return config
    return dataclasses.replace(config, evaluation=dataclasses.replace(config.evaluation,
                                                                      path_loss_db=float(path_loss_db)))


def subjects(config: SweepConfig) -> list[Subject]:
    """The configured plant, then one variant per ``config.u_maxes`` entry (each checked
    to have the control limits +-U_max: ConfigError naming the file otherwise), each at
    every path loss of :func:`path_losses` (labelled by it where there are several)."""
    (_, plant0, name0), *variants = subject_names(config)
    u0 = _input_range(plant0)
    plants = [Subject("", f"U_max = {u0:g}, {name0}" if variants else "", plant0, name0,
                      base.plant_checkpoints_or_default(config.checkpoints_root, plant0), u0)]
    for u, (key, plant, name) in zip(config.u_maxes, variants):
        nonaffine_map.check_plant_range(plant, u)
        plants.append(Subject(key, f"U_max = {u:g}, {name}", plant, name,
                              nonaffine_map.variant_checkpoints(u, root=config.checkpoints_root), u))
    losses = path_losses(config)
    out = []
    for s in plants:
        for pl in losses:
            key = "_".join(k for k in (s.key, path_loss_key(config, pl)) if k)
            label = ", ".join(x for x in (s.label, f"path loss {pl:g} dB" if len(losses) > 1 else "") if x)
            out.append(Subject(key, label, s.plant, s.name, s.checkpoints, s.u_max, pl))
    return out


def checkpoints_read(config: SweepConfig) -> tuple[list[str], list[str], Path | None]:
    """(plant folders under the root, methods, checkpoints root) a power experiment reads,
    for its fingerprint: the plant's, then each input range's set."""
    root = base.root_path(config.checkpoints_root)
    folders = [config.plant]
    for u in config.u_maxes:
        f = nonaffine_map.variant_checkpoints(u, root=root)
        top = root if root is not None else CHECKPOINTS_DIR
        folders.append(str(f.relative_to(top)) if f.is_relative_to(top) else str(f))
    return folders, [config.method], root


def least_power_w(snr_db: float, kappa: float, outage: float, path_loss_db: float) -> float:
    """The channel layer's least SC power (W) meeting ``outage`` at ``snr_db``."""
    from wncs_mj.wireless.channel import RicianChannel, RicianChannelConfig

    return RicianChannel(RicianChannelConfig(kappa=kappa, snr_threshold_db=snr_db,
                                             path_loss_db=path_loss_db,
                                             outage_threshold=outage)).least_power_w()


def settings(config: Any, snr: float, kappa: float, delta: float, subject: Subject) -> dict[str, Any]:
    """The EvaluationConfig keywords of one power-sweep run on ``subject``."""
    return base.run_settings(
        config.evaluation, plant=subject.plant, methods=(config.method,), snr_db=float(snr),
        kappa=float(kappa), delta=float(delta), checkpoints=subject.checkpoints)


def sweep(config: Any, param: str, values: tuple[float, ...], subject: Subject, progress: bool,
          desc: str, cache: base.EvaluationCache) -> list[base.Row]:
    """One row per (param value, SNR) on ``subject``. ``config`` has method, snr_dbs,
    outage, path_loss_db, kappa, delta, V, battery_j, sims, steps, seed.

    Every point goes to :func:`base.evaluate_many` at once, so ``--executor ray`` runs
    them side by side (the same results as one by one: cached per point, blocks merged
    bit for bit)."""
    rows: list[base.Row] = []
    jobs = [(float(v), float(snr), float(v) if param == "kappa" else float(config.kappa),
             float(v) if param == "delta" else float(config.delta))
            for v in values for snr in config.snr_dbs]
    if progress:
        print(f"  {desc}" + (f" ({subject.label})" if subject.label else "") + f": {len(jobs)} points",
              flush=True)
    outs = base.evaluate_many([settings(config, snr, kappa, delta, subject) for _, snr, kappa, delta in jobs],
                              cache, progress)
    for (v, snr, kappa, delta), res in zip(jobs, outs):
        out = res[config.method]
        met = out["metrics"]
        energy = np.asarray(out["sc_energy_j_per_sim"], float)
        rows.append({
            "plant": subject.name, "u_max": subject.u_max, "path_loss_db": float(config.path_loss_db),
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


Analyse = Callable[[base.ExperimentResult, Any, Subject, base.EvaluationCache, bool], None]
"""One subject's analysis: sweep it and fill the (scratch) result's tables, summary,
verdicts and notes as if it were the only subject."""


def run_mapped(name: str, title: str, config: Any, out_dir: Path, progress: bool,
               cache: base.EvaluationCache | None, analyse: Analyse,
               figure: Callable[[list[base.Row], Any, str], "Any"]) -> base.ExperimentResult:
    """Run ``analyse`` on every :func:`subjects` entry and merge: the ``name`` table
    concatenated (its rows carry ``plant`` and ``u_max``), other tables one per subject
    (``<table>_u<tag>`` for a variant), summary keys of a variant under ``u<tag>/``,
    verdicts named by the subject's label (after the verdict word, so the report still
    reads their status), notes too unless every subject has them, one figure per subject
    (``figure(rows, config, plant)``)."""
    res = base.new_result(name, title, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    notes: list[tuple[Subject, list[str]]] = []
    for subject in subjects(config):
        part = base.new_result(name, title, config)
        analyse(part, with_path_loss(config, subject.path_loss_db), subject, cache, progress)
        notes.append((subject, part.notes))
        for table, rows in part.tables.items():
            # the sweep's own table gathers every subject (its rows carry plant and
            # u_max); any other (columns that may differ per subject: the model-scale
            # deltas) stays one table per subject, ``<table>_u<tag>`` for a variant
            key = table if table == name or not subject.key else f"{table}_{subject.key}"
            res.tables.setdefault(key, []).extend(rows)
        prefix = f"{subject.key}/" if subject.key else ""
        res.summary.update({prefix + k: v for k, v in part.summary.items()})
        if subject.key:
            res.summary[prefix + "plant"] = subject.name
        res.verdicts += [label_verdict(v, subject.label) if subject.label else v for v in part.verdicts]
    # a note every subject has (the path loss) once, unlabelled; the others named
    common = [n for n in notes[0][1] if all(n in ns for _, ns in notes)]
    res.notes += common
    res.notes += [f"[{subject.label}] {n}" if subject.label else n
                  for subject, ns in notes for n in ns if n not in common]
    return base.finish(res, out_dir, figures_per_subject(name, res.tables[name], config, figure), cache)


def figures_per_subject(name: str, rows: list[base.Row], config: Any,
                        figure: Callable[[list[base.Row], Any, str], "Any"]) -> dict[str, "Any"]:
    """``{name: figure of the configured plant, name_u<tag>: figure of each variant,
    ..._pl<tag>: at each other path loss}`` from the stored rows (split by their ``plant``
    and ``path_loss_db`` columns; rows without one are the plant's, at the evaluation's)."""
    figs: dict[str, Any] = {}
    named = subject_names(config)
    own = float(config.path_loss_db)
    for key, _, plant in named:
        for pl in path_losses(config):
            sub = [r for r in rows if r.get("plant", named[0][2]) == plant
                   and float(r.get("path_loss_db", own)) == pl]
            k = "_".join(x for x in (key, path_loss_key(config, pl)) if x)
            if sub:
                figs[f"{name}_{k}" if k else name] = figure(sub, with_path_loss(config, pl), plant)
    return figs


def stability_caveat(rows: list[base.Row], config: Any) -> str | None:
    """A sentence on whether the plant stays bounded across the sweep, in the paper's terms
    (the bounded share: never left the divergence bound; the settle test beside it).

    Runs whose battery ran empty are told apart: there the plant falling is the paper's
    own mechanism (no transmissions left), not the controller. None when every run is
    bounded (>= 90% of simulations); a "caution" when some run with a charged battery is
    not: the transmissions, energies and the model-scale delta then describe a falling
    plant, not the scheduler's steady state.
    """
    def span(key: str, rs: list[base.Row]) -> str:
        return f"{base.fmt(min(r[key] for r in rs), 3)} to {base.fmt(max(r[key] for r in rs), 3)}"

    charged = [r for r in rows if r["battery_empty_fraction"] == 0]
    emptied = [r for r in rows if r["battery_empty_fraction"] > 0]
    if all(r["bounded_fraction"] >= 0.9 for r in rows):
        return None
    if charged and all(r["bounded_fraction"] >= 0.9 for r in charged):
        return (f"the plant stays bounded wherever the battery lasts: bounded share {span('bounded_fraction', charged)} "
                f"of {config.sims} simulations in the {len(charged)} runs with no battery emptied (settled "
                f"{span('stabilised_fraction', charged)}, the settle test); in the {len(emptied)} runs where "
                f"batteries ran empty (from {base.fmt(min(r['snr_db'] for r in emptied), 3)} dB) bounded "
                f"{span('bounded_fraction', emptied)}: the paper's mechanism (no transmissions left, the "
                "belief is pure prediction).")
    bad = [r for r in charged if r["bounded_fraction"] < 0.9] or rows
    when = "with batteries charged" if charged else "(every run had batteries run empty)"
    return (f"caution, the plant leaves the divergence bound in this sweep {when}: bounded share "
            f"{span('bounded_fraction', bad)} of {config.sims} simulations in {len(bad)} of {len(rows)} runs "
            f"(settled {span('stabilised_fraction', rows)} over the sweep, the settle test; clip {config.clip}, "
            f"nonaffine_share up to {base.fmt(max(r['nonaffine_share'] for r in rows), 3)}); the SNR shape of the "
            "per-packet power is the channel formula's, but transmission counts, energies and the model-scale "
            "delta come from diverging runs.")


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
                 symbol: str, plant: str | None = None) -> "Any":
    """The figure of battery_usage_snr (param delta) and battery_usage_k (param kappa).

    (a) per-packet SC power p_SC (W, log): the channel formula (line), the loop's
    measurement (x) and, dashed, the paper's own parameters (0 dB path loss);
    (b) battery energy spent on SC transmissions per simulation (J, log): mean and
    10th-90th percentile band, the battery capacity p_b,0 (J), and the SNR from which
    some battery ran empty; (c) the stabilised, diverged and battery-empty fractions.
    Series that coincide get offset markers and a note saying by how much they differ.

    Args:
        rows: the sweep's rows (:func:`sweep`) of one plant; param: ``"delta"`` or ``"kappa"``;
        values: the swept values in legend order; symbol: mathtext of the parameter;
        plant: the plant the title names (default ``config.plant``).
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
    fig.suptitle(f"{config.method} on {plant or config.plant}, outage {config.outage:g}, {config.sims} sims x "
                 f"{config.steps} steps, no recharge; one packet draws $p_{{SC}}$ x 1 step from the battery",
                 fontsize=9)
    return fig
