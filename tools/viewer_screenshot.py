#!/usr/bin/env python3
"""Screenshot a recording in the rerun web viewer, headless (checks the layout a user sees).

Serves ``RRD`` with the project's ``rerun`` on 127.0.0.1 (free ports), opens the web viewer
in headless Chromium through Playwright, waits until the viewer has loaded the recording
(two identical, non-blank shots 3 s apart), writes the PNG and stops the server by its PID.

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python
package (``pip install playwright``; no browser download: the system Chromium is used).
Chromium renders WebGL with ``--use-angle=swiftshader`` (``--use-gl=swiftshader`` gives a
blank page).

    python tools/viewer_screenshot.py runs/reproduce-quick/total_cost_double_pendulum_cubic.rrd \
        docs/figures/viewer.png --rerun .venv/bin/rerun
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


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


def settled_screenshot(page: "object", max_s: float, every_s: float = 3.0,
                       min_bytes: int = 150_000) -> bytes:
    """A PNG of ``page`` once the viewer has loaded: two shots ``every_s`` apart that are
    identical and busy (a blank page, or the viewer's welcome screen before the recording
    has streamed in, compresses below ``min_bytes``: 71 kB for the welcome screen at
    1600x1000, about 390 kB with a recording's views).
    Raises TimeoutError after ``max_s`` seconds without that (the viewer draws everything
    on one canvas, so there is no DOM element to wait for)."""
    deadline = time.monotonic() + max_s
    previous = b""
    while time.monotonic() < deadline:
        time.sleep(every_s)
        shot = page.screenshot(timeout=150_000)  # type: ignore[attr-defined]  # slow under swiftshader
        if shot == previous and len(shot) >= min_bytes:
            return shot
        previous = shot
    raise TimeoutError(f"the viewer did not settle within {max_s} s (last shot {len(previous)} bytes)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("rrd", type=Path, help="recording to show")
    parser.add_argument("out", type=Path, help="PNG to write")
    parser.add_argument("--rerun", default=shutil.which("rerun") or "rerun", help="rerun executable")
    parser.add_argument("--chromium", default="/usr/bin/chromium", help="Chromium executable")
    parser.add_argument("--wait-s", type=float, default=180.0,
                        help="most seconds to wait for the viewer to load the recording and settle "
                             "(two identical, non-blank shots 3 s apart)")
    parser.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT in pixels")
    args = parser.parse_args(argv)
    if not args.rrd.is_file():
        parser.error(f"{args.rrd}: no such recording")
    try:
        width, height = (int(v) for v in args.size.split("x"))
    except ValueError:
        parser.error(f"--size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x1000")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("needs the playwright package: pip install playwright", file=sys.stderr)
        return 2

    web_port, grpc_port = free_port(), free_port()
    server = subprocess.Popen([args.rerun, str(args.rrd), "--web-viewer", "--bind", "127.0.0.1",
                               "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # the rerun wrapper starts the viewer as a child
    try:
        base = f"http://127.0.0.1:{web_port}"
        wait_for_http(base + "/", 30.0)
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(f"{base}/?url={source}")
            shot = settled_screenshot(page, args.wait_s)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            tmp = args.out.with_name(f".partial-{os.getpid()}-{args.out.name}")
            tmp.write_bytes(shot)
            os.replace(tmp, args.out)
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the whole group: wrapper and viewer
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
