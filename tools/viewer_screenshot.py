#!/usr/bin/env python3
"""Screenshot a recording in the rerun web viewer, headless (checks the layout a user sees).

Serves the web viewer with the project's ``rerun`` (``rerun --web-viewer --bind
127.0.0.1``, free ports) and the ``.rrd`` itself from a small HTTP server on 127.0.0.1
(with a CORS header: the viewer page fetches it from another port), opens
``http://127.0.0.1:<viewer>/?url=http://127.0.0.1:<files>/<name>.rrd`` in headless
Chromium through Playwright, waits until the viewer says in its console that the data
source has finished loading and two shots ``--every-s`` apart are identical, writes the
PNG, and stops both servers (the viewer by its process group's PID).

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python
package (``pip install playwright``; no browser download: the system Chromium is used).
Chromium renders WebGL with ``--use-angle=swiftshader`` (``--use-gl=swiftshader`` gives a
blank page). Under swiftshader the viewer draws a frame in seconds, not milliseconds: on
the shared 2-core machine a 0.3 MB recording loaded in about 30 s (load average 3) and the
4.5 MB headline one in 6 to 12 min (load average 12-15), hence the long ``--wait-s``.

Why an HTTP URL and not the viewer's own gRPC proxy (``rerun FILE.rrd --web-viewer``,
``?url=rerun+http://127.0.0.1:<grpc>/proxy``, what ``wncs replay`` suggests): that works
too (a small recording shows in seconds) but gives no sign that the whole file has
arrived, and under swiftshader on the loaded 2-core machine the 4 MB headline recording
had not appeared after 180 s (the earlier version of this tool stayed on the welcome
screen). Over HTTP the viewer downloads the file and logs "Data source <url> has
finished" once it holds all of it; it then plays from the first step (slowly under
swiftshader), so the shot never settles: ``--keys Space`` pauses it once loaded (the
viewer URL's ``#when=step@499`` fragment, ``--when``, was ignored for an HTTP file in
rerun 0.41, and so was the End key).

    python tools/viewer_screenshot.py runs/reproduce-quick/total_cost_double_pendulum_cubic.rrd \\
        docs/figures/viewer.png --rerun .venv/bin/rerun --keys Space
"""

from __future__ import annotations

import argparse
import functools
import http.server
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
LOADED_MARK = "has finished"
"""What rerun 0.41's viewer logs to the console once a data source has loaded completely
(``re_viewer::app::logic: Data source <url> has finished``)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_http(url: str, timeout_s: float) -> None:
    """Poll ``url`` until it answers or ``timeout_s`` passes (then raise TimeoutError)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            time.sleep(0.3)
    raise TimeoutError(f"{url} did not answer within {timeout_s} s")


class _FileHandler(http.server.SimpleHTTPRequestHandler):
    """Serves one folder, read-only, with ``Access-Control-Allow-Origin: *``, quietly."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002  (the base class's name)
        pass


def serve_folder(folder: Path) -> http.server.ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1 (a free port) serving ``folder`` from a daemon thread;
    stop it with ``shutdown()``."""
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(_FileHandler, directory=str(folder)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def settled_screenshot(page: Any, loaded: threading.Event, max_s: float, every_s: float = 5.0,
                       shots_dir: Path | None = None, keys: tuple[str, ...] = ()) -> bytes:
    """A PNG of ``page`` once the viewer has loaded the recording (``loaded`` set by the
    console listener) and its drawing has settled: two shots ``every_s`` apart that are
    identical. Raises TimeoutError when loading takes more than ``max_s`` seconds, or
    settling ``max_s`` more (the viewer draws everything on one canvas, so there is no DOM
    element to wait for).

    Waits with ``page.wait_for_timeout``, not ``time.sleep``: Playwright's sync API
    delivers console events (and so sets ``loaded``) only while a call into it runs.
    ``shots_dir``: also keep every shot compared there (``shot-001.png`` ...). ``keys``:
    pressed once loaded (Playwright key names, e.g. ``Space`` pauses the playback the
    viewer starts), after a click on the empty left panel to give the canvas focus."""
    t0 = time.monotonic()
    deadline = t0 + max_s
    while not loaded.is_set():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the viewer did not finish loading the recording within {max_s} s")
        page.wait_for_timeout(1000)
    print(f"the viewer loaded the recording in {time.monotonic() - t0:.0f} s; waiting for it to settle",
          file=sys.stderr, flush=True)
    if keys:
        page.mouse.click(100, 180)  # the blank space under the sources list
        for key in keys:
            page.keyboard.press(key)
    deadline = time.monotonic() + max_s
    previous = b""
    n = 0
    while time.monotonic() < deadline:
        page.wait_for_timeout(every_s * 1000)
        shot = page.screenshot(timeout=150_000)  # slow under swiftshader
        n += 1
        if shots_dir is not None:
            (shots_dir / f"shot-{n:03d}.png").write_bytes(shot)
        if shot == previous:
            return shot
        previous = shot
    raise TimeoutError(f"the viewer did not settle within {max_s} s of loading ({n} shots)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("rrd", type=Path, help="recording to show")
    parser.add_argument("out", type=Path, help="PNG to write")
    parser.add_argument("--rerun", default=shutil.which("rerun") or "rerun", help="rerun executable")
    parser.add_argument("--chromium", default="/usr/bin/chromium", help="Chromium executable")
    parser.add_argument("--wait-s", type=float, default=600.0,
                        help="most seconds to wait for the viewer to load the recording, and then "
                             "as many for its drawing to settle")
    parser.add_argument("--every-s", type=float, default=5.0,
                        help="seconds between the shots compared to tell the drawing has settled")
    parser.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT in pixels")
    parser.add_argument("--console-log", type=Path, default=None,
                        help="also write the viewer's browser console to this file (to debug a load)")
    parser.add_argument("--when", default=None, metavar="TIMELINE@TIME",
                        help="open the recording with the time cursor here (the viewer URL's #when= "
                             "fragment, e.g. step@499; default: the viewer plays from the start)")
    parser.add_argument("--keys", default="", metavar="KEY,...",
                        help="keys to press once loaded, e.g. Space (pauses the playback the viewer "
                             "starts; in rerun 0.41 End does not jump to the last step)")
    parser.add_argument("--shots-dir", type=Path, default=None,
                        help="also keep every shot compared while waiting to settle in this folder")
    args = parser.parse_args(argv)
    if not args.rrd.is_file():
        parser.error(f"{args.rrd}: no such recording")
    if shutil.which(args.rerun) is None:
        parser.error(f"--rerun {args.rerun!r}: not an executable (give the venv's bin/rerun)")
    try:
        width, height = (int(v) for v in args.size.split("x"))
    except ValueError:
        parser.error(f"--size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x1000")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("needs the playwright package: pip install playwright", file=sys.stderr)
        return 2

    rrd = args.rrd.resolve()
    files = serve_folder(rrd.parent)
    web_port, grpc_port = free_port(), free_port()
    server = subprocess.Popen([args.rerun, "--web-viewer", "--bind", "127.0.0.1",
                               "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # the rerun wrapper starts the viewer as a child
    log = open(args.console_log, "w", buffering=1) if args.console_log is not None else None
    t0 = time.monotonic()
    try:
        base = f"http://127.0.0.1:{web_port}"
        wait_for_http(base + "/", 30.0)
        rrd_url = f"http://127.0.0.1:{files.server_address[1]}/{urllib.parse.quote(rrd.name)}"
        open_url = rrd_url + (f"#when={args.when}" if args.when else "")
        loaded = threading.Event()

        def on_console(msg: Any) -> None:
            if LOADED_MARK in msg.text and rrd_url in msg.text:
                loaded.set()
            if log is not None:
                log.write(f"{msg.type}: {msg.text}\n")

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.on("console", on_console)
            page.goto(f"{base}/?url={urllib.parse.quote(open_url, safe='')}")
            if args.shots_dir is not None:
                args.shots_dir.mkdir(parents=True, exist_ok=True)
            shot = settled_screenshot(page, loaded, args.wait_s, args.every_s, args.shots_dir,
                                      tuple(k for k in args.keys.split(",") if k))
            args.out.parent.mkdir(parents=True, exist_ok=True)
            tmp = args.out.with_name(f".partial-{os.getpid()}-{args.out.name}")
            tmp.write_bytes(shot)
            os.replace(tmp, args.out)
            browser.close()
    finally:
        if log is not None:
            log.close()
        files.shutdown()
        os.killpg(server.pid, signal.SIGTERM)  # the whole group: wrapper and viewer
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
    print(f"wrote {args.out} ({time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
