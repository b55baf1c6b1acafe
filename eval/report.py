"""Write ``report.md``: per experiment, under a heading naming the paper's label, the
figure, our numbers beside the paper's (``wncs_apps.eval.paper_numbers``), and plain sentences on
whether the paper's claim holds here, all computed from the measured values.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from wncs_apps.eval.experiments import BEYOND_PAPER, EXPERIMENT_FIGURES, EXPERIMENT_NAMES
from wncs_apps.eval.experiments.base import ExperimentResult, atomic_write_text, fmt
from wncs_apps.eval.paper_numbers import (CLAIM_STATUSES, COST_TOLERANCE, DEPENDS, FAILS, HOLDS, NOT_TESTABLE,
                                PAPER_BANDWIDTH_HZ, PAPER_KAPPA, PAPER_MAX_POWER_W,
                                PAPER_NOISE_DBM_PER_HZ, PAPER_OUTAGE, PAPER_SNR_DB,
                                TREND_SIZE_TOLERANCE, claim_status, claim_status_per_setting,
                                match_verdicts, paper_citation, paper_numbers_for, verdict_status)

MAX_TABLE_ROWS = 40
"""Tables with more rows are linked (CSV) rather than printed."""

POWER_EXPERIMENTS = ("battery_usage_snr", "battery_usage_k", "totalcost_k")


@dataclass
class ReportInputs:
    """Everything the report needs besides the results.

    Attributes:
        preset: the preset name.
        out_dir: where the files are (links in the report are relative to it).
        results: name -> result, for the experiments that ran (or were loaded).
        failures: name -> one-line reason, for experiments that could not run.
        requested: names asked for, in the paper's order.
        wall_s: total wall time of this invocation (s).
        recording: file name of the headline recording, or None.
        recording_note: what happened with the recording (skipped, why).
    """

    preset: str
    out_dir: Path
    results: dict[str, ExperimentResult]
    failures: dict[str, str] = field(default_factory=dict)
    requested: Sequence[str] = EXPERIMENT_NAMES
    wall_s: float = 0.0
    recording: str | None = None
    mismatched: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Runs that served an error model under settings other than its fit's (label -> info)."""
    recording_note: str = ""
    more_recordings: list[tuple[str | None, str]] = field(default_factory=list)
    """(file name or None, a sentence for the report) of each further recording."""
    seed_results: dict[str, list[ExperimentResult]] = field(default_factory=dict)
    """name -> its result at every seed (``--seeds R`` > 1; empty otherwise)."""
    loops_ran: str = "in this process"
    """Where the closed loops ran (``on Ray, <W> CPUs`` or ``in this process``)."""


_TAG_OPEN = re.compile(r"<(?=[A-Za-z/!?])")


def md_text(text: str) -> str:
    """A measured sentence or setting as Markdown text: a ``<`` that would open an HTML tag
    (before a letter, ``/``, ``!`` or ``?``) written ``&lt;``, so a placeholder such as
    ``@box<s>`` shows as written (a bare ``<s>`` struck through the rest of the published
    page); ``K <= N_c`` stays as it is."""
    return _TAG_OPEN.sub("&lt;", text)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(fmt(v) if not isinstance(v, str) else md_text(v) for v in r) + " |")
    return out


def _setting(result: ExperimentResult, name: str) -> Any:
    """A loop setting of a stored result: in its config's ``evaluation`` (or top level)."""
    ev = result.config.get("evaluation")
    return ev.get(name) if isinstance(ev, dict) and name in ev else result.config.get(name)


def claim_counts(name: str, verdicts: Sequence[str]) -> dict[str, int]:
    """The paper's claims an experiment tests, counted by status (``holds``, ``fails``,
    ``not testable here``: :func:`~wncs_apps.eval.paper_numbers.claim_status`), plus
    ``beyond`` / ``beyond_holds``: the verdicts that test no claim of the paper (every
    verdict of an experiment beyond the paper) and how many of those hold. A claim no
    verdict of the run tests counts as not testable here."""
    out = {k: 0 for k in CLAIM_STATUSES}
    if name in BEYOND_PAPER:
        rest = list(verdicts)
    else:
        paired, rest = match_verdicts(name, list(verdicts))
        for _, vs in paired:
            out[claim_status(vs)] += 1
    judged = [verdict_status(v) for v in rest]
    out["beyond"] = sum(st is not None for st in judged)
    out["beyond_holds"] = sum(st == HOLDS for st in judged)
    return out


SUMMARY_RULES = (
    "Each of the paper's claims counts once: **holds** only if every verdict on it holds, "
    "**fails** if any verdict on it does not hold (\"not shown\", the right direction within "
    "the noise, counts as failing), **not testable here** if no verdict of this run tests it or "
    "one says it cannot be tested (a verdict whose closed-loop runs all left the divergence "
    "bound is \"not testable here: every run diverged\", never \"holds\"). \"Stabilises\" is "
    "judged on the paper's terms: the bounded share (never left the divergence bound over T) "
    f"and the cost beside the paper's number (within {COST_TOLERANCE:g}x); the settle test "
    "(stabilised share) is reported beside it. A trend the paper prints at both ends holds "
    "only if ours moves the same way by a comparable amount: our log change end/start within "
    f"{TREND_SIZE_TOLERANCE:g}x of the paper's. A claim mapped over a choice the paper leaves "
    "open (the cubic's input range U_max, the error fit's weighting, ...; each verdict naming "
    "its setting in brackets) is judged at each setting by these rules, then counts over the "
    "settings that can test it as **holds** if it holds at every one, **fails** if it fails at "
    "every one, **depends on an open choice** if it holds at some and fails at others, "
    "otherwise not testable here; its status line gives the map. Checks beyond the "
    "paper's sentences are counted in their own column and never in the claims."
)


def _comparison(result: ExperimentResult) -> list[str]:
    nums = paper_numbers_for(result.name)
    if not nums:
        return []
    rows = []
    for p in nums:
        ours = result.summary.get(p.key)
        if not isinstance(ours, (int, float)) or isinstance(ours, bool):
            rows.append([p.label, p.value, "not measured", "-", p.where])
            continue
        ratio = ours / p.value if p.value else math.nan
        rows.append([p.label, p.value, ours, ratio, p.where])
    return (["**Ours beside the paper's printed numbers** (ratio = ours / paper; each row names "
             "the exact statistic we computed):", ""]
            + _md_table(["statistic", "paper", "ours", "ratio", "paper source"], rows) + [""])


def _claims_and_verdicts(result: ExperimentResult) -> list[str]:
    """Each claim of the paper this experiment tests, quoted with its section, followed by
    our verdicts on it; verdicts that test no single sentence of the paper come last."""
    paired, rest = match_verdicts(result.name, result.verdicts)
    out: list[str] = []
    for claim, verdicts in paired:
        per = claim_status_per_setting(verdicts)
        where = (" (" + "; ".join(f"{label or 'unlabelled'}: {st}" for label, st in per.items()) + ")"
                 if per else "")
        out += [f"> **The paper ({claim.section}):** \"{claim.quote}\"", "",
                f"**Status here: {claim_status(verdicts)}{where}.**", ""]
        if verdicts:
            out += ["**Ours:**", ""] + [f"- {md_text(v)}" for v in verdicts] + [""]
        else:
            out += ["**Ours:** no verdict of this run tests it.", ""]
    if rest:
        out += ["**Further checks** (beyond a single sentence of the paper):", ""]
        out += [f"- {md_text(v)}" for v in rest] + [""]
    return out


def _computed_at(out_dir: Path, name: str) -> str:
    """When a reused result was computed (its result file's modification time, UTC)."""
    from wncs_apps.eval.experiments.base import result_path

    try:
        t = result_path(out_dir, name).stat().st_mtime
    except OSError:
        return "at an unknown time"
    return "at " + _dt.datetime.fromtimestamp(t, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def time_line(inputs: ReportInputs) -> str:
    """The header's time line: what this invocation computed and how long it took, and
    which results it reused from an earlier run (and when those were computed)."""
    ran = [n for n in inputs.requested if n in inputs.results and not inputs.results[n].skipped]
    reused = [n for n in inputs.requested if n in inputs.results and inputs.results[n].skipped]
    parts = []
    if ran:
        parts.append(f"Computed now: {', '.join(ran)} in {fmt(inputs.wall_s, 3)} s of wall time "
                     f"on {platform.machine()}, {os.cpu_count() or 1} CPUs, closed loops {inputs.loops_ran} "
                     "(closed-loop runs cached by an earlier run are reused)")
    else:
        parts.append(f"Computed now: nothing ({fmt(inputs.wall_s, 3)} s to load and write)")
    if reused:
        parts.append("reused from an earlier run: " + ", ".join(
            f"{n} (computed {_computed_at(inputs.out_dir, n)}, "
            f"{fmt(inputs.results[n].elapsed_s, 3)} s then)" for n in reused))
    return "; ".join(parts) + "."


def _tables(result: ExperimentResult) -> list[str]:
    out: list[str] = []
    for table, rows in result.tables.items():
        csv_name = result.files.get(f"csv:{table}", "")
        if not rows:
            continue
        if len(rows) > MAX_TABLE_ROWS:
            out += [f"Table `{table}`: {len(rows)} rows in [{csv_name}]({csv_name}).", ""]
            continue
        cols = list(rows[0].keys())
        out += [f"Table `{table}` ([{csv_name}]({csv_name})):", ""]
        out += _md_table(cols, [[r[c] for c in cols] for r in rows]) + [""]
    return out


def transmit_power_finding() -> list[str]:
    """The transmit-power finding, recomputed from the wireless layer's formula."""
    from wncs_apps.eval.experiments.power_sweep import least_power_w

    p0 = least_power_w(PAPER_SNR_DB, PAPER_KAPPA, PAPER_OUTAGE, 0.0)
    p40 = least_power_w(40.0, 3.0, PAPER_OUTAGE, 0.0)
    return [
        f"With the paper's own parameters (N0 = {PAPER_NOISE_DBM_PER_HZ:g} dBm/Hz, "
        f"W = {PAPER_BANDWIDTH_HZ:g} Hz, gamma0 = {PAPER_SNR_DB:g} dB, kappa = {PAPER_KAPPA:g}, "
        f"outage {PAPER_OUTAGE:g}) the least SC power meeting the outage threshold is "
        f"{p0:.3g} W, and {p40:.3g} W at 40 dB with kappa = 3. The paper's power figures reach "
        f"about {PAPER_MAX_POWER_W:g} W, so its absolute powers cannot come from its stated "
        f"parameters (a factor {PAPER_MAX_POWER_W / p40:.3g} at its most demanding point). The "
        "power experiments therefore add an explicit path loss, stated under each of them; "
        "the shape of every power curve (proportional to 10^(SNR/10), larger for smaller kappa) "
        "does not depend on it, only the absolute scale and whether the battery can run out.",
    ]


def claims_at_a_glance(results: dict[str, ExperimentResult], width: int = 90) -> list[str]:
    """A markdown table of every paper claim the results test: experiment, the claim
    (shortened to ``width`` characters), and its status here with the map of a mapped
    claim (what the README's "claims at a glance" shows, from the latest report)."""
    rows = []
    for name in EXPERIMENT_NAMES:
        if name not in results or name in BEYOND_PAPER:
            continue
        paired, _ = match_verdicts(name, results[name].verdicts)
        for claim, vs in paired:
            quote = " ".join(claim.quote.split())
            quote = quote if len(quote) <= width else quote[: width - 3].rstrip() + "..."
            per = claim_status_per_setting(vs)
            held = [label for label, st in per.items() if label and st == HOLDS]
            failed = [label for label, st in per.items() if label and st == FAILS]
            where = f"holds at {', '.join(held)}; fails at {', '.join(failed)}" if held and failed else ""
            status = claim_status(vs)
            rows.append([name, quote.replace("|", "\\|"), f"**{status}**" + (f" ({where})" if where and status == DEPENDS
                                                                           else "")])
    return _md_table(["experiment", "the paper's claim", "here"], rows) if rows else []


def path_loss_finding(results: dict[str, ExperimentResult]) -> list[str]:
    """Which of the power claims hold at each mapped path loss, and the sentence naming
    those that no single path loss satisfies together. A claim holds at a path loss where
    its verdicts labelled with it (over every input range) hold; empty where no power
    experiment mapped the path loss."""
    import re

    at: dict[float, dict[str, str]] = {}
    names: list[str] = []
    for exp in POWER_EXPERIMENTS:
        if exp not in results:
            continue
        paired, _ = match_verdicts(exp, results[exp].verdicts)
        for i, (claim, vs) in enumerate(paired):
            quote = claim.quote if len(claim.quote) <= 70 else claim.quote[:67].rstrip() + "..."
            label = f"{exp}: \"{quote}\""
            by_pl: dict[float, list[str]] = {}
            for v in vs:
                m = re.search(r"path loss ([0-9.eE+-]+) dB", v.split(":", 1)[0])
                if m:
                    by_pl.setdefault(float(m.group(1)), []).append(v)
            if not by_pl:
                continue
            names.append(label)
            for pl, group in by_pl.items():
                at.setdefault(pl, {})[label] = claim_status(group)
    if len(at) < 2:
        return []
    lines = ["## The power claims over the path loss", "",
             "The paper states no path loss (its own N0, W and SNR give packets far below its ~1 W); each power "
             "sweep ran at every path loss below, its verdicts labelled with it. Status of each claim per path loss:", ""]
    rows = [[n] + [at[pl].get(n, "-") for pl in sorted(at)] for n in names]
    lines += _md_table(["claim"] + [f"{fmt(pl)} dB" for pl in sorted(at)], rows) + [""]
    held = {pl: {n for n, st in claims.items() if st == HOLDS} for pl, claims in at.items()}
    somewhere = sorted(set().union(*held.values()))
    best = max(sorted(at), key=lambda pl: len(held[pl]))
    missing = [n for n in somewhere if n not in held[best]]
    if not somewhere:
        lines += ["No power claim holds at any mapped path loss.", ""]
    elif all(set(somewhere) <= held[pl] for pl in at):
        lines += [f"Every power claim that holds anywhere holds at every mapped path loss ({', '.join(somewhere)}).", ""]
    elif any(set(somewhere) <= held[pl] for pl in at):
        pl = next(p for p in sorted(at) if set(somewhere) <= held[p])
        lines += [f"One path loss satisfies every claim that holds anywhere: {fmt(pl)} dB.", ""]
    else:
        lines += [f"No single path loss satisfies together the claims that hold somewhere: the most at one path "
                  f"loss hold at {fmt(best)} dB ({len(held[best])} of {len(somewhere)}), without "
                  + ", ".join(f"{n} (holds at {', '.join(fmt(p) + ' dB' for p in sorted(at) if n in held[p])})"
                              for n in missing) + ".", ""]
    return lines


def preset_differences(preset: str, names: Sequence[str], against: str = "paper") -> list[str]:
    """The report's section on what this preset runs otherwise than the ``against`` one:
    per experiment, each setting whose value differs (sizes as ``ours (paper's)``; a mapped
    choice, a list, as the values only one of them runs), so a verdict that moves between
    the presets can be traced to a value one of them does not run. Empty for that preset
    itself, or a preset name the presets do not know."""
    from wncs_apps.eval.experiments.base import config_dict
    from wncs_apps.eval.presets import PRESET_NAMES, experiment_config

    if preset == against or preset not in PRESET_NAMES:
        return []

    def flat(d: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in d.items() if k != "evaluation"}
        out.update(d.get("evaluation") or {})
        return out

    rows = []
    for name in names:
        ours, theirs = (flat(config_dict(experiment_config(p, name))) for p in (preset, against))
        for key in sorted(set(ours) | set(theirs)):
            a, b = ours.get(key), theirs.get(key)
            if a == b:
                continue
            if isinstance(a, list) and isinstance(b, list):
                only_b = [v for v in b if v not in a]
                only_a = [v for v in a if v not in b]
                what = "; ".join(part for part in (
                    f"{against} adds {', '.join(map(str, only_b))}" if only_b else "",
                    f"only here: {', '.join(map(str, only_a))}" if only_a else "") if part) or "order"
            else:
                what = f"{a} here, {b} in {against}"
            rows.append([name, f"`{key}`", what])
    if not rows:
        return []
    return ([f"## What the `{against}` preset runs otherwise", "",
             f"Settings of this `{preset}` run that differ from the `{against}` preset's (sizes, and the "
             "values of each mapped choice that only one of them runs): a verdict that differs between "
             "the two presets rests on one of these.", ""]
            + _md_table(["experiment", "setting", f"here vs {against}"], rows) + [""])


def render(inputs: ReportInputs) -> str:
    """The report as markdown text."""
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# wncs-mj: the paper's experiments, reproduced",
        "",
        f"Paper: {paper_citation()}, Section V (Results). Every verdict below first quotes the "
        "paper's claim it tests, then gives ours, computed from the measured numbers; the "
        "experiments beyond the paper, last, say what their numbers show.",
        "",
        f"Preset `{inputs.preset}`, written {now}. {time_line(inputs)}",
        "",
    ]
    rows = []
    totals = {k: 0 for k in (*CLAIM_STATUSES, "beyond", "beyond_holds")}
    for name in inputs.requested:
        if name in inputs.results:
            r = inputs.results[name]
            c = claim_counts(name, r.verdicts)
            for k in totals:
                totals[k] += c[k]
            status = (f"reused (unchanged config; computed {_computed_at(inputs.out_dir, name)})"
                      if r.skipped else "computed now")
            paper = (["-", "-", "-", "-"] if name in BEYOND_PAPER
                     else [str(c[HOLDS]), str(c[FAILS]), str(c[DEPENDS]), str(c[NOT_TESTABLE])])
            rows.append([f"[{name}](#{name})", status, *paper,
                         f"{c['beyond_holds']} of {c['beyond']} hold", fmt(r.elapsed_s, 3)])
        elif name in inputs.failures:
            rows.append([f"[{name}](#{name})", "failed", "-", "-", "-", "-", "-", "-"])
    if rows:
        rows.append(["**all**", "", str(totals[HOLDS]), str(totals[FAILS]), str(totals[DEPENDS]),
                     str(totals[NOT_TESTABLE]), f"{totals['beyond_holds']} of {totals['beyond']} hold", ""])
    lines += _md_table(["experiment", "status", "paper's claims: holds", "fails", "depends on an open choice",
                        "not testable here",
                        "checks beyond the paper",
                        "compute time when computed (s; cached closed-loop runs reused)"], rows) + [""]
    lines += [SUMMARY_RULES, ""]
    glance = claims_at_a_glance(inputs.results)
    if glance:
        lines += ["## The paper's claims at a glance", ""] + glance + [""]
    lines += preset_differences(inputs.preset, [n for n in inputs.requested if n in inputs.results])

    for name in inputs.requested:
        lines += [f"## {name}", ""]
        if name in inputs.failures:
            lines += [f"Not run: {inputs.failures[name]}", ""]
            continue
        if name not in inputs.results:
            continue
        r = inputs.results[name]
        lines += [f"*{r.title}.*", ""]
        labels = EXPERIMENT_FIGURES.get(name, (name,))
        # then the figures an experiment adds per mapped subject (``<name>_u<tag>``)
        labels += tuple(k.removeprefix("png:") for k in r.files
                        if k.startswith(f"png:{name}_") and k.removeprefix("png:") not in labels)
        for label in labels:
            png = r.files.get(f"png:{label}")
            if label != name:
                lines += [f"### {label}", ""]
            if png:
                lines += [f"![{label}]({png})", ""]
        lines += _comparison(r)
        if r.verdicts and name in BEYOND_PAPER:
            lines += ["**What the numbers say** (the paper has no such experiment):", ""]
            lines += [f"- {md_text(v)}" for v in r.verdicts] + [""]
        elif r.verdicts:
            lines += ["**Does the paper's claim hold here?**", ""]
            lines += _claims_and_verdicts(r)
        if r.notes:
            lines += ["Settings: " + md_text(" ".join(r.notes)), ""]
        if name in POWER_EXPERIMENTS:
            pl = _setting(r, "path_loss_db")
            more = [p for p in (_setting(r, "path_loss_dbs") or []) if p != pl]
            lines += [f"Path loss used: **{fmt(pl)} dB**"
                      + (f" (the sweep repeated at {', '.join(fmt(p) + ' dB' for p in more)})" if more else "")
                      + ".", ""]
        lines += _tables(r)

    lines += seed_section(inputs.seed_results)
    lines += ["## Transmit power from the paper's stated parameters", ""] + transmit_power_finding() + [""]
    used = [f"{n}: {fmt(_setting(inputs.results[n], 'path_loss_db'))} dB"
            for n in POWER_EXPERIMENTS if n in inputs.results]
    if used:
        lines += ["Path loss per power experiment: " + "; ".join(used) + ".", ""]
    lines += path_loss_finding(inputs.results)
    mismatched = dict(inputs.mismatched)
    for r in inputs.results.values():
        mismatched.update(getattr(r, "error_model_mismatches", {}) or {})
    if mismatched:
        lines += ["## Error models served under other settings than their fit", "",
                  "These cells run a checkpoint's error model under loop settings other than those it was "
                  "fitted under (the mapped choices: their E_hat is the fit's, not refitted per cell):", ""]
        lines += [f"- {label}: fitted under "
                  + ", ".join(f"{k} {v}" for k, v in info.get("fitted_under", {}).items()) for label, info in
                  sorted(mismatched.items())] + [""]
    lines += ["## Recording", ""]
    if inputs.recording:
        lines += [f"The headline comparison (total_cost on the cubic pendulum) is recorded in "
                  f"[{inputs.recording}]({inputs.recording}); open it with "
                  f"`rerun {inputs.recording}` (or `wncs replay {inputs.recording}`).", ""]
    if inputs.recording_note:
        lines += [inputs.recording_note, ""]
    for _, note in inputs.more_recordings:
        lines += [note, ""]
    return "\n".join(lines)


def write_report(inputs: ReportInputs, path: Path | None = None) -> Path:
    """Render and write ``report.md`` atomically; returns its path."""
    path = Path(path) if path is not None else Path(inputs.out_dir) / "report.md"
    atomic_write_text(path, render(inputs))
    return path


def load_results(out_dir: Path, names: Sequence[str] = EXPERIMENT_NAMES) -> dict[str, ExperimentResult]:
    """Stored results under ``out_dir`` (no config check), for re-rendering a report."""
    import json

    from wncs_apps.eval.experiments.base import result_path

    out: dict[str, ExperimentResult] = {}
    for n in names:
        p = result_path(out_dir, n)
        if p.is_file():
            out[n] = ExperimentResult.from_json_dict(json.loads(p.read_text()))
    return out


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): Student-t interval of the mean over R >= 2 finite values
    (mean +- t_{(1+level)/2, R-1} s / sqrt(R), s the sample standard deviation);
    NaN bounds for fewer than 2 finite values."""
    from scipy import stats

    v = [float(x) for x in values if isinstance(x, (int, float)) and math.isfinite(float(x))]
    if not v:
        return math.nan, math.nan, math.nan
    mean = math.fsum(v) / len(v)
    if len(v) < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(math.fsum((x - mean) ** 2 for x in v) / (len(v) - 1))
    half = float(stats.t.ppf(0.5 + level / 2, len(v) - 1)) * sd / math.sqrt(len(v))
    return mean, mean - half, mean + half


def _method_groups(keys: Sequence[str]) -> dict[tuple[str, str], list[str]]:
    """Summary keys ``<prefix>/<method>/<metric>`` grouped by (prefix, metric): the
    method comparisons a seed interval can decide."""
    from wncs_mj.control.registry import METHODS

    groups: dict[tuple[str, str], list[str]] = {}
    for k in keys:
        parts = k.split("/")
        if len(parts) >= 3 and parts[-2].split("_perfect_comms")[0] in METHODS:
            groups.setdefault(("/".join(parts[:-2]), parts[-1]), []).append(parts[-2])
    return {g: ms for g, ms in groups.items() if len(ms) >= 2}


LOWER_IS_BETTER = ("total_cost", "control_cost", "true_cost")


def seed_section(seed_results: dict[str, list[ExperimentResult]]) -> list[str]:
    """The report's "Across seeds" section (empty list when no experiment has >= 2 seeds).

    Per experiment: every numeric summary value as mean and 95% Student-t interval over
    the R seeds, and, for costs compared between methods (summary keys
    ``<plant>/<method>/<cost>``), a verdict from the intervals: the lowest-mean method
    is "ahead" only where its interval lies entirely below every other method's.
    """
    multi = {n: rs for n, rs in seed_results.items() if len(rs) >= 2}
    if not multi:
        return []
    lines = ["## Across seeds", "",
             "Mean and 95% confidence interval over the seeds (Student t with R - 1 degrees of "
             "freedom on the per-seed values); each seed is a full rerun of the experiment "
             "with new initial states, fading and noise.", ""]
    for name, rs in multi.items():
        seeds = [_setting(r, "seed") for r in rs]
        lines += [f"### {name} ({len(rs)} seeds: {', '.join(map(str, seeds))})", ""]
        keys = [k for k, v in rs[0].summary.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)]
        ci = {k: t_interval([r.summary.get(k, math.nan) for r in rs]) for k in keys}
        verdicts = []
        for (prefix, metric), methods in _method_groups(keys).items():
            if metric not in LOWER_IS_BETTER:
                continue
            ks = {m: f"{prefix}/{m}/{metric}" for m in methods}
            best = min(methods, key=lambda m: ci[ks[m]][0] if math.isfinite(ci[ks[m]][0]) else math.inf)
            others = [m for m in methods if m != best]
            sep = all(ci[ks[best]][2] < ci[ks[m]][1] for m in others)
            verdicts.append(
                f"{prefix}, {metric}: {best} has the lowest mean; "
                + ("its interval lies below every other method's, so it is ahead across seeds"
                   if sep else "its interval overlaps another method's, so the seeds do not separate them")
                + " (" + "; ".join(f"{m} {fmt(ci[ks[m]][0])} [{fmt(ci[ks[m]][1])}, {fmt(ci[ks[m]][2])}]"
                                    for m in methods) + ").")
        if verdicts:
            lines += ["**Method comparisons from the intervals:**", ""] + [f"- {v}" for v in verdicts] + [""]
        rows = [[k, ci[k][0], ci[k][1], ci[k][2]] for k in keys]
        lines += _md_table(["summary value", "mean", "95% CI low", "95% CI high"], rows) + [""]
    return lines


__all__ = ["claim_counts", "SUMMARY_RULES", "seed_section", "t_interval", "ReportInputs", "render", "write_report", "load_results", "transmit_power_finding"]
