"""Re-check the failures a user can cause (issue 18's "Why" list), each as a real ``wncs`` process.

    nice -n 10 python tools/failure_cases.py [--only SUBSTR] [--keep DIR] [--list]

Every case the issue lists (work lost or silently wrong; hangs and tracebacks; outside
plants; the first hour) sets up what it needs in a temporary folder at tiny sizes (``--sims 2
--steps 20``, the ``tiny`` reproduce preset, the oracle where a checkpoint is not the point,
copies of the shipped checkpoints where it is, dm_control's suite files or a small MJCF of
our own where an outside plant is), runs ``python -m wncs_apps.cli ...`` with a timeout, and
judges the result against what the issue asks: refused in one line before any work, naming
the bad value (exit 2), or run correctly; for interrupted work, nothing lost (the rerun
computes only the missing blocks); for two writers on one folder, the second refused with
the lock's message. No run may time out or print a Python traceback.

It prints one markdown table, ``case | before | after | ok``: *before* is the issue's words,
short; *after* is what was observed now (exit code, wall time, the first error line or the
line that shows the case is handled). Exit status 1 if any case is not ok. The figure and
screenshot items of the issue (cameras, axes, legends, panels) are judged by eye and by
tests/test_figures.py, tests/test_recording*.py; they are not re-run here.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

ROOT = Path(__file__).resolve().parent.parent
CHECKPOINTS = ROOT / "checkpoints"
TIMEOUT_S = 180.0
"""Wall-clock limit of one ``wncs`` process (a loaded 2-core machine runs the slowest case,
a tiny training, in well under a minute)."""
TRACEBACK = "Traceback (most recent call last)"


# ------------------------------------------------------------------------------ running


@dataclass
class Run:
    """One finished (or killed) process: what the table reports of it."""

    argv: list[str]
    rc: int | None
    wall_s: float
    stdout: str
    stderr: str
    timed_out: bool = False

    @property
    def traceback(self) -> bool:
        """Whether stdout or stderr holds a Python traceback."""
        return TRACEBACK in self.stdout or TRACEBACK in self.stderr

    @property
    def err_lines(self) -> list[str]:
        """The non-empty lines of stderr."""
        return [line for line in self.stderr.splitlines() if line.strip()]

    @property
    def first_error(self) -> str:
        """The first stderr line that says ``error`` (else the first stderr line, else '')."""
        lines = self.err_lines
        return next((line for line in lines if line.startswith("wncs ")),
                    next((line for line in lines if "error" in line.lower()), lines[0] if lines else ""))


def _env() -> dict[str, str]:
    env = dict(os.environ, MUJOCO_GL="disable", PYTHONUNBUFFERED="1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def wncs(args: Sequence[str], timeout_s: float = TIMEOUT_S, python_args: Sequence[str] = ()) -> Run:
    """Run ``python -m wncs_apps.cli ARGS`` from the repository root."""
    return run_python([*python_args, "-m", "wncs_apps.cli", *map(str, args)], timeout_s)


def run_python(argv: Sequence[str], timeout_s: float = TIMEOUT_S) -> Run:
    """Run ``sys.executable ARGV`` to completion or to ``timeout_s`` (then killed)."""
    cmd = [sys.executable, *map(str, argv)]
    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                             env=_env(), start_new_session=True)
    try:
        out, err = child.communicate(timeout=timeout_s)
        timed_out = False
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        out, err = child.communicate()
        timed_out = True
    return Run(cmd, child.returncode, time.perf_counter() - start, out, err, timed_out)


def _start(argv: Sequence[str]) -> subprocess.Popen[str]:
    """Start ``sys.executable ARGV`` in the background, in its own process group."""
    return subprocess.Popen([sys.executable, *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env(), start_new_session=True)


def _finish(child: subprocess.Popen[str], start: float, timeout_s: float = 60.0) -> Run:
    """Wait for a background child (killing it after ``timeout_s``) and describe it."""
    try:
        out, err = child.communicate(timeout=timeout_s)
        timed_out = False
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        out, err = child.communicate()
        timed_out = True
    return Run(list(map(str, child.args)), child.returncode, time.perf_counter() - start, out, err,
               timed_out)


def _wait_for(predicate: Callable[[], bool], child: subprocess.Popen[str], timeout_s: float) -> bool:
    """Poll ``predicate`` until true (True), the child ends or the time is up (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if child.poll() is not None:
            return predicate()
        time.sleep(0.05)
    return False


# A sweep whose blocks each take 1 s more (so a signal lands between them on a loaded
# machine), as tests/test_executor.py's interrupted-sweep test does; SIGINT restored
# (a job started in the background hands its children SIGINT ignored).
SLOW_SWEEP = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
import wncs_apps.eval.executor as ex
run = ex.run_block
def slow(block):
    time.sleep(1.0)
    return run(block)
ex.run_block = slow
from wncs_apps.cli import main
sys.exit(main(sys.argv[1:]))
"""


# ------------------------------------------------------------------------------- judging


@dataclass
class Outcome:
    """A case's verdict: ``ok``, the run the table reports, and what it showed."""

    ok: bool
    run: Run | None
    shown: str
    why: list[str] = field(default_factory=list)


def _clean(run: Run, why: list[str]) -> None:
    """Every run: no timeout, no traceback."""
    if run.timed_out:
        why.append(f"timed out after {run.wall_s:.0f} s")
    if run.traceback:
        why.append("printed a traceback")


def refused(run: Run, *needles: str, max_s: float | None = None, untouched: Sequence[Path] = (),
            foreign_log: bool = False) -> Outcome:
    """Refused in one line (exit 2) naming every needle, leaving ``untouched`` paths absent,
    within ``max_s`` seconds when given. ``foreign_log``: other lines on stderr are allowed
    (Ray's own logger and its C++ core write theirs there); one ``wncs`` line still."""
    why: list[str] = []
    _clean(run, why)
    if run.rc != 2:
        why.append(f"exit {run.rc}, expected 2")
    ours = [line for line in run.err_lines if line.startswith("wncs ")] if foreign_log else run.err_lines
    if len(ours) != 1:
        why.append(f"{len(ours)} {'wncs ' if foreign_log else ''}stderr lines, expected 1")
    for n in needles:
        if n not in run.stderr:
            why.append(f"stderr lacks {n!r}")
    for p in untouched:
        if p.exists():
            why.append(f"{p.name} was written")
    if max_s is not None and run.wall_s > max_s:
        why.append(f"took {run.wall_s:.1f} s (> {max_s:.0f} s: not before work)")
    return Outcome(not why, run, run.first_error, why)


def succeeded(run: Run, shown: str, *checks: tuple[bool, str], rc: int = 0) -> Outcome:
    """Exit ``rc``, no timeout or traceback, and every ``(condition, what failed)`` true."""
    why: list[str] = []
    _clean(run, why)
    if run.rc != rc:
        why.append(f"exit {run.rc}, expected {rc}: {run.first_error}")
    why += [what for cond, what in checks if not cond]
    return Outcome(not why, run, shown, why)


def _line_with(text: str, needle: str) -> str:
    """The first line of ``text`` holding ``needle`` ('' if none)."""
    return next((line.strip() for line in text.splitlines() if needle in line), "")


# ------------------------------------------------------------------------------- set-ups


def _dm_suite(name: str) -> Path:
    """``dm_control/suite/NAME`` (found, not imported: importing the suite loads every domain)."""
    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("dm_control is not installed (pip install -e .)")
    return Path(list(spec.submodule_search_locations)[0]) / "suite" / name


def _write_json(path: Path, obj: object) -> Path:
    path.write_text(json.dumps(obj))
    return path


def _copy_checkpoint(plant: str, model: str, dest: Path) -> Path:
    shutil.copytree(CHECKPOINTS / plant / model, dest)
    return dest


EVAL_TINY = ["--sims", "2", "--steps", "20", "--no-progress"]
ORACLE_CARTPOLE = ["evaluate", "--plant", "cartpole", "--methods", "oracle", *EVAL_TINY]
RESUME_GRID = {"plant": "cartpole", "methods": ["oracle"], "kappa": [3.0, 10.0], "sims": 4, "steps": 10}
RESUME_BLOCKS = 8
"""2 points x 1 method x 4 simulations in blocks of 1: SIGINT after 2 is 25%."""

REACHER = ROOT / "docs" / "outside_plants" / "reacher.xml"
"""gymnasium's reacher in small: one actuated hinge, the target on two unactuated slides."""

FLOATING = """<mujoco><worldbody><body name="base" pos="0 0 1"><freejoint name="root"/>
  <geom type="sphere" size="0.1" mass="1"/><body name="arm"><joint name="elbow" type="hinge" axis="0 1 0"/>
  <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" mass="0.1"/></body></body></worldbody>
  <actuator><motor name="tau" joint="elbow"/></actuator></mujoco>"""
"""A free-joint plant: no default target can be derived for it."""


def _tiny_collect(plant: str, out: Path, *extra: str, trajectories: int = 60, steps: int = 20) -> Run:
    return wncs(["collect", "--plant", plant, "--trajectories", str(trajectories), "--steps", str(steps),
                 "--out", out, "--no-progress", *extra])


def _tiny_train(plant: str, data: Path, out: Path, model: str = "proposed", *extra: str) -> Run:
    return wncs(["train", "--plant", plant, "--model", model, "--data", data, "--out", out, "--epochs", "2",
                 "--horizon", "5", "--threads", "1", "--no-progress", *extra])


def _setup_failed(run: Run, what: str) -> Outcome:
    return Outcome(False, run, f"set-up {what} failed: {run.first_error or run.stdout[-200:]}",
                   [f"set-up {what}: exit {run.rc}"])


_SHARED: dict[str, object] = {}
"""Set-ups several cases read and none changes (a reference sweep, a trained outside
checkpoint), made once per tool run."""


def _shared_folder(name: str) -> Path:
    """A temporary folder for a shared set-up, removed when the tool exits."""
    import atexit

    folder = Path(tempfile.mkdtemp(prefix=f"wncs-case-{name}-"))
    atexit.register(shutil.rmtree, folder, True)
    return folder


# --------------------------------------------------------------------- work lost or wrong


def _reference_sweep() -> Path | Run:
    """``results.csv`` of an uninterrupted run of :data:`RESUME_GRID` (made once per tool run)."""
    if "sweep" not in _SHARED:
        folder = _shared_folder("sweep")
        ref = wncs(["sweep", _write_json(folder / "grid.json", RESUME_GRID), "--out", folder / "ref",
                    "--block-sims", "1", "--no-progress"])
        _SHARED["sweep"] = ref if ref.rc != 0 else folder / "ref" / "results.csv"
    return _SHARED["sweep"]  # type: ignore[return-value]


def _interrupted_sweep(t: Path, signum: signal.Signals) -> Outcome:
    grid = _write_json(t / "grid.json", RESUME_GRID)
    ref = _reference_sweep()
    if isinstance(ref, Run):
        return _setup_failed(ref, "reference sweep")
    out = t / "run"
    blocks = lambda: sorted((out / "_evaluations").glob("*.blocks/*.pkl"))  # noqa: E731
    start = time.perf_counter()
    child = _start(["-c", SLOW_SWEEP, "sweep", grid, "--out", out, "--block-sims", "1", "--no-progress"])
    landed = _wait_for(lambda: len(blocks()) >= RESUME_BLOCKS // 4, child, TIMEOUT_S)
    if child.poll() is None:
        child.send_signal(signum)
    first = _finish(child, start)
    kept = len(blocks())
    why: list[str] = []
    _clean(first, why)
    if not landed:
        why.append("no block landed before the sweep ended")
    if signum == signal.SIGINT and (first.rc != 130 or "interrupted" not in first.stderr):
        why.append(f"SIGINT: exit {first.rc}, expected 130 and 'interrupted'")
    if not 1 <= kept < RESUME_BLOCKS:
        why.append(f"{kept} of {RESUME_BLOCKS} blocks kept")
    rerun = wncs(["sweep", grid, "--out", out, "--block-sims", "1", "--no-progress"])
    said = _line_with(rerun.stdout, "finished blocks of an interrupted run loaded")
    same = (out / "results.csv").is_file() and \
        (out / "results.csv").read_bytes() == ref.read_bytes()
    expected = f"{kept} finished blocks of an interrupted run loaded, {RESUME_BLOCKS - kept} computed"
    res = succeeded(rerun, f"{signum.name} at {kept}/{RESUME_BLOCKS} blocks: exit {first.rc}; rerun: "
                           + (said.split("; ", 1)[-1].split(")")[0] if said else "(no resume line)")
                           + ("; CSV byte-identical" if same else ""),
                    (expected in rerun.stdout, f"rerun did not say {expected!r}"),
                    (same, "rerun's CSV differs from an uninterrupted run's"))
    res.why = why + res.why
    res.ok = not res.why
    return res


def case_sweep_sigint(t: Path) -> Outcome:
    return _interrupted_sweep(t, signal.SIGINT)


def case_sweep_sigkill(t: Path) -> Outcome:
    return _interrupted_sweep(t, signal.SIGKILL)


def case_wrong_kind(t: Path) -> Outcome:
    _copy_checkpoint("cartpole", "dkuc", t / "CK" / "proposed")
    out = t / "run.json"
    run = wncs(["evaluate", "--plant", "cartpole", "--methods", "proposed", "--checkpoints", t / "CK",
                *EVAL_TINY, "--json", out])
    return refused(run, "dkuc", "proposed", untouched=[out])


def _two_writers(first_argv: list[str], lock: Path, second_argv: list[str], needle: str) -> Outcome:
    start = time.perf_counter()
    first = _start(first_argv)
    held = _wait_for(lock.exists, first, TIMEOUT_S)
    second = wncs(second_argv) if held else None
    if first.poll() is None:
        first.send_signal(signal.SIGINT)
    first_run = _finish(first, start)
    if second is None:
        return Outcome(False, first_run, f"the first run never held {lock.name}: {first_run.first_error}",
                       ["no lock held"])
    res = refused(second, needle, "pid ", max_s=60)
    _clean(first_run, res.why)
    res.ok = not res.why
    return res


def case_train_two_writers(t: Path) -> Outcome:
    data = t / "d.npz"
    c = _tiny_collect("cartpole", data)
    if c.rc != 0:
        return _setup_failed(c, "collect")
    train = ["train", "--plant", "cartpole", "--model", "dkac", "--data", data, "--out", t / "CK",
             "--horizon", "5", "--threads", "1", "--no-progress"]
    code = ("import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from wncs_apps.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    return _two_writers(["-c", code, *train, "--epochs", "100000"], t / "CK" / ".train-dkac.lock",
                        [*train, "--epochs", "1"], "another wncs train of dkac is writing there")


def case_sweep_two_writers(t: Path) -> Outcome:
    grid = _write_json(t / "grid.json", RESUME_GRID)
    sweep = ["sweep", grid, "--out", t / "run", "--block-sims", "1", "--no-progress"]
    return _two_writers(["-c", SLOW_SWEEP, *sweep], t / "run" / ".sweep.lock", sweep,
                        "another wncs sweep is writing there")


def _nan_data(t: Path) -> Path | Run:
    import numpy as np

    data = t / "d.npz"
    c = _tiny_collect("cartpole", data)
    if c.rc != 0:
        return c
    with np.load(data, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["states"] = arrays["states"].copy()
    arrays["states"][:3, 7, 0] = np.nan
    arrays["states"][3, 2, 1] = np.inf
    bad = t / "bad.npz"
    np.savez(bad, **arrays)
    return bad


def case_nan_windows_counted(t: Path) -> Outcome:
    bad = _nan_data(t)
    if isinstance(bad, Run):
        return _setup_failed(bad, "collect")
    run = _tiny_train("cartpole", bad, t / "CK", "dkac")
    said = _line_with(run.stdout + run.stderr, "hold NaN/Inf data")
    return succeeded(run, said, (bool(said), "no line counting the dropped windows"))


def case_nan_windows_strict(t: Path) -> Outcome:
    bad = _nan_data(t)
    if isinstance(bad, Run):
        return _setup_failed(bad, "collect")
    run = _tiny_train("cartpole", bad, t / "CK", "dkac", "--strict")
    return refused(run, "--strict", "NaN/Inf", max_s=90, untouched=[t / "CK" / "dkac" / "model.pt"])


def case_unfinished_checkpoint(t: Path) -> Outcome:
    ck = _copy_checkpoint("cartpole", "proposed", t / "CK" / "proposed")
    meta = json.loads((ck / "meta.json").read_text())
    meta["finished"] = False
    _write_json(ck / "meta.json", meta)
    out = t / "run.json"
    run = wncs(["evaluate", "--plant", "cartpole", "--methods", "proposed", "--checkpoints", t / "CK",
                *EVAL_TINY, "--json", out])
    said = _line_with(run.stderr, "is unfinished (finished: false")
    recorded = out.is_file() and "proposed" in json.loads(out.read_text()).get("unfinished_checkpoints", {})
    return succeeded(run, said + ("; recorded in the JSON" if recorded else ""),
                     (bool(said), "no line saying the checkpoint is unfinished"),
                     (recorded, "unfinished_checkpoints not in the JSON"))


def case_fit_error_few_samples(t: Path) -> Outcome:
    ck = _copy_checkpoint("cartpole", "proposed", t / "proposed")
    before = (ck / "error_model.json").read_bytes()
    run = wncs(["fit-error", "--checkpoint", ck, "--samples", "5", "--no-progress"])
    res = refused(run, "--samples 5", "accepted", max_s=60)
    if (ck / "error_model.json").read_bytes() != before:
        res.why.append("error_model.json changed")
        res.ok = False
    return res


def case_spec_key_custom_declares(t: Path) -> Outcome:
    spec = _write_json(t / "spec.json", {"divergence_bound": [3, 3, 3, 3]})
    out = t / "d.npz"
    run = wncs(["collect", "--plant", ROOT / "models" / "cartpole.xml", "--plant-spec", spec,
                "--trajectories", "4", "--steps", "3", "--out", out, "--no-progress"])
    return refused(run, "divergence_bound", "<custom> in cartpole.xml declares", max_s=60, untouched=[out])


# ---------------------------------------------------------------------- hangs, tracebacks


def _ray_sweep(t: Path, address: str, timeout_s: float) -> list[str]:
    grid = _write_json(t / "grid.json", {"plant": "cartpole", "methods": ["oracle"], "sims": 1, "steps": 2})
    return ["sweep", grid, "--out", t / "o", "--executor", "ray", "--address", address,
            "--connect-timeout", str(timeout_s), "--no-progress"]


def case_ray_unreachable(t: Path) -> Outcome:
    run = wncs(_ray_sweep(t, "127.0.0.1:1", 5), timeout_s=90)
    return refused(run, "'127.0.0.1:1'", "--connect-timeout", max_s=60)


class _SilentListener:
    """A TCP port on 127.0.0.1 that takes connections (the kernel's backlog) and never
    answers: what a Ray client sees of a host whose Ray is hung, where it retries forever."""

    def __enter__(self) -> str:
        import socket

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(64)
        return f"127.0.0.1:{self.sock.getsockname()[1]}"

    def __exit__(self, *exc: object) -> None:
        self.sock.close()


def case_ray_silent(t: Path) -> Outcome:
    with _SilentListener() as address:
        run = wncs(_ray_sweep(t, address, 5), timeout_s=90)
    return refused(run, f"'{address}'", "within 5 s", "--connect-timeout", max_s=60, foreign_log=True)


def case_ray_sigterm(t: Path) -> Outcome:
    with _SilentListener() as address:
        start = time.perf_counter()
        child = _start(["-m", "wncs_apps.cli", *map(str, _ray_sweep(t, address, 300))])
        line = child.stdout.readline() if child.stdout else ""  # the grid's estimate, then Ray connects
        time.sleep(5.0)  # Ray is starting here and retrying the silent address
        signalled = time.perf_counter()
        running = child.poll() is None
        if running:
            child.send_signal(signal.SIGTERM)
        run = _finish(child, start, timeout_s=30)
    stop_s = time.perf_counter() - signalled
    run.stdout = line + run.stdout
    return succeeded(run, f"stopped {stop_s:.1f} s after SIGTERM: {run.first_error}",
                     (running, "the sweep ended before the SIGTERM"),
                     (stop_s < 15, f"{stop_s:.0f} s to stop after SIGTERM"),
                     (line.startswith("sweep:"), f"the estimate line did not come first: {line!r}"),
                     rc=130)


def case_ray_auto(t: Path) -> Outcome:
    run = wncs(_ray_sweep(t, "auto", 10), timeout_s=120)
    return refused(run, "'auto'", max_s=90, foreign_log=True)


def case_ray_client(t: Path) -> Outcome:
    run = wncs(_ray_sweep(t, "ray://127.0.0.1:1", 5), timeout_s=90)
    res = refused(run, "'ray://127.0.0.1:1'", max_s=60)
    if "requires ray[client]" in run.stderr:
        res.why.append("Ray Client missing")
        res.ok = False
    return res


def _delay(t: Path, spec: str, flag: str = "--delay-steps") -> Run:
    return wncs([*ORACLE_CARTPOLE[:-5], "--sims", "2", "--steps", "50", "--no-progress", flag, spec,
                 "--json", t / "run.json"], timeout_s=120)


def _delay_ran(run: Run) -> str:
    delivered = _line_with(run.stdout, "sc_delivered")
    return f"ran, {' '.join(delivered.split())}" if delivered else "ran"


def case_delay_huge_fixed(t: Path) -> Outcome:
    # the SC link only: a fixed CA delay of N_c or more is refused (case ca-delay-ge-nc)
    run = _delay(t, "100000000", "--sc-delay-steps")
    ok = (t / "run.json").is_file()
    return succeeded(run, _delay_ran(run), (ok, "no JSON written"),
                     (run.wall_s < 60, f"{run.wall_s:.0f} s"))


def case_delay_geometric_tiny(t: Path) -> Outcome:
    run = _delay(t, "geometric(1e-300)")
    ok = (t / "run.json").is_file()
    return succeeded(run, _delay_ran(run), (ok, "no JSON written"),
                     (run.wall_s < 60, f"{run.wall_s:.0f} s"))


def case_delay_uniform_int64(t: Path) -> Outcome:
    return refused(_delay(t, "uniform(0, 9223372036854775807)"), "9223372036854775807", "accepted",
                   max_s=60, untouched=[t / "run.json"])


def case_delay_1e23(t: Path) -> Outcome:
    return refused(_delay(t, "1e23"), "1e23", "accepted", max_s=60, untouched=[t / "run.json"])


def _name_max(t: Path) -> int:
    sys.path.insert(0, str(ROOT))
    from wncs_mj.atomic import name_max

    return name_max(t)


def case_long_json_name(t: Path) -> Outcome:
    limit = _name_max(t)
    target = t / ("x" * (limit - 5) + ".json")  # exactly NAME_MAX: its temporary name is longer
    run = wncs([*ORACLE_CARTPOLE, "--json", target])
    left = [p.name for p in t.iterdir() if p != target]
    return succeeded(run, f"{limit}-byte name written, no temporary file left",
                     (target.is_file(), "not written"), (not left, f"left {left}"))


def case_too_long_json_name(t: Path) -> Outcome:
    limit = _name_max(t)
    target = t / ("y" * (limit - 4) + ".json")
    return refused(wncs([*ORACLE_CARTPOLE, "--json", target]), f"at most {limit} bytes", max_s=60)


def case_long_collect_name(t: Path) -> Outcome:
    limit = _name_max(t)
    target = t / ("z" * (limit - 4) + ".npz")
    run = _tiny_collect("cartpole", target, trajectories=4, steps=3)
    left = [p.name for p in t.iterdir() if p != target]
    return succeeded(run, f"{limit}-byte name written, no temporary file left",
                     (target.is_file(), "not written"), (not left, f"left {left}"))


def case_grid_million_points(t: Path) -> Outcome:
    grid = _write_json(t / "g.json", {"plant": "cartpole", "methods": ["oracle"], "kappa": list(range(1000)),
                                      "snr_db": list(range(1000)), "sims": 2, "steps": 10})
    return refused(wncs(["sweep", grid, "--out", t / "o"]), "1,000,000 point x seed run(s)", "--yes",
                   max_s=30, untouched=[t / "o"])


def case_grid_sim_steps(t: Path) -> Outcome:
    grid = _write_json(t / "g.json", {"plant": "cartpole", "methods": ["oracle", "dkac"], "kappa": [1.0, 2.0],
                                      "sims": 10000, "steps": 1000000})
    return refused(wncs(["sweep", grid, "--out", t / "o"]), "4e+10 sim-steps", "--yes", max_s=30,
                   untouched=[t / "o"])


# ---------------------------------------------------------------------------- outside plants


def _trained(plant: Path, t: Path, model: str = "dkac") -> Path | Run:
    """``t/CK/<model>``: a tiny checkpoint of ``plant`` (collect, train, fit-error), or the
    set-up run that failed."""
    c = _tiny_collect(str(plant), t / "d.npz", trajectories=100)
    if c.rc != 0:
        return c
    tr = _tiny_train(str(plant), t / "d.npz", t / "CK", model)
    if tr.rc != 0:
        return tr
    fe = wncs(["fit-error", "--checkpoint", t / "CK" / model, "--samples", "300", "--max-beta", "10",
               "--no-progress"])
    return fe if fe.rc != 0 else t / "CK"


def _outside_checkpoint(t: Path) -> tuple[Path, Path] | Run:
    """dm_control's pendulum.xml (unedited) with a tiny dkac checkpoint trained with no
    side-car; made once per tool run (in a folder of its own) and shared by the cases."""
    if "outside" not in _SHARED:
        folder = _shared_folder("outside")
        plant = _dm_suite("pendulum.xml")
        made = _trained(plant, folder)
        _SHARED["outside"] = made if isinstance(made, Run) else (plant, made)
    return _SHARED["outside"]  # type: ignore[return-value]


def case_eval_only_key(t: Path) -> Outcome:
    made = _outside_checkpoint(t)
    if isinstance(made, Run):
        return _setup_failed(made, "collect/train")
    plant, ck = made
    spec = _write_json(t / "spec.json", {"settle_tolerance": [0.5, 0.5]})
    run = wncs(["evaluate", "--plant", plant, "--plant-spec", spec, "--methods", "dkac", "--checkpoints", ck,
                *EVAL_TINY, "--json", t / "run.json"])
    return succeeded(run, "checkpoint accepted under a settle_tolerance side-car, evaluated: "
                     + " ".join(_line_with(run.stdout, "total_cost").split()), ((t / "run.json").is_file(), "no JSON"))


def case_mismatch_names_the_part(t: Path) -> Outcome:
    made = _outside_checkpoint(t)
    if isinstance(made, Run):
        return _setup_failed(made, "collect/train")
    plant, ck = made
    spec = _write_json(t / "spec.json", {"divergence_bound": [2, 20]})
    run = wncs(["evaluate", "--plant", plant, "--plant-spec", spec, "--methods", "dkac", "--checkpoints", ck,
                *EVAL_TINY])
    return refused(run, "differs in side-car key divergence_bound", max_s=60)


def case_fit_error_spec_alone(t: Path) -> Outcome:
    ck = _copy_checkpoint("cartpole", "proposed", t / "proposed")
    spec = _write_json(t / "wide.json", {"divergence_bound": [3, 3, 3, 3]})
    run = wncs(["fit-error", "--checkpoint", ck, "--plant-spec", spec, "--samples", "600", "--no-progress"])
    return refused(run, "side-car wide.json sets divergence_bound", max_s=60)


def case_collect_suggestion(t: Path) -> Outcome:
    first = wncs(["collect", "--plant", "double_pendulum_tanh", "--trajectories", "5", "--steps", "400",
                  "--out", t / "a.npz", "--no-progress"])
    res = refused(first, "would work:", untouched=[t / "a.npz"])
    if not res.ok:
        return res
    m = re.search(r"would work: --steps (\d+)", first.stderr)
    if m is None:  # no shorter run works: then none may be offered, and fewer trajectories never
        res.ok = "--trajectories " not in first.stderr.split("would work:")[1]
        return res
    steps = int(m.group(1))
    hint = re.search(r"wncs train --horizon (\d+)", first.stderr)
    second = _tiny_collect("double_pendulum_tanh", t / "b.npz", trajectories=5, steps=steps)
    if second.rc != 0:
        return Outcome(False, second, f"the suggested --steps {steps} failed: {second.first_error}", ["suggestion"])
    horizon = ["--horizon", hint.group(1)] if hint else []
    train = wncs(["train", "--plant", "double_pendulum_tanh", "--model", "dkac", "--data", t / "b.npz",
                  "--out", t / "CK", "--epochs", "1", *horizon, "--threads", "1", "--no-progress"])
    return succeeded(train, f"suggested --steps {steps}" + (f" with --horizon {hint.group(1)}" if hint else "")
                     + ": collect and train then exit 0",
                     ("--trajectories " not in first.stderr.split("would work:")[1], "offered --trajectories"))


def case_ctrlrange(t: Path) -> Outcome:
    spec = _write_json(t / "wide.json", {"control_low": [-5], "control_high": [5]})
    out = t / "d.npz"
    run = wncs(["collect", "--plant", ROOT / "docs" / "outside_plants" / "offaxis_cartpole.xml", "--plant-spec",
                spec, "--trajectories", "4", "--steps", "3", "--out", out, "--no-progress"])
    return refused(run, "beyond ctrlrange [-1, 1]", max_s=60, untouched=[out])


def case_unactuated(t: Path) -> Outcome:
    xml = REACHER
    made = _trained(xml, t)
    if isinstance(made, Run):
        return _setup_failed(made, "collect/train/fit-error")
    out = t / "run.json"
    run = wncs(["evaluate", "--plant", xml, "--methods", "dkac,oracle", "--checkpoints", t / "CK", *EVAL_TINY,
                "--json", out])
    doc = json.loads(out.read_text()) if out.is_file() else {}
    said = _line_with(run.stderr, "oracle: not evaluated")
    return succeeded(run, said[:220] + ("; dkac's results kept" if "dkac" in doc.get("methods", {}) else ""),
                     ("target_x, target_y" in said, "the unactuated joints are not named"),
                     ("dkac" in doc.get("methods", {}), "the other method's results were lost"),
                     ("oracle" in doc.get("failed_methods", {}), "failed_methods lacks the oracle"), rc=1)


def case_describe_free_joint(t: Path) -> Outcome:
    xml = t / "floating.xml"
    xml.write_text(FLOATING)
    run = wncs(["plants", "--describe", xml])
    res = refused(run, "free/ball joints", max_s=60)
    layout = _line_with(run.stdout, "state (")
    layout = layout[layout.find("state ("):]
    if not layout.startswith("state (15): root[0]") or "controls (1): tau" not in run.stdout:
        res.why.append("the state layout was not printed")
        res.ok = False
    res.shown = f"{layout[:60]}... printed, then: {res.shown}"
    return res


# ------------------------------------------------------------------------------ first hour


def _reproduce(t: Path, only: str) -> Run:
    return wncs(["reproduce", "--preset", "tiny", "--out", t / "r", "--only", only, "--no-recording"],
                timeout_s=300)


def case_reproduce_estimate(t: Path) -> Outcome:
    run = _reproduce(t, "shared_channel")
    lines = run.stderr.splitlines()
    first = lines[0] if lines else ""
    return succeeded(run, first[:170],
                     (first.startswith("reproduce tiny: estimate "), "the estimate is not the first line"),
                     (len(lines) > 1 and lines[1] == "reproduce tiny: 1/1 experiment shared_channel started",
                      "the experiment is not named as it starts"),
                     ("\r" not in run.stderr and "\x1b[" not in run.stderr, "carriage returns in the log"))


def case_reproduce_labelled(t: Path) -> Outcome:
    run = _reproduce(t, "stat_no_of_a")
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    bare = [line for line in lines if not line.startswith("reproduce")
            and not (line.startswith("  ") and line.lstrip().startswith(("[stat_no_of_a]", "stat_no_of_a")))]
    return succeeded(run, f"{len(lines)} log lines, {len(bare)} unlabelled",
                     (not bare, f"unlabelled: {bare[:2]}"), ("\r" not in run.stderr, "carriage returns"))


def _readme_grid(**smaller: object) -> dict[str, object]:
    """The documented sweep grid (the JSON after "e.g." on the reproducing page, where the
    README's reference moved), with ``smaller`` settings over it."""
    for page in (ROOT / "docs" / "reproducing.md", ROOT / "README.md"):
        m = re.search(r'^\s+(\{"plant": "double_pendulum_cubic".*?\})\s*$', page.read_text(), re.M | re.S)
        if m is not None:
            return {**json.loads(m.group(1)), **smaller}
    raise RuntimeError("docs/reproducing.md: the sweep grid example was not found")


SMALLER_GRID = {"snr_db": [10, 40], "kappa": [3], "sims": 4, "steps": 300}
"""The README's grid cut to 2 points x 4 simulations x 300 steps."""


def _readme_sweep(t: Path, grid: dict[str, object]) -> tuple[Run, list[dict[str, str]]]:
    run = wncs(["sweep", _write_json(t / "g.json", grid), "--out", t / "o", "--no-progress"], timeout_s=300)
    table = t / "o" / "results.csv"
    return run, list(csv.DictReader(io.StringIO(table.read_text()))) if table.is_file() else []


def case_readme_sweep(t: Path) -> Outcome:
    """The README's sweep grid as written (smaller): its simulations stabilise."""
    run, rows = _readme_sweep(t, _readme_grid(**SMALLER_GRID))
    shares = [float(r["stabilised_fraction"]) for r in rows]
    return succeeded(run, f"{len(rows)} rows, stabilised " + ", ".join(f"{v:g}" for v in shares),
                     (bool(rows) and min(shares) > 0, "a row with stabilised 0"))


def case_readme_sweep_default_clip(t: Path) -> Outcome:
    """The README's grid without its ``clip monotone``: every simulation diverges at the
    default clip, and the sweep must say so."""
    grid = _readme_grid(**SMALLER_GRID)
    grid.pop("clip", None)
    run, rows = _readme_sweep(t, grid)
    none = all(float(r["stabilised_fraction"]) == 0 for r in rows)
    said = _line_with(run.stderr, "--clip monotone")
    return succeeded(run, said[:160] if none else "some simulations stabilised at the default clip",
                     (bool(rows), "no rows"), (not none or bool(said), "every run diverged, and nothing said so"))


def case_help_fast(t: Path) -> Outcome:
    help_run = wncs(["--help"], python_args=["-X", "importtime"])
    heavy = sorted({m for m in ("torch", "control", "cvxpy", "matplotlib", "rerun", "mujoco")
                    if re.search(rf"\|\s+{m}$", help_run.stderr, re.M)})
    timed = wncs(["--help"])
    plants = wncs(["plants"])
    help_run.stderr = ""  # the import-time table is not an error
    return succeeded(timed, f"--help {timed.wall_s:.2f} s, plants {plants.wall_s:.2f} s; heavy imports: "
                            f"{', '.join(heavy) or 'none'}",
                     (not heavy, f"--help imports {heavy}"), (plants.rc == 0, "wncs plants failed"),
                     (not plants.traceback, "wncs plants: traceback"))


def case_help_text(t: Path) -> Outcome:
    sys.path.insert(0, str(ROOT))
    from wncs_apps.cli import COMMANDS

    problems: list[str] = []
    last: Run | None = None
    for name in COMMANDS:
        last = wncs([name, "--help"])
        text = " ".join(last.stdout.split())
        if last.rc != 0:
            problems.append(f"{name}: exit {last.rc}")
        if re.search(r"\(default:? ([^)]*)\)\.? \(default:? \1\)", text):
            problems.append(f"{name}: a default stated twice")
        if "None means" in text or "``" in text:
            problems.append(f"{name}: 'None means' or markup")
        for metavar in ("CLIP", "DECODE", "WEIGHTING"):
            if re.search(rf"--{metavar.lower()} {metavar}\b", text):
                problems.append(f"{name}: choices hidden behind {metavar}")
    assert last is not None
    readme = (ROOT / "README.md").read_text()
    if re.search(r"^\s+wncs .*--scheduler [a-z-]+\|", readme, re.M):
        problems.append("README pastes --scheduler a|b as a shell pipe")
    return succeeded(last, f"{len(COMMANDS)} commands' --help clean; README's --scheduler runnable"
                     if not problems else "; ".join(problems[:2]), (not problems, "; ".join(problems)))


def case_replay_loops(t: Path) -> Outcome:
    rrd = t / "run.rrd"
    ev = wncs(["evaluate", "--loops", "double_pendulum_tanh:oracle,cartpole:oracle*2", "--channels", "1",
               "--sims", "2", "--steps", "10", "--no-progress", "--record", rrd], timeout_s=240)
    if ev.rc != 0:
        return _setup_failed(ev, "evaluate --loops --record")
    run = wncs(["replay", "--no-viewer", rrd])
    text = run.stdout
    order = [text.find(f"loop {k}") for k in range(3)]
    return succeeded(run, _line_with(text, "loop 0")[:100] or text.splitlines()[0][:100] if text else "",
                     (all(i >= 0 for i in order) and order == sorted(order), "loops not listed in order"),
                     ("cartpole" in text and "double_pendulum_tanh" in text, "no plant per loop"))


@dataclass(frozen=True)
class Case:
    """One failure of issue 18: its name, the issue's words for it, and how to re-check it."""

    name: str
    group: str
    before: str
    check: Callable[[Path], Outcome]


# ------------------------------------------------ issue "No result lost, overwritten or silently stale"


def case_json_record_same_file(t: Path) -> Outcome:
    return refused(wncs([*ORACLE_CARTPOLE, "--json", t / "x.rrd", "--record", t / "x.rrd"]), "name one file",
                   max_s=60, untouched=[t / "x.rrd"])


def case_record_interrupted_keeps_old(t: Path) -> Outcome:
    rec = t / "run.rrd"
    first = wncs([*ORACLE_CARTPOLE, "--record", rec])
    if first.rc != 0:
        return _setup_failed(first, "first recording")
    before = rec.read_bytes()
    code = ("import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from wncs_apps.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    start = time.perf_counter()
    child = _start(["-c", code, "evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "50",
                    "--steps", "20000", "--no-progress", "--record", rec, "--seed", "3"])
    partial = lambda: any(p.name.startswith(".partial-") for p in t.iterdir())  # noqa: E731
    started = _wait_for(partial, child, TIMEOUT_S)
    if child.poll() is None:
        child.send_signal(signal.SIGINT)
    run = _finish(child, start)
    left = sorted(p.name for p in t.iterdir() if p.name != "run.rrd")
    return succeeded(run, f"SIGINT mid-recording: exit {run.rc}; the earlier recording "
                          + ("kept byte for byte" if rec.read_bytes() == before else "CHANGED")
                          + (f"; left {left}" if left else "; nothing else left"),
                     (started, "the recording never started"), (rec.read_bytes() == before, "recording replaced"),
                     (not left, f"left {left}"), rc=130)


def case_train_finished_needs_force(t: Path) -> Outcome:
    ck = t / "CK"
    _copy_checkpoint("cartpole", "dkac", ck / "dkac")
    before = (ck / "dkac" / "model.pt").read_bytes()
    run = wncs(["train", "--plant", "cartpole", "--model", "dkac", "--out", ck, "--epochs", "1", "--no-progress"])
    res = refused(run, "finished checkpoint", "--force", max_s=60)
    if (ck / "dkac" / "model.pt").read_bytes() != before:
        res.why.append("model.pt changed")
        res.ok = False
    return res


def case_error_model_for_other_model(t: Path) -> Outcome:
    folder = t / "cartpole"
    _copy_checkpoint("cartpole", "dkac", folder / "dkac")
    em = json.loads((folder / "dkac" / "error_model.json").read_text())
    _write_json(folder / "dkac" / "error_model.json", {**em, "model_sha256": "0" * 64})
    return refused(wncs(["evaluate", "--plant", "cartpole", "--methods", "dkac", "--checkpoints", folder,
                         *EVAL_TINY]), "fitted for another model.pt", "wncs fit-error", max_s=60)


def case_reproduce_checkpoints_dir(t: Path) -> Outcome:
    shutil.copytree(CHECKPOINTS, t / "ck")
    run = wncs(["reproduce", "--preset", "tiny", "--only", "nonaffine_map,shared_channel", "--checkpoints",
                t / "ck", "--out", t / "out", "--no-progress", "--no-recording"], timeout_s=TIMEOUT_S)
    ok = (t / "out" / "report.md").is_file() and (t / "out" / "shared_channel.csv").is_file()
    return succeeded(run, _line_with(run.stdout, "report:") or "ran", (ok, "no report or shared_channel.csv"))


def _huge(flag: str, value: str, needle: str) -> Callable[[Path], Outcome]:
    def check(t: Path) -> Outcome:
        return refused(wncs([*ORACLE_CARTPOLE, flag, value, "--json", t / "run.json"]), needle, max_s=60,
                       untouched=[t / "run.json"])
    return check


def case_mujoco_gl_bogus(t: Path) -> Outcome:
    env = {**_env(), "MUJOCO_GL": "bogus"}
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "wncs_apps.cli", "plants"], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=TIMEOUT_S)
    run = Run(["plants"], proc.returncode, time.perf_counter() - start, proc.stdout, proc.stderr)
    return succeeded(run, run.stderr.strip()[:120], (run.stderr.count("\n") == 1, "not one stderr line"),
                     ("cartpole" in run.stdout, "no plant listed"))


SMALL_ARM = ('<mujoco model="arm"><worldbody><body name="arm"><joint name="q" type="hinge" axis="0 1 0"/>'
             '<geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="{mass}"/></body></worldbody>'
             '<actuator><motor name="tau" joint="q" ctrlrange="-10 10"/></actuator></mujoco>')
"""A one-hinge MJCF of our own (its geom's mass filled in per case)."""


def case_ca_delay_ge_nc(t: Path) -> Outcome:
    return refused(wncs([*ORACLE_CARTPOLE, "--nc", "5", "--ca-delay-steps", "5", "--json", t / "run.json"]),
                   "ca_delay_steps='5' with nc=5", "every command packet", max_s=60, untouched=[t / "run.json"])


def case_bound_inside_box(t: Path) -> Outcome:
    xml = t / "arm.xml"
    xml.write_text(SMALL_ARM.format(mass=1))
    (t / "arm.wncs.json").write_text(json.dumps({"initial_state_low": [-0.5, -0.1], "initial_state_high": [0.5, 0.1],
                                                 "divergence_bound": [0.3, 5]}))
    return refused(wncs(["evaluate", "--plant", xml, "--methods", "oracle", *EVAL_TINY, "--json", t / "run.json"]),
                   "divergence_bound lies inside the initial-state box", "q (box reaches 0.5, bound 0.3)",
                   max_s=60, untouched=[t / "run.json"])


def case_mjcf_mass_nan(t: Path) -> Outcome:
    xml = t / "arm.xml"
    xml.write_text(SMALL_ARM.format(mass="nan"))
    return refused(wncs(["evaluate", "--plant", xml, "--methods", "oracle", *EVAL_TINY]), "mass='nan'", max_s=60)


def case_describe_folder(t: Path) -> Outcome:
    run = wncs(["plants", "--describe", t])
    return refused(run, "is a folder", max_s=60)


def case_nested_state_weights(t: Path) -> Outcome:
    xml = t / "arm.xml"
    xml.write_text(SMALL_ARM.format(mass=1))
    (t / "arm.wncs.json").write_text(json.dumps({"state_weights": [[1, 0.5], [0.5, 2]]}))
    run = wncs(["plants", "--describe", xml])
    return succeeded(run, next((ln.strip() for ln in run.stdout.splitlines() if "state_weights" in ln), ""),
                     ("[1, 0.5, 0.5, 2]" in run.stdout, "the rows were not read as the full matrix"))


def _dataset_case(transform: Callable[[object], object], *needles: str) -> Callable[[Path], Outcome]:
    def check(t: Path) -> Outcome:
        from wncs_apps.training.collect import collect, save_dataset
        from wncs_mj.plants import load_plant

        ds = collect(load_plant("cartpole", nthread=1), 20, 12, seed=0, progress=False)
        save_dataset(t / "data.npz", transform(ds))
        return refused(wncs(["train", "--plant", "cartpole", "--model", "dkuc", "--data", t / "data.npz",
                             "--out", t / "ck", "--horizon", "4", "--no-progress"]), *needles, max_s=90,
                       untouched=[t / "ck"])
    return check


def _replaced(**arrays: Callable[[object], object]) -> Callable[[object], object]:
    import dataclasses

    return lambda ds: dataclasses.replace(ds, **{k: f(getattr(ds, k)) for k, f in arrays.items()})


CASES: tuple[Case, ...] = (
    Case("sweep-sigint-resume", "work lost", "SIGINT at 25% kept nothing; the rerun recomputed everything",
         case_sweep_sigint),
    Case("sweep-sigkill-resume", "work lost", "a killed sweep kept nothing", case_sweep_sigkill),
    Case("checkpoint-wrong-kind", "work lost", "a dkuc checkpoint in CK/proposed reported as proposed",
         case_wrong_kind),
    Case("train-two-writers", "work lost", "two `train --out SAME` both succeeded; the last writer won",
         case_train_two_writers),
    Case("sweep-two-writers", "work lost", "two `sweep` into one folder both succeeded", case_sweep_two_writers),
    Case("train-nan-windows", "work lost", "NaN/Inf windows dropped without a word", case_nan_windows_counted),
    Case("train-nan-strict", "work lost", "(no way to refuse bad data)", case_nan_windows_strict),
    Case("unfinished-checkpoint", "work lost", "a `finished: false` checkpoint evaluated, nothing in the JSON",
         case_unfinished_checkpoint),
    Case("fit-error-5-samples", "work lost", "`--samples 5` wrote 29 samples at one ‖x‖, claimed a range",
         case_fit_error_few_samples),
    Case("spec-key-custom-declares", "work lost", "a --plant-spec key <custom> declares: ignored, hash changed",
         case_spec_key_custom_declares),
    Case("ray-unreachable", "hangs", "`--address 127.0.0.1:1` retried forever", case_ray_unreachable),
    Case("ray-silent-address", "hangs", "(a host that takes the connection and never answers)", case_ray_silent),
    Case("ray-sigterm", "hangs", "the Ray connect ignored SIGTERM", case_ray_sigterm),
    Case("ray-auto-no-cluster", "hangs", "`--address auto`, no cluster: raw ConnectionError", case_ray_auto),
    Case("ray-client-address", "hangs", "`ray://` raised 'Ray Client requires ray[client]'", case_ray_client),
    Case("delay-1e8-fixed", "hangs", "`--sc-delay-steps 100000000` on 50 steps tried 2.98 GiB", case_delay_huge_fixed),
    Case("delay-geometric-1e-300", "hangs", "`geometric(1e-300)`: traceback", case_delay_geometric_tiny),
    Case("delay-uniform-2^63", "hangs", "`uniform(0, 2^63-1)`: traceback", case_delay_uniform_int64),
    Case("delay-1e23", "hangs", "`1e23`: traceback", case_delay_1e23),
    Case("long-json-name", "hangs", "a legal 255-byte --json name failed after the run, table lost",
         case_long_json_name),
    Case("too-long-json-name", "hangs", "(an illegal name found only at the end)", case_too_long_json_name),
    Case("long-collect-name", "hangs", "`collect --out` with a legal long name: the same", case_long_collect_name),
    Case("grid-1e6-points", "hangs", "a 10^6-point grid ground on with no estimate", case_grid_million_points),
    Case("grid-4e10-sim-steps", "hangs", "a 4x10^10 sim-step grid started without one", case_grid_sim_steps),
    Case("outside-eval-only-key", "outside plants", "settle_tolerance in a side-car: checkpoint refused, retrain",
         case_eval_only_key),
    Case("outside-mismatch-part", "outside plants", "mismatch named the plant twice, two hashes, not the spec",
         case_mismatch_names_the_part),
    Case("fit-error-spec-alone", "outside plants", "`fit-error --plant-spec` ignored without --plant",
         case_fit_error_spec_alone),
    Case("collect-suggestion", "outside plants", "suggested settings failed in turn; --steps 18 broke train",
         case_collect_suggestion),
    Case("ctrlrange-wider-spec", "outside plants", "a range beyond ctrlrange accepted, then clamped by MuJoCo",
         case_ctrlrange),
    Case("unactuated-joints", "outside plants", "reacher: 'dlqr failed', joints unnamed, took the others down",
         case_unactuated),
    Case("describe-free-joint", "outside plants", "describe refused a free joint before printing its states",
         case_describe_free_joint),
    Case("reproduce-estimate", "first hour", "no estimate; experiment named after it finished; tqdm \\r in log",
         case_reproduce_estimate),
    Case("reproduce-labelled", "first hour", "six unlabelled runs after stat_no_of_a", case_reproduce_labelled),
    Case("readme-sweep", "first hour", "README's cubic sweep example: 16/16 rows stabilised 0", case_readme_sweep),
    Case("readme-sweep-default-clip", "first hour", "... and no warning", case_readme_sweep_default_clip),
    Case("help-fast", "first hour", "`wncs --help` 3.6 s (torch, control imported)", case_help_fast),
    Case("help-text", "first hour", "defaults twice, 'None means', CLIP metavars, pasted `a|b` pipe",
         case_help_text),
    Case("replay-multi-loop", "first hour", "replay listed loops as methods, lexicographic, no plants",
         case_replay_loops),
    Case("json-record-same-file", "stale results", "`--json x.rrd --record x.rrd` ran; the JSON replaced the recording",
         case_json_record_same_file),
    Case("record-interrupted", "stale results", "an interrupted --record replaced a complete earlier recording",
         case_record_interrupted_keeps_old),
    Case("train-finished-no-force", "stale results", "train over a finished checkpoint replaced it without --force",
         case_train_finished_needs_force),
    Case("error-model-other-model", "stale results", "an error model of another model.pt served with no word",
         case_error_model_for_other_model),
    Case("reproduce-checkpoints-dir", "stale results", "`reproduce --checkpoints DIR` failed for every DIR",
         case_reproduce_checkpoints_dir),
    Case("snr-db-1e308", "numbers", "--snr-db 1e308: OverflowError traceback", _huge("--snr-db", "1e308", "--snr-db")),
    Case("path-loss-1e308", "numbers", "--path-loss-db 1e308: OverflowError traceback",
         _huge("--path-loss-db", "1e308", "--path-loss-db")),
    Case("noise-std-1e308", "numbers", "--noise-std 1e308: overflow warnings, NaN costs, exit 0",
         _huge("--noise-std", "1e308", "--noise-std")),
    Case("kappa-1e308", "numbers", "--kappa 1e308: a message about sc_power_w naming no flag",
         _huge("--kappa", "1e308", "--kappa")),
    Case("outage-1e-320", "numbers", "--outage 1e-320: a message about sc_power_w naming no flag",
         _huge("--outage", "1e-320", "--outage")),
    Case("snr-db-negative-exponent", "numbers", "--snr-db -1e308: argparse 'expected one argument'",
         _huge("--snr-db", "-1e308", "--snr-db")),
    Case("mujoco-gl-bogus", "numbers", "MUJOCO_GL=bogus: a traceback at import for commands that never render",
         case_mujoco_gl_bogus),
    Case("ca-delay-ge-nc", "cannot work", "a CA delay >= N_c accepted: every command dropped, every run diverged",
         case_ca_delay_ge_nc),
    Case("bound-inside-box", "cannot work", "a side-car divergence bound inside the initial box accepted",
         case_bound_inside_box),
    Case("data-beyond-range", "cannot work", "actions 5x beyond the control range trained, exit 0, no word",
         _dataset_case(_replaced(actions=lambda u: u * 5), "outside plant 'cartpole''s control range",
                       "--accept-out-of-range")),
    Case("data-1e308", "cannot work", "actions x 1e308: trained, saved nothing, left a resume.pt",
         _dataset_case(_replaced(actions=lambda u: u * 1e308), "exceed float32's range")),
    Case("all-nan-data", "messages", "an all-NaN dataset was told to 'lower --horizon'",
         _dataset_case(_replaced(states=lambda x: x * float("nan")), "holds no finite state", "wncs collect")),
    Case("nested-state-weights", "messages", "a nested state_weights refused though the docs say 'full'",
         case_nested_state_weights),
    Case("describe-folder", "messages", "`plants --describe DIR`: MuJoCo printed 'File size over 2GB' first",
         case_describe_folder),
    Case("mjcf-mass-nan", "messages", "an MJCF mass=\"nan\" passed with only MuJoCo's warning", case_mjcf_mass_nan),
)


def run_case(case: Case, keep: Path | None = None) -> tuple[Outcome, float]:
    """Run one case in a fresh temporary folder (under ``keep`` when given); its outcome and
    wall time. An exception in the tool itself is reported as a failed case."""
    start = time.perf_counter()
    if keep is not None:
        folder = keep / case.name
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        ctx: object = None
    else:
        ctx = tempfile.TemporaryDirectory(prefix=f"wncs-case-{case.name}-")
        folder = Path(ctx.name)  # type: ignore[attr-defined]
    try:
        outcome = case.check(folder)
    except Exception as exc:  # the tool's own failure: reported, not raised
        outcome = Outcome(False, None, f"tool error: {type(exc).__name__}: {exc}", ["tool error"])
    finally:
        if ctx is not None:
            ctx.cleanup()  # type: ignore[attr-defined]
    outcome.shown = outcome.shown.replace(str(folder), "TMP")
    return outcome, time.perf_counter() - start


def _cell(text: str, width: int = 160) -> str:
    text = re.sub(r"/tmp/wncs-case-[^/\s']+", "TMP", " ".join(text.split()))
    text = text if len(text) <= width else text[: width - 1] + "…"
    return text.replace("|", "\\|")


def table_row(case: Case, outcome: Outcome, wall_s: float) -> str:
    """One markdown row: case | before | after | ok."""
    r = outcome.run
    head = f"exit {r.rc}, {r.wall_s:.1f} s" if r is not None else f"{wall_s:.1f} s"
    if r is not None and r.timed_out:
        head += " (timed out)"
    after = f"{head}: {outcome.shown}" if outcome.shown else head
    if outcome.why:
        after += f" — NOT OK: {'; '.join(outcome.why)}"
    return f"| {case.name} | {_cell(case.before, 90)} | {_cell(after, 260)} | {'yes' if outcome.ok else 'NO'} |"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=None, metavar="SUBSTR", help="run the cases whose name holds SUBSTR")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="set each case up under DIR/<case> and keep it (default: a temporary folder)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    args = parser.parse_args(argv)
    cases = [c for c in CASES if args.only is None or args.only in c.name]
    if args.list:
        for c in cases:
            print(f"{c.name:28s} {c.group:15s} {c.before}")
        return 0
    if not cases:
        print(f"no case name holds {args.only!r}; see --list", file=sys.stderr)
        return 2
    start = time.perf_counter()
    load0 = os.getloadavg()[0]
    rows = []
    ok = 0
    for c in cases:
        outcome, wall = run_case(c, args.keep)
        ok += outcome.ok
        row = table_row(c, outcome, wall)
        rows.append(row)
        print(f"{'ok ' if outcome.ok else 'NO '} {c.name} ({wall:.0f} s)", file=sys.stderr, flush=True)
    total = time.perf_counter() - start
    print("| case | before | after | ok |\n|---|---|---|---|")
    print("\n".join(rows))
    print(f"\n{ok} of {len(cases)} cases ok in {total:.0f} s (load average {load0:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end)")
    return 0 if ok == len(cases) else 1


if __name__ == "__main__":
    sys.exit(main())
