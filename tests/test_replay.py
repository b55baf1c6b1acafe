"""`wncs replay`: summary of a recording, viewer launch only with a display, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from wncs_apps.eval import replay as replay_cmd
from wncs_apps.cli import main
from wncs_mj.errors import WncsError
from wncs_mj.plants import load_plant
from wncs_mj.recording import RecordingError, RecordingHeader, RunRecorder
from wncs_mj.recording import summarize_recording


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory) -> Path:
    plant = load_plant("cartpole")
    path = tmp_path_factory.mktemp("replay") / "cart.rrd"
    rng = np.random.default_rng(3)
    n, t = 4, 30
    arrays = {"x_true": rng.normal(0, 0.1, (n, t + 1, plant.state_dim)),
              "cost": rng.random((n, t)), "aoi": np.ones((n, t))}
    with RunRecorder(path, RecordingHeader(plant, {"delta": 0.2}, ("proposed", "oracle"), {}, 0.2), (1, 3)) as rec:
        for m in ("proposed", "oracle"):
            rec.on_block(m, 0, 20, {k: v[:, 0:20] for k, v in arrays.items()})
            rec.on_block(m, 20, 30, {k: v[:, 20:30] for k, v in arrays.items()})
    return path


def test_summary_names_methods_sims_steps_and_plant(small_recording):
    s = summarize_recording(small_recording)
    plant = load_plant("cartpole")
    assert s.complete and s.footer and s.has_blueprint
    assert s.methods == {"oracle": (1, 3), "proposed": (1, 3)}
    assert s.steps == (0, 29)
    assert s.plant == "cartpole" and s.plant_sha256 == plant.file_sha256


def test_headless_prints_how_to_open_and_starts_nothing(small_recording, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(replay_cmd.sys, "platform", "linux")
    launched: list = []
    monkeypatch.setattr(replay_cmd, "_detached_launch", launched.append)
    assert main(["replay", str(small_recording)]) == 0
    out = capsys.readouterr().out
    assert f"rerun --web-viewer --bind 127.0.0.1 {small_recording}" in out
    assert "no display" in out and "method proposed: simulations 1, 3, steps 0..29" in out
    assert "localhost" not in out and "0.0.0.0" not in out
    assert launched == []


def test_with_a_display_the_viewer_is_started_on_the_file(small_recording, capsys):
    launched: list = []
    rc = replay_cmd.replay(small_recording, environ={"DISPLAY": ":0"}, launcher=launched.append)
    assert rc == 0
    assert len(launched) == 1
    argv = launched[0]
    assert Path(argv[0]).name == "rerun" and argv[1:] == [str(small_recording)]
    assert "opening the rerun viewer" in capsys.readouterr().out


def test_no_viewer_flag_wins_over_a_display(small_recording, capsys):
    launched: list = []
    assert replay_cmd.replay(small_recording, no_viewer=True, environ={"DISPLAY": ":0"},
                             launcher=launched.append) == 0
    out = capsys.readouterr().out
    assert launched == [] and f"rerun {small_recording}" in out
    assert "no display" not in out and "--no-viewer" in out
    assert f"rerun --web-viewer --bind 127.0.0.1 {small_recording}" in out


@pytest.mark.parametrize("env, platform, want", [
    ({}, "linux", False), ({"DISPLAY": ":1"}, "linux", True), ({"WAYLAND_DISPLAY": "w"}, "linux", True),
    ({"DISPLAY": ""}, "linux", False), ({}, "darwin", True), ({}, "win32", True),
])
def test_display_detection(env, platform, want):
    assert replay_cmd.display_available(env, platform) is want


def test_bad_files_are_one_line_errors_with_exit_2(tmp_path, capsys):
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"not a recording at all")
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    cases = [(tmp_path / "missing.rrd", "does not exist"), (text, "not a .rrd file"),
             (garbage, "not a readable rerun recording"), (tmp_path, "not a file")]
    for path, message in cases:
        with pytest.raises(RecordingError, match=message):
            summarize_recording(path)
        assert main(["replay", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("wncs replay: error:") and message in err and "\n" not in err
    assert issubclass(RecordingError, WncsError)


def test_footerless_file_is_reported_incomplete_but_readable(tmp_path):
    path = tmp_path / "partial.rrd"
    stream = rr.RecordingStream("wncs_mj", recording_id="partial")
    stream.save(path, write_footer=False)
    stream.send_columns("/proposed/sim_0/cost/J", indexes=[rr.TimeColumn("step", sequence=[0, 1, 2])],
                        columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))
    stream.flush()
    stream.disconnect()
    s = summarize_recording(path)
    assert not s.complete and not s.footer and s.steps == (0, 2) and s.methods == {"proposed": (0,)}
    assert any("incomplete" in line for line in s.lines())


def test_closed_without_completion_marker_is_incomplete(tmp_path, capsys):
    """A writer that closed its file (footer) without ``finish`` was interrupted."""
    plant = load_plant("cartpole")
    path = tmp_path / "interrupted.rrd"
    rec = RunRecorder(path, RecordingHeader(plant, {}, ("proposed", "dkuc", "dkac", "oracle")), (0,))
    x = np.zeros((1, 11, plant.state_dim))
    rec.on_block("proposed", 0, 10, {"x_true": x, "cost": np.ones((1, 10))})
    rec.close()
    assert main(["replay", "--no-viewer", str(path)]) == 0
    out = capsys.readouterr().out
    assert "incomplete" in out and "  complete" not in out
    assert "method proposed" in out and "method dkuc" not in out and "method oracle" not in out
    assert "no data for: dkac, dkuc, oracle" in out


def test_a_viewer_that_cannot_start_is_a_recording_error(small_recording):
    def broken(argv):
        raise FileNotFoundError(2, "No such file or directory", argv[0])

    with pytest.raises(RecordingError, match="could not start the rerun viewer"):
        replay_cmd.replay(small_recording, environ={"DISPLAY": ":0"}, launcher=broken)


def test_a_recordings_series_read_back_as_a_tidy_table(tmp_path) -> None:
    """``wncs replay FILE --to-csv OUT.csv``: every scalar series, one row per step, equal to
    the run's own trace (the applied force of simulation 0 here)."""
    import csv

    import numpy as np

    from wncs_apps.cli import main as cli
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
    from wncs_mj.recording.reader import SERIES_COLUMNS

    rec, out = tmp_path / "run.rrd", tmp_path / "series.csv"
    assert cli(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "2", "--steps", "25",
                "--seed", "4", "--no-progress", "--record", str(rec), "--record-sims", "1"]) == 0
    assert cli(["replay", str(rec), "--to-csv", str(out)]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(SERIES_COLUMNS)
    force = [r for r in rows if r["series"] == "action/force/applied"]
    assert [int(r["step"]) for r in force] == list(range(25)) and {r["sim"] for r in force} == {"0"}
    assert float(force[1]["sim_time"]) == pytest.approx(0.02)
    trace = run_evaluation(prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), sims=2,
                                                               steps=25, seed=4)), progress=False).traces["oracle"]
    np.testing.assert_allclose([float(r["value"]) for r in force], trace.u_applied[0, :, 0], rtol=1e-6)
