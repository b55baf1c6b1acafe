"""Beyond the paper: medium access on the shared channel. Does a central scheduler that
knows every loop's error beat loops that decide alone and contend?

K loops (the shared_channel mix, cycled) share C sub-channels of SC packets per step
(:mod:`wncs_mj.loop.multi_loop`). Four medium-access schemes run the same scenario (the
same initial states, fading and noise per loop; the random-access MACs the same
sub-channel and back-off draws, :mod:`wncs_mj.wireless.link`):

- ``scheduled``: the joint Lyapunov scheduler (central knowledge of every loop's error,
  AoI, battery and queue) grants at most C loops a step, collision-free;
- ``tdma``: fixed slots, loop (t C + j) mod K, no knowledge of the errors;
- ``slotted-aloha``: each loop sends by its own single-loop Lyapunov decision on a random
  sub-channel; two or more senders on one collide;
- ``csma``: the same decisions, plus a back-off of W mini-slots: the earliest sends, ties
  collide, the rest defer.

Per (K, C, MAC): the bounded share (loop-simulations that never diverged), the settled
share (stabilised at the end, :meth:`wncs_mj.plants.Plant.is_stabilised`), the true-state
cost, the AoI and Jain's index of the loops' AoI, the collision share of packets sent,
the deferred share of loop-steps, and the SC energy per delivered packet (NaN where no
packet was delivered: every one collided, or none was sent). Intervals:
95% Student t over simulations of the per-simulation mean over the K loops. The
scheduled + lyapunov scenarios are the shared_channel experiment's (the same cache keys:
computed once for both where the sizes agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval.experiments import base
from wncs_apps.eval.experiments import shared_channel as sc
from wncs_mj.loop import EvaluationConfig
from wncs_mj.wireless.link import DEFAULT_BACKOFF_WINDOW, MEDIUM_ACCESS, RANDOM_ACCESS

NAME = "medium_access"
TITLE = "Medium access on a shared channel: central scheduling against TDMA, slotted ALOHA and CSMA"

DECIDE_ALONE: tuple[str, ...] = RANDOM_ACCESS
"""The MACs whose loops decide alone (no central knowledge): the link's random-access ones."""


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every loop's settings (as shared_channel's: outage 0.05, clip
            monotone, the same for every loop and MAC).
        mix: ``PLANT:METHOD`` entries cycled to make K loops.
        loop_counts: the K values.
        channels: the C values (sub-channels, SC packets per step).
        macs: the medium-access schemes compared (``scheduled`` uses the joint
            ``lyapunov`` scheduler).
        backoff_window: W, CSMA's mini-slots.
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
    """

    evaluation: EvaluationConfig = EvaluationConfig(outage=0.05, clip="monotone")
    mix: tuple[str, ...] = sc.Config.mix
    loop_counts: tuple[int, ...] = (4, 8, 16)
    channels: tuple[int, ...] = (1, 2)
    macs: tuple[str, ...] = MEDIUM_ACCESS
    backoff_window: int = DEFAULT_BACKOFF_WINDOW
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        base.check_nonempty_tuple("mix", self.mix)
        for entry in self.mix:
            sc.parse_loops(entry)
        for name in ("loop_counts", "channels"):
            base.check_nonempty_tuple(name, getattr(self, name))
            for v in getattr(self, name):
                base.check_int(name, v, 1)
        base.check_nonempty_tuple("macs", self.macs)
        for m in self.macs:
            base.check_choice("macs", m, MEDIUM_ACCESS)
        base.check_int("backoff_window", self.backoff_window, 1)


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    return sc.checkpoints_read(config)  # type: ignore[arg-type]


def _row(k: int, c: int, mac: str, summary: Mapping[str, Any], ev: EvaluationConfig) -> base.Row:
    """One CSV row: shared_channel's columns plus the medium access's."""
    from wncs_apps.eval.report import t_interval

    row = sc._row(k, c, "lyapunov", summary, ev)
    loops, agg = summary["loops"], summary["aggregate"]
    per = {key: np.array([d["per_sim"][key] for d in loops], float)  # (K, N)
           for key in ("diverged", "aoi_mean", "sc_energy_j", "delivered", "collisions")}
    # bounded: never diverged (until metrics.py gives bounded_fraction; see the merge note)
    b_mid, b_lo, b_hi = t_interval((1.0 - per["diverged"]).mean(axis=0))
    with np.errstate(invalid="ignore"):
        a_mid, a_lo, a_hi = t_interval(per["aoi_mean"].mean(axis=0))
    delivered = float(per["delivered"].sum())
    out: base.Row = {"loops": k, "channels": c, "mac": mac, "scheduler": "lyapunov"}
    out.update({
        "bounded_share": b_mid, "bounded_share_ci_low": max(b_lo, 0.0), "bounded_share_ci_high": min(b_hi, 1.0),
        "settled_share": row["stabilised_share"], "settled_share_ci_low": row["stabilised_share_ci_low"],
        "settled_share_ci_high": row["stabilised_share_ci_high"],
        "true_cost": row["true_cost"], "true_cost_ci_low": row["true_cost_ci_low"],
        "true_cost_ci_high": row["true_cost_ci_high"],
        "total_cost": row["total_cost"], "total_cost_ci_low": row["total_cost_ci_low"],
        "total_cost_ci_high": row["total_cost_ci_high"],
        "aoi_mean": a_mid, "aoi_mean_ci_low": a_lo, "aoi_mean_ci_high": a_hi,
        "worst_aoi_mean": row["worst_aoi_mean"], "aoi_fairness_jain": row["aoi_fairness_jain"],
        "collisions_per_loop_step": float(per["collisions"].sum()) / (k * ev.sims * ev.steps),
        "collision_share": agg["collision_share"], "deferred_share": agg["deferred_share"],
        "channel_utilisation": row["channel_utilisation"], "unserved_share": row["unserved_share"],
        "energy_j_per_delivered": float(per["sc_energy_j"].sum()) / delivered if delivered else math.nan,
        "delivered_per_loop_step": delivered / (k * ev.sims * ev.steps),
    })
    return out


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Run every (K, C, MAC) scenario; write the CSV and the figure."""
    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    points = [(k, c, m) for k in config.loop_counts for c in config.channels for m in config.macs]
    scenarios = [sc.scenario(config, k, c, "lyapunov", mac=m,  # type: ignore[arg-type]
                             backoff_window=config.backoff_window) for k, c, m in points]
    summaries = sc.run_scenarios(scenarios, cache, progress)
    rows = [_row(k, c, m, s, config.evaluation) for (k, c, m), s in zip(points, summaries)]
    res.tables = {NAME: rows}
    for r in rows:
        for metric in ("bounded_share", "settled_share", "true_cost", "aoi_mean", "collision_share",
                       "energy_j_per_delivered"):
            res.summary[f"K={r['loops']}/C={r['channels']}/{r['mac']}/{metric}"] = r[metric]
    res.verdicts += verdicts(rows)
    ev = config.evaluation
    res.notes.append(
        f"Loops: {', '.join(config.mix)} cycled to K; {ev.sims} simulations x {ev.steps} steps per scenario; "
        f"outage {ev.outage:g}, SNR {ev.snr_db:g} dB, V = {ev.V:g}, delta = {ev.delta:g}, clip {ev.clip}; CSMA "
        f"back-off window W = {config.backoff_window}. scheduled = the joint Lyapunov scheduler; slotted-aloha "
        "and csma loops send by their own single-loop Lyapunov decision. Bounded = never diverged; settled = "
        "stabilised at the end. Intervals: 95% Student t over simulations of the per-simulation mean over the "
        "K loops.")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def _separated(a: base.Row, b: base.Row, metric: str, higher: bool) -> bool:
    """a's interval lies entirely on the better side of b's."""
    lo, hi = f"{metric}_ci_low", f"{metric}_ci_high"
    vals = (a[lo], a[hi], b[lo], b[hi])
    if not all(math.isfinite(v) for v in vals):
        return False
    return a[lo] > b[hi] if higher else a[hi] < b[lo]


def verdicts(rows: Sequence[base.Row]) -> list[str]:
    """Per (K, C): the best MAC per metric, and whether central knowledge (scheduled)
    beats the loops that decide alone, with intervals; then the tally."""
    out: list[str] = []
    judged = (("bounded_share", True), ("settled_share", True), ("true_cost", False))
    points = sorted({(r["loops"], r["channels"]) for r in rows})
    beats: dict[str, list[str]] = {m: [] for m, _ in judged}
    loses: dict[str, list[str]] = {m: [] for m, _ in judged}
    for k, c in points:
        rs = [dict(r, scheduler=r["mac"]) for r in rows if r["loops"] == k and r["channels"] == c]
        parts = []
        for metric, higher in judged:
            best, sep, text = sc._ahead(rs, metric, higher)
            parts.append(f"{'highest' if higher else 'lowest'} {metric}: {best}"
                         + (" (separated)" if sep else " (not separated)") + f" — {text}")
        central = [r for r in rs if r["mac"] == "scheduled"]
        alone = [r for r in rs if r["mac"] in DECIDE_ALONE]
        if central and alone:
            cen = central[0]
            for metric, higher in judged:
                if all(_separated(cen, a, metric, higher) for a in alone):
                    beats[metric].append(f"K={k}/C={c}")
                elif any(_separated(a, cen, metric, higher) for a in alone):
                    loses[metric].append(f"K={k}/C={c}")
        parts.append("collision share of packets sent: " + ", ".join(
            f"{r['mac']} {base.fmt(100 * r['collision_share'], 3)}%" for r in rs))
        parts.append("SC energy per delivered packet (J): " + ", ".join(
            f"{r['mac']} {base.fmt(r['energy_j_per_delivered'], 3)}" for r in rs))
        out.append(f"K = {k} loops, C = {c}: " + "; ".join(parts) + ".")
    head = []
    for metric, _ in judged:
        head.append(f"{metric}: scheduled ahead of every decide-alone MAC (intervals separated) at "
                    f"{len(beats[metric])} of {len(points)} (K, C) points"
                    + (f" ({', '.join(beats[metric])})" if beats[metric] else "")
                    + f", behind one at {len(loses[metric])}"
                    + (f" ({', '.join(loses[metric])})" if loses[metric] else ""))
    out.insert(0, "When does central knowledge of the errors beat loops that decide alone? " + "; ".join(head)
               + ".")
    return out


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored table (no closed loop runs)."""
    return {NAME: _figure(tables[NAME], config)}


def _figure(rows: list[base.Row], config: Config) -> "plt.Figure":
    """Against K (log2 axis), one colour per MAC, solid C = smallest, dashed the next:
    (a) bounded and (b) settled share, (c) true-state cost (log), each with its 95%
    interval; (d) mean AoI with interval and (e) Jain's index of the loops' AoI; (f) the
    collision share of packets sent (marker) and the deferred share of loop-steps (v,
    thin); (g) SC energy per delivered packet (log); (h) delivered packets per loop-step."""
    from wncs_apps.eval import figures as F

    fig, axes = F.figure(4, nrows=2, width=3.8, height=3.2)
    ks = sorted({int(r["loops"]) for r in rows})
    bars = sc.ci_bars
    for mi, m, c, x, sel, kw in sc.series_over_k(rows, "mac"):
        name = f"{m}{' + lyapunov' if m == 'scheduled' else ''}, C={c}"
        bars(axes[0], x, sel, "bounded_share", name, kw)
        bars(axes[1], x, sel, "settled_share", name, kw)
        bars(axes[2], x, sel, "true_cost", name, kw)
        bars(axes[3], x, sel, "aoi_mean", name, kw)
        axes[4].plot(x, [r["aoi_fairness_jain"] for r in sel], label=name, **kw)
        axes[5].plot(x, [r["collision_share"] for r in sel], label=name, **kw)
        axes[5].plot(x, [r["deferred_share"] for r in sel], color=f"C{mi}", ls=kw["ls"], marker="v", ms=4,
                     alpha=0.6, lw=0.8)
        axes[6].plot(x, [r["energy_j_per_delivered"] for r in sel], label=name, **kw)
        axes[7].plot(x, [r["delivered_per_loop_step"] for r in sel], label=name, **kw)
    for ax in axes:
        ax.set_xticks(np.log2(ks))
        ax.set_xticklabels([str(k) for k in ks])
    xl = "loops K sharing the channel (-)"
    for ax in (axes[0], axes[1]):
        ax.set_ylim(-0.04, 1.04)
    F.label(axes[0], xl, "share of loop-simulations (-)", "(a) bounded (never diverged)\nbars: 95% t-interval")
    axes[0].legend(fontsize=6, loc="lower left", ncol=2)
    F.label(axes[1], xl, "share of loop-simulations (-)", "(b) settled (stabilised at the end)\n95% t-interval")
    axes[2].set_yscale("log")
    F.label(axes[2], xl, "true-state cost (-, log)", "(c) cost on the true state,\nmean over loops, 95% t-interval")
    axes[3].set_yscale("log")
    F.label(axes[3], xl, "AoI (steps, log)", "(d) time-mean AoI, mean loop,\n95% t-interval")
    axes[4].set_ylim(-0.04, 1.04)
    F.label(axes[4], xl, "Jain index (-)", "(e) fairness of the loops' AoI\n(1: all equal)")
    axes[5].set_ylim(-0.04, 1.04)
    F.label(axes[5], xl, "share (-)", "(f) collided share of packets sent (marker);\n"
                                      "deferred share of loop-steps (v, thin)")
    axes[6].set_yscale("log")
    F.label(axes[6], xl, "J per delivered packet (log)", "(g) SC battery energy per\ndelivered packet")
    F.label(axes[7], xl, "packets per loop-step (-)", "(h) SC packets delivered\nper loop-step")
    ev = config.evaluation
    fig.suptitle(f"Medium access: K loops ({', '.join(config.mix)} cycled) on C sub-channels; outage "
                 f"{ev.outage:g}, clip {ev.clip}, W = {config.backoff_window}, {ev.sims} sims x {ev.steps} steps",
                 fontsize=9)
    return fig
