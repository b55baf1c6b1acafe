"""tools/failure_cases.py (issue 18's cases re-checked as real ``wncs`` processes): its
cheapest cases run through the tool's own functions, and its verdicts catch what they must
(a traceback, an extra line, a timeout), so the tool cannot rot unnoticed."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parent.parent / "tools" / "failure_cases.py"


@pytest.fixture(scope="module")
def fc():
    spec = importlib.util.spec_from_file_location("failure_cases", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules["failure_cases"] = module  # dataclasses resolve the module by name
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("failure_cases", None)


@pytest.mark.parametrize("name", ["spec-key-custom-declares", "ctrlrange-wider-spec", "describe-free-joint"])
def test_the_cheapest_cases_pass_and_fill_a_row(fc, name: str, tmp_path: Path) -> None:
    case = next(c for c in fc.CASES if c.name == name)
    outcome, wall_s = fc.run_case(case, keep=tmp_path)
    assert outcome.ok, outcome.why
    r = outcome.run
    assert r is not None and r.rc == 2 and not r.traceback and not r.timed_out
    assert r.first_error.startswith("wncs ") and "error:" in r.first_error
    row = fc.table_row(case, outcome, wall_s)
    assert row.startswith(f"| {name} | ") and row.endswith("| yes |")
    assert f"exit 2, {r.wall_s:.1f} s: " in row and str(tmp_path) not in row
    assert (tmp_path / name).is_dir()  # --keep keeps the case's folder


def _run(fc, rc: int | None, stderr: str, stdout: str = "", timed_out: bool = False, wall_s: float = 1.0):
    return fc.Run(["wncs"], rc, wall_s, stdout, stderr, timed_out)


def test_the_verdicts_fail_what_the_issue_forbids(fc, tmp_path: Path) -> None:
    one = "wncs collect: error: --steps 0: accepted an integer >= 1"
    assert fc.refused(_run(fc, 2, one + "\n"), "--steps 0").ok
    assert not fc.refused(_run(fc, 2, one), "--steps 5").ok                       # the bad value not named
    assert not fc.refused(_run(fc, 1, one), "--steps 0").ok                       # exit code
    assert not fc.refused(_run(fc, 2, one + "\nmore"), "--steps 0").ok             # two lines
    assert fc.refused(_run(fc, 2, "ray: INFO ...\n" + one), foreign_log=True).ok  # Ray's own log allowed
    tb = "Traceback (most recent call last):\n  File x\nValueError: y\n"
    assert not fc.refused(_run(fc, 2, one, stdout=tb)).ok
    assert not fc.refused(_run(fc, 2, one, timed_out=True)).ok
    assert not fc.refused(_run(fc, 2, one, wall_s=100.0), max_s=30).ok           # not before work
    (tmp_path / "out.npz").write_text("x")
    assert not fc.refused(_run(fc, 2, one), untouched=[tmp_path / "out.npz"]).ok  # wrote its output
    assert fc.succeeded(_run(fc, 0, ""), "ran", (True, "")).ok
    bad = fc.succeeded(_run(fc, 0, ""), "ran", (False, "rows lost"))
    assert not bad.ok and bad.why == ["rows lost"]
    assert not fc.succeeded(_run(fc, 0, tb), "ran").ok
    row = fc.table_row(fc.CASES[0], bad, 1.0)
    assert row.endswith("| NO |") and "NOT OK: rows lost" in row


def test_every_case_is_named_once_and_only_filters(fc, capsys) -> None:
    names = [c.name for c in fc.CASES]
    assert len(names) == len(set(names)) >= 30
    assert {c.group for c in fc.CASES} == {"work lost", "hangs", "outside plants", "first hour", "stale results",
                                          "numbers", "cannot work", "messages"}
    assert fc.main(["--only", "no-such-case"]) == 2
    assert fc.main(["--list", "--only", "delay"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert len(listed) == 5 and all("delay" in line for line in listed)
