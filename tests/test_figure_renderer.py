"""Figures drawn in a background process (``FigureRenderer``): the same PNG bytes as
drawing them here, the finished marker only after its figures, errors kept per experiment."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from wncs_apps.eval.experiments import base  # noqa: E402


def _figure(title: str) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    x = np.linspace(0.0, 1.0, 50)
    ax.plot(x, np.sin(6 * x), label="sin")
    ax.set_title(title)
    ax.legend()
    return fig


def test_background_pngs_equal_foreground_ones_and_markers_wait_for_them(tmp_path: Path) -> None:
    base.save_figure(_figure("a"), tmp_path / "here.png")
    renderer = base.FigureRenderer()
    marks: list[bool] = []
    try:
        renderer.submit(_figure("a"), tmp_path / "there.png")
        fig = _figure("b")
        fig.axes[0].xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.1f}"))  # does not pickle
        renderer.submit(fig, tmp_path / "lambda.png")
        assert (tmp_path / "lambda.png").is_file()  # drawn here at once
        renderer.after("first", lambda: marks.append((tmp_path / "there.png").is_file()))
        renderer.drain()
    finally:
        renderer.close()
    assert marks == [True]
    assert (tmp_path / "there.png").read_bytes() == (tmp_path / "here.png").read_bytes()
    assert renderer.failures == {}


def test_a_figure_that_cannot_be_drawn_fails_its_experiment_only(tmp_path: Path) -> None:
    renderer = base.FigureRenderer()
    marks: list[str] = []
    try:
        bad = _figure("ok")
        bad.axes[0].set_xlabel(r"$\frac{1$")  # bad mathtext: raises when drawn
        renderer.submit(bad, tmp_path / "bad.png")
        renderer.after("broken", lambda: marks.append("broken"))
        renderer.submit(_figure("fine"), tmp_path / "good.png")
        renderer.after("fine", lambda: marks.append("fine"))
        renderer.drain()
    finally:
        renderer.close()
    assert marks == ["fine"] and (tmp_path / "good.png").is_file()
    assert set(renderer.failures) == {"broken"} and "bad.png" in renderer.failures["broken"]
    assert not (tmp_path / "bad.png").exists()


def test_reproduce_with_background_figures_writes_the_same_files(tmp_path: Path) -> None:
    from wncs_apps.eval.reproduce import reproduce

    files = {}
    for on in (False, True):
        out = tmp_path / ("bg" if on else "fg")
        inputs = reproduce("tiny", out, only=("consecutive_ca_failure",), recording=False,
                           progress=False, background_figures=on)
        assert not inputs.failures
        files[on] = {p.name: p.read_bytes() for p in sorted(out.glob("consecutive_ca_failure*"))
                     if p.suffix in (".csv", ".png")}
        assert base.result_path(out, "consecutive_ca_failure").is_file()
    assert files[True] == files[False] and any(n.endswith(".png") for n in files[True])


def test_close_drops_what_is_still_queued(tmp_path: Path) -> None:
    renderer = base.FigureRenderer()
    marks: list[str] = []
    try:
        for i in range(3):
            renderer.submit(_figure(str(i)), tmp_path / f"f{i}.png")
        renderer.after("late", lambda: marks.append("late"))
    finally:
        renderer.close()  # an interrupted run: no finished marker for work not written
    assert marks == []


def test_reproduce_makes_the_shared_channel_recording_in_the_background(tmp_path: Path) -> None:
    from wncs_apps.eval.reproduce import SHARED_RECORDING_NAME, reproduce
    from wncs_mj.recording import summarize_recording

    inputs = reproduce("tiny", tmp_path, only=("shared_channel",), recording=True, progress=False,
                       background_figures=True)
    assert not inputs.failures
    (name, note), = inputs.more_recordings
    assert name == SHARED_RECORDING_NAME and f"]({name})" in note
    assert summarize_recording(tmp_path / name).complete
    assert not list(tmp_path.glob(".partial-*"))
    assert base.result_path(tmp_path, "shared_channel").is_file()


def test_a_figure_submitted_after_the_process_is_gone_is_drawn_here(tmp_path: Path) -> None:
    renderer = base.FigureRenderer()
    renderer.close()  # as if the process had died: submit cannot schedule any more
    renderer.submit(_figure("late"), tmp_path / "late.png")
    assert (tmp_path / "late.png").is_file()
    assert renderer.call(print, "never") is None  # the caller runs it itself
