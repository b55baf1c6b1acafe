"""The cubic pendulum's headline mapped where the paper leaves it open.

The paper (Sec. V-B-2) claims that on the double pendulum with the control
non-affinity u - u^3/3 "only the proposed method maintains a low total cost". It gives
no input range; the shipped plant's +-2 is ours, and at +-2 an R = 0.001 LQR saturates
at h(+-2) = -+2/3, full torque the wrong way (DESIGN.md, "Decoding the latent control").
So this experiment maps the claim over what decides it:

* the admissible input range U_max in ``u_maxes`` (plant variants
  ``models/nonaffine_map/double_pendulum_cubic_u<tag>.xml``, only the control limits
  changed, and their checkpoints ``checkpoints/nonaffine_map/u<tag>/<method>/``,
  trained on data covering that range; tag = U_max with ``.`` as ``p``);
* the initial box (``boxes``, EvaluationConfig ``initial_box_scale``);
* the decode (``decodes``, EvaluationConfig ``decode``: ``network`` g_rho, or
  ``projection`` onto the learned action image);
* the latent LQR's feed-forward (``feedforwards``, EvaluationConfig ``feedforward``:
  ``equilibrium`` w_eq - K (z - z0), or the paper's ``plain`` -K (z - z0));
* perfect communication and the default link (``links``);
* the methods proposed, DKAC, DKUC and the oracle (LQR on MuJoCo's linearisation; it
  has no latent decode or feed-forward, so it runs once per cell, under ``network`` and
  ``equilibrium``, and its rows show ``-`` for both).

Every cell runs ``seeds`` root seeds (evaluation.seed, +1, ...); per cell the bounded
share (never left the divergence bound), the settled share (the settle test) and the
true-state and total costs, each as the mean over seeds with a 95% Student-t interval
(:func:`wncs_apps.eval.report.t_interval`). The verdict names the cells where the
paper's sentence holds and those where it fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval.experiments import base
from wncs_mj import CHECKPOINTS_DIR, MODELS_DIR
from wncs_mj.control.registry import BASELINE_METHODS, LEARNED_METHODS, METHODS, PROPOSED_METHOD, REFERENCE_METHODS
from wncs_mj.control.registry import missing_checkpoints as registry_missing
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.loop import EvaluationConfig
from wncs_mj.loop.config import DECODE_CHOICES, FEEDFORWARDS

NAME = "nonaffine_map"
TITLE = "Cubic pendulum: who holds, over input range x initial box x decode x feed-forward x link"

LINKS: tuple[str, ...] = ("perfect", "link")
"""``perfect``: every state and command delivered; ``link``: the default wireless links."""

QUANTITIES: tuple[str, ...] = ("bounded_share", "settled_share", "true_cost", "total_cost", "clip_share",
                               "control_cost", "sc_per_step", "error_bound_share")
"""Per-cell quantities, each with ``_ci_low``/``_ci_high`` over seeds (``clip_share``: the
loop's share of applied steps at the clip bound, where saturation binds; ``control_cost``:
the cost on the controller's belief, the paper's "control cost"; ``sc_per_step``: SC
transmissions per step; ``error_bound_share``: share of steps where E_hat > delta forced a
transmission)."""


PLANT_PATTERN: str = "nonaffine_map/double_pendulum_cubic_u{tag}.xml"
"""The cubic plant variant of an input range (only its control limits changed), under ``models/``."""
CHECKPOINT_PATTERN: str = "nonaffine_map/u{tag}"
"""The checkpoint set trained on data covering that range, under ``checkpoints/``."""


def u_tag(u_max: float) -> str:
    """The file tag of an input range: 1 -> ``1``, 1.5 -> ``1p5``."""
    return f"{u_max:g}".replace(".", "p")


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every run's loop settings (:class:`EvaluationConfig`; sizes, seed,
            V, links); plant, methods, checkpoints, perfect_comms, initial_box_scale,
            decode and feedforward are set per cell.
        u_maxes: admissible input ranges U_max (the plant's control limits are +-U_max).
        boxes: initial-box scales.
        decodes: decode modes of the learned methods.
        feedforwards: latent-LQR feed-forwards of the learned methods, each in
            :data:`FEEDFORWARDS`.
        methods: controllers (the oracle needs no checkpoint).
        links: ``perfect`` and/or ``link``.
        seeds: root seeds per cell (evaluation.seed, +1, ...); >= 2 for intervals.
        plant_pattern: the plant of U_max: ``{tag}`` is :func:`u_tag`; a relative
            ``.xml`` path is under ``models/``, anything else a registered plant name.
        checkpoint_pattern: the folder holding ``<method>/`` for U_max, ``{tag}`` as
            above; relative to ``checkpoints_root``.
        checkpoints_root: the folder of checkpoint sets (``wncs reproduce
            --checkpoints DIR``; None: the shipped ``checkpoints/``).
    """

    evaluation: EvaluationConfig = EvaluationConfig(sims=20, steps=500)
    u_maxes: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0)
    boxes: tuple[float, ...] = (1.0, 2.0)
    decodes: tuple[str, ...] = DECODE_CHOICES
    feedforwards: tuple[str, ...] = FEEDFORWARDS
    methods: tuple[str, ...] = METHODS
    links: tuple[str, ...] = LINKS
    seeds: int = 3
    plant_pattern: str = PLANT_PATTERN
    checkpoint_pattern: str = CHECKPOINT_PATTERN
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        for name in ("u_maxes", "boxes", "decodes", "feedforwards", "methods", "links"):
            base.check_nonempty_tuple(name, getattr(self, name))
        for u in self.u_maxes:
            base.check_finite("u_maxes entry", u, 0.0, low_open=True)
        for b in self.boxes:
            base.check_finite("boxes entry", b, 0.0, low_open=True)
        for d in self.decodes:
            base.check_choice("decodes entry", d, DECODE_CHOICES)
        for f in self.feedforwards:
            base.check_choice("feedforwards entry", f, FEEDFORWARDS)
        for m in self.methods:
            base.check_choice("methods entry", m, METHODS)
        for link in self.links:
            base.check_choice("links entry", link, LINKS)
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ConfigError(f"seeds={self.seeds!r}: expected an integer >= 1")


def variant_plant(u_max: float, pattern: str = PLANT_PATTERN) -> str:
    """The plant (path or registered name) of one input range under ``pattern``
    (``{tag}`` is :func:`u_tag`; a relative ``.xml`` path is under ``models/``)."""
    text = pattern.format(tag=u_tag(u_max))
    if text.lower().endswith(".xml"):
        p = Path(text)
        return str(p if p.is_absolute() else MODELS_DIR / p)
    return text


def variant_checkpoints(u_max: float, pattern: str = CHECKPOINT_PATTERN, root: str | Path | None = None) -> Path:
    """The folder holding ``<method>/`` for one input range under ``pattern`` (relative
    to ``root``, default the shipped ``checkpoints/``)."""
    p = Path(pattern.format(tag=u_tag(u_max)))
    return p if p.is_absolute() else (Path(root) if root else CHECKPOINTS_DIR) / p


def plant_for(config: Config, u_max: float) -> str:
    """The plant (path or registered name) of one input range."""
    return variant_plant(u_max, config.plant_pattern)


def checkpoints_for(config: Config, u_max: float) -> Path:
    """The folder holding ``<method>/`` for one input range."""
    return variant_checkpoints(u_max, config.checkpoint_pattern, config.checkpoints_root)


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(folders as ``<root>/<name>``, methods, root) this experiment reads, for its fingerprint."""
    folders = [checkpoints_for(config, u) for u in config.u_maxes]
    root = folders[0].parent
    return [str(f.relative_to(root)) if f.parent == root else str(f) for f in folders], \
        list(config.methods), root


def _settings(config: Config, u_max: float, box: float, link: str, decode: str, feedforward: str,
              seed: int, methods: tuple[str, ...]) -> dict[str, Any]:
    """The ``EvaluationConfig`` keywords of one run."""
    ev = config.evaluation
    return base.run_settings(ev, plant=plant_for(config, u_max), methods=methods,
                             checkpoints=checkpoints_for(config, u_max),
                             perfect_comms=link == "perfect", initial_box_scale=float(box),
                             decode=decode, feedforward=feedforward, seed=ev.seed + seed)


def bounded_share(run: Mapping[str, Any]) -> float:
    """Share of simulations that never left the divergence bound: the loop's
    ``bounded_fraction`` metric where it has one, else 1 - the diverged share."""
    met = run["metrics"]
    if "bounded_fraction" in met:
        return float(met["bounded_fraction"])
    return 1.0 - float(np.mean(np.asarray(run["diverged_per_sim"], bool)))


def check_plant_range(plant: str, u_max: float) -> None:
    """ConfigError unless the plant's control limits are +-u_max."""
    from wncs_mj.plants import load_plant

    p = load_plant(plant)
    if not (np.allclose(p.control_high, u_max) and np.allclose(p.control_low, -u_max)):
        raise ConfigError(f"{NAME}: plant {plant} has control limits [{p.control_low.tolist()}, "
                          f"{p.control_high.tolist()}], not +-{u_max:g}")


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Run every cell at every seed; write the CSV and the heat map."""
    from wncs_apps.eval.report import t_interval

    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    jobs: list[tuple[float, float, str, str, str, int, tuple[str, ...]]] = []
    combos = [(d, f) for d in config.decodes for f in config.feedforwards]
    for u in config.u_maxes:
        plant = plant_for(config, u)
        try:
            check_plant_range(plant, u)
        except Exception as exc:  # a missing variant must not lose the others
            res.notes.append(f"U_max = {u:g}: not run ({exc}).")
            continue
        missing = registry_missing(checkpoints_for(config, u), config.methods)
        if missing:
            res.notes.append(f"U_max = {u:g}: no checkpoint for {', '.join(missing)} under "
                             f"{checkpoints_for(config, u)}; left out.")
        learned = tuple(m for m in config.methods if m in LEARNED_METHODS and m not in missing)
        refs = tuple(m for m in config.methods if m in REFERENCE_METHODS)
        for box in config.boxes:
            for link in config.links:
                for k in range(config.seeds):
                    for j, (d, f) in enumerate(combos):
                        methods = learned + (refs if j == 0 else ())
                        if methods:
                            jobs.append((u, box, link, d, f, k, methods))
    settings = [_settings(config, u, b, link, d, f, k, ms) for u, b, link, d, f, k, ms in jobs]
    try:
        outs = base.evaluate_many(settings, cache, progress)
    except CheckpointError as exc:
        raise ConfigError(f"{NAME}: {exc}") from None
    per_cell: dict[tuple[float, float, str, str, str, str], list[dict[str, float]]] = {}
    for (u, box, link, d, f, k, methods), out in zip(jobs, outs):
        for m in methods:
            run_ = out[m]
            met = run_["metrics"]
            dec, ff = (d, f) if m in LEARNED_METHODS else ("-", "-")
            per_cell.setdefault((u, box, link, dec, ff, m), []).append({
                "bounded_share": bounded_share(run_),
                "settled_share": float(met["stabilised_fraction"]),
                "true_cost": float(met["true_cost"]),
                "total_cost": float(met["total_cost"]),
                "clip_share": float(met.get("clip_share", math.nan)),
                "control_cost": float(met["control_cost"]),
                "sc_per_step": float(met["sc_per_step"]),
                "error_bound_share": float(met.get("error_bound_share", math.nan)),
            })
    rows: list[base.Row] = []
    for (u, box, link, dec, ff, m), vals in per_cell.items():
        row: base.Row = {"u_max": u, "initial_box_scale": box, "link": link, "decode": dec,
                         "feedforward": ff, "method": m, "seeds": len(vals)}
        for q in QUANTITIES:
            mid, lo, hi = t_interval([v[q] for v in vals])
            if q.endswith("_share") and math.isfinite(lo):
                lo, hi = max(lo, 0.0), min(hi, 1.0)
            row[q], row[f"{q}_ci_low"], row[f"{q}_ci_high"] = mid, lo, hi
        rows.append(row)
        for q in QUANTITIES:
            res.summary[f"{cell_key(u, box, link, dec, ff)}/{m}/{q}"] = row[q]
    if not rows:
        raise ConfigError(f"{NAME}: no cell could run (" + " ".join(res.notes) + ")")
    res.tables = {NAME: rows}
    res.verdicts += claim_verdicts(rows)
    res.verdicts += mechanism_statement(rows)
    ev = config.evaluation
    res.notes.append(
        f"{ev.sims} simulations x {ev.steps} steps per run, {config.seeds} seeds per cell "
        f"(root seeds {ev.seed}..{ev.seed + config.seeds - 1}), V = {ev.V:g}, clip = {ev.clip}; "
        "intervals: 95% Student t over the seeds of the per-seed value. Bounded: never left the "
        "divergence bound over T; settled: the settle test over the last 10% of steps. The oracle "
        "has no latent decode or feed-forward (decode and feedforward '-'). Clip share: share of "
        "applied steps with an input at the clip bound.")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def cell_key(u_max: float, box: float, link: str, decode: str, feedforward: str) -> str:
    """Summary-key prefix of one cell: ``U=<u>/box=<b>/<link>/<decode>/<feedforward>``."""
    return f"U={u_max:g}/box={box:g}/{link}/{decode}/{feedforward}"


def _cell_word(rows: Sequence[base.Row]) -> str | None:
    """``holds`` / ``fails`` / ``not shown`` / ``not testable`` for one cell's rows (one
    per method), or None when the cell lacks the proposed model or both baselines.

    Holds: the proposed model stays bounded in most simulations (mean bounded share >=
    0.5) and its total cost's interval lies below both DKAC's and DKUC's. Fails: a
    baseline's total cost interval lies below the proposed model's, or the proposed
    model is bounded in under half of its simulations. Not testable: every run of every
    method diverged."""
    by = {r["method"]: r for r in rows}
    if PROPOSED_METHOD not in by or not all(m in by for m in BASELINE_METHODS):
        return None
    if all(by[m]["bounded_share"] == 0.0 for m in LEARNED_METHODS):
        return "not testable"
    p = by[PROPOSED_METHOD]
    p_hi, p_lo = p["total_cost_ci_high"], p["total_cost_ci_low"]
    if not math.isfinite(p_hi):  # one seed: compare means
        p_hi = p_lo = p["total_cost"]
    below = []
    above = []
    for m in BASELINE_METHODS:
        b_lo, b_hi = by[m]["total_cost_ci_low"], by[m]["total_cost_ci_high"]
        if not math.isfinite(b_lo):
            b_lo = b_hi = by[m]["total_cost"]
        below.append(p_hi < b_lo)
        above.append(b_hi < p_lo)
    if p["bounded_share"] < 0.5 or any(above):
        return "fails"
    return "holds" if all(below) else "not shown"


def claim_verdicts(rows: Sequence[base.Row]) -> list[str]:
    """The verdicts on the paper's "only the proposed method maintains a low total cost"
    on the cubic pendulum: one per input range U_max, labelled ``U_max = u``
    (:func:`~wncs_apps.eval.paper_numbers.label_verdict`: the claim mapped over the choice
    the paper leaves open), unlabelled where the rows hold one range; each names the cells
    (U_max, box, link, decode, feed-forward) of each outcome (a row without
    ``feedforward``, from before the axis, counts as ``equilibrium``)."""
    from wncs_apps.eval.paper_numbers import label_verdict

    ranges = sorted({r["u_max"] for r in rows if r["method"] in LEARNED_METHODS})
    if len(ranges) <= 1:
        return _range_verdicts(rows)
    out = []
    for u in ranges:
        out += [label_verdict(v, f"U_max = {u:g}") for v in _range_verdicts([r for r in rows if r["u_max"] == u])]
    return out


def learned_cells(rows: Sequence[base.Row]) -> dict[tuple[float, float, str, str, str], list[base.Row]]:
    """The learned methods' rows by cell (U_max, box, link, decode, feed-forward; a row
    without ``feedforward``, from before the axis, counts as ``equilibrium``)."""
    cells: dict[tuple[float, float, str, str, str], list[base.Row]] = {}
    for r in rows:
        if r["method"] in LEARNED_METHODS:
            cells.setdefault((r["u_max"], r["initial_box_scale"], r["link"], r["decode"],
                              r.get("feedforward", FEEDFORWARDS[0])), []).append(r)
    return cells


def _range_verdicts(rows: Sequence[base.Row]) -> list[str]:
    """:func:`claim_verdicts` over the cells of ``rows`` pooled (one verdict or none)."""
    words: dict[str, list[str]] = {}
    for (u, box, link, dec, ff), rs in sorted(learned_cells(rows).items()):
        w = _cell_word(rs)
        if w is not None:
            p = next(r for r in rs if r["method"] == "proposed")
            clip = p.get("clip_share", math.nan)
            clip_text = f", clip share {base.fmt(clip, 2)}" if isinstance(clip, float) and math.isfinite(clip) else ""
            words.setdefault(w, []).append(
                f"U_max {u:g}, box x{box:g}, {link}, {dec}, {ff} (proposed bounded "
                f"{base.fmt(p['bounded_share'], 2)}, total cost {base.fmt(p['total_cost'], 3)}{clip_text})")
    if not words:
        return []
    n = sum(len(v) for v in words.values())
    held = len(words.get("holds", []))
    testable = n - len(words.get("not testable", []))
    if testable == 0:
        head = "not testable here: every run diverged"
    elif held == testable:
        head = "holds"
    elif held == 0:
        head = "does not hold"
    else:
        head = "does not hold in every cell"
    parts = [f"{w} in {', '.join(v)}" for w, v in words.items()]
    return [f"{head}: on the cubic pendulum only the proposed method maintains a low total cost "
            f"in {held} of {testable} testable cells (intervals over seeds must separate; the "
            f"proposed model must stay bounded in >= half its simulations). " + "; ".join(parts) + "."]


def mechanism_statement(rows: Sequence[base.Row]) -> list[str]:
    """Which mechanism carries the verdict, from the cells where it holds: the paper's
    (the baselines diverge: its control costs 114.04 and 217.93) or another (the baselines
    stay bounded and pay in transmissions their error models force). A statement, not a
    verdict: one line naming each baseline's bounded share, control cost, transmissions
    per step and forced-send and clip shares over those cells, beside the proposed model's."""
    from wncs_apps.eval.paper_numbers import paper_value

    held = [rs for rs in learned_cells(rows).values() if _cell_word(rs) == "holds" and all("control_cost" in r for r in rs)]
    if not held:
        return []
    f = base.fmt

    def span(method: str, q: str, scale: float = 1.0) -> str:
        vals = [scale * r[q] for rs in held for r in rs if r["method"] == method and math.isfinite(r[q])]
        if not vals:
            return "-"
        lo, hi = min(vals), max(vals)
        return f(lo, 3) if lo == hi else f"{f(lo, 3)}-{f(hi, 3)}"

    bounded = {m: [r["bounded_share"] for rs in held for r in rs if r["method"] == m] for m in BASELINE_METHODS}
    diverge = all(v and max(v) < 0.5 for v in bounded.values())
    parts = [f"{m}: bounded {span(m, 'bounded_share')}, control cost {span(m, 'control_cost')} (paper "
             f"{f(paper_value('total_cost', f'double_pendulum_cubic/{m}/control_cost'), 5)}), "
             f"{span(m, 'sc_per_step')} transmissions per step, {span(m, 'error_bound_share', 100)}% of steps "
             f"forced by the error bound, clip share {span(m, 'clip_share')}"
             for m in (PROPOSED_METHOD,) + BASELINE_METHODS]
    how = ("the baselines diverge, as in the paper" if diverge else
           "the baselines stay bounded and pay in transmissions (their error models exceed delta and force "
           "sends), not by diverging as in the paper")
    return [f"mechanism: in the {len(held)} cell(s) where only the proposed method is low, {how}. "
            + "; ".join(parts) + "."]


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored table (no closed loop runs)."""
    return {NAME: _figure(tables[NAME], config)}


def _figure(rows: list[base.Row], config: Config) -> "plt.Figure":
    """One heat map per link: rows method x decode x feed-forward, columns U_max x box;
    colour the bounded share (mean over seeds), text the true-state cost (mean), the
    settled share and the clip share."""
    from wncs_apps.eval import figures as F

    links = [link for link in config.links if any(r["link"] == link for r in rows)]
    def key(r: base.Row) -> tuple[str, str, str]:
        return r["method"], r["decode"], r.get("feedforward", FEEDFORWARDS[0] if r["decode"] != "-" else "-")

    row_keys = list(dict.fromkeys(key(r) for r in sorted(
        rows, key=lambda r: (METHODS.index(r["method"]), str(r["decode"]), str(key(r)[2])))))
    col_keys = sorted({(float(r["u_max"]), float(r["initial_box_scale"])) for r in rows})
    fig, axes = F.figure(len(links), width=max(4.5, 0.9 * len(col_keys) + 1.8),
                         height=max(2.6, 0.55 * len(row_keys) + 1.4))
    axes = np.atleast_1d(axes)
    im = None
    for ax, link in zip(axes, links):
        grid = np.full((len(row_keys), len(col_keys)), np.nan)
        for r in rows:
            if r["link"] != link:
                continue
            i = row_keys.index(key(r))
            j = col_keys.index((float(r["u_max"]), float(r["initial_box_scale"])))
            grid[i, j] = r["bounded_share"]
            clip = r.get("clip_share", math.nan)
            ax.text(j, i, f"{base.fmt(r['true_cost'], 2)}\ns {base.fmt(r['settled_share'], 2)}"
                    f" c {base.fmt(clip, 2)}", ha="center", va="center", fontsize=6.5)
        im = ax.imshow(grid, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
        ax.set_xticks(range(len(col_keys)))
        ax.set_xticklabels([f"U {u:g}\nbox x{b:g}" for u, b in col_keys], fontsize=7)
        ax.set_yticks(range(len(row_keys)))
        ax.set_yticklabels([m if d == "-" else f"{m} / {d} / {'eq' if f == 'equilibrium' else f}"
                            for m, d, f in row_keys], fontsize=7)
        ax.set_title("perfect communication" if link == "perfect" else "default link", fontsize=9)
    if im is not None:
        cb = fig.colorbar(im, ax=list(axes), shrink=0.9)
        cb.set_label("bounded share (mean over seeds)", fontsize=8)
    ev = config.evaluation
    fig.suptitle(f"cubic pendulum, {ev.sims} sims x {ev.steps} steps x {config.seeds} seeds per cell; "
                 "text: true-state cost (mean), s = settled share, c = clip share; rows: method / decode / "
                 "feed-forward (eq = equilibrium)", fontsize=8.5)
    return fig
