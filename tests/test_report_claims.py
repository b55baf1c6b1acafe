"""report.md frames every verdict with the paper's claim, names exact statistics, cites
the paper by title and authors and has a time line that reads right on a cached rerun."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.eval.experiments import BEYOND_PAPER, EXPERIMENT_NAMES
from wncs_apps.eval.experiments.base import ExperimentResult, result_path
from wncs_apps.eval.paper_numbers import PAPER_CLAIMS, PAPER_NUMBERS, match_verdicts
from wncs_apps.eval.report import ReportInputs, render


def _result(name: str, verdicts: list[str], skipped: bool) -> ExperimentResult:
    return ExperimentResult(name=name, title="t", config={"path_loss_db": 0.0}, config_hash="h",
                            verdicts=verdicts, elapsed_s=2.5, skipped=skipped)


def test_every_experiment_has_quoted_claims_with_a_section() -> None:
    for name in EXPERIMENT_NAMES:
        if name in BEYOND_PAPER:  # no claim of the paper to quote
            assert not [c for c in PAPER_CLAIMS if c.experiment == name]
            continue
        claims = [c for c in PAPER_CLAIMS if c.experiment == name]
        assert claims, name
        for c in claims:
            assert c.section.startswith("Section V-B-") and len(c.quote) > 30 and c.tests
            assert "\\gls" not in c.quote and "$" not in c.quote


def test_verdicts_follow_the_claim_they_test(tmp_path: Path) -> None:
    verdicts = ["holds: on the cartpole DKUC's total cost (3) is more than 10x that of DKAC",
                "holds: on the tanh pendulum all three methods stabilise",
                "the lambda sum a_t term is at least 5% of every learned method's cost"]
    paired, rest = match_verdicts("total_cost", verdicts)
    by_quote = {c.quote: vs for c, vs in paired}
    assert any("194.8" in q and vs == [verdicts[0]] for q, vs in by_quote.items())
    assert rest == [verdicts[2]]
    text = render(ReportInputs(preset="tiny", out_dir=tmp_path,
                               results={"total_cost": _result("total_cost", verdicts, False)},
                               requested=("total_cost",), wall_s=7.0))
    assert "## The paper's claims at a glance" in text  # the short table first, then each claim in full
    text = text.split("## total_cost", 1)[1]
    tanh_quote = text.index("0.1116, 0.1040 and 0.1052")
    assert tanh_quote < text.index(verdicts[1]) < text.index("for the cartpole system, only") < text.index(verdicts[0])
    assert text.index("Further checks") < text.index(verdicts[2])
    assert "Section V-B-2, Stability comparison" in text


def test_report_cites_the_paper_by_title_and_authors_never_by_path(tmp_path: Path) -> None:
    text = render(ReportInputs(preset="tiny", out_dir=tmp_path, results={}, requested=()))
    assert "Stability-Aware Joint Communication and Control" in text
    for author in ("Vijithasena", "Scaciota", "Bennis", "Samarakoon"):
        assert author in text
    for bad in ("../shared", "DESIGN.md", ".tex"):
        assert bad not in text
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "../shared" not in readme and "DESIGN.md" not in readme
    assert "Vijithasena" in readme and "Samarakoon" in readme


def test_time_line_on_a_cached_rerun_names_what_was_reused_and_when(tmp_path: Path) -> None:
    result_path(tmp_path, "totalcost_k").write_text("{}")
    os.utime(result_path(tmp_path, "totalcost_k"), (1_700_000_000, 1_700_000_000))
    inputs = ReportInputs(preset="tiny", out_dir=tmp_path,
                          results={"totalcost_k": _result("totalcost_k", [], True)},
                          requested=("totalcost_k",), wall_s=0.4)
    text = render(inputs)
    assert "Computed now: nothing (0.4 s to load and write)" in text
    assert "reused from an earlier run: totalcost_k (computed at 2023-11-14 22:13 UTC, 2.5 s then)" in text


def test_paper_number_labels_name_the_statistic() -> None:
    for p in PAPER_NUMBERS:
        if p.experiment in ("total_cost", "stat_no_of_a") and "reduction" not in p.key:
            assert p.label.startswith("mean over simulations of"), p.label


def test_summary_counts_only_the_papers_claims(tmp_path: Path) -> None:
    """total_cost tests four paper claims; a beyond-paper check that holds must not raise
    the claims' count (the old summary showed "3 of 7" with none of the four holding)."""
    from wncs_apps.eval.report import claim_counts

    verdicts = ["does not hold: on the tanh pendulum not all three methods stay bounded",
                "does not hold: on the cartpole DKUC's total cost (3) is not more than 10x",
                "holds: the lambda sum a_t term is at least 5% of every learned method's cost",
                "holds: some further check"]
    c = claim_counts("total_cost", verdicts)
    assert (c["holds"], c["fails"], c["not testable here"]) == (0, 2, 2)   # cubic, sc/step: untested
    assert (c["beyond"], c["beyond_holds"]) == (2, 2)
    text = render(ReportInputs(preset="tiny", out_dir=tmp_path,
                               results={"total_cost": _result("total_cost", verdicts, False)},
                               requested=("total_cost",)))
    row = next(line for line in text.splitlines() if line.startswith("| [total_cost]"))
    assert "| 0 | 2 | 0 | 2 | 2 of 2 hold |" in row  # holds, fails, depends on an open choice, not testable
    beyond = claim_counts("shared_channel", ["holds: x", "a statement"])
    assert (beyond["holds"], beyond["beyond"], beyond["beyond_holds"]) == (0, 1, 1)


def test_claim_status_rules() -> None:
    from wncs_apps.eval.paper_numbers import claim_status

    assert claim_status(["holds: a", "holds on the true state: b"]) == "holds"
    assert claim_status(["holds: a", "not shown: b"]) == "fails"
    assert claim_status(["holds: a", "does not hold: b"]) == "fails"
    assert claim_status(["holds: a", "not testable here: every run diverged (...)"]) == "not testable here"
    assert claim_status([]) == "not testable here"
    assert claim_status(["caution, a statement"]) == "not testable here"


def test_a_verdict_on_all_diverged_runs_is_not_testable() -> None:
    from wncs_apps.eval.paper_numbers import (EVERY_RUN_DIVERGED, claim_status, guard_every_run_diverged,
                                              unless_every_run_diverged)

    v = "holds: the SC energy per simulation grows with the SNR threshold"
    out = unless_every_run_diverged(v, [0.0] * 20)
    assert out.startswith(EVERY_RUN_DIVERGED) and "grows with the snr" in out.lower()
    assert claim_status([out]) == "not testable here"
    assert unless_every_run_diverged(v, [0.0] * 19 + [0.05]) == v       # one run held: judged
    assert unless_every_run_diverged("caution, x", [0.0]) == "caution, x"  # statements stay
    vs = [v, "does not hold: y"]
    guard_every_run_diverged(vs, [0.0, 0.0])
    assert all(x.startswith(EVERY_RUN_DIVERGED) for x in vs)
    paired, _ = match_verdicts("battery_usage_snr", [out])
    assert paired[0][1] == [out]                               # still filed under its claim


def test_trend_claims_are_judged_on_size_as_well_as_sign() -> None:
    from wncs_apps.eval.paper_numbers import TREND_SIZE_TOLERANCE, trend_matches

    ok, why = trend_matches((50.0, 54.7), (50.07, 454.38))     # the case: right sign, 1/20 the size
    assert not ok and "accepted" in why
    assert trend_matches((48.0, 400.0), (50.07, 454.38))[0]
    assert not trend_matches((400.0, 48.0), (50.07, 454.38))[0]   # wrong sign
    assert trend_matches((19.0, 2.5), (19.89, 2.19))[0]           # a fall, comparable
    assert not trend_matches((19.0, 17.0), (19.89, 2.19))[0]
    r = 454.38 / 50.07
    assert trend_matches((1.0, r ** TREND_SIZE_TOLERANCE * 0.999), (1.0, r))[0]
    assert not trend_matches((1.0, r ** TREND_SIZE_TOLERANCE * 1.01), (1.0, r))[0]


def _stat_rows(sc: list[float], aoi: list[float], bounded: float = 1.0) -> list[dict]:
    outages = [1e-4, 1e-3, 1e-2, 1e-1]
    return [{"outage": o, "sc_per_1000_steps": s, "sc_per_1000_steps_se": 0.5, "peak_aoi_mean": a,
             "error_bound_share": 0.0, "diverged_fraction": 1.0 - bounded, "bounded_fraction": bounded,
             "steps_run_mean": 1000.0} for o, s, a in zip(outages, sc, aoi)]


def test_stat_no_of_a_judges_the_trend_on_size() -> None:
    from wncs_apps.eval.experiments import stat_no_of_a
    from wncs_apps.eval.paper_numbers import claim_status

    def verdicts(rows: list[dict]) -> list[str]:
        res = ExperimentResult(name="stat_no_of_a", title="t", config={}, config_hash="h")
        stat_no_of_a._assess(res, rows)
        return res.verdicts

    small = verdicts(_stat_rows([50.0, 51.0, 53.0, 54.7], [19.0, 18.0, 17.0, 16.0]))
    paired, _ = match_verdicts("stat_no_of_a", small)
    assert [claim_status(vs) for _, vs in paired] == ["fails", "fails"]
    assert "not by the paper size" in small[0]
    assert "reason: the paper's own scheduler predicts 50 -> 55.25 here (V = 20" in small[0]
    like = verdicts(_stat_rows([50.0, 53.0, 103.0, 450.0], [19.9, 18.5, 9.6, 2.2]))
    paired, _ = match_verdicts("stat_no_of_a", like)
    assert [claim_status(vs) for _, vs in paired] == ["holds", "holds"]
    fallen = verdicts(_stat_rows([50.0, 53.0, 103.0, 450.0], [19.9, 18.5, 9.6, 2.2], bounded=0.0))
    paired, _ = match_verdicts("stat_no_of_a", fallen)
    assert [claim_status(vs) for _, vs in paired] == ["not testable here", "not testable here"]


def test_label_verdict_keeps_the_verdict_word_first() -> None:
    from wncs_apps.eval.paper_numbers import EVERY_RUN_DIVERGED, label_verdict, verdict_label, verdict_status

    assert label_verdict("holds: x grows", "U_max = 3") == "holds [U_max = 3]: x grows"
    assert label_verdict("does not hold: no", "L") == "does not hold [L]: no"
    diverged = f"{EVERY_RUN_DIVERGED} (bounded share 0 in all 4 runs it rests on), so ..."
    assert label_verdict(diverged, "L").startswith(f"{EVERY_RUN_DIVERGED} [L] (bounded")
    assert label_verdict("the battery ran empty", "L") == "[L] the battery ran empty"
    for v in ("holds: a", "does not hold: b", "not shown: c", diverged, "a statement"):
        assert verdict_status(label_verdict(v, "L")) == verdict_status(v)
        assert verdict_label(label_verdict(v, "U_max = 1.5, p")) == "U_max = 1.5, p"
        assert verdict_label(v) is None


def test_a_mapped_claim_is_judged_per_setting() -> None:
    """A claim mapped over an open choice: holds if it holds wherever it can be tested,
    fails if it fails wherever it can, depends on the choice otherwise, and the map says
    which setting gave what."""
    from wncs_apps.eval.paper_numbers import (DEPENDS, EVERY_RUN_DIVERGED, FAILS, HOLDS, NOT_TESTABLE,
                                              claim_status, claim_status_per_setting, label_verdict)

    diverged = f"{EVERY_RUN_DIVERGED} (bounded share 0 in all 4 runs it rests on), so ..."
    held, failed = "holds: power grows", "does not hold: power flat"
    mapped = [label_verdict(diverged, "U_max = 2"), label_verdict(held, "U_max = 3")]
    assert claim_status(mapped) == HOLDS
    assert claim_status_per_setting(mapped) == {"U_max = 2": NOT_TESTABLE, "U_max = 3": HOLDS}
    assert claim_status(mapped + [label_verdict(failed, "U_max = 1")]) == DEPENDS  # holds at 3, fails at 1
    assert claim_status([label_verdict(failed, "U_max = 1"), label_verdict(failed, "U_max = 3")]) == FAILS
    assert claim_status([label_verdict(diverged, "a"), label_verdict(diverged, "b")]) == NOT_TESTABLE
    # two verdicts at one setting: both must hold there (a fails, b holds: the choice decides)
    assert claim_status([label_verdict(held, "a"), label_verdict(failed, "a"),
                         label_verdict(held, "b")]) == DEPENDS
    assert claim_status([label_verdict(held, "a"), label_verdict(failed, "a")]) == FAILS
    # unlabelled verdicts keep the strict rule: one untestable makes the claim untestable
    assert claim_status([diverged, held]) == NOT_TESTABLE
    assert claim_status_per_setting([diverged, held]) == {}

def test_ca_failure_comparisons_leave_out_k_zero() -> None:
    """At K = 0 no command is lost, the three actuator policies run the same loop, and a
    comparison there says nothing: the B2-vs-B1 and cache-lowest verdicts count K > 0 only."""
    from wncs_apps.eval.experiments import consecutive_ca_failure as cf
    from wncs_apps.eval.paper_numbers import FAILS, claim_status

    def rows(costs: dict[str, list[float]]) -> list[dict]:
        return [{"policy": p, "failures": k, "control_cost_mean": c, "control_cost_std": 0.1 * c,
                 "true_cost": c, "stabilised_fraction": 1.0}
                for p, cs in costs.items() for k, c in zip((0, 5, 10), cs)]

    def per_sim(costs: dict[str, list[float]], noise: float) -> dict[tuple[str, int], np.ndarray]:
        jitter = np.random.default_rng(0).normal(0.0, noise, 20)  # the same simulations under every policy
        return {(p, k): c + jitter * (k > 0) * (1 + (p == "b2")) for p, cs in costs.items()
                for k, c in zip((0, 5, 10), cs)}

    means = {"b1": [1.0, 3.0, 9.0], "b2": [1.0, 2.0, 4.0], "cache": [1.0, 1.5, 2.0]}
    cfg = cf.Config(failures=(0, 5, 10))
    res = ExperimentResult(name=cf.NAME, title="t", config={}, config_hash="h")
    cf._assess(res, rows(means), cfg, per_sim(means, 0.1))
    b2 = next(v for v in res.verdicts if "B2 is below B1" in v)
    assert b2.startswith("holds: B2 is below B1 at 2 of 2 K values (K = 0 left out")
    cache = next(v for v in res.verdicts if "lowest control cost" in v)
    assert cache.startswith("holds: the proposed cache has the lowest control cost at 2 of 2 K values")
    # a gap inside the run's own noise: the verdict says so ("not shown"), naming the K
    means["b2"] = [1.0, 2.99, 8.0]
    res = ExperimentResult(name=cf.NAME, title="t", config={}, config_hash="h")
    cf._assess(res, rows(means), cfg, per_sim(means, 0.5))
    b2 = next(v for v in res.verdicts if "B2 is below B1" in v)
    assert b2.startswith("not shown: B2 is below B1 at 1 of 2 K values (K = 0 left out"), b2
    assert b2.endswith("beyond the run's 95% interval (paired over simulations); within it at K = 5."), b2
    assert claim_status([b2]) == FAILS


def test_paired_comparison_closed_forms() -> None:
    from wncs_apps.eval.experiments.base import paired_comparison
    from wncs_mj.errors import ConfigError

    a = np.array([1.0, 2.0, 3.0, np.nan])
    # differences -1, -2, -3 (the NaN row dropped): mean -2, s = 1, t_{0.975,2} = 4.303
    word, mid, half, n = paired_comparison(a, np.array([2.0, 4.0, 6.0, 1.0]))
    assert (word, n) == ("within", 3) and mid == pytest.approx(-2.0) and half == pytest.approx(4.303 / 3 ** 0.5, 1e-3)
    assert paired_comparison(np.zeros(5), np.ones(5))[0] == "below"  # no spread: the gap is exact
    assert paired_comparison(np.zeros(1), np.ones(1))[0] == "within"  # one simulation: no interval
    assert paired_comparison(np.array([0.0, 0.1, 0.0]), np.array([1.0, 1.0, 1.2]))[0] == "below"
    assert paired_comparison(np.array([1.0, 1.0, 1.2]), np.array([0.0, 0.1, 0.0]))[0] == "above"
    with pytest.raises(ConfigError, match="equal"):
        paired_comparison(np.zeros(3), np.zeros(4))


def test_the_report_names_the_power_claims_no_single_path_loss_satisfies() -> None:
    from wncs_apps.eval.paper_numbers import label_verdict
    from wncs_apps.eval.report import path_loss_finding

    res = ExperimentResult(name="totalcost_k", title="t", config={}, config_hash="h")
    res.verdicts = [label_verdict("holds: the total cost is flat up to 25 dB", "path loss 32 dB"),
                    label_verdict("does not hold: the total cost is flat up to 25 dB", "path loss 41.12 dB"),
                    label_verdict("does not hold: the total cost rises at high SNR", "path loss 32 dB"),
                    label_verdict("holds: the total cost rises at high SNR", "path loss 41.12 dB")]
    text = "\n".join(path_loss_finding({"totalcost_k": res}))
    assert "| 32 dB | 41.12 dB |" in text
    assert "No single path loss satisfies together the claims that hold somewhere" in text
    both = ExperimentResult(name="totalcost_k", title="t", config={}, config_hash="h")
    both.verdicts = [label_verdict("holds: the total cost is flat", f"path loss {p} dB") for p in ("0", "32")]
    assert "holds at every mapped path loss" in "\n".join(path_loss_finding({"totalcost_k": both}))
    assert path_loss_finding({"totalcost_k": ExperimentResult(name="totalcost_k", title="t", config={},
                                                              config_hash="h")}) == []


def test_the_report_names_what_the_paper_preset_runs_otherwise() -> None:
    from wncs_apps.eval.report import preset_differences

    lines = preset_differences("quick", ["battery_usage_snr", "nonaffine_map"])
    table = "\n".join(lines)
    assert "| battery_usage_snr | `u_maxes` | paper adds 1.0, 1.5 |" in table
    assert "| nonaffine_map | `feedforwards` | paper adds plain |" in table
    assert "| battery_usage_snr | `sims` | 20 here, 100 in paper |" in table
    assert preset_differences("paper", ["battery_usage_snr"]) == []


def test_the_paper_preset_has_a_time_estimate(tmp_path) -> None:
    """Every experiment of the paper preset has a recorded time (Ray on 2 CPUs), so its
    first line estimates the run instead of "no time estimate"."""
    from wncs_apps.eval.presets import experiment_config
    from wncs_apps.eval.reproduce import RECORDED_RAY_S, estimate

    configs = {n: experiment_config("paper", n) for n in EXPERIMENT_NAMES}
    assert set(RECORDED_RAY_S["paper"]) == set(EXPERIMENT_NAMES)
    line = estimate("paper", configs, tmp_path, False, ray_cpus=2)
    assert "no time estimate" not in line and "no recorded time" not in line, line


def test_a_placeholder_in_angle_brackets_is_text_not_html(tmp_path: Path) -> None:
    """total_cost's note names "@box<s> rows": written raw, "<s>" struck through the rest of
    the published page."""
    r = _result("total_cost", ["the lambda sum a_t term is a <s> placeholder", "covers K <= N_c - 1"], False)
    r.notes = ["@box<s> rows draw the initial states from the box scaled by s"]
    text = render(ReportInputs(preset="tiny", out_dir=tmp_path, results={"total_cost": r},
                               requested=("total_cost",)))
    assert "<s>" not in text and "@box&lt;s> rows" in text and "a &lt;s> placeholder" in text
    assert "covers K <= N_c - 1" in text  # no tag opens there: left as written
