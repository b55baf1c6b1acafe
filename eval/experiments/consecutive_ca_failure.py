"""Fig. consecutive_ca_failure: control cost against K consecutive CA-link failures.

Paper Sec. V-B-3: the time-averaged control cost (1/T) sum J_t, mean and standard
deviation over simulations, for B1 (no control on a failure), B2 (repeat the last
received action) and the proposed planned cache, N_c = 25, T = 200, 100 simulations.
Here the K failures are forced on every simulation from step ``ca_failure_start``
(``EvaluationConfig.force_ca_failures``); all three policies use the same controller
and the same scheduler.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wncs_apps.eval import figures
from wncs_apps.eval.experiments import base
from wncs_apps.eval.paper_numbers import guard_every_run_diverged
from wncs_mj.control.registry import METHODS
from wncs_mj.loop import EvaluationConfig

NAME = "consecutive_ca_failure"
TITLE = "Control cost vs consecutive CA failures: B1, B2, proposed cache"

POLICIES = (("b1", "B1 (no control)"), ("b2", "B2 (hold last)"), ("cache", "proposed (cache)"))


@dataclass(frozen=True)
class Config(base.EvaluationView):
    """Attributes:
        evaluation: every run's loop settings (:class:`EvaluationConfig`; paper:
            N_c = 25, 100 x 200, failures from step ``ca_failure_start`` = 50), read as
            ``config.nc`` etc.; plant, methods, checkpoints, actuator and
            force_ca_failures (swept) are set per run.
        plant: the system (the paper does not name it; the tanh double pendulum here:
            on the cubic one the proposed model with the admissible-range clip diverges
            in every simulation before the failures start (quick preset, 50/50 at
            K = 0), so no policy could be judged there).
        method: controller used by all three actuator policies.
        failures: the K values (consecutive CA failures) on the x-axis (K <= nc is where
            the cache can cover).
        checkpoints_root: folder holding ``<plant>/<method>/`` (None: shipped).
        failure_starts, boxes: the B1/B2 comparison mapped over two choices the paper
            leaves open, the step the failures start at and the initial-box scale: the
            whole K sweep of B1 and B2 is repeated at every (start, box) pair of these
            (with the evaluation's own start and box 1 among them), each pair's "B2 is
            below B1" verdict labelled by it (table ``b1_b2_map``), with the mechanism
            measured at the largest K the cache covers: the action B2 holds against the
            one the controller planned for those steps. Empty: no map.
    """

    evaluation: EvaluationConfig = EvaluationConfig(nc=25, steps=200, ca_failure_start=50)
    plant: str = "double_pendulum_tanh"
    method: str = "proposed"
    failures: tuple[int, ...] = (0, 5, 10, 15, 20, 25)
    checkpoints_root: str | None = None
    failure_starts: tuple[int, ...] = ()
    boxes: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        base.check_evaluation(self)
        base.check_choice("method", self.method, METHODS)
        base.check_nonempty_tuple("failures", self.failures)
        for k in self.failures:
            base.check_positive_int("failures entry", k, 0)
        for s in self.failure_starts:
            base.check_positive_int("failure_starts entry", s, 1)
            if s + max(self.failures) > self.steps:
                raise base.ConfigError(f"failure_starts entry {s}: failures up to {max(self.failures)} do not fit "
                                       f"in steps={self.steps}; accepted: start + max(failures) <= steps")
        for b in self.boxes:
            base.check_finite("boxes entry", b, 0.0, low_open=True)
        if self.ca_failure_start + max(self.failures) > self.steps:
            raise base.ConfigError(
                f"failures up to {max(self.failures)} from step {self.ca_failure_start} do not fit "
                f"in steps={self.steps}; accepted: ca_failure_start + max(failures) <= steps")


def checkpoints_read(config: Config) -> tuple[list[str], list[str], Path | None]:
    """(plants, methods, checkpoints root) this experiment reads, for its fingerprint."""
    return [config.plant], [config.method], base.root_path(config.checkpoints_root)


def run(config: Config, out_dir: Path, progress: bool = True,
        cache: base.EvaluationCache | None = None) -> base.ExperimentResult:
    """Sweep K for each actuator policy, write the CSV and the figure."""
    from wncs_mj.progress import progress as tqdm

    res = base.new_result(NAME, TITLE, config)
    cache = cache if cache is not None else base.EvaluationCache.under(out_dir)
    rows: list[base.Row] = []
    jobs = [(pol, k) for pol, _ in POLICIES for k in config.failures]

    def settings(pol: str, k: int) -> dict[str, Any]:
        return _settings(config, pol, k)

    require = ("ca_failures_covered",)
    base.prefetch([settings(pol, k) for pol, k in jobs], cache, progress, require)
    costs: dict[tuple[str, int], np.ndarray] = {}  # (policy, K) -> per-simulation control cost
    for pol, k in tqdm(jobs, desc=NAME, disable=not progress, leave=False):
        out = base.evaluate(settings(pol, k), cache, progress, require=require)[config.method]
        per_sim = costs[(pol, int(k))] = np.asarray(out["control_cost_per_sim"], float)
        rows.append({"policy": pol, "failures": int(k),
                     "control_cost_mean": float(np.nanmean(per_sim)),
                     "control_cost_std": float(np.nanstd(per_sim)),
                     "true_cost": out["metrics"]["true_cost"],
                     "ca_failures": out["metrics"]["ca_failures"],
                     "bounded_fraction": out["metrics"]["bounded_fraction"],
                     "stabilised_fraction": out["metrics"]["stabilised_fraction"],
                     **figures.percentile_columns("control_cost", per_sim),
                     "diverged_fraction": out["metrics"]["diverged"] / out["sims"],
                     **base.mechanism_columns(out),
                     "ca_failures_covered": out["metrics"]["ca_failures_covered"]})
    res.tables = {NAME: rows}
    s = res.summary
    for r in rows:
        s[f"{r['policy']}/K={r['failures']}/control_cost_mean"] = r["control_cost_mean"]
        s[f"{r['policy']}/K={r['failures']}/control_cost_std"] = r["control_cost_std"]
    _assess(res, rows, config, costs)
    _assess_cache_use(res, rows, config)
    if config.failure_starts or config.boxes:
        _b1_b2_map(res, config, cache, progress)
    guard_every_run_diverged(res.verdicts, [r["bounded_fraction"] for r in rows])
    base_rows = [r for r in rows if r["failures"] == min(config.failures)]
    worst = min(base_rows, key=lambda r: r["bounded_fraction"])
    if worst["bounded_fraction"] < 0.9:
        res.verdicts.insert(0, f"caution: at K = {worst['failures']} only "
                               f"{base.share_text(worst['bounded_fraction'], config.sims)} simulations "
                               f"stay bounded ({worst['policy']}; settled "
                               f"{base.share_text(worst['stabilised_fraction'], config.sims)}), so the "
                               "plant falls whatever the actuator does on a CA failure.")
    res.notes.append(f"{config.method} controller on {config.plant}, N_c = {config.nc}, "
                     f"{config.sims} sims x {config.steps} steps, failures forced from step "
                     f"{config.ca_failure_start}.")
    return base.finish(res, out_dir, figures_for(res.tables, config), cache)


def _series(rows: list[base.Row], pol: str, key: str) -> list[float]:
    return [r[key] for r in sorted((r for r in rows if r["policy"] == pol), key=lambda r: r["failures"])]


def _below_at(costs: dict[tuple[str, int], np.ndarray], pol: str, others: tuple[str, ...],
              ks: list[int]) -> dict[str, list[int]]:
    """Per K, is policy ``pol``'s control cost below every one of ``others``'s beyond the
    run's 95% interval (:func:`base.paired_comparison`, paired over simulations)?
    ``{"below": [K...], "within": [...], "above": [...]}``: above = above some other one
    beyond the interval; within = neither."""
    out: dict[str, list[int]] = {"below": [], "within": [], "above": []}
    for k in ks:
        words = [base.paired_comparison(costs[(pol, k)], costs[(o, k)])[0] for o in others]
        out["above" if "above" in words else "below" if all(w == "below" for w in words) else "within"].append(k)
    return out


def _ci_verdict(what: str, split: dict[str, list[int]], n_k: int, left_out: str) -> str:
    """The verdict sentence of a "<what> at every K" claim from :func:`_below_at`: holds
    when below beyond the interval at every K; "not shown" when never above but within
    the interval somewhere (the run cannot tell); does not hold when above somewhere."""
    word = ("holds" if len(split["below"]) == n_k else "does not hold" if split["above"] else "not shown")
    parts = [f"{what} at {len(split['below'])} of {n_k} K values{left_out} beyond the run's "
             f"{100 * base.PAIRED_LEVEL:g}% interval (paired over simulations)"]
    if split["within"]:
        parts.append(f"within it at K = {', '.join(map(str, split['within']))}")
    if split["above"]:
        parts.append(f"above at K = {', '.join(map(str, split['above']))}")
    return f"{word}: " + "; ".join(parts)


def _assess(res: base.ExperimentResult, rows: list[base.Row], config: Config,
            costs: dict[tuple[str, int], np.ndarray]) -> None:
    f = base.fmt
    ks = sorted(config.failures)
    b1, b2, pr = (_series(rows, p, "control_cost_mean") for p in ("b1", "b2", "cache"))
    if len(ks) >= 2:
        ok = b1[-1] > 2 * b1[0]
        res.verdicts.append(f"{'holds' if ok else 'does not hold'}: B1's control cost "
                            f"{'rises' if ok else 'does not rise'} markedly with K "
                            f"({f(b1[0])} at K={ks[0]} to {f(b1[-1])} at K={ks[-1]}; 'markedly' = over 2x).")
    # the policies differ only where a command is lost: K = 0 compares three identical runs
    lossy = [i for i, k in enumerate(ks) if k > 0]
    left_out = " (K = 0 left out: no command is lost there, so the policies cannot differ)" if 0 in ks else ""
    if not lossy:
        res.verdicts.append("not testable here: no K > 0, so no CA failure separates the actuator policies.")
        return
    lossy_ks = [ks[i] for i in lossy]
    res.verdicts.append(_ci_verdict("B2 is below B1", _below_at(costs, "b2", ("b1",), lossy_ks), len(lossy),
                                    left_out) + ".")
    res.verdicts.append(_ci_verdict("the proposed cache has the lowest control cost",
                                    _below_at(costs, "cache", ("b1", "b2"), lossy_ks), len(lossy), left_out)
                        + f" (at K={ks[-1]}: cache {f(pr[-1])}, B1 {f(b1[-1])}, B2 {f(b2[-1])}).")
    sd = {p: _series(rows, p, "control_cost_std")[-1] for p in ("b1", "b2", "cache")}
    ok = sd["cache"] <= min(sd["b1"], sd["b2"])
    res.verdicts.append(f"{'holds' if ok else 'does not hold'}: the cache's standard deviation at K={ks[-1]} "
                        f"({f(sd['cache'])}) is {'the' if ok else 'not the'} narrowest "
                        f"(B1 {f(sd['b1'])}, B2 {f(sd['b2'])}).")
    tr = {p: _series(rows, p, "true_cost")[-1] for p in ("b1", "b2", "cache")}
    st = {p: _series(rows, p, "stabilised_fraction")[-1] for p in ("b1", "b2", "cache")}
    res.verdicts.append(f"on the true state at K={ks[-1]} (J uses the controller's belief, which does not "
                        f"see what the actuator applied): cost cache {f(tr['cache'])}, B1 {f(tr['b1'])}, "
                        f"B2 {f(tr['b2'])}; stabilised fraction cache {f(st['cache'], 3)}, "
                        f"B1 {f(st['b1'], 3)}, B2 {f(st['b2'], 3)}.")
    if any(k > config.nc for k in ks):
        res.notes.append(f"K > N_c = {config.nc}: the cache runs out and applies zero, as B1.")


def _settings(config: Config, pol: str, k: int, start: int | None = None,
              box: float | None = None) -> dict[str, Any]:
    """The EvaluationConfig keywords of one run: actuator policy ``pol``, K = ``k`` forced
    failures, from step ``start`` with the initial box scaled by ``box`` (None: the
    evaluation's own)."""
    where: dict[str, Any] = {}
    if start is not None:
        where["ca_failure_start"] = int(start)
    if box is not None:
        where["initial_box_scale"] = float(box)
    return base.run_settings(config.evaluation, plant=config.plant, methods=(config.method,), actuator=pol,
                             force_ca_failures=int(k), **where,
                             checkpoints=base.plant_checkpoints_or_default(config.checkpoints_root, config.plant))


def map_settings(config: Config) -> list[tuple[int, float]]:
    """The (failure start, box scale) pairs of the B1/B2 map, the evaluation's own first."""
    starts = list(dict.fromkeys((config.ca_failure_start, *config.failure_starts)))
    boxes = list(dict.fromkeys((float(config.evaluation.initial_box_scale), *(float(b) for b in config.boxes))))
    return [(s, b) for s in starts for b in boxes]


def _b1_b2_map(res: base.ExperimentResult, config: Config, cache: base.EvaluationCache, progress: bool) -> None:
    """B2 against B1 at every :func:`map_settings` pair (labelled verdicts replacing the
    unlabelled one), and the mechanism at the largest K the cache covers."""
    from wncs_apps.eval.paper_numbers import label_verdict
    from wncs_mj.loop import EvaluationConfig

    f = base.fmt
    ks = [k for k in sorted(config.failures) if k > 0]
    covered = [k for k in ks if k < config.nc]
    k_star = max(covered) if covered else (max(ks) if ks else 0)
    settings = functools.partial(_settings, config)

    pairs = map_settings(config)
    jobs = [(pol, k, s, b) for s, b in pairs for pol in ("b1", "b2") for k in ks]
    outs = base.evaluate_many([settings(*j) for j in jobs], cache, progress)
    by = {j: o[config.method] for j, o in zip(jobs, outs)}
    rows: list[base.Row] = []
    res.verdicts[:] = [v for v in res.verdicts if "B2 is below B1" not in v]
    for s, b in pairs:
        label = f"failures from step {s}, box x{b:g}"
        costs = {(pol, k): np.asarray(by[(pol, k, s, b)]["control_cost_per_sim"], float)
                 for pol in ("b1", "b2") for k in ks}
        for k in ks:
            c1, c2 = float(np.nanmean(costs[("b1", k)])), float(np.nanmean(costs[("b2", k)]))
            word, gap_mean, half, _ = base.paired_comparison(costs[("b2", k)], costs[("b1", k)])
            rows.append({"failure_start": s, "initial_box_scale": b, "failures": k, "b1_control_cost": c1,
                         "b2_control_cost": c2, "b2_minus_b1": gap_mean, "b2_minus_b1_ci95_half": half,
                         "b2_against_b1": word,
                         "b1_bounded_fraction": by[("b1", k, s, b)]["metrics"]["bounded_fraction"],
                         "b2_bounded_fraction": by[("b2", k, s, b)]["metrics"]["bounded_fraction"]})
        held, planned, gap = _held_against_planned(
            EvaluationConfig(**settings("b2", k_star, s, b)), config.method, s, k_star) if k_star else (np.nan,) * 3
        for r in rows[-len(ks):]:
            r.update(held_action_norm=held, planned_action_norm=planned, held_minus_planned_norm=gap,
                     mechanism_failures=k_star)
        res.verdicts.append(label_verdict(
            _ci_verdict("B2 is below B1", _below_at(costs, "b2", ("b1",), ks), len(ks), " (K = 0 left out)")
            + f"; at K = {k_star} B2 holds "
            f"an action of mean size {f(held, 3)} where the controller planned {f(planned, 3)} (mean "
            f"|held - planned| {f(gap, 3)}).", label))
    res.tables["b1_b2_map"] = rows


def _held_against_planned(cfg: Any, method: str, start: int, k: int) -> tuple[float, float, float]:
    """B2's mechanism over its failure window [start, start + k): mean ||u_applied|| (the
    held action), mean ||u_planned|| (what the controller planned for those steps) and
    mean ||u_applied - u_planned||, over the simulations still running there."""
    from wncs_mj.loop import prepare_evaluation, run_evaluation

    tr = run_evaluation(prepare_evaluation(cfg), progress=False).traces[method].padded()
    window = slice(start, start + k)
    held, planned = tr.u_applied[:, window], tr.u_planned[:, window]
    ok = np.isfinite(held).all(axis=(1, 2)) & np.isfinite(planned).all(axis=(1, 2))
    if not ok.any():
        return (float("nan"),) * 3
    h, p = held[ok], planned[ok]
    return (float(np.linalg.norm(h, axis=-1).mean()), float(np.linalg.norm(p, axis=-1).mean()),
            float(np.linalg.norm(h - p, axis=-1).mean()))


def _assess_cache_use(res: base.ExperimentResult, rows: list[base.Row], config: Config) -> None:
    """Did the cache act? Per policy, the share of CA-failure steps on which the actuator
    applied a non-zero action (ca_failures_covered / ca_failures), per K."""
    f = base.fmt
    parts = []
    for pol, _ in POLICIES:
        cells = []
        for r in sorted((r for r in rows if r["policy"] == pol), key=lambda r: r["failures"]):
            if r["ca_failures"] > 0:
                share = r["ca_failures_covered"] / r["ca_failures"]
                res.summary[f"{pol}/K={r['failures']}/cache_use_share"] = share
                cells.append(f"K={r['failures']}: {f(100 * share, 3)}% of {f(r['ca_failures'], 3)}")
        if cells:
            parts.append(f"{pol}: " + ", ".join(cells))
    # The last delivered packet (step ca_failure_start - 1) plans steps t' .. t' + N_c - 1,
    # so K forced failures are covered iff K <= N_c - 1.
    covered = [r for r in rows if r["policy"] == "cache" and 0 < r["failures"] < config.nc
               and r["ca_failures"] > 0]
    ok = bool(covered) and all(r["ca_failures_covered"] >= r["failures"] for r in covered)
    res.verdicts.append(
        f"the planned cache {'acts on every forced failure it can cover' if ok else 'does not act on every forced failure it could cover'}"
        ": share of CA-failure steps per simulation on which the actuator applied a non-zero action (of "
        f"the mean number of CA failures per simulation; the last packet before the failures covers "
        f"K <= N_c - 1 = {config.nc - 1}): " + "; ".join(parts) + ".")


def figures_for(tables: dict[str, list[base.Row]], config: Config) -> dict[str, "plt.Figure"]:
    """Every figure of this experiment from its stored tables (no closed loop runs)."""
    return {NAME: _figure(tables[NAME], config)}


def _figure(rows: list[base.Row], config: Config) -> "plt.Figure":
    """(a) the paper's control cost (J on the controller's belief) against K: mean and
    10th-90th percentile band over simulations; (b) the cost on the true state (mean);
    (c) the stabilised fraction, as steps. The dotted line marks K = N_c."""
    from wncs_apps.eval import figures as F

    fig, axes = F.figure(3, width=4.0, height=3.4)
    stab: dict[str, list[float]] = {}
    div: dict[str, list[float]] = {}
    ks: list[int] = []
    offs = F.offsets(len(POLICIES), 0.5)
    for j, (pol, name) in enumerate(POLICIES):
        sub = sorted((r for r in rows if r["policy"] == pol), key=lambda r: r["failures"])
        if not sub:
            continue
        k = np.array([r["failures"] for r in sub], float)
        ks = sorted(set(ks) | set(int(v) for v in k))
        mean = np.array([r["control_cost_mean"] for r in sub], float)
        lo_k, _, hi_k = F.pcols("control_cost")
        lo = [r[lo_k] for r in sub] if lo_k in sub[0] else None
        hi = [r[hi_k] for r in sub] if hi_k in sub[0] else None
        F.band(axes[0], k, mean, lo, hi, label=name, marker=F.MARKERS[j], dx=offs[j], color=f"C{j}")
        F.band(axes[1], k, [r["true_cost"] for r in sub], label=name, marker=F.MARKERS[j], dx=offs[j],
               color=f"C{j}")
        stab[name] = [r["stabilised_fraction"] for r in sub]
        if "diverged_fraction" in sub[0]:
            div[name] = [r["diverged_fraction"] for r in sub]
    for ax in axes[:2]:
        ax.set_yscale("log")
        ax.axvline(config.nc, color="k", ls=":", lw=0.8)
    F.label(axes[0], "consecutive CA failures K (steps)", "control cost (1/T) sum J_t (-, log)",
            "(a) paper's J, on the controller's belief\nline: mean; band: 10th-90th percentile")
    axes[0].legend(fontsize=7, loc="upper left")
    F.label(axes[1], "consecutive CA failures K (steps)", "cost on the true state (-, log)",
            "(b) (1/T) sum J_t on the true state x_t, mean")
    F.note(axes[1], f"dotted: K = N_c = {config.nc}", "lower right")
    F.stabilised_panel(axes[2], ks, stab, "consecutive CA failures K (steps)", diverged=div or None)
    axes[2].legend(fontsize=6.5, loc="best")
    fig.suptitle(f"{config.plant}, N_c = {config.nc}, T = {config.steps}, {config.sims} sims, "
                 f"failures from step {config.ca_failure_start}", fontsize=9)
    return fig
