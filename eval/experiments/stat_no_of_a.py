"""Table stat_no_of_a and Fig. a_vs_time: SC transmissions and AoI against the outage
threshold.

Paper Sec. V-B-4: tanh double pendulum, SNR threshold 20 dB, V = 20, outage thresholds
1e-4, 1e-3, 1e-2, 1e-1, 100 simulations of 1000 steps. Fig. a_vs_time shows the SC
transmissions over the first 30 steps; the table gives the mean and variance of the
AoI and the number of SC transmissions per simulation.

Which AoI statistic: the paper's mean AoI (~20 with ~50 transmissions in 1000 steps,
2.19 with 454) is the inter-delivery interval, i.e. the AoI just before each delivery
(``peak_aoi_mean``/``peak_aoi_var`` of the loop's metrics); the time average of beta_t
(``aoi_mean``) would be about half of it. Both are in the CSV; the table compares the
peak statistics.

What the paper's own scheduler implies (:func:`wncs_mj.wireless.scheduler.slack_bound_prediction`):
sending needs Gamma = 1, so the virtual queue never exceeds 1 and drops out; with the
error bound slack the sensor sends once the AoI reaches about V and every step until a
packet arrives, so N ~ T (1/(1 - O)) / (V - 1 + 1/(1 - O)): 50 -> 55 per 1000 steps over
the paper's thresholds at V = 20, against its printed 50.07 -> 454.38. Every row carries
that prediction (``sc_per_1000_slack_bound``, ``peak_aoi_slack_bound``); only the error
bound can force more sends, so the experiment maps delta (``delta_multiples``) and the
plant noise (``noise_stds``) and states the largest rise any mapped setting reaches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval.experiments import base
from wncs_apps.eval.paper_numbers import guard_every_run_diverged, trend_matches
from wncs_mj.control.registry import METHODS
from wncs_mj.loop import CA_FEEDBACK_MODES, EvaluationConfig
from wncs_mj.wireless.scheduler import slack_bound_prediction

NAME = "stat_no_of_a"
TITLE = "SC transmissions and AoI against the outage threshold (+ Fig. a_vs_time)"
FIGURE_A_VS_TIME = "a_vs_time"
WINDOW = "window"
"""Table of simulation 0's first steps per outage (a_t, delivered, beta_t) for Fig. a_vs_time."""


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every run's loop settings (:class:`EvaluationConfig`; paper:
            V = 20, SNR threshold 20 dB, delta = 0.3, 100 x 1000), read as
            ``config.V`` etc.; plant, methods, checkpoints, outage (swept), delta (the
            model-scale sweep) and ca_feedback (the feedback table) are set per run.
        plant: paper: tanh double pendulum.
        method: controller (paper: proposed).
        outages: outage-probability thresholds.
        first_steps: steps shown in Fig. a_vs_time (paper: 30).
        delta_multiples: multiples of the model-scale delta
            (:func:`base.model_scale_deltas`) also swept over every outage (table
            ``deltas``); empty: none.
        feedback_outage: outage at which every CA-feedback mode is run (table
            ``ca_feedback``; None: skip).
        noise_stds: plant noise stds (state units per step) also swept over every
            outage (table ``noise``; the paper gives none, ours 1e-4): more noise, larger
            prediction errors, more sends the error bound forces. Empty: none.
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
    """

    evaluation: EvaluationConfig = EvaluationConfig(V=20.0, snr_db=20.0, delta=0.3)
    plant: str = "double_pendulum_tanh"
    method: str = "proposed"
    outages: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1)
    first_steps: int = 30
    delta_multiples: tuple[float, ...] = (1.0, 4.0)
    feedback_outage: float | None = 0.1
    noise_stds: tuple[float, ...] = (1e-3,)
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        base.check_choice("method", self.method, METHODS)
        base.check_nonempty_tuple("outages", self.outages)
        for o in self.outages:
            base.check_finite("outages entry", o, 0.0, 0.999999, low_open=True)
        base.check_positive_int("first_steps", self.first_steps)
        for k in self.delta_multiples:
            base.check_finite("delta_multiples entry", k, 0.0, low_open=True)
        if self.feedback_outage is not None:
            base.check_finite("feedback_outage", self.feedback_outage, 0.0, 0.999999, low_open=True)
        for s in self.noise_stds:
            base.check_finite("noise_stds entry", s, 0.0)


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    return [config.plant], [config.method], base.root_path(config.checkpoints_root)


def _key(outage: float) -> str:
    return f"outage={outage:g}"


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep the outage threshold; write the table CSV, the per-step CSV and both figures."""
    from wncs_mj.progress import progress as tqdm

    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    table: list[base.Row] = []
    per_step: list[base.Row] = []
    window: list[base.Row] = []
    base.prefetch([_settings(config, float(o), config.delta) for o in config.outages]
                  + ([_settings(config, config.feedback_outage, config.delta, ca_feedback=mode)
                      for mode in CA_FEEDBACK_MODES] if config.feedback_outage is not None else []),
                  cache, progress)
    for o in tqdm(config.outages, desc=NAME, disable=not progress, leave=False):
        out = base.evaluate(_settings(config, float(o), config.delta), cache, progress)[config.method]
        met = out["metrics"]
        sc = met["sc_scheduled"]
        rate = 1000.0 * float(np.mean(out["sc_rate_per_sim"]))
        table.append({"outage": float(o), "peak_aoi_mean": met["peak_aoi_mean"],
                      "peak_aoi_var": met["peak_aoi_var"], "aoi_time_mean": met["aoi_mean"],
                      "aoi_time_var": met["aoi_var"], "sc_transmissions": sc,
                      "sc_per_1000_steps": rate,
                      "sc_per_1000_steps_se": 1000.0 * base.mean_se(out["sc_rate_per_sim"])[1],
                      "sc_delivered": met["sc_delivered"],
                      "steps_run_mean": float(np.mean(out["steps_run_per_sim"])),
                      "diverged_fraction": met["diverged"] / out["sims"],
                      "bounded_fraction": met["bounded_fraction"],
                      "stabilised_fraction": met["stabilised_fraction"],
                      "total_cost": met["total_cost"], "delta": config.delta,
                      **base.mechanism_columns(out), **_slack_columns(config, float(o))})
        first = out["scheduled_first"][: config.first_steps]
        cum = np.cumsum(first)
        for t, (a, c) in enumerate(zip(first, cum)):
            per_step.append({"outage": float(o), "step": t, "scheduled_fraction": float(a),
                             "cumulative_transmissions": float(c)})
        win_s = out.get("window_scheduled", [])
        for t, (a, d, b) in enumerate(zip(win_s, out.get("window_delivered", []),
                                          out.get("window_aoi", []))):
            window.append({"outage": float(o), "step": t, "scheduled": int(a), "delivered": int(d),
                           "aoi": float(b), "diverged_at": int(out.get("window_diverged_at", -1))})
        k = _key(float(o))
        res.summary[f"{k}/aoi_mean"] = met["peak_aoi_mean"]
        res.summary[f"{k}/aoi_var"] = met["peak_aoi_var"]
        res.summary[f"{k}/aoi_time_mean"] = met["aoi_mean"]
        res.summary[f"{k}/sc_per_1000_steps"] = rate
        res.summary[f"{k}/sc_transmissions"] = sc
    res.tables = {NAME: table, FIGURE_A_VS_TIME: per_step}
    if window:
        res.tables[WINDOW] = window
    _assess(res, table, V=config.V)
    res.verdicts.append("measured SC outage per threshold (scheduled packets that faded; the link is "
                        "powered to meet the threshold): "
                        + ", ".join(f"{r['outage']:g}: {base.fmt(r['sc_outage_rate'], 3)}" for r in table)
                        + "; CA outage " + ", ".join(f"{r['outage']:g}: {base.fmt(r['ca_outage_rate'], 3)}"
                                                     for r in table) + ".")
    if config.delta_multiples:
        ref_outage = 1e-3 if 1e-3 in config.outages else float(config.outages[0])
        deltas, e, xm = base.model_scale_deltas(_settings(config, ref_outage, config.delta),
                                                config.method, config.delta_multiples, cache, progress)
        res.summary["model_delta/base"] = e
        res.summary["model_delta/x_norm_median"] = xm
        rows_d: list[base.Row] = []
        base.prefetch([_settings(config, float(o), d) for d in deltas for o in config.outages], cache, progress)
        for k, d in zip(config.delta_multiples, deltas):
            for o in config.outages:
                out = base.evaluate(_settings(config, float(o), d), cache, progress)[config.method]
                rows_d.append(_row(float(o), d, k, out, config))
        res.tables["deltas"] = rows_d
        res.notes.append(f"{base.DELTA_RULE}; reference run at outage {ref_outage:g}: median ||x|| "
                         f"{base.fmt(xm, 3)}, E_hat = {base.fmt(e, 3)}; multiples "
                         + ", ".join(f"{k:g} (delta {base.fmt(d, 3)})" for k, d in zip(config.delta_multiples, deltas))
                         + ".")
        for k, d in zip(config.delta_multiples, deltas):
            sub = [r for r in rows_d if r["delta_multiple"] == k]
            _assess(res, sub, f"delta = {base.fmt(d, 3)} ({k:g} x the model-scale value): ", V=config.V)
            binds = [r for r in sub if r["error_bound_share"] > 0]
            res.verdicts.append(
                f"{'holds' if len(binds) == len(sub) else 'does not hold'}: at delta = {base.fmt(d, 3)} the "
                f"error constraint E_hat <= delta binds at {len(binds)} of {len(sub)} outage thresholds "
                "(share of steps it forced a transmission: "
                + ", ".join(f"{r['outage']:g}: {base.fmt(100 * r['error_bound_share'], 3)}%" for r in sub)
                + f"; at the paper's delta {config.delta:g}: "
                + ", ".join(f"{r['outage']:g}: {base.fmt(100 * r['error_bound_share'], 3)}%" for r in table)
                + ").")
        res.tables["delta_side_by_side"] = _side_by_side(table, rows_d, config.delta)
    if config.feedback_outage is not None:
        rows_f: list[base.Row] = []
        for mode in CA_FEEDBACK_MODES:
            out = base.evaluate(_settings(config, config.feedback_outage, config.delta, ca_feedback=mode),
                                cache, progress)[config.method]
            rows_f.append({"ca_feedback": mode, **_row(config.feedback_outage, config.delta, 1.0, out, config)})
        res.tables["ca_feedback"] = rows_f
        n = config.sims
        for r in rows_f:
            res.summary[f"ca_feedback={r['ca_feedback']}/diverged_fraction"] = r["diverged_fraction"]
        res.verdicts.append(
            f"CA feedback at outage {config.feedback_outage:g}, V = {config.V}, delta {config.delta:g}: diverged "
            "simulations (95% Wilson interval) "
            + ", ".join(f"{r['ca_feedback']} {base.share_text(r['diverged_fraction'], n)}" for r in rows_f)
            + "; measured CA outage " + ", ".join(f"{r['ca_feedback']} {base.fmt(r['ca_outage_rate'], 3)}"
                                                  for r in rows_f)
            + " (piggyback equals none with zero delay: the delivered x_t already contains the applied "
              "actions).")
        ack = next((r for r in rows_f if r["ca_feedback"] == "ack"), None)
        if ack is not None:
            lo, hi = base.wilson_interval(int(round(ack["diverged_fraction"] * n)), n)
            word = "holds" if hi <= 0.1 else "not shown" if ack["diverged_fraction"] <= 0.1 else "does not hold"
            res.verdicts.append(f"{word}: with the default ack at most 10% of simulations diverge at outage "
                                f"{config.feedback_outage:g} ({base.share_text(ack['diverged_fraction'], n)}; "
                                "'holds' needs the interval's upper end <= 0.1).")
    rows_n: list[base.Row] = []
    if config.noise_stds:
        base.prefetch([_settings(config, float(o), config.delta, noise_std=float(s))
                       for s in config.noise_stds for o in config.outages], cache, progress)
        for s in config.noise_stds:
            for o in config.outages:
                out = base.evaluate(_settings(config, float(o), config.delta, noise_std=float(s)),
                                    cache, progress)[config.method]
                rows_n.append({"noise_std": float(s), **_row(float(o), config.delta, 1.0, out, config)})
        res.tables["noise"] = rows_n
    _own_equations(res, config, table, res.tables.get("deltas", []), rows_n)
    res.notes.append(f"{config.method} on {config.plant}, V = {config.V}, SNR threshold "
                     f"{config.snr_db} dB, {config.sims} sims x {config.steps} steps. "
                     "AoI mean/variance: the AoI just before each delivery (see module doc); "
                     "SC transmissions: scheduled a_t = 1 per simulation, and the rate per 1000 steps run.")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def _settings(config: Config, outage: float, delta: float, **extra: object) -> dict[str, object]:
    """The EvaluationConfig keywords of one run."""
    return base.run_settings(
        config.evaluation, plant=config.plant, methods=(config.method,), outage=float(outage),
        delta=float(delta),
        checkpoints=base.plant_checkpoints_or_default(config.checkpoints_root, config.plant),
        **extra)


def _side_by_side(table: list[base.Row], rows_d: list[base.Row], paper_delta: float) -> list[base.Row]:
    """One row per outage threshold: transmissions per 1000 steps (with their standard
    error), ``error_bound_share``, ``nonaffine_share`` and the diverged fraction at the
    paper's delta and at each model-scale delta, side by side (columns
    ``<quantity>@delta=<value>``)."""
    out: list[base.Row] = []
    for r0 in sorted(table, key=lambda r: r["outage"]):
        row: base.Row = {"outage": r0["outage"]}
        runs = [(paper_delta, r0)] + [(r["delta"], r) for r in rows_d if r["outage"] == r0["outage"]]
        for d, r in runs:
            row.update(base.delta_columns(r, d, {"sc_per_1000": "sc_per_1000_steps",
                                                 "sc_per_1000_se": "sc_per_1000_steps_se",
                                                 "error_bound": "error_bound_share",
                                                 "nonaffine": "nonaffine_share",
                                                 "diverged": "diverged_fraction"}))
        out.append(row)
    return out


def _slack_columns(config: Config, outage: float) -> base.Row:
    """What the paper's own scheduler gives at this outage with the error bound slack."""
    p = slack_bound_prediction(config.V, outage)
    return {"sc_per_1000_slack_bound": 1000.0 * p.sends_per_step, "peak_aoi_slack_bound": p.peak_aoi_mean}


def _rise(rows: list[base.Row]) -> float:
    """Transmissions per 1000 steps at the loosest threshold over the strictest."""
    rows = sorted(rows, key=lambda r: r["outage"])
    lo, hi = rows[0]["sc_per_1000_steps"], rows[-1]["sc_per_1000_steps"]
    return hi / lo if lo > 0 else math.nan


def _own_equations(res: base.ExperimentResult, config: Config, table: list[base.Row],
                   rows_d: list[base.Row], rows_n: list[base.Row]) -> None:
    """The statement beside the verdicts: the paper's own scheduler's prediction, ours and
    the paper's rise, and the largest rise any mapped setting (delta, noise) reaches."""
    f = base.fmt
    rows = sorted(table, key=lambda r: r["outage"])
    lo, hi = rows[0], rows[-1]
    pred = (lo["sc_per_1000_slack_bound"], hi["sc_per_1000_slack_bound"])
    paper = (_paper(lo["outage"]), _paper(hi["outage"]))
    mapped = [(f"the paper's delta {config.delta:g}", _rise(table))]
    for k in sorted({r["delta_multiple"] for r in rows_d}):
        sub = [r for r in rows_d if r["delta_multiple"] == k]
        mapped.append((f"delta {f(sub[0]['delta'], 3)}", _rise(sub)))
    for s in sorted({r["noise_std"] for r in rows_n}):
        mapped.append((f"noise {s:g}", _rise([r for r in rows_n if r["noise_std"] == s])))
    finite = [(label, r) for label, r in mapped if math.isfinite(r)]
    best = max(finite, key=lambda x: x[1]) if finite else ("none", math.nan)
    res.summary["slack_bound/rise"] = pred[1] / pred[0]
    res.summary["mapped/largest_rise"] = best[1]
    res.verdicts.append(
        f"the paper's own equations: with the error bound slack its scheduler (eq. final_problem; the "
        f"queue never exceeds 1) sends once the AoI reaches V = {config.V:g} and then every step until a "
        f"packet arrives, N ~ T/(1 - O)/(V - 1 + 1/(1 - O)): {f(pred[0])} -> {f(pred[1])} per 1000 steps "
        f"from outage {lo['outage']:g} to {hi['outage']:g} (x{f(pred[1] / pred[0], 3)}); ours "
        f"{f(lo['sc_per_1000_steps'])} -> {f(hi['sc_per_1000_steps'])} (x{f(_rise(table), 3)}); the paper "
        f"prints {f(paper[0])} -> {f(paper[1])} (x{f(paper[1] / paper[0], 3)}). Only the error bound can force "
        "more sends; the largest rise over the mapped settings ("
        + ", ".join(f"{label}: x{f(r, 3)}" for label, r in mapped)
        + f") is x{f(best[1], 3)} at {best[0]}.")


def _row(outage: float, delta: float, multiple: float, out: dict, config: Config) -> base.Row:
    met = out["metrics"]
    return {"outage": outage, "delta": float(delta), "delta_multiple": float(multiple),
            "peak_aoi_mean": met["peak_aoi_mean"], "peak_aoi_var": met["peak_aoi_var"],
            "sc_transmissions": met["sc_scheduled"],
            "sc_per_1000_steps": 1000.0 * float(np.mean(out["sc_rate_per_sim"])),
            "sc_per_1000_steps_se": 1000.0 * base.mean_se(out["sc_rate_per_sim"])[1],
            "steps_run_mean": float(np.mean(out["steps_run_per_sim"])),
            "diverged_fraction": met["diverged"] / out["sims"],
            "bounded_fraction": met["bounded_fraction"],
            "stabilised_fraction": met["stabilised_fraction"], "total_cost": met["total_cost"],
            **base.mechanism_columns(out), **_slack_columns(config, outage)}


def _assess(res: base.ExperimentResult, table: list[base.Row], prefix: str = "", V: float = 20.0) -> None:
    first = len(res.verdicts)
    _judge(res, table, prefix, V)
    tail = res.verdicts[first:]
    guard_every_run_diverged(tail, [r.get("bounded_fraction", 1.0) for r in table])
    res.verdicts[first:] = tail


def _judge(res: base.ExperimentResult, table: list[base.Row], prefix: str = "", V: float = 20.0) -> None:
    f = base.fmt
    rows = sorted(table, key=lambda r: r["outage"])
    sc = [r["sc_per_1000_steps"] for r in rows]
    aoi = [r["peak_aoi_mean"] for r in rows]
    lo, hi = rows[0], rows[-1]
    se = [r["sc_per_1000_steps_se"] for r in rows]
    gap, noise = sc[-1] - sc[0], 2.0 * math.hypot(se[0], se[-1])
    # grows: no step down beyond 2 standard errors of the two points, and a rise overall
    grows = all(b - a >= -2.0 * math.hypot(ea, eb) for a, b, ea, eb in zip(sc, sc[1:], se, se[1:])) \
        and sc[-1] > sc[0]
    # size as well as sign, against the paper's printed ends (paper_numbers.trend_matches)
    sized, size_text = trend_matches((sc[0], sc[-1]), (_paper(lo["outage"]), _paper(hi["outage"])))
    word = ("holds" if grows and gap > noise and sized else
            "not shown" if grows and gap <= noise else "does not hold")
    res.verdicts.append(f"{prefix}{word}: SC transmissions per 1000 steps "
                        f"{'grow' if grows else 'do not grow'} with the outage threshold"
                        f"{'' if sized else ', not by the paper size'} (size: {size_text}; "
                        "no step down beyond 2 standard errors; "
                        + ", ".join(f"{r['outage']:g}: {f(r['sc_per_1000_steps'])} +- {f(e, 2)}"
                                    for r, e in zip(rows, se))
                        + f"; rise {f(gap, 3)} against 2 standard errors {f(noise, 2)}"
                        + "; paper: " + ", ".join(f"{r['outage']:g}: {f(_paper(r['outage']))}" for r in rows)
                        + "; E_hat > delta forced "
                        + ", ".join(f"{f(100 * r['error_bound_share'], 3)}%" for r in rows)
                        + " of steps)"
                        + ("" if word == "holds" else
                           f"; reason: the paper's own scheduler predicts "
                           f"{f(1000 * slack_bound_prediction(V, lo['outage']).sends_per_step)} -> "
                           f"{f(1000 * slack_bound_prediction(V, hi['outage']).sends_per_step)} here "
                           f"(V = {V:g}, error bound slack), so the "
                           "paper's rise needs the error bound to force sends")
                        + ".")
    falls = base.monotone(aoi, increasing=False) and aoi[-1] < aoi[0]
    sized, size_text = trend_matches((aoi[0], aoi[-1]), (_paper(lo["outage"], "aoi_mean"),
                                                          _paper(hi["outage"], "aoi_mean")))
    ok = falls and sized
    res.verdicts.append(f"{prefix}{'holds' if ok else 'does not hold'}: the mean AoI "
                        f"{'falls' if falls else 'does not fall monotonically'} as the threshold grows"
                        f"{'' if sized else ', not by the paper size'} ("
                        + ", ".join(f"{r['outage']:g}: {f(r['peak_aoi_mean'])}" for r in rows)
                        + f"; size: {size_text}).")
    div = [r for r in rows if r["diverged_fraction"] > 0]
    if div:
        res.verdicts.append(
            prefix + "caution: the plant diverged in " + ", ".join(
                f"{f(100 * r['diverged_fraction'], 3)}% of sims at {r['outage']:g} (mean {f(r['steps_run_mean'], 4)} "
                f"steps run)" for r in div)
            + "; counts are per simulation over the steps run, the per-1000-steps rate over those steps.")
    if prefix:
        return
    res.verdicts.append(f"at the strictest threshold ({lo['outage']:g}) transmissions come every "
                        f"{f(lo['peak_aoi_mean'], 3)} steps on average (paper: about 20); at "
                        f"{hi['outage']:g} every {f(hi['peak_aoi_mean'], 3)} (paper: 2.19).")


def _paper(outage: float, what: str = "sc_per_1000_steps") -> float:
    """The paper's printed value for this outage threshold (NaN where it prints none)."""
    from wncs_apps.eval.paper_numbers import paper_numbers_for

    for p in paper_numbers_for(NAME):
        if p.key == f"{_key(outage)}/{what}":
            return p.value
    return float("nan")


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return {NAME: _table_figure(tables[NAME], config),
            FIGURE_A_VS_TIME: _time_figure(tables.get(WINDOW) or [], tables[FIGURE_A_VS_TIME], config)}


def _table_figure(table: list[base.Row], config: Config) -> "plt.Figure":
    """The table as four panels against the outage threshold (log axis): peak AoI mean
    (steps) and variance (steps^2), SC transmissions per 1000 steps, and the diverged and
    stabilised fractions; the paper's printed values as hollow markers, what the paper's
    own scheduler gives with the error bound slack as a dotted line."""
    from wncs_apps.eval import figures as F

    rows = sorted(table, key=lambda r: r["outage"])
    o = np.array([r["outage"] for r in rows], float)
    fig, axes = F.figure(4, width=3.4, height=3.2)
    xl = r"outage threshold $\tilde{O}$ (-, log)"
    panels = (("peak_aoi_mean", "aoi_mean", "peak AoI, mean (steps)", "(a) peak AoI: beta just before a delivery"),
              ("peak_aoi_var", "aoi_var", r"peak AoI, variance (steps$^2$)", "(b) peak AoI variance"),
              ("sc_per_1000_steps", "sc_per_1000_steps", "SC transmissions per 1000 steps (-, log)",
               "(c) SC transmissions (a_t = 1)"))
    for ax, (key, paper_key, yl, title) in zip(axes, panels):
        ax.plot(o, [r[key] for r in rows], marker="o", color="C0", label="ours")
        paper = [_paper(v, paper_key) for v in o]
        if any(np.isfinite(paper)):
            ax.plot(o, paper, marker="s", mfc="none", ls="--", color="k", label="paper (its table)")
        own = {"sc_per_1000_steps": lambda p: 1000.0 * p.sends_per_step, "peak_aoi_mean": lambda p: p.peak_aoi_mean,
               "peak_aoi_var": lambda p: p.peak_aoi_var}.get(key)
        if own is not None:
            grid = np.geomspace(o.min(), o.max(), 60)
            ax.plot(grid, [own(slack_bound_prediction(config.V, float(v))) for v in grid], ls=":", color="C3",
                    label="paper's own scheduler,\nerror bound slack (closed form)")
        ax.set_xscale("log")
        if key == "sc_per_1000_steps":
            ax.set_yscale("log")
        F.label(ax, xl, yl, title)
        ax.legend(fontsize=7, loc="best")
    F.stabilised_panel(axes[3], o, {config.method: [r["stabilised_fraction"] for r in rows]}, xl,
                       diverged={config.method: [r["diverged_fraction"] for r in rows]})
    axes[3].set_xscale("log")
    axes[3].set_title("(d) " + F.STABILISED_TITLE + "\ndashed: diverged fraction", fontsize=9)
    axes[3].legend(fontsize=7, loc="center left")
    fig.suptitle(f"{config.plant}, {config.method}, V = {config.V:g}, SNR threshold {config.snr_db:g} dB, "
                 f"{config.sims} sims x {config.steps} steps", fontsize=9)
    return fig


def _time_figure(window: list[base.Row], per_step: list[base.Row], config: Config) -> "plt.Figure":
    """One panel per outage threshold: simulation 0's AoI beta_t (steps) over a window of
    about six peak-AoI periods, its transmissions marked on the curve (filled: delivered,
    cross: lost in a fade) and its divergence step. Without the window table (an older
    result) it falls back to the share of simulations transmitting per step."""
    from wncs_apps.eval import figures as F

    src = window or per_step
    outs = sorted({r["outage"] for r in src})
    # thresholds whose series are identical share one panel (and say so)
    def signature(o: float) -> tuple[Any, ...]:
        return tuple((r["step"], r.get("aoi"), r.get("scheduled"), r.get("delivered"),
                      r.get("diverged_at"), r.get("scheduled_fraction"))
                     for r in sorted((r for r in src if r["outage"] == o), key=lambda r: r["step"]))

    groups: dict[tuple[Any, ...], list[float]] = {}
    for o in outs:
        groups.setdefault(signature(o), []).append(o)
    same = {g[0]: g for g in groups.values()}
    outs = list(same)
    fig, axes = F.figure(1, len(outs), width=8.0, height=1.7 if len(outs) > 1 else 2.4, sharex=True)
    if window:
        peak = max((max((r["aoi"] for r in window if r["outage"] == o), default=1.0) for o in outs),
                   default=1.0)
        length = max(r["step"] for r in window) + 1
        span = int(min(length, max(60, 6 * peak)))
        divs = [r["diverged_at"] for r in window if 0 <= r["diverged_at"] < length]
        if divs:  # show where the plant diverges too (the story at a loose threshold)
            span = int(min(length, max(span, max(divs) + 0.15 * span)))
    for ax, o in zip(axes, outs):
        otxt = rf"$\tilde{{O}}$ = " + ", ".join(f"{v:g}" for v in same[o])
        if len(same[o]) > 1:
            otxt += " (identical: the same steps sent and delivered under each)"
        if not window:
            sub = [r for r in per_step if r["outage"] == o]
            ax.step([r["step"] for r in sub], [r["scheduled_fraction"] for r in sub], where="mid")
            ax.set_ylim(-0.05, 1.05)
            F.label(ax, "time step t (steps)", "share with a_t = 1 (-)", otxt)
            continue
        sub = sorted((r for r in window if r["outage"] == o and r["step"] < span), key=lambda r: r["step"])
        t = np.array([r["step"] for r in sub])
        b = np.array([r["aoi"] for r in sub], float)
        a = np.array([r["scheduled"] for r in sub], bool)
        d = np.array([r["delivered"] for r in sub], bool)
        ax.step(t, b, where="post", color="C0", lw=1.0, label=r"AoI $\beta_t$")
        ax.plot(t[a & d], b[a & d], ls="none", marker="v", color="C2", ms=5,
                label=f"a_t = 1, delivered ({int((a & d).sum())})")
        ax.plot(t[a & ~d], b[a & ~d], ls="none", marker="x", color="C3", ms=6,
                label=f"a_t = 1, lost ({int((a & ~d).sum())})")
        div = sub[0]["diverged_at"] if sub else -1
        if 0 <= div < span:
            ax.axvline(div, color="k", ls="--", lw=1.0, label=f"diverged at t = {div}")
        ax.set_ylim(0, max(b.max() if b.size else 1.0, 1.0) * 1.15)
        F.label(ax, "time step t (steps)", r"AoI $\beta_t$ (steps)", otxt, fontsize=8)
        ax.legend(fontsize=6.5, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(f"SC transmissions and AoI of simulation 0, {config.plant}, V = {config.V:g}, "
                 f"SNR threshold {config.snr_db:g} dB", fontsize=9)
    return fig
