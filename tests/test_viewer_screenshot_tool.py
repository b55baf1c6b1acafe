"""tools/viewer_screenshot.py's file server: the viewer page (another port) may fetch the
.rrd only with a CORS header, and the server binds to 127.0.0.1 alone."""

from __future__ import annotations

import importlib.util
import urllib.request
from pathlib import Path

TOOL = Path(__file__).resolve().parent.parent / "tools" / "viewer_screenshot.py"


def _tool():
    spec = importlib.util.spec_from_file_location("viewer_screenshot", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def test_the_recording_is_served_on_loopback_with_a_cors_header(tmp_path: Path) -> None:
    (tmp_path / "run.rrd").write_bytes(b"RRF2 not really")
    httpd = _tool().serve_folder(tmp_path)
    try:
        host, port = httpd.server_address[:2]
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/run.rrd", timeout=10) as r:
            assert r.read() == b"RRF2 not really"
            assert r.headers["Access-Control-Allow-Origin"] == "*"
    finally:
        httpd.shutdown()
        httpd.server_close()


def test_a_missing_recording_is_refused_before_anything_starts(tmp_path: Path, capsys) -> None:
    import pytest

    with pytest.raises(SystemExit) as exc:
        _tool().main([str(tmp_path / "none.rrd"), str(tmp_path / "out.png")])
    assert exc.value.code == 2 and "no such recording" in capsys.readouterr().err
