"""``wncs reproduce`` on the command line: bad input fails cleanly, --only selects."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "disable")

from wncs_apps.eval.experiments import EXPERIMENT_NAMES  # noqa: E402
from wncs_apps.eval.reproduce import parse_only  # noqa: E402
from wncs_apps.cli import main  # noqa: E402
from wncs_mj.errors import ConfigError  # noqa: E402


def test_unknown_only_name_lists_valid_names_and_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    rc = main(["reproduce", "--preset", "tiny", "--out", str(out), "--only", "total_cost,bogus"])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1
    assert "'bogus'" in err
    for name in EXPERIMENT_NAMES:
        assert name in err
    assert not out.exists()


def test_unknown_preset_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    rc = main(["reproduce", "--preset", "huge", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "valid presets" in err and "quick" in err and "paper" in err
    assert not (tmp_path / "o").exists()


def test_parse_only_keeps_paper_order() -> None:
    assert parse_only(None) == EXPERIMENT_NAMES
    assert parse_only("totalcost_k, total_cost") == ("total_cost", "totalcost_k")
    with pytest.raises(ConfigError):
        parse_only(" , ")


def test_only_runs_the_named_experiment(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    rc = main(["reproduce", "--preset", "tiny", "--out", str(out), "--only", "battery_usage_k",
               "--no-progress"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "battery_usage_k.csv" in printed and "report.md" in printed
    assert (out / "battery_usage_k.csv").is_file() and (out / "battery_usage_k.png").is_file()
    assert not (out / "total_cost.csv").exists()
    text = (out / "report.md").read_text()
    assert "## battery_usage_k" in text and "## total_cost" not in text
    assert "closed loops in this process" in text  # --executor auto: the tiny preset runs here
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))


def test_only_keeps_other_finished_results_in_the_report(tmp_path: Path) -> None:
    from wncs_apps.eval.reproduce import reproduce

    out = tmp_path / "run"
    reproduce("tiny", out, only=("battery_usage_k",), progress=False, recording=False)
    second = reproduce("tiny", out, only=("totalcost_k",), progress=False, recording=False)
    assert second.results["battery_usage_k"].skipped
    assert not second.results["totalcost_k"].skipped
    text = (out / "report.md").read_text()
    assert text.index("## battery_usage_k") < text.index("## totalcost_k")
    # --force recomputes, including the cached closed-loop runs
    cache = out / "_evaluations"
    before = {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}
    forced = reproduce("tiny", out, only=("totalcost_k",), progress=False, recording=False, force=True)
    assert not forced.results["totalcost_k"].skipped
    after = {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}
    assert set(after) == set(before) and all(after[k] > before[k] for k in before)
    assert forced.results["totalcost_k"].summary == pytest.approx(
        second.results["totalcost_k"].summary, nan_ok=True)  # same seed, same numbers


def test_headline_recording_holds_every_learned_methods_real_checkpoint_hash(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``/meta/checkpoints`` of the headline recording names the sha256 each learned
    controller was loaded from (meta.json's model_sha256), never ``unknown``."""
    import json

    import wncs_apps.eval.reproduce as reproduce_mod
    from wncs_apps.eval.presets import experiment_config
    from test_recording import read_rrd
    from wncs_mj import CHECKPOINTS_DIR
    from wncs_mj.control.registry import LEARNED_METHODS

    monkeypatch.setattr(reproduce_mod, "recording_settings", lambda _: {"sims": 1, "steps": 3})
    cfg = experiment_config("tiny", "total_cost", methods=LEARNED_METHODS)
    name, note = reproduce_mod.record_headline("tiny", cfg, tmp_path, progress=False)
    assert name == reproduce_mod.RECORDING_NAME, note
    doc = read_rrd(tmp_path / name)["/meta/checkpoints"]["static"]["TextDocument:text"][0]
    for m in LEARNED_METHODS:
        sha = json.loads((CHECKPOINTS_DIR / reproduce_mod.RECORDING_PLANT / m / "meta.json").read_text())
        assert f"| {m} | `{sha['model_sha256']}` |" in doc
    assert "unknown" not in doc


def test_checkpoints_dir_reads_every_experiment_from_a_copy(tmp_path: Path, capsys) -> None:
    """``--checkpoints DIR`` (a copy of the shipped checkpoints) gives the same CSVs as the
    shipped ones, for an experiment of one plant per input range and one of mixed plants."""
    import shutil

    from wncs_mj import CHECKPOINTS_DIR

    copy = tmp_path / "my checkpoints"
    shutil.copytree(CHECKPOINTS_DIR, copy)
    only = "nonaffine_map,shared_channel"
    for name, extra in (("copy", ["--checkpoints", str(copy)]), ("shipped", [])):
        rc = main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / name), "--only", only,
                   "--no-progress", "--no-recording", *extra])
        assert rc == 0, capsys.readouterr().err
    for csv in ("nonaffine_map.csv", "shared_channel.csv"):
        assert (tmp_path / "copy" / csv).read_bytes() == (tmp_path / "shipped" / csv).read_bytes()
    capsys.readouterr()
    shutil.rmtree(copy / "double_pendulum_cubic" / "dkuc")  # the copy is what is read (tiny: the cubic set)
    rc = main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "gone"), "--only", "nonaffine_map",
               "--no-progress", "--no-recording", "--checkpoints", str(copy)])
    assert rc == 0
    assert str(copy / "double_pendulum_cubic") in (tmp_path / "gone" / "report.md").read_text()  # its note


def test_reproduce_gives_no_refit_advice_and_the_report_lists_the_cells_once(tmp_path: Path, capsys) -> None:
    """The mapped cells serve the shipped error models under other decodes on purpose: no
    advice to rewrite shipped files on the console; the report says once which ones."""
    rc = main(["reproduce", "--preset", "tiny", "--only", "nonaffine_map", "--out", str(tmp_path / "r"),
               "--no-progress", "--no-recording"])
    said = capsys.readouterr()
    assert rc == 0
    assert "refit with" not in said.out + said.err
    report = (tmp_path / "r" / "report.md").read_text()
    section = report.split("## Error models served under other settings than their fit", 1)[1].split("\n## ", 1)[0]
    assert "double_pendulum_cubic/proposed (decode projection): fitted under decode network" in section
