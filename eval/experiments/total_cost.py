"""Fig. total_cost: log total cost per system for DKAC, DKUC and the proposed model.

Paper Sec. V-B-2: eq. (mainProblem)'s total cost (1/T)(sum J_t + lambda sum a_t),
100 simulations of 1000 steps, V = 10, on the tanh double pendulum, the cartpole and
the cubic double pendulum, with the time-averaged control cost and SC transmissions
per step. Our references beside them: the proposed model with perfect communication
(every state and command delivered) and the oracle (LQR on MuJoCo's linearisation).
Because J_t is measured on the controller's belief x_tilde, we also give the cost on
the true state and the fraction of simulations that were stabilised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base
from wncs_apps.eval.paper_numbers import (COST_TOLERANCE, cost_matches, label_verdict, paper_value,
                                         unless_every_run_diverged)
from wncs_mj.control.registry import BASELINE_METHODS, LEARNED_METHODS, METHODS, PROPOSED_METHOD, REFERENCE_METHODS
from wncs_mj.errors import CheckpointError
from wncs_mj.loop import CLIP_CHOICES, EvaluationConfig
from wncs_mj.loop.config import FEEDFORWARDS

NAME = "total_cost"
TITLE = "Log total cost per system: DKAC, DKUC, proposed (+ perfect comms, oracle)"

PLANTS = ("double_pendulum_tanh", "cartpole", "double_pendulum_cubic")
SHIPPED_SET = "shipped"
"""The label of the main checkpoints (``checkpoints_root``) where ``checkpoint_sets`` are run."""
STABLE_FRACTION = 0.9
"""A method 'achieves stability' (the paper's term: bounded state and cost) here when at
least this share of its simulations stays bounded (``bounded_fraction``: never left the
divergence bound over T); the settle test (``stabilised_fraction``) is reported beside it."""


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every run's loop settings (sizes, seed, V, clip of the main runs,
            links; :class:`EvaluationConfig`, paper: 100 x 1000, V = 10, the
            admissible-range clip), read as ``config.sims`` etc.; plant, methods and
            checkpoints are set per run.
        plants: systems, in the figure's order.
        methods: compared controllers (paper: dkac, dkuc, proposed).
        perfect_comms_method: method rerun with perfect communication (None: skip).
        include_oracle: also run the oracle controller.
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
        variant_plants: plants also run under every variant below (paper-free
            settings, rows labelled ``<method>@<variant>``).
        variant_clips: the other clip modes run there (``monotone``: h's monotone
            branch, prior knowledge of h).
        box_scale: the larger initial box run there (EvaluationConfig
            ``initial_box_scale``; None: skip), under every clip mode.
        variant_feedforwards: the other latent-LQR feed-forwards (EvaluationConfig
            ``feedforward``, each in :data:`FEEDFORWARDS`; the evaluation's own is the main
            run) run there for the compared methods at the main clip and box (rows
            ``<method>@<feedforward>``); the cubic pendulum's claims are judged under each.
        checkpoint_sets: ``(label, root)`` pairs: other trainings of the compared methods
            (``<root>/<plant>/<method>/``, a relative root from the repository), run on
            every plant of ``plants`` they hold, at the main settings (rows
            ``<method>@<label>``); each plant's claims are judged per set, labelled
            ``checkpoints: <label>`` beside ``checkpoints: shipped`` (the data the models
            learned from is a choice the paper's protocol does not fix for our plants). A
            root that does not exist is left out with a note.
    """

    evaluation: EvaluationConfig = EvaluationConfig()
    plants: tuple[str, ...] = PLANTS
    methods: tuple[str, ...] = BASELINE_METHODS + (PROPOSED_METHOD,)
    perfect_comms_method: str | None = "proposed"
    include_oracle: bool = True
    checkpoints_root: str | None = None
    variant_plants: tuple[str, ...] = ("double_pendulum_cubic",)
    variant_clips: tuple[str, ...] = ("monotone",)
    box_scale: float | None = 2.0
    variant_feedforwards: tuple[str, ...] = ("plain",)
    checkpoint_sets: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        object.__setattr__(self, "checkpoint_sets", tuple((str(a), str(b)) for a, b in self.checkpoint_sets))
        for label, root in self.checkpoint_sets:
            if not label or any(c in label for c in "@/[]") or label == SHIPPED_SET:
                raise base.ConfigError(f"checkpoint_sets label {label!r}: accepted a non-empty name without "
                                       f"'@', '/', '[' or ']', other than {SHIPPED_SET!r}")
            if not root:
                raise base.ConfigError(f"checkpoint_sets root {root!r} of {label!r}: accepted a folder path")
        for ff in self.variant_feedforwards:
            base.check_choice("variant_feedforwards entry", ff, FEEDFORWARDS)
        for c in self.variant_clips:
            base.check_choice("variant_clips entry", c, CLIP_CHOICES)
        if self.box_scale is not None:
            base.check_finite("box_scale", self.box_scale, 0.0, low_open=True)
        base.check_nonempty_tuple("plants", self.plants)
        base.check_nonempty_tuple("methods", self.methods)
        for m in self.methods:
            base.check_choice("methods entry", m, METHODS)
        if self.perfect_comms_method is not None:
            base.check_choice("perfect_comms_method", self.perfect_comms_method,
                              METHODS)


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    methods = list(config.methods)
    if config.perfect_comms_method:
        methods.append(config.perfect_comms_method)
    return list(config.plants), methods, base.root_path(config.checkpoints_root)


def set_root(root: str) -> Path:
    """A checkpoint set's root as a path (relative: from the repository)."""
    from wncs_mj import CHECKPOINTS_DIR

    path = Path(root)
    return path if path.is_absolute() else Path(CHECKPOINTS_DIR).parent / path


def set_plants(config: Config, root: str) -> list[str]:
    """The plants of ``config.plants`` a checkpoint set holds (a folder per plant)."""
    folder = set_root(root)
    return [p for p in config.plants if (folder / p).is_dir()]


def more_checkpoints_read(config: Config) -> list[tuple[list[str], list[str], Path | None]]:
    """The checkpoint sets' (plants, methods, root), for the fingerprint beside
    :func:`checkpoints_read`: a set trained or changed reruns the experiment."""
    return [(set_plants(config, root), [m for m in config.methods if m in LEARNED_METHODS], set_root(root))
            for _, root in config.checkpoint_sets]


def eval_settings(config: Config, plant: str, methods: tuple[str, ...],
                  perfect: bool = False, clip: str | None = None,
                  box_scale: float = 1.0, feedforward: str | None = None,
                  checkpoints_root: str | None = None) -> dict[str, Any]:
    """The ``EvaluationConfig`` keywords of one run (also used for the recording);
    ``feedforward`` None: the evaluation's own; ``checkpoints_root`` None: the config's."""
    root = config.checkpoints_root if checkpoints_root is None else str(set_root(checkpoints_root))
    return base.run_settings(
        config.evaluation, plant=plant, methods=methods, perfect_comms=perfect,
        clip=config.clip if clip is None else clip, initial_box_scale=float(box_scale),
        feedforward=config.evaluation.feedforward if feedforward is None else feedforward,
        checkpoints=base.plant_checkpoints_or_default(root, plant))


def feedforward_variants(config: Config) -> list[str]:
    """The feed-forwards run beside the evaluation's own on ``variant_plants``."""
    return [ff for ff in dict.fromkeys(config.variant_feedforwards) if ff != config.evaluation.feedforward]


def variants(config: Config) -> list[tuple[str, str, float]]:
    """(label suffix, clip, box scale) of the extra runs on ``variant_plants``."""
    out = [(f"@{c}", c, 1.0) for c in config.variant_clips if c != config.clip]
    if config.box_scale is not None:
        for c in (config.clip, *config.variant_clips):
            out.append((f"@box{config.box_scale:g}" + ("" if c == config.clip else f"-{c}"), c,
                        float(config.box_scale)))
    return out


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Evaluate every plant, write the CSV and the bar chart (see module docstring)."""
    from wncs_mj.progress import progress as tqdm

    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    rows: list[base.Row] = []
    jobs: list[tuple[str, tuple[str, ...], bool, str, str, float, str | None, str | None]] = []
    for plant in config.plants:
        methods = tuple(config.methods) + (tuple(m for m in REFERENCE_METHODS if m not in config.methods)
                                           if config.include_oracle else ())
        missing = base.missing_checkpoints(plant, methods, config.checkpoints_root)
        if missing:
            res.notes.append(f"{plant}: no checkpoint for {', '.join(missing)}; left out.")
        methods = tuple(m for m in methods if m not in missing)
        pc = config.perfect_comms_method
        pc_ok = bool(pc) and pc not in base.missing_checkpoints(plant, (pc,), config.checkpoints_root)
        runs = [("", config.clip, 1.0)] + (variants(config) if plant in config.variant_plants else [])
        for suffix, clip, box in runs:
            if methods:
                jobs.append((plant, methods, False, suffix, clip, box, None, None))
            if pc_ok:
                jobs.append((plant, (pc,), True, suffix, clip, box, None, None))
        learned = tuple(m for m in methods if m not in REFERENCE_METHODS)  # the oracle has no feed-forward
        if plant in config.variant_plants and learned:
            for ff in feedforward_variants(config):
                jobs.append((plant, learned, False, f"@{ff}", config.clip, 1.0, ff, None))
    for label, root in config.checkpoint_sets:
        if not set_root(root).is_dir():
            res.notes.append(f"checkpoint set {label!r}: {root} does not exist; left out.")
        for plant in set_plants(config, root):
            compared = tuple(m for m in config.methods if m in LEARNED_METHODS)
            missing = base.missing_checkpoints(plant, compared, str(set_root(root)))
            if missing:
                res.notes.append(f"checkpoint set {label!r}, {plant}: no checkpoint for {', '.join(missing)}; "
                                 "left out.")
            compared = tuple(m for m in compared if m not in missing)
            if compared:
                jobs.append((plant, compared, False, f"@{label}", config.clip, 1.0, None, root))
    base.prefetch([eval_settings(config, plant, methods, perfect, clip, box, ff, root)
                   for plant, methods, perfect, suffix, clip, box, ff, root in jobs], cache, progress)
    set_of = dict((f"@{label}", label) for label, _ in config.checkpoint_sets)
    for plant, methods, perfect, suffix, clip, box, ff, root in tqdm(jobs, desc=NAME, disable=not progress,
                                                                     leave=False):
        try:
            out = base.evaluate(eval_settings(config, plant, methods, perfect, clip, box, ff, root), cache, progress)
        except CheckpointError:
            # One unusable checkpoint must not lose the others: run them one by one (the
            # per-simulation randomness does not depend on which methods run together).
            out = {}
            for m in methods:
                try:
                    out.update(base.evaluate(eval_settings(config, plant, (m,), perfect, clip, box, ff, root),
                                             cache, progress))
                except CheckpointError as exc:
                    res.notes.append(f"{plant}: {m} not run: {exc}")
            methods = tuple(m for m in methods if m in out)
        for m in methods:
            met = out[m]["metrics"]
            label = (f"{m}_perfect_comms" if perfect else m) + suffix
            rows.append({
                "plant": plant, "method": label,
                "total_cost": met["total_cost"],
                "log10_total_cost": base.safe_log10(met["total_cost"]),
                "control_cost": met["control_cost"],
                "true_cost": met["true_cost"],
                "sc_per_step": float(np.mean(out[m]["sc_rate_per_sim"])),
                "bounded_fraction": met["bounded_fraction"],
                "stabilised_fraction": met["stabilised_fraction"],
                "diverged_fraction": met["diverged"] / out[m]["sims"],
                "total_cost_std": float(np.std(out[m]["total_cost_per_sim"])),
                "clip": clip, "initial_box_scale": box,
                "feedforward": "-" if m in REFERENCE_METHODS else (ff or config.evaluation.feedforward),
                "checkpoint_set": "-" if m in REFERENCE_METHODS else set_of.get(suffix, SHIPPED_SET),
                **base.mechanism_columns(out[m]),
                **figures.percentile_columns("total_cost", out[m]["total_cost_per_sim"]),
                **figures.percentile_columns("control_cost", out[m]["control_cost_per_sim"]),
            })
    if not rows:
        raise base.ConfigError("total_cost: no method could run (every checkpoint is missing)")
    res.tables = {NAME: rows}
    for plant in config.variant_plants:
        side = side_by_side(rows, plant, config.evaluation.feedforward)
        if side:
            res.tables[f"settings_{plant}"] = side
    s = res.summary
    for r in rows:
        for k in ("total_cost", "control_cost", "true_cost", "sc_per_step", "stabilised_fraction",
                  "bounded_fraction", "total_cost_std", "diverged_fraction", "error_bound_share", "nonaffine_share",
                  "clip_share"):
            s[f"{r['plant']}/{r['method']}/{k}"] = r[k]
    _assess(res, config)
    _assess_variants(res, config)
    res.notes.append(f"{config.sims} simulations x {config.steps} steps per method, V = {config.V}, "
                     f"clip = {config.clip}, other settings the paper's table (EvaluationConfig "
                     "defaults). log = log10. clip = range: a controller clips its u only to the "
                     "plant's admissible range (MJCF ctrlrange, +-2 on the pendulums), as none of the "
                     "paper's methods knows h; @monotone rows clip to h's monotone branch (|u| <= 1 for "
                     "u - u^3/3), prior knowledge of h; @box<s> rows draw the initial states from the "
                     "plant's box scaled by s about the target (controls leave h's affine range: see "
                     "nonaffine_share). @<feed-forward> rows (e.g. @plain) run the compared methods "
                     f"with that latent-LQR feed-forward instead of {config.evaluation.feedforward!r} "
                     "(EvaluationConfig feedforward; plain: the paper's w* = -K (z - z0)); clip_share: "
                     "share of applied steps with an input at the clip bound. A diverged simulation "
                     "costs, for each remaining step, the stage cost of its last finite state (averages "
                     "over T).")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def setting_tag(clip: str, box: float, feedforward: str | None = None) -> str:
    """A run's setting as a column tag: ``<clip>_x<box scale>``, ``_<feedforward>``
    appended for a feed-forward variant."""
    return f"{clip}_x{box:g}" + (f"_{feedforward}" if feedforward else "")


def side_by_side(rows: list[base.Row], plant: str, main_feedforward: str = FEEDFORWARDS[0]) -> list[base.Row]:
    """One row per method on ``plant``: per setting (clip mode x initial box x
    feed-forward) the stabilised fraction, the diverged fraction, ``nonaffine_share`` and
    ``error_bound_share``, side by side (columns ``<quantity>@<clip>_x<box>[_<ff>]``, the
    feed-forward named where it is not ``main_feedforward``)."""
    sub = [r for r in rows if r["plant"] == plant and r.get("checkpoint_set", SHIPPED_SET) in (SHIPPED_SET, "-")]

    def tag_of(r: base.Row) -> str:
        ff = r.get("feedforward", main_feedforward)
        return setting_tag(r["clip"], r["initial_box_scale"], None if ff in ("-", main_feedforward) else ff)

    tags = list(dict.fromkeys(tag_of(r) for r in sub))
    if len(tags) < 2:
        return []
    out: list[base.Row] = []
    for m in dict.fromkeys(r["method"].split("@")[0] for r in sub):
        row: base.Row = {"method": m}
        for tag in tags:
            hit = [r for r in sub if r["method"].split("@")[0] == m and tag_of(r) == tag]
            for q, col in (("stabilised", "stabilised_fraction"), ("diverged", "diverged_fraction"),
                           ("nonaffine", "nonaffine_share"), ("error_bound", "error_bound_share")):
                row[f"{q}@{tag}"] = hit[0][col] if hit else math.nan
        out.append(row)
    return out


def _get(s: dict[str, Any], plant: str, method: str, key: str) -> float:
    return float(s.get(f"{plant}/{method}/{key}", math.nan))


def _shares(s: dict[str, Any], p: str, ms: list[str], n: int) -> str:
    """'<m> bounded k/n [interval], settled k/n' per method: the paper's term first."""
    return ", ".join(f"{m} bounded {base.share_text(_get(s, p, m, 'bounded_fraction'), n)}, settled "
                     f"{base.share_text(_get(s, p, m, 'stabilised_fraction'), n)}" for m in ms)


def _assess(res: base.ExperimentResult, config: Config) -> None:
    """The paper's Sec. V-B-2 claims, on its own terms: "achieves stability" = the bounded
    share (>= STABLE_FRACTION), a "low cost" = within COST_TOLERANCE of the paper's printed
    value; the settle test beside it. A plant whose compared runs all diverged gives "not
    testable here: every run diverged" (paper_numbers.unless_every_run_diverged)."""
    s = res.summary
    trio = [m for m in BASELINE_METHODS + (PROPOSED_METHOD,) if m in config.methods]
    sets = [(f"@{label}", label) for label, _ in config.checkpoint_sets]
    for p in ("double_pendulum_tanh", "cartpole"):
        held = [(suffix, label) for suffix, label in sets if all(f"{p}/{m}{suffix}/total_cost" in s for m in trio)]
        for suffix, label in [("", SHIPPED_SET)] + held:
            before = len(res.verdicts)
            _assess_plant(res, config, p, trio, suffix)
            if held:  # judged per checkpoint set: labelled, so the report maps the claim over the sets
                res.verdicts[before:] = [label_verdict(v, f"checkpoints: {label}") for v in res.verdicts[before:]]
    _assess_rest(res, config, trio)


def _assess_plant(res: base.ExperimentResult, config: Config, p: str, trio: list[str], suffix: str) -> None:
    """The tanh pendulum's or the cartpole's claim on the rows ``<method><suffix>``."""
    s, f, n = res.summary, base.fmt, config.sims
    ms = [m + suffix for m in trio]

    def guard(p: str, last: int) -> None:  # the last verdicts, which rest on plant p's runs
        bounded = [_get(s, p, m, "bounded_fraction") for m in ms]  # (ms: this set's rows)
        res.verdicts[-last:] = [unless_every_run_diverged(v, bounded) for v in res.verdicts[-last:]]

    def at(m: str, key: str) -> float:  # method m's value in this set
        return _get(s, p, m + suffix, key)

    if p == "double_pendulum_tanh" and p in config.plants and len(trio) == 3 \
            and all(f"{p}/{m}/total_cost" in s for m in ms):
        bd = {m: at(m, "bounded_fraction") for m in trio}
        tc = {m: at(m, "total_cost") for m in trio}
        paper = {m: paper_value(NAME, f"{p}/{m}/total_cost") for m in trio}
        stable = all(v >= STABLE_FRACTION for v in bd.values())
        low = all(cost_matches(tc[m], paper[m]) for m in trio)
        res.verdicts.append(
            f"{'holds' if stable and low else 'does not hold'}: on the tanh pendulum "
            + ("all three methods stay bounded" if stable else "not all three methods stay bounded")
            + (" with costs as low as the paper's" if low else ", costs not within "
               f"{COST_TOLERANCE:g}x of the paper's" if stable else "")
            + " (" + _shares(s, p, ms, n) + "; total cost "
            + ", ".join(f"{m} {f(tc[m])} (paper {f(paper[m])})" for m in trio)
            + f"; thresholds: bounded >= {STABLE_FRACTION}, cost within {COST_TOLERANCE:g}x).")
        guard(p, 1)
    if p == "cartpole" and p in config.plants and len(trio) == 3 and all(f"{p}/{m}/total_cost" in s for m in ms):
        tc = {m: at(m, "total_cost") for m in trio}
        paper = {m: paper_value(NAME, f"{p}/{m}/total_cost") for m in trio}
        apart = tc["dkuc"] > 10 * max(tc["dkac"], tc["proposed"])
        low = all(cost_matches(tc[m], paper[m]) for m in ("dkac", "proposed"))
        stable = all(at(m, "bounded_fraction") >= STABLE_FRACTION for m in ("dkac", "proposed"))
        ok = apart and low and stable
        res.verdicts.append(
            f"{'holds' if ok else 'does not hold'}: on the cartpole DKUC's total cost "
            f"({f(tc['dkuc'])}, paper {f(paper['dkuc'])}) is {'more' if apart else 'not more'} than 10x that of "
            f"DKAC ({f(tc['dkac'])}, paper {f(paper['dkac'])}) and the proposed model ({f(tc['proposed'])}, "
            f"paper {f(paper['proposed'])}); DKAC's and the proposed model's costs are "
            f"{'' if low else 'not '}within {COST_TOLERANCE:g}x of the paper's and they "
            f"{'' if stable else 'do not both '}stay bounded (" + _shares(s, p, ms, n) + ").")
        guard(p, 1)


def _assess_rest(res: base.ExperimentResult, config: Config, trio: list[str]) -> None:
    """The cubic pendulum's claims (per feed-forward), the transmission share and the
    belief-cost caveat."""
    s, f = res.summary, base.fmt
    p = "double_pendulum_cubic"
    if p in config.plants and len(trio) == 3:
        ffs = [("", config.evaluation.feedforward)]
        if p in config.variant_plants:
            ffs += [(f"@{ff}", ff) for ff in feedforward_variants(config)]
        for suffix, ff in ffs:
            if all(f"{p}/{m}{suffix}/total_cost" in s for m in trio):
                _assess_cubic(res, config, trio, suffix, ff)
    shares = [(r_p, r_m, 1.0 - _get(s, r_p, r_m, "control_cost") / _get(s, r_p, r_m, "total_cost"))
              for r_p in config.plants for r_m in trio if f"{r_p}/{r_m}/total_cost" in s]
    if shares:
        lo = min(x[2] for x in shares)
        res.verdicts.append(f"the lambda sum a_t term is at least {f(100 * lo, 3)}% of every learned method's "
                            "total cost here, so the total cost mostly counts transmissions; the true-state "
                            "cost (right panel) separates the controllers.")
    # The belief-cost caveat: where J on x_tilde hides a true plant that is not stabilised.
    hidden = []
    for p in config.plants:
        for m in list(trio) + ["proposed_perfect_comms", *REFERENCE_METHODS] + \
                [f"{m}@{label}" for label, _ in config.checkpoint_sets for m in trio]:
            tc, tr = _get(s, p, m, "control_cost"), _get(s, p, m, "true_cost")
            bd = _get(s, p, m, "bounded_fraction")
            if math.isfinite(tc) and (bd < STABLE_FRACTION or (math.isfinite(tr) and tr > 2 * tc)):
                hidden.append(f"{m} on {p} (J on belief {f(tc)}, on true state {f(tr)}, "
                              f"bounded {f(bd, 3)}, settled {f(_get(s, p, m, 'stabilised_fraction'), 3)})")
    if hidden:
        res.verdicts.append("caution, the belief cost J flatters or the plant is not held: "
                            + "; ".join(hidden) + ".")
    else:
        res.verdicts.append("the cost on the true state agrees with J on the belief within 2x, and "
                            f"every method stayed bounded in >= {STABLE_FRACTION} of its simulations.")


def _assess_cubic(res: base.ExperimentResult, config: Config, trio: list[str], suffix: str,
                  feedforward: str) -> None:
    """The paper's cubic-pendulum claims (lowest total cost, on the true state, SC
    transmissions per step) on the rows ``<method><suffix>``, run with ``feedforward``
    (each sentence names it, so the report shows the forms side by side)."""
    s, f, n = res.summary, base.fmt, config.sims
    p = "double_pendulum_cubic"
    ms = [m + suffix for m in trio]
    ffw = f"{feedforward} feed-forward"

    def guard(last: int) -> None:
        bounded = [_get(s, p, m, "bounded_fraction") for m in ms]
        res.verdicts[-last:] = [unless_every_run_diverged(v, bounded) for v in res.verdicts[-last:]]

    tc = {m: _get(s, p, m + suffix, "total_cost") for m in trio}
    best_base = min(tc["dkac"], tc["dkuc"])
    red = 100.0 * (1.0 - tc["proposed"] / best_base) if best_base > 0 else math.nan
    s[f"{p}/reduction_vs_best_baseline_pct{suffix}"] = red
    base_m = "dkac" if tc["dkac"] <= tc["dkuc"] else "dkuc"
    se = math.hypot(_get(s, p, "proposed" + suffix, "total_cost_std"), _get(s, p, base_m + suffix, "total_cost_std"))
    se /= math.sqrt(config.sims)
    gap = best_base - tc["proposed"]
    paper_p = paper_value(NAME, f"{p}/proposed/total_cost")
    low = cost_matches(tc["proposed"], paper_p)
    stable = _get(s, p, "proposed" + suffix, "bounded_fraction") >= STABLE_FRACTION
    word = ("holds" if gap > 2 * se and low and stable else
            "not shown" if gap > 0 and low and stable else "does not hold")
    res.verdicts.append(
        f"{word}: on the cubic pendulum the proposed model ({ffw}) "
        f"{'has' if gap > 0 else 'does not have'} the lowest total cost ({f(tc['proposed'])}, paper "
        f"{f(paper_p)}, {'' if low else 'not '}within {COST_TOLERANCE:g}x; DKAC {f(tc['dkac'])}, DKUC "
        f"{f(tc['dkuc'])}; gap to {base_m} {f(gap)} against 2 standard errors {f(2 * se)}; reduction vs "
        f"the better baseline {f(red, 3)}%, paper 99.9%; " + _shares(s, p, ms, n) + ").")
    tr = {m: _get(s, p, m + suffix, "true_cost") for m in trio}
    bd = {m: _get(s, p, m + suffix, "bounded_fraction") for m in trio}
    ok = tr["proposed"] < min(tr["dkac"], tr["dkuc"]) and bd["proposed"] >= max(bd["dkac"], bd["dkuc"])
    res.verdicts.append(
        f"{'holds' if ok else 'does not hold'} on the true state: on the cubic pendulum the proposed "
        f"model ({ffw}) {'has' if ok else 'does not have'} both the lowest true-state cost and the largest "
        "bounded share (true cost " + ", ".join(f"{m} {f(v)}" for m, v in tr.items())
        + "; " + _shares(s, p, ms, n) + ").")
    sc = {m: _get(s, p, m + suffix, "sc_per_step") for m in trio}
    paper_sc = paper_value(NAME, f"{p}/proposed/sc_per_step")
    ok = all(cost_matches(v, paper_sc) for v in sc.values())
    res.verdicts.append(
        f"{'holds' if ok else 'does not hold'}: SC transmissions per step on the cubic pendulum ({ffw}) "
        f"{'are' if ok else 'are not all'} within {COST_TOLERANCE:g}x of the paper's: "
        + ", ".join(f"{m} {f(v, 3)}" for m, v in sc.items()) + f" (paper: {f(paper_sc, 3)} for all three).")
    guard(3)


def _assess_variants(res: base.ExperimentResult, config: Config) -> None:
    """Say, per variant plant, what the clip mode and the larger box change, with the
    95% Wilson interval of every stabilised share (n = sims)."""
    s, f, n = res.summary, base.fmt, config.sims
    for p in config.variant_plants:
        labels = [("", config.clip, 1.0)] + variants(config)
        parts = []
        for suffix, clip, box in labels:
            cells = []
            for m in REFERENCE_METHODS + LEARNED_METHODS + (f"{PROPOSED_METHOD}_perfect_comms",):
                key = f"{p}/{m}{suffix}/stabilised_fraction"
                if key in s:
                    cells.append(f"{m} {base.share_text(s[key], n)} (nonaffine "
                                 f"{f(s[f'{p}/{m}{suffix}/nonaffine_share'], 2)})")
            if cells:
                parts.append(f"clip {clip}, box x{box:g}: " + ", ".join(cells))
        if parts:
            res.verdicts.append(f"stabilised simulations on {p} per setting (95% Wilson interval): "
                                + "; ".join(parts) + ".")
        mono = next((c for c in config.variant_clips if c == "monotone" and c != config.clip), None)
        if mono is not None:
            for m in ("proposed_perfect_comms", "proposed", "oracle"):
                a = s.get(f"{p}/{m}/stabilised_fraction")
                b = s.get(f"{p}/{m}@{mono}/stabilised_fraction")
                if a is None or b is None:
                    continue
                lo_b, _ = base.wilson_interval(int(round(b * n)), n)
                _, hi_a = base.wilson_interval(int(round(a * n)), n)
                word = "holds" if lo_b > hi_a else "not shown" if b > a else "does not hold"
                res.verdicts.append(
                    f"{word}: on {p}, knowing h's monotone branch (clip {mono}) stabilises more of "
                    f"{m}'s simulations than the admissible-range clip ({base.share_text(b, n)} against "
                    f"{base.share_text(a, n)}; 'holds' needs disjoint intervals). None of the paper's "
                    "methods is given this knowledge.")
        ora = s.get(f"{p}/oracle@box{config.box_scale:g}-monotone/stabilised_fraction") if config.box_scale else None
        if ora is not None:
            lo, _ = base.wilson_interval(int(round(ora * n)), n)
            res.verdicts.append(
                f"the box x{config.box_scale:g} {'is' if ora >= 0.95 else 'is not'} one where the oracle "
                f"(monotone clip) still catches >= 95% ({base.share_text(ora, n)}; interval low end "
                f"{f(lo, 3)}); there the applied controls leave h's affine range in "
                f"{f(100 * s.get(f'{p}/oracle@box{config.box_scale:g}-monotone/nonaffine_share', math.nan), 3)}% "
                "of entries.")


def _is_reference(method: str) -> bool:
    """Our references (the registry's reference methods and any perfect-comms rerun): drawn
    in their own panel, since perfect comms sends every step and its total cost ~ lambda
    would squash the compared methods onto one line."""
    name = method.split("@", 1)[0]  # variant rows: "<method>@<clip/box>"
    return name.endswith("_perfect_comms") or name in REFERENCE_METHODS


def _all_diverged(rows: list[base.Row]) -> bool:
    """Whether there are rows and no simulation of any of them stabilised."""
    return bool(rows) and all(float(r["stabilised_fraction"]) == 0 for r in rows)


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return {NAME: _figure(tables[NAME], config)}


def _figure(rows: list[base.Row], config: Config) -> "plt.Figure":
    """Four panels per plant group: (a) the paper's total cost of the compared methods,
    (b) the same for our references, (c) the time-averaged cost on the true state and
    (d) the stabilised fraction. Markers: mean over simulations; bars: 10th-90th
    percentile of the per-simulation value (where the CSV carries it)."""
    from wncs_apps.eval import figures as F

    # x categories: (plant, setting); a row's method label is "<method>[@<setting>]"
    def split(r: base.Row) -> tuple[tuple[str, str], str]:
        m, _, var = str(r["method"]).partition("@")
        return (str(r["plant"]), var), m

    cats: list[tuple[str, str]] = []
    methods: list[str] = []
    for p in config.plants:
        for r in rows:
            c, m = split(r)
            if c[0] == p and c not in cats:
                cats.append(c)
            if c[0] == p and m not in methods:
                methods.append(m)
    ticks = [F.short_plant(p) + ("\n" + v.replace("-", "\n") if v else "") for p, v in cats]
    compared = [m for m in methods if not _is_reference(m)]
    refs = [m for m in methods if _is_reference(m)]
    colour = {m: f"C{j}" for j, m in enumerate(methods)}
    mark = {m: F.MARKERS[j % len(F.MARKERS)] for j, m in enumerate(methods)}
    fig, axes = F.figure(2, 2, width=max(5.6, 1.5 * len(cats)), height=3.6)
    xs = np.arange(len(cats), dtype=float)

    from wncs_apps.eval.paper_numbers import paper_numbers_for

    paper = {p.key: p.value for p in paper_numbers_for(NAME)}

    def draw(ax: Any, group: list[str], key: str, spread: str | None, hollow: bool = False) -> None:
        offs = F.offsets(len(group), 0.6 if len(group) > 1 else 0.0)
        # the paper's printed value of (plant, method, key), at the plant's default setting
        F.paper_marks(ax, [(i + offs[j], paper[f"{c[0]}/{m}/{key}"]) for j, m in enumerate(group)
                           for i, c in enumerate(cats) if not c[1] and f"{c[0]}/{m}/{key}" in paper])
        for j, m in enumerate(group):
            pts = [(i, r) for i, c in enumerate(cats) for r in rows if split(r) == (c, m)]
            if not pts:
                continue
            x = np.array([i for i, _ in pts], float) + offs[j]
            y = np.array([float(r[key]) for _, r in pts])
            lo_k, _, hi_k = F.pcols(spread) if spread else ("", "", "")
            if spread and lo_k in pts[0][1]:
                lo = np.array([float(r[lo_k]) for _, r in pts])
                hi = np.array([float(r[hi_k]) for _, r in pts])
                F.whiskers(ax, x, y, lo, hi, marker=mark[m], color=colour[m], label=m)
            else:
                ax.plot(x, y, ls="none", marker=mark[m], ms=5 if hollow else 6, color=colour[m],
                        mfc="none" if hollow else colour[m], label=None if hollow else m)
        ax.set_yscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels(ticks, fontsize=7)
        ax.set_xlim(-0.6, len(cats) - 0.4)

    lam_txt = "(1/T)(sum J_t + lambda sum a_t), J on the belief"
    draw(axes[0], compared, "total_cost", "total_cost")
    F.label(axes[0], "plant, setting", "total cost (-, log)", "(a) paper's total cost, compared methods")
    if compared:
        axes[0].legend(fontsize=7, title=lam_txt, title_fontsize=6.5, loc="upper left",
                       bbox_to_anchor=(1.0, 1.0))
    F.all_diverged_note(axes[0], [t.replace("\n", " ") for t, c in zip(ticks, cats)
                                  if _all_diverged([r for r in rows if split(r)[0] == c
                                                    and split(r)[1] in compared])],
                        loc="lower right")
    draw(axes[1], refs, "total_cost", "total_cost")
    F.label(axes[1], "plant, setting", "total cost (-, log)",
            "(b) our references, own axis\n(perfect comms sends every step: lambda sum a_t / T = lambda)")
    if refs:
        axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    draw(axes[2], methods, "true_cost", None)
    draw(axes[2], methods, "control_cost", None, hollow=True)
    F.label(axes[2], "plant, setting", "time-averaged control cost (-, log)",
            "(c) (1/T) sum J_t: filled on the true state x_t,\nhollow on the belief (the paper's J); mean")
    axes[2].legend(fontsize=6.5, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    F.stabilised_panel(axes[3], xs, {m: [next((float(r["stabilised_fraction"]) for r in rows
                                               if split(r) == (c, m)), np.nan)
                                         for c in cats] for m in methods},
                       "plant, setting", categorical=ticks)
    axes[3].set_title("(d) " + F.STABILISED_TITLE + ", colours as in (c)", fontsize=9)
    fig.suptitle(f"total cost, {config.sims} sims x {config.steps} steps, V = {config.V:g}; "
                 f"{F.SPREAD_NOTE}", fontsize=9)
    return fig
