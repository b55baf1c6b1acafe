"""What a new user sees first: reproduce's estimate before any work, each experiment named
as it starts, every run line labelled, one line per unit off a terminal."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from wncs_apps.cli import main
from wncs_mj.progress import progress, start_unit


def test_a_started_unit_names_itself_and_labels_the_runs_inside() -> None:
    buf = io.StringIO()
    outer = progress(["exp_a", "exp_b"], desc="reproduce x", unit="experiment", file=buf)
    for name in outer:
        start_unit(outer, name)
        inner = progress(total=3, desc="plant/method", unit="step", fine=True, file=buf)
        inner.update(3)
        inner.close()
        own = progress(total=1, desc=f"{name}", file=buf)  # already named: no prefix
        own.update(1)
        own.close()
    lines = buf.getvalue().splitlines()
    assert lines[0] == "reproduce x: 1/2 experiment exp_a started"
    assert lines[1].startswith("  [exp_a] plant/method: 3/3 step done")
    assert lines[2].startswith("  exp_a: 1/1 (")
    assert lines[3].startswith("reproduce x: 1/2 experiment exp_a (")
    assert lines[4] == "reproduce x: 2/2 experiment exp_b started"
    assert lines[5].startswith("  [exp_b] plant/method")


def test_reproduce_prints_its_estimate_first_and_names_the_experiment_as_it_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main(["reproduce", "--preset", "tiny", "--out", str(out), "--only", "shared_channel",
                 "--no-recording"]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b[" not in err  # shared_channel's bar is one line off a tty
    lines = err.splitlines()
    assert lines[0].startswith("reproduce tiny: estimate ") and "recorded tiny run" in lines[0]
    assert lines[1] == "reproduce tiny: 1/1 experiment shared_channel started"
    assert lines[-1].startswith("reproduce tiny: 1/1 experiment shared_channel (")
    assert all(line.startswith(("reproduce", "  ")) for line in lines)
    # a rerun loads the finished result, and says so in the estimate
    elapsed = json.loads((out / "shared_channel.result.json").read_text())["elapsed_s"]
    assert elapsed > 0
    assert main(["reproduce", "--preset", "tiny", "--out", str(out), "--only", "shared_channel",
                 "--no-recording"]) == 0
    again = capsys.readouterr().err.splitlines()
    assert again[0].startswith("reproduce tiny: estimate 0 s") and "1 finished, loaded" in again[0]


def test_a_plant_that_diverged_everywhere_gets_one_line_naming_the_way_out() -> None:
    from wncs_mj.notices import all_diverged_notice

    rows = [{"plant": "double_pendulum_cubic", "method": m, "stabilised_fraction": 0.0}
            for m in ("proposed", "dkac") for _ in range(8)]
    rows += [{"plant": "cartpole", "method": "proposed", "stabilised_fraction": 0.5},
             {"plant": "cartpole", "method": "dkac", "stabilised_fraction": 0.0}]
    lines = all_diverged_notice(rows, "range")
    assert len(lines) == 1 and "double_pendulum_cubic" in lines[0] and "16 run(s)" in lines[0]
    assert "--clip monotone" in lines[0]
    assert "--clip" not in all_diverged_notice(rows, "monotone")[0]
    assert all_diverged_notice(rows[-2:], "range") == []
