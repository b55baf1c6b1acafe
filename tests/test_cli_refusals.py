"""Every command refuses bad output paths, a folder as --plant and sizes beyond the
machine before any work starts: one line on stderr, exit 2, nothing written. Also the
reproduce lock, the non-terminal progress lines and --help's defaults."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wncs_mj import validation
from wncs_mj.atomic import LockHeld, exclusive_lock
from wncs_apps.cli import build_parser, main
from wncs_mj.errors import ConfigError
from wncs_mj.progress import progress

TINY_EVAL = ["--methods", "oracle", "--sims", "2", "--steps", "5", "--no-progress"]


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _refuses(argv: list[str], root: Path, capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    before = _files(root)
    rc = main(argv)
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert rc == 2, (argv, captured)
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)
    assert _files(root) == before, "a refusal must write nothing"
    return err


def _cases(t: Path) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    f = t / "afile"
    return {
        "collect-out-under-file": (["collect", "--plant", "cartpole", "--out", str(f / "x.npz")],
                                   ("--out", "is a file")),
        "collect-out-is-folder": (["collect", "--plant", "cartpole", "--out", str(t / "d.npz")],
                                  ("--out", "is a folder")),
        "train-out-under-file": (["train", "--plant", "cartpole", "--model", "dkac", "--out", str(f)],
                                 ("--out", "is a file")),
        "train-save-data-under-file": (["train", "--plant", "cartpole", "--model", "dkac", "--out",
                                        str(t / "ck"), "--save-data", str(f / "d.npz")],
                                       ("--save-data", "is a file")),
        "evaluate-json-under-file": (["evaluate", "--plant", "cartpole", *TINY_EVAL, "--json",
                                      str(f / "a.json")], ("--json", "is a file")),
        "evaluate-record-under-file": (["evaluate", "--plant", "cartpole", *TINY_EVAL, "--record",
                                        str(f / "a.rrd")], ("--record", "is a file")),
        "fit-error-checkpoint-is-file": (["fit-error", "--checkpoint", str(f)],
                                         ("--checkpoint", "is a file")),
        "reproduce-out-under-file": (["reproduce", "--preset", "tiny", "--out", str(f / "r")],
                                     ("--out", "is a file")),
        "reproduce-out-is-file": (["reproduce", "--preset", "tiny", "--out", str(f)],
                                  ("--out", "is a file")),
        "collect-plant-folder": (["collect", "--plant", str(t / "d.npz"), "--out", str(t / "x.npz")],
                                 ("--plant", "is a folder")),
        "train-plant-folder": (["train", "--plant", str(t / "d.npz"), "--model", "dkac", "--out",
                                str(t / "ck")], ("--plant", "is a folder")),
        "evaluate-plant-folder": (["evaluate", "--plant", str(t / "d.npz"), *TINY_EVAL],
                                  ("--plant", "is a folder")),
        "collect-too-many-trajectories": (["collect", "--plant", "cartpole", "--out", str(t / "x.npz"),
                                           "--trajectories", str(10**12)],
                                          ("--trajectories", "PB of memory", "available")),
        "evaluate-too-many-sims": (["evaluate", "--plant", "cartpole", *TINY_EVAL[:2],
                                    "--sims", str(10**9), "--steps", "1000"],
                                   ("--sims", "of memory", "available")),
        "evaluate-too-many-steps": (["evaluate", "--plant", "cartpole", *TINY_EVAL[:2],
                                     "--sims", "100", "--steps", str(10**10)],
                                    ("--steps", "of memory", "available")),
        "fit-error-too-many-samples": (["fit-error", "--checkpoint", str(t / "ck"), "--samples",
                                        str(10**13)], ("--samples", "of memory", "available")),
        "fit-error-too-few-samples": (["fit-error", "--checkpoint", str(t / "ck"), "--samples", "5"],
                                      ("--samples 5", "1 last-delivered state", "accepted", "580")),
    }


CASE_NAMES = sorted(_cases(Path("/x")))


@pytest.mark.parametrize("case", CASE_NAMES)
def test_refusal_is_one_line_exit_2_and_writes_nothing(case: str, tmp_path: Path, capsys) -> None:
    (tmp_path / "afile").write_text("not a folder")
    (tmp_path / "d.npz").mkdir()
    (tmp_path / "ck").mkdir()
    argv, needles = _cases(tmp_path)[case]
    _refuses(argv, tmp_path, capsys, *needles)


def test_unwritable_folder_is_refused_for_every_command(tmp_path: Path, capsys, monkeypatch) -> None:
    # root ignores permission bits, so make the write probe fail as a read-only mount would
    def no_write(*a, **k):
        raise PermissionError(30, "Read-only file system")

    monkeypatch.setattr(validation.tempfile, "mkstemp", no_write)
    (tmp_path / "ck").mkdir()
    cases = [
        ["collect", "--plant", "cartpole", "--out", str(tmp_path / "x.npz")],
        ["train", "--plant", "cartpole", "--model", "dkac", "--out", str(tmp_path / "ck")],
        ["evaluate", "--plant", "cartpole", *TINY_EVAL, "--json", str(tmp_path / "a.json")],
        ["evaluate", "--plant", "cartpole", *TINY_EVAL, "--record", str(tmp_path / "a.rrd")],
        ["fit-error", "--checkpoint", str(tmp_path / "ck")],
        ["reproduce", "--preset", "tiny", "--out", str(tmp_path / "r")],
    ]
    for argv in cases:
        _refuses(argv, tmp_path, capsys, "not writable", "Read-only file system")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_refused(tmp_path: Path, capsys) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refuses(["collect", "--plant", "cartpole", "--out", str(ro / "x.npz")], tmp_path, capsys,
                 "not writable")
    finally:
        ro.chmod(0o755)


def test_train_refuses_a_preset_beyond_the_memory_available(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(validation, "available_memory_bytes", lambda: 1000)
    err = _refuses(["train", "--plant", "cartpole", "--model", "dkac", "--out", str(tmp_path / "ck")],
                   tmp_path, capsys, "preset quick", "1 kB available")
    assert "MB" in err


def test_check_output_path_accepts_new_folders_and_leaves_nothing(tmp_path: Path) -> None:
    p = validation.check_output_path("--out", tmp_path / "a" / "b", directory=True)
    assert p == tmp_path / "a" / "b" and not (tmp_path / "a").exists()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ConfigError, match="does not exist"):
        validation.check_output_path("--json", tmp_path / "a" / "x.json", create_parents=False)
    with pytest.raises(ConfigError, match=r"\.rrd"):
        validation.check_output_path("--record", tmp_path / "x.txt", suffix=".rrd")


def test_memory_estimate_counts_every_trace_array() -> None:
    from wncs_mj.loop.trace import TRACE_FIELDS, Trace, evaluation_bytes

    n, t, d, du = 3, 7, 4, 1
    tr = Trace.empty(n, t, d, du)
    trace = sum(getattr(tr, f).nbytes for f in TRACE_FIELDS)
    randomness = 8 * n * (d + t * (2 + d))
    assert evaluation_bytes(n, t, d, du, 2) == 2 * trace + randomness  # stored at once: no growth
    # 1000 steps: the loop's trace grows from 16 steps (storage_steps), both held at once
    grown = Trace.empty(n, 1000, d, du)
    per_step = (sum(getattr(Trace.empty(n, 2, d, du), f).nbytes for f in TRACE_FIELDS)
                - sum(getattr(Trace.empty(n, 1, d, du), f).nbytes for f in TRACE_FIELDS))
    assert evaluation_bytes(n, 1000, d, du, 2) == (2 * sum(getattr(grown, f).nbytes for f in TRACE_FIELDS)
                                                  + 16 * per_step + 8 * n * (d + 1000 * (2 + d)))
    with pytest.raises(ConfigError, match="would need about 2 kB of memory, more than the 1 kB"):
        validation.check_fits_in_memory("--sims 1", 2000, available=1000)
    assert validation.available_memory_bytes() > 0


# --------------------------------------------------------------------------- the lock


def test_second_reproduce_into_one_folder_refuses_in_one_line(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    with exclusive_lock(out / ".reproduce.lock", "first run"):
        before = _files(tmp_path)
        rc = main(["reproduce", "--preset", "tiny", "--out", str(out), "--only", "battery_usage_k",
                   "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1
        assert "another wncs reproduce" in err and f"pid {os.getpid()}" in err
        assert _files(tmp_path) == before
    assert not (out / ".reproduce.lock").exists(), "the lock file is removed on exit"


def test_lock_of_a_killed_process_does_not_block(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    code = ("import sys, time; from wncs_mj.atomic import exclusive_lock\n"
            f"with exclusive_lock({str(lock)!r}, 'child'):\n"
            "    print('held', flush=True); time.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(LockHeld, match=f"pid {child.pid}"):
            with exclusive_lock(lock, "parent"):
                pass
    finally:
        child.kill()
        child.wait()
    with exclusive_lock(lock, "parent"):  # the kernel dropped the dead child's lock
        assert lock.read_text().strip() == str(os.getpid())
    assert not lock.exists()


# ----------------------------------------------------------------------- progress


def test_progress_off_a_terminal_prints_one_line_per_unit_nested_in_order() -> None:
    buf = io.StringIO()
    for name in progress(["a", "b"], desc="outer", unit="experiment", file=buf):
        inner = progress(total=500, desc=f"steps {name}", unit="step", fine=True, file=buf)
        for _ in range(500):
            inner.update(1)
        inner.close()
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue()
    assert len(lines) == 4
    assert lines[0].startswith("  steps a: 500/500 step done")
    assert lines[1].startswith("outer: 1/2 experiment")
    assert lines[2].startswith("  steps b: 500/500 step done")
    assert lines[3].startswith("outer: 2/2 experiment")


def test_reproduce_log_has_no_redraws(tmp_path: Path, capsys) -> None:
    rc = main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "r"), "--only",
               "battery_usage_k", "--no-recording"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b[" not in err
    lines = err.splitlines()
    assert lines[-1].startswith("reproduce tiny: 1/1 experiment")
    assert len(lines) < 200


# --------------------------------------------------------------------------- help


def test_help_shows_defaults_and_no_markup() -> None:
    parser = build_parser()
    top = parser.format_help()
    assert "``" not in top and "wncs-mj" in top
    sub = next(a for a in parser._actions if isinstance(a, type(parser._subparsers._group_actions[0])))
    train = sub.choices["train"].format_help()
    assert "(default: quick)" in " ".join(train.split())
    collect = " ".join(sub.choices["collect"].format_help().split())
    assert "(default: 0)" in collect or "default 0" in collect
    for name, cmd in sub.choices.items():
        text = cmd.format_help()
        assert "``" not in text, name
        assert "(default: None)" not in text and "(default: False)" not in text, name


def test_help_exits_0_from_the_console() -> None:
    out = subprocess.run([sys.executable, "-m", "wncs_apps.cli", "reproduce", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "usage: wncs reproduce" in out.stdout


# ------------------------------------------------------- sizes checked before work (issue 18)


def test_a_legal_long_output_name_works_and_a_longer_one_is_refused_first(tmp_path: Path, capsys) -> None:
    import json

    from wncs_mj.atomic import atomic_write_text, name_max

    limit = name_max(tmp_path)
    longest = tmp_path / ("x" * (limit - 5) + ".json")  # exactly NAME_MAX: its temporary name is longer
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "2", "--steps", "5",
               "--no-progress", "--json", str(longest)])
    assert rc == 0 and json.loads(longest.read_text())["methods"]["oracle"]
    capsys.readouterr()
    assert [p.name for p in tmp_path.iterdir()] == [longest.name], "no temporary file left"
    wide = tmp_path / ("é" * ((limit - 4) // 2) + ".txt")
    atomic_write_text(wide, "multi-byte names fit too")
    wide.unlink()
    too_long = tmp_path / ("y" * (limit - 4) + ".json")
    _refuses(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "2", "--steps", "5",
              "--no-progress", "--json", str(too_long)], tmp_path, capsys,
             f"{limit + 1} bytes long: accepted names of at most {limit} bytes")


@pytest.mark.parametrize("delay", ["100000000", "geometric(1e-300)"])
def test_delays_far_beyond_the_run_need_a_ring_of_steps_plus_two(delay: str) -> None:
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    # (a fixed CA delay of N_c steps or more drops every command: refused, so the CA link
    # takes the unbounded law only)
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=2, steps=50, sc_delay_steps=delay,
                           ca_delay_steps=delay if "geometric" in delay else "0")
    setup = prepare_evaluation(cfg)
    assert int(setup.randomness.sc_delay.max()) <= 51
    res = run_evaluation(setup, progress=False)
    assert res.metrics["oracle"]["sc_delivered"] == 0


@pytest.mark.parametrize("delay, says", [("uniform(0, 9223372036854775807)", "high=9223372036854775807: accepted at most 2\\*\\*62"),
                                         ("100000000000000000000000", "fixed_steps=.*accepted at most 2\\*\\*62"),
                                         ("1e23", "accepted forms")])
def test_delays_beyond_int64_are_refused_in_one_line(tmp_path: Path, capsys, delay: str, says: str) -> None:
    import re

    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "2", "--steps", "5",
               "--no-progress", "--delay-steps", delay])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and re.search(says, err), err


def test_a_full_disk_leaves_no_half_written_experiment_and_stops_reproduce_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from wncs_apps.eval.experiments import base

    calls = {"n": 0}
    real = base.write_csv

    def full_on_second(path, rows):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, rows)

    monkeypatch.setattr(base, "write_csv", full_on_second)
    res = base.ExperimentResult(name="x", title="t", config={}, config_hash="h")
    res.tables = {"x": [{"a": 1}], "more": [{"b": 2}]}
    with pytest.raises(OSError):
        base.finish(res, tmp_path / "out", {})
    assert calls["n"] == 2 and list((tmp_path / "out").iterdir()) == []  # x.csv went with the failure

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "rep" / "stat_no_of_a.csv"))

    monkeypatch.setattr(base, "run_experiment", no_space)
    rc = main(["reproduce", "--preset", "tiny", "--only", "stat_no_of_a,total_cost", "--out", str(tmp_path / "rep"),
               "--executor", "local", "--no-progress", "--no-recording"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("wncs reproduce: error: no space left writing")
    assert "total_cost" not in err  # it stopped at the first full write


def test_the_memory_estimate_counts_the_plans_of_nc_entries(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """N_c = 10^5 planned actions for 10^5 simulations: ~400 GB of plans alone, refused
    before work (the traces of 5 steps are small); the message names --nc."""
    from wncs_mj.loop.trace import PLAN_COPIES, evaluation_bytes

    small = evaluation_bytes(100, 5, 4, 1, 1)
    assert evaluation_bytes(100, 5, 4, 1, 1, nc=1000) - small == 100 * PLAN_COPIES * 8 * 1000
    assert evaluation_bytes(100, 5, 4, 1, 3, nc=1000, running_loops=3) - evaluation_bytes(100, 5, 4, 1, 3) \
        == 3 * 100 * PLAN_COPIES * 8 * 1000
    _refuses(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "100000", "--steps", "5",
              "--nc", "100000", "--no-progress"], tmp_path, capsys, "--nc 100000", "plans")
