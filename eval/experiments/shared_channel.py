"""Beyond the paper: many loops sharing one channel, the joint Lyapunov scheduler
against the field's baselines.

K loops (a mix of the three shipped plants, cycled: tanh pendulum, cartpole, cubic
pendulum, ...) share an SC channel that carries C packets per step
(:mod:`wncs_mj.loop.multi_loop`). For K in ``loop_counts`` and C in ``channels`` every
scheduler of :data:`wncs_mj.wireless.joint_scheduler.SCHEDULERS` runs the same
scenario (the same initial states, fading and noise per loop): ``lyapunov`` (the
paper's drift-plus-penalty, solved jointly with the error bounds first), and the
baselines ``round-robin`` (loop t mod K, as in the tail-based-control work),
``random`` (C random loops) and ``greedy-aoi`` (the C oldest).

Per scenario and scheduler it reports the stabilised share of all loop-simulations,
the mean and worst loop's AoI, the total cost (mean over loops), the SC energy per
loop-step, Jain's fairness index of the loops' AoI, the channel utilisation, and how
often the capacity bound: the share of loop-steps where the error bound demanded a
transmission the channel could not grant (``unserved_share``) and the share where the
error bound forced one (``error_bound_share``). Spreads are 95% Student-t intervals
over simulations of the per-simulation value (stabilised share or mean cost over the
K loops of that simulation); verdicts name a scheduler "ahead" only where its interval
separates from every other scheduler's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval.experiments import base
from wncs_mj.loop import EvaluationConfig, resolve_checkpoints
from wncs_mj.loop.multi_loop import (LoopSpec, MultiLoopConfig, loop_evaluation, parse_loops,
                                     scenario_plugin_identity)
from wncs_mj.wireless.joint_scheduler import SCHEDULERS
from wncs_mj.wireless.link import DEFAULT_BACKOFF_WINDOW

NAME = "shared_channel"
TITLE = "Many loops, one channel: the joint Lyapunov scheduler against round-robin, random and greedy-AoI"

LOWER_IS_BETTER = ("total_cost", "true_cost", "aoi_mean", "worst_aoi_mean", "energy_j_per_loop_step")
HIGHER_IS_BETTER = ("stabilised_share",)


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every loop's settings (:class:`EvaluationConfig`); ``plant`` and
            ``methods`` are set per loop from ``mix``. Default outage 0.05 (packets are
            lost often enough that scheduling matters) and ``clip = monotone``: the
            cubic pendulum's loops are stabilisable at all only with h's monotone
            branch (under the default ``range`` every learned method diverges there,
            README "The paper's mechanisms"), the same named option for every loop and
            scheduler, recorded in the config.
        mix: ``PLANT:METHOD`` entries cycled to make K loops.
        loop_counts: the K values.
        channels: the C values (SC packets per step).
        schedulers: schedulers compared.
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
    """

    evaluation: EvaluationConfig = EvaluationConfig(outage=0.05, clip="monotone")
    mix: tuple[str, ...] = ("double_pendulum_tanh:proposed", "cartpole:proposed",
                            "double_pendulum_cubic:proposed")
    loop_counts: tuple[int, ...] = (2, 4, 8, 16)
    channels: tuple[int, ...] = (1, 2)
    schedulers: tuple[str, ...] = SCHEDULERS
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        base.check_nonempty_tuple("mix", self.mix)
        for entry in self.mix:
            parse_loops(entry)
        base.check_nonempty_tuple("loop_counts", self.loop_counts)
        for k in self.loop_counts:
            base.check_int("loop_counts", k, 1)
        base.check_nonempty_tuple("channels", self.channels)
        for c in self.channels:
            base.check_int("channels", c, 1)
        base.check_nonempty_tuple("schedulers", self.schedulers)
        for s in self.schedulers:
            base.check_choice("schedulers", s, SCHEDULERS)


def loops_of(config: Config, k: int) -> tuple[LoopSpec, ...]:
    """The K loops: ``mix`` cycled."""
    mix = [parse_loops(e)[0] for e in config.mix]
    return tuple(mix[i % len(mix)] for i in range(k))


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    specs = [parse_loops(e)[0] for e in config.mix]
    return [s.plant for s in specs], [s.method for s in specs], base.root_path(config.checkpoints_root)


def scenario(config: Config, k: int, c: int, scheduler: str, mac: str = "scheduled",
             backoff_window: int = DEFAULT_BACKOFF_WINDOW) -> MultiLoopConfig:
    """The :class:`MultiLoopConfig` of one point (``config``: any experiment Config with
    ``evaluation``, ``mix`` and ``checkpoints_root``; ``mac`` and ``backoff_window``: the
    medium access, :mod:`wncs_mj.wireless.link`)."""
    loops = loops_of(config, k)
    return MultiLoopConfig(loops=loops, evaluation=config.evaluation, channels=c, scheduler=scheduler, mac=mac,
                           backoff_window=backoff_window,
                           checkpoints_root=None if config.checkpoints_root is None else str(config.checkpoints_root))


def run_scenarios(configs: Sequence[MultiLoopConfig], cache: base.EvaluationCache,
                  progress: bool) -> list[dict[str, Any]]:
    """Every scenario's summary (:meth:`MultiLoopResult.summary`), cached under
    ``cache.folder`` by the scenario's settings and the checkpoints it reads; the
    uncached ones go to ``cache.executor`` (None: this process) as whole scenarios."""
    from wncs_apps.eval.executor import LocalExecutor, ScenarioBlock
    from wncs_mj.progress import progress as tqdm  # one line per unit off a terminal

    for plant, method, folder in dict.fromkeys(
            (spec.plant, spec.method, resolve_checkpoints(loop_evaluation(cfg, spec.plant), spec.plant))
            for cfg in configs for spec in cfg.loops):
        base.note_unfinished(cache, plant, (method,), folder)
    keys, paths = [], []
    for cfg in configs:
        ident = {"scenario": cfg.to_dict(), "format": base.RESULT_FORMAT,
                 "checkpoints": base.checkpoint_fingerprint([s.plant for s in cfg.loops],
                                                            [s.method for s in cfg.loops],
                                                            base.root_path(cfg.checkpoints_root))}
        plugins = scenario_plugin_identity(cfg, builtins=False)  # an edited plug-in is a new key
        if plugins:
            ident["plugins"] = plugins
        key = "shared-" + base.stable_hash(ident)
        keys.append(key)
        paths.append(Path(cache.folder) / f"{key}.json" if cache.folder is not None else None)
    out: dict[str, dict[str, Any]] = {}
    todo: dict[str, MultiLoopConfig] = {}
    for cfg, key, path in zip(configs, keys, paths):
        usable = not cache.refresh or key in cache.fresh
        if path is not None and usable and path.is_file():
            try:
                out[key] = json.loads(path.read_text())
                continue
            except (OSError, json.JSONDecodeError):
                pass
        todo.setdefault(key, cfg)
    if todo:
        blocks = [(key, ScenarioBlock(cfg)) for key, cfg in todo.items()]
        executor = cache.executor if cache.executor is not None else LocalExecutor()
        # Handed over all at once; each scenario is cached as it lands (on_result), so an
        # interrupted run keeps what finished and no worker waits for a round to end.
        bar = tqdm(total=sum(b.sims * b.steps for _, b in blocks), unit="loop-step",
                   desc=f"{NAME} ({executor.name}, {len(blocks)} scenarios)", disable=not progress,
                   leave=False, dynamic_ncols=True, fine=True)

        def landed(i: int, block: Any, summary: dict[str, Any]) -> None:
            key = blocks[i][0]
            out[key] = summary
            path = paths[keys.index(key)]
            if path is not None:  # the driver writes every cache file: one owner per key
                base.atomic_write_text(path, json.dumps(summary, allow_nan=True))
                cache.fresh.add(key)

        try:
            executor.run([b for _, b in blocks], on_result=landed,
                         on_done=lambda i, b: bar.update(b.sims * b.steps))
        finally:
            bar.close()
    return [out[k] for k in keys]


def _t_interval(values: Sequence[float]) -> tuple[float, float, float]:
    from wncs_apps.eval.report import t_interval

    return t_interval(values)


def _row(k: int, c: int, scheduler: str, summary: Mapping[str, Any], ev: EvaluationConfig) -> base.Row:
    """One CSV row of a scenario's summary."""
    loops = summary["loops"]
    agg = summary["aggregate"]
    stab = np.array([d["per_sim"]["stabilised"] for d in loops], float)  # (K, N)
    cost = np.array([d["per_sim"]["total_cost"] for d in loops], float)
    true = np.array([d["per_sim"]["true_cost"] for d in loops], float)
    energy = np.array([d["per_sim"]["sc_energy_j"] for d in loops], float)
    s_mid, s_lo, s_hi = _t_interval(stab.mean(axis=0))
    s_lo, s_hi = max(s_lo, 0.0), min(s_hi, 1.0)  # a share's interval, clipped to [0, 1]
    with np.errstate(invalid="ignore"):
        c_mid, c_lo, c_hi = _t_interval(cost.mean(axis=0))
        x_mid, x_lo, x_hi = _t_interval(true.mean(axis=0))
    row: base.Row = {
        "loops": k, "channels": c, "scheduler": scheduler,
        "stabilised_share": s_mid, "stabilised_share_ci_low": s_lo, "stabilised_share_ci_high": s_hi,
        "total_cost": c_mid, "total_cost_ci_low": c_lo, "total_cost_ci_high": c_hi,
        "true_cost": x_mid, "true_cost_ci_low": x_lo, "true_cost_ci_high": x_hi,
        "aoi_mean": agg["mean_aoi_mean"], "worst_aoi_mean": agg["worst_aoi_mean"],
        "peak_aoi_mean": agg["mean_peak_aoi_mean"],
        "energy_j_per_loop_step": float(energy.sum(axis=0).mean()) / (k * ev.steps),
        "aoi_fairness_jain": agg["aoi_fairness_jain"], "channel_utilisation": agg["channel_utilisation"],
        "capacity_bound_share": agg["capacity_bound_share"],
        "unserved_share": agg["unserved_forced_share"], "error_bound_share": agg["mean_error_bound_share"],
        "sc_outage_rate": agg["mean_sc_outage_rate"], "diverged_share":
            float(np.mean([np.mean(d["per_sim"]["diverged"]) for d in loops])),
    }
    # the paper's "stable": the share of loop-simulations that never left the bound
    row["bounded_share"] = 1.0 - row["diverged_share"]
    for plant in dict.fromkeys(d["plant"] for d in loops):
        vals = [np.mean(d["per_sim"]["stabilised"]) for d in loops if d["plant"] == plant]
        row[f"stabilised@{plant}"] = float(np.mean(vals))
    return row


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Run every (K, C, scheduler) scenario; write the CSV and the figure."""
    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    points = [(k, c, s) for k in config.loop_counts for c in config.channels for s in config.schedulers]
    summaries = run_scenarios([scenario(config, k, c, s) for k, c, s in points], cache, progress)
    rows = [_row(k, c, s, summ, config.evaluation) for (k, c, s), summ in zip(points, summaries)]
    # the settled share per plant: its own tidy table (the plant a column, not part of a name)
    by_plant = [{"loops": r["loops"], "channels": r["channels"], "scheduler": r["scheduler"],
                 "plant": key.split("@", 1)[1], "stabilised_share": r[key]}
                for r in rows for key in r if key.startswith("stabilised@")]
    rows = [{k: v for k, v in r.items() if not k.startswith("stabilised@")} for r in rows]
    res.tables = {NAME: rows, "by_plant": by_plant}
    for r in rows:
        prefix = f"K={r['loops']}/C={r['channels']}"
        for metric in (*HIGHER_IS_BETTER, *LOWER_IS_BETTER):
            res.summary[f"{prefix}/{r['scheduler']}/{metric}"] = r[metric]
    res.verdicts += verdicts(rows, config)
    ev = config.evaluation
    res.notes.append(
        f"Loops: {', '.join(config.mix)} cycled to K; {ev.sims} simulations x {ev.steps} steps per "
        f"scenario; outage {ev.outage:g}, SNR {ev.snr_db:g} dB, V = {ev.V:g}, delta = {ev.delta:g}, "
        f"clip {ev.clip} (the same for every loop and scheduler), battery {ev.battery_j:g} J. Intervals: "
        "95% Student t over simulations of the per-simulation mean over the K loops.")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def _ahead(rows: Sequence[base.Row], metric: str, higher: bool) -> tuple[str, bool, str]:
    """(best scheduler by mean, separated by intervals from every other, text)."""
    sign = -1.0 if higher else 1.0
    finite = [r for r in rows if math.isfinite(r[metric])]
    if not finite:
        return "none", False, "no finite values"
    best = min(finite, key=lambda r: sign * r[metric])
    lo, hi = f"{metric}_ci_low", f"{metric}_ci_high"
    text = "; ".join(f"{r['scheduler']} {base.fmt(r[metric], 3)}"
                     + (f" [{base.fmt(r[lo], 3)}, {base.fmt(r[hi], 3)}]" if lo in r else "") for r in rows)
    tied = [r["scheduler"] for r in finite if r[metric] == best[metric]]
    if len(tied) > 1:
        return "tie (" + ", ".join(tied) + ")", False, text
    sep = False
    if lo in best:
        others = [r for r in rows if r is not best]
        sep = bool(others) and all(
            (best[lo] > r[hi]) if higher else (best[hi] < r[lo]) for r in others
            if math.isfinite(r.get(lo, math.nan)) and math.isfinite(r.get(hi, math.nan)))
    return str(best["scheduler"]), sep, text


def verdicts(rows: Sequence[base.Row], config: Config) -> list[str]:
    """Which scheduler wins where, from the numbers and their intervals."""
    out: list[str] = []
    judged = (("stabilised_share", True), ("true_cost", False), ("total_cost", False))
    wins: dict[str, dict[str, int]] = {m: {} for m, _ in judged}
    sep_wins: dict[str, dict[str, int]] = {m: {} for m in wins}
    points = sorted({(r["loops"], r["channels"]) for r in rows})
    for k, c in points:
        rs = [r for r in rows if r["loops"] == k and r["channels"] == c]
        parts = []
        for metric, higher in judged:
            best, sep, text = _ahead(rs, metric, higher)
            wins[metric][best] = wins[metric].get(best, 0) + 1
            if sep:
                sep_wins[metric][best] = sep_wins[metric].get(best, 0) + 1
            parts.append(f"{'highest' if higher else 'lowest'} {metric}: {best}"
                         + (" (interval separated from every other scheduler)" if sep
                            else " (intervals overlap: not separated)") + f" — {text}")
        ly = [r for r in rs if r["scheduler"] == "lyapunov"]
        if ly:
            parts.append(f"the capacity cut what lyapunov would have sent at {base.fmt(100 * ly[0]['capacity_bound_share'], 3)}% "
                         f"of (simulation, step) pairs, and the error bound forced {base.fmt(100 * ly[0]['error_bound_share'], 3)}% "
                         "of its loop-steps")
        parts.append("error-forced packets left unserved: "
                     + ", ".join(f"{r['scheduler']} {base.fmt(100 * r['unserved_share'], 3)}%" for r in rs)
                     + " of loop-steps")
        out.append(f"K = {k} loops, C = {c}: " + "; ".join(parts) + ".")
    for metric in reversed(list(wins)):
        unique = {s: n for s, n in wins[metric].items() if not s.startswith("tie")}
        ties = sum(n for s, n in wins[metric].items() if s.startswith("tie"))
        tally = ", ".join(f"{s} at {n}" for s, n in sorted(unique.items(), key=lambda x: -x[1])) or "none alone"
        sep_tally = ", ".join(f"{s} at {n}" for s, n in sorted(sep_wins[metric].items(), key=lambda x: -x[1])) or "none"
        out.insert(0, f"Over the {len(points)} (K, C) points, the best mean {metric}: {tally}"
                      + (f" (tied at {ties})" if ties else "") + f"; ahead with intervals separated from every "
                      f"other scheduler's: {sep_tally}.")
    return out


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored table (no closed loop runs)."""
    return {NAME: _figure(tables[NAME], config)}


def ci_bars(ax: Any, x: np.ndarray, sel: Sequence[base.Row], key: str, name: str, kw: dict[str, Any]) -> None:
    """``key`` of the rows ``sel`` at ``x`` with its 95% interval (``key_ci_low/high``) as error bars."""
    mid = np.array([r[key] for r in sel], float)
    lo = np.array([r[f"{key}_ci_low"] for r in sel], float)
    hi = np.array([r[f"{key}_ci_high"] for r in sel], float)
    err = np.nan_to_num(np.vstack([np.maximum(mid - lo, 0), np.maximum(hi - mid, 0)]))
    ax.errorbar(x, mid, yerr=err, capsize=2, label=name, **kw)


def series_over_k(rows: Sequence[base.Row], column: str) -> Iterator[tuple[int, Any, int, np.ndarray,
                                                                            list[base.Row], dict[str, Any]]]:
    """Per value of ``column`` (colour) and C (line style): (colour index, value, C, x =
    log2 K offset so the series do not overlap, the rows by K, the line's style)."""
    from wncs_apps.eval import figures as F

    cs = sorted({int(r["channels"]) for r in rows})
    values = list(dict.fromkeys(r[column] for r in rows))
    offs = F.offsets(len(values) * len(cs), 0.25)
    styles = ["-", "--", ":", "-."]
    j = 0
    for vi, v in enumerate(values):
        for ci, c in enumerate(cs):
            sel = sorted((r for r in rows if r[column] == v and int(r["channels"]) == c), key=lambda r: r["loops"])
            if not sel:
                continue
            x = np.log2([r["loops"] for r in sel]) + offs[j]
            j += 1
            yield vi, v, c, x, sel, dict(color=f"C{vi}", ls=styles[ci % len(styles)],
                                         marker=F.MARKERS[vi % len(F.MARKERS)], ms=4)


def _figure(rows: list[base.Row], config: Config) -> "plt.Figure":
    """Against K (log2 axis), one colour per scheduler, line style per C: (a) the stabilised
    share with its 95% interval, (b) the mean and worst loop's AoI, (c) the total cost
    and (d) the true-state cost with their intervals (log), (e) SC energy per loop-step,
    (f) the channel utilisation and the share of loop-steps where the capacity left an
    error-forced transmission unserved."""
    from wncs_apps.eval import figures as F

    fig, axes = F.figure(3, nrows=2, width=4.8, height=3.6)
    ks = sorted({int(r["loops"]) for r in rows})
    bars = ci_bars
    for si, s, c, x, sel, kw in series_over_k(rows, "scheduler"):
        ls = kw["ls"]
        name = f"{s}, C={c}"
        bars(axes[0], x, sel, "stabilised_share", name, kw)
        axes[1].plot(x, [r["aoi_mean"] for r in sel], label=name, **kw)
        axes[1].plot(x, [r["worst_aoi_mean"] for r in sel], color=f"C{si}", ls=ls, marker="x", ms=5,
                     alpha=0.6, lw=0.8)
        bars(axes[2], x, sel, "total_cost", name, kw)
        bars(axes[3], x, sel, "true_cost", name, kw)
        axes[4].plot(x, [r["energy_j_per_loop_step"] for r in sel], label=name, **kw)
        axes[5].plot(x, [r["channel_utilisation"] for r in sel], label=name, **kw)
        axes[5].plot(x, [r["unserved_share"] for r in sel], color=f"C{si}", ls=ls, marker="v", ms=4,
                     alpha=0.6, lw=0.8)
    for ax in axes:
        ax.set_xticks(np.log2(ks))
        ax.set_xticklabels([str(k) for k in ks])
    xl = "loops K sharing the channel (-)"
    axes[0].set_ylim(-0.04, 1.04)
    F.label(axes[0], xl, "share of loop-simulations (-)",
            "(a) " + F.STABILISED_TITLE + ", all K loops\nbars: 95% t-interval over simulations")
    F.label(axes[1], xl, "AoI (steps)", "(b) time-mean AoI: mean loop (marker),\nworst loop (x, thin)")
    for ax in (axes[2], axes[3], axes[4]):
        ax.set_yscale("log")
    F.label(axes[2], xl, "total cost (-, log)", "(c) paper's total cost (J + lambda a_t),\nmean over loops, 95% t-interval")
    F.label(axes[3], xl, "true-state cost (-, log)", "(d) cost on the true state,\nmean over loops, 95% t-interval")
    F.label(axes[4], xl, "SC energy per loop-step (J, log)", "(e) battery energy spent on SC packets")
    axes[5].set_ylim(-0.04, 1.04)
    F.label(axes[5], xl, "share (-)", "(f) channel utilisation (marker); error-forced\n"
                                      "packets the capacity left unserved (v, thin)")
    # one legend for the six panels, below them (off the data): colour = scheduler, line = C
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4), fontsize=7.5,
                   title="scheduler, C (colour: scheduler; line style: C)", title_fontsize=7.5)
    ev = config.evaluation
    fig.suptitle(f"K loops ({', '.join(config.mix)} cycled) sharing C SC packets per step; outage "
                 f"{ev.outage:g}, clip {ev.clip}, {ev.sims} sims x {ev.steps} steps", fontsize=9)
    return fig
