"""``wncs replay FILE.rrd``: check a recording, describe it, and open it in the rerun viewer.

It first says what the file holds: complete (the run wrote its completion marker) or
incomplete (interrupted or killed), and only the methods that have per-step data. Where
a display exists the rerun viewer (the ``rerun`` executable that rerun-sdk installs) is
started on the file, detached from this process. On a headless machine (no
``DISPLAY``/``WAYLAND_DISPLAY`` on Linux) it prints how to serve the file to a browser
(``rerun --web-viewer --bind 127.0.0.1``); with ``--no-viewer`` it prints how to open it. A missing, non-``.rrd`` or unreadable file is a
:class:`wncs_mj.recording.RecordingError` (one line, exit 2).
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from wncs_mj.recording import RecordingError, summarize_recording

#: starts a process from an argv list (replaced in tests)
Launcher = Callable[[Sequence[str]], object]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``wncs replay``."""
    parser.add_argument("file", type=Path, help="a .rrd recording written by `wncs evaluate --record`")
    parser.add_argument(
        "--no-viewer", action="store_true",
        help="only describe the recording and print how to open it; do not start the viewer",
    )
    parser.add_argument("--to-csv", type=Path, default=None, metavar="OUT.csv",
                        help="write every scalar series of the recording as one tidy CSV (entity, method, sim, "
                             "series, step, sim_time, value) and exit, without the viewer")


def display_available(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can be shown: always on macOS/Windows, else DISPLAY or WAYLAND_DISPLAY."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat == "darwin" or plat.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def viewer_command(path: Path) -> list[str]:
    """argv that opens ``path`` in the rerun viewer: the ``rerun`` beside this Python, else on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.is_file() else shutil.which("rerun")
    if exe is None:
        raise RecordingError(
            "the rerun viewer executable was not found; install rerun-sdk 0.41 "
            "(pip install 'rerun-sdk==0.41.*')"
        )
    return [exe, str(path)]


def web_viewer_command(path: Path) -> str:
    """The command that serves ``path`` to a browser from this machine, bound to 127.0.0.1."""
    return f"rerun --web-viewer --bind 127.0.0.1 {path}"


def how_to_open(path: Path, headless: bool) -> str:
    """How to open ``path`` where no viewer is started here (headless, or ``--no-viewer``)."""
    lead = ("no display here: serve the recording to a browser with" if headless
            else "viewer not started (--no-viewer); open the recording with\n"
                 f"  rerun {path}\nor serve it to a browser with")
    return (
        f"{lead}\n"
        f"  {web_viewer_command(path)}\n"
        "and open the http://127.0.0.1:9090 url it prints (from another machine: "
        "ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 THIS_HOST first)"
        + (f", or copy the file to a machine with a display and run `rerun {path}`" if headless else "")
        + " (rerun-sdk 0.41: pip install 'rerun-sdk==0.41.*')"
    )


def _detached_launch(argv: Sequence[str]) -> object:
    return subprocess.Popen(
        list(argv), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def replay(path: Path, *, no_viewer: bool = False, environ: Mapping[str, str] | None = None,
           launcher: Launcher = _detached_launch) -> int:
    """Describe ``path`` and open it in the viewer where possible. Returns the exit status."""
    summary = summarize_recording(path)
    print("\n".join(summary.lines()))
    if no_viewer or not display_available(environ):
        print(how_to_open(path, headless=not no_viewer))
        return 0
    argv = viewer_command(path)
    print(f"opening the rerun viewer: {shlex.join(argv)}")
    try:
        launcher(argv)
    except OSError as exc:
        raise RecordingError(f"could not start the rerun viewer {argv[0]!r}: {exc}") from exc
    return 0


def run(args: argparse.Namespace) -> int:
    """Entry point of ``wncs replay``."""
    if getattr(args, "to_csv", None) is not None:
        return to_csv(Path(args.file), Path(args.to_csv))
    return replay(Path(args.file), no_viewer=bool(args.no_viewer))


def to_csv(path: Path, out: Path) -> int:
    """``--to-csv``: the recording's scalar series as one tidy CSV (written atomically)."""
    from wncs_mj.atomic import atomic_write_csv
    from wncs_mj.recording.reader import SERIES_COLUMNS, series_table
    from wncs_mj.validation import check_output_path

    check_output_path("--to-csv", out, suffix=".csv", create_parents=False)
    rows = series_table(path)
    atomic_write_csv(out, rows, columns=SERIES_COLUMNS)
    print(f"wrote {out}: {len(rows)} rows, {len({r['entity'] for r in rows})} series")
    return 0
