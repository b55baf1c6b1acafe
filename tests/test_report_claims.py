"""report.md frames every verdict with the paper's claim, names exact statistics, cites
the paper by title and authors and has a time line that reads right on a cached rerun."""

from __future__ import annotations

import os
from pathlib import Path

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
