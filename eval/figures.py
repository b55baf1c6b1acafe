"""Plotting helpers shared by every experiment figure of ``wncs reproduce``.

The rules the figures follow (and the tests in ``tests/test_figures.py`` check on the
artist tree):

* every axis has a label with units (:func:`label`);
* every panel has a title or a shared legend;
* log quantities go on log axes (never log10 values on a linear axis);
* spread is drawn as percentiles over simulations (:data:`PERCENTILES`,
  :func:`band`, :func:`whiskers`), never as a mean +- std band;
* wherever a cost on the controller's belief is plotted, the cost on the true state and
  the stabilised fraction (:func:`stabilised_panel`) sit beside it;
* series that coincide are drawn with offset markers and say so (:func:`coincidence`).

:func:`redraw` re-renders the figures of finished experiments from their stored
``<name>.result.json`` (tables + config) through each experiment's
``figures_for(tables, config)``, without rerunning any closed loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

PERCENTILES: tuple[float, float, float] = (10.0, 50.0, 90.0)
"""Lower, middle and upper percentile over simulations of every spread drawn."""

SPREAD_NOTE = "band/bar: 10th-90th percentile over simulations"
"""How the spread is described on a figure (matches :data:`PERCENTILES`)."""

STABILISED_TITLE = "stabilised fraction (true state)"
"""Title of every stabilised-fraction panel (tests find the panel by it)."""

MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X", "*")
"""Distinct markers, one per series, so coinciding series stay distinguishable."""

COINCIDE_REL = 0.02
"""Series whose values differ by less than this share of their magnitude coincide."""


# ---------------------------------------------------------------- numbers


def percentiles(values: Iterable[float], q: Sequence[float] = PERCENTILES) -> list[float]:
    """Percentiles ``q`` (in %) of the finite ``values``; NaN for each when none is finite.

    Args:
        values: per-simulation values, shape (N,).
        q: percentiles in [0, 100].

    Returns:
        one float per entry of ``q``.
    """
    v = np.asarray(list(values), float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [math.nan for _ in q]
    return [float(x) for x in np.percentile(v, q)]


def percentile_columns(prefix: str, values: Iterable[float]) -> dict[str, float]:
    """CSV columns ``<prefix>_p10``, ``<prefix>_p50``, ``<prefix>_p90`` of per-sim values."""
    return dict(zip(pcols(prefix), percentiles(values)))


def pcols(prefix: str) -> tuple[str, str, str]:
    """The names :func:`percentile_columns` gives (lower, middle, upper)."""
    a, b, c = (f"{prefix}_p{q:g}" for q in PERCENTILES)
    return a, b, c


def offsets(n: int, width: float) -> np.ndarray:
    """``n`` x-offsets centred on 0 spanning ``width`` (shape (n,)), to separate series."""
    if n <= 1:
        return np.zeros(max(n, 0))
    return np.linspace(-width / 2, width / 2, n)


def coincidence(series: Sequence[Sequence[float]]) -> float:
    """Largest relative spread between series at the same x, shape (S, X) -> float.

    ``max_x (max_s y - min_s y) / max_s |y|`` over x where every series is finite and not
    all zero; 0 when nothing is comparable. Below :data:`COINCIDE_REL` the series coincide.
    """
    if len(series) < 2:
        return math.nan
    y = np.asarray([np.asarray(s, float) for s in series])
    ok = np.all(np.isfinite(y), axis=0) & (np.max(np.abs(y), axis=0) > 0)
    if not ok.any():
        return 0.0
    y = y[:, ok]
    return float(np.max((y.max(axis=0) - y.min(axis=0)) / np.max(np.abs(y), axis=0)))


# ---------------------------------------------------------------- drawing


def label(ax: Axes, xlabel: str, ylabel: str, title: str | None = None,
          fontsize: float = 8.5) -> None:
    """Set both axis labels (they must name units) and the title of a panel."""
    if not xlabel or not ylabel:
        raise ValueError("every axis needs a label with units")
    ax.set_xlabel(xlabel, fontsize=fontsize)
    ax.set_ylabel(ylabel, fontsize=fontsize)
    if title:
        ax.set_title(title, fontsize=fontsize + 0.5)
    ax.tick_params(labelsize=fontsize - 0.5)
    ax.grid(True, which="major", alpha=0.3)


def band(ax: Axes, x: Sequence[float], mid: Sequence[float], lo: Sequence[float] | None = None,
         hi: Sequence[float] | None = None, label: str | None = None, color: str | None = None,
         marker: str = "o", dx: float = 0.0, step: bool = False, **kw: Any) -> Line2D:
    """A line with markers at ``mid`` and, where given, a shaded ``lo``..``hi`` band.

    Args:
        x, mid, lo, hi: shape (X,); ``lo``/``hi`` are percentiles (never mean +- std),
            so the band stays inside the data and is valid on a log axis.
        dx: x-offset of the markers (separates coinciding series; the band is not moved).
        step: draw the line as steps (for fractions of binary outcomes).
    """
    x = np.asarray(x, float)
    line, = ax.plot(x + dx, mid, marker=marker, ms=5, label=label, color=color,
                    drawstyle="steps-mid" if step else "default", **kw)
    if lo is not None and hi is not None:
        ax.fill_between(x, np.asarray(lo, float), np.asarray(hi, float), alpha=0.18,
                        color=line.get_color(), lw=0, step="mid" if step else None)
    return line


def whiskers(ax: Axes, x: Sequence[float], y: Sequence[float], lo: Sequence[float],
             hi: Sequence[float], **kw: Any) -> Any:
    """Markers at ``y`` with asymmetric bars to the percentiles ``lo``..``hi`` (shape (X,))."""
    y = np.asarray(y, float)
    err = np.vstack([np.clip(y - np.asarray(lo, float), 0, None),
                     np.clip(np.asarray(hi, float) - y, 0, None)])
    err = np.where(np.isfinite(err), err, 0.0)
    kw.setdefault("capsize", 3)
    kw.setdefault("ls", "none")
    kw.setdefault("ms", 6)
    return ax.errorbar(x, y, yerr=err, **kw)


def stabilised_panel(ax: Axes, x: Sequence[float], series: Mapping[str, Sequence[float]],
                     xlabel: str, diverged: Mapping[str, Sequence[float]] | None = None,
                     categorical: Sequence[str] | None = None, width: float = 0.8) -> None:
    """The share of simulations whose true state was stabilised, per series.

    Args:
        x: shape (X,): the swept quantity (or category positions when ``categorical``).
        series: label -> stabilised fraction in [0, 1], shape (X,).
        xlabel: the x-axis label with units.
        diverged: label -> diverged fraction, drawn dashed in the same colour.
        categorical: tick labels; draws grouped bars instead of steps.
        width: total width of a bar group (categorical) or of the marker offsets (steps).
    """
    n = len(series)
    if categorical is not None:
        offs = offsets(n, width * (n - 1) / max(n, 1))
        for j, (name, fr) in enumerate(series.items()):
            xb = np.asarray(x, float) + offs[j]
            ax.bar(xb, fr, width=width / max(n, 1), label=name, color=f"C{j}", edgecolor="k", lw=0.4)
            for xi, v in zip(xb, fr):  # a zero-height bar is invisible: say 0
                if np.isfinite(v) and v < 0.02:
                    ax.text(xi, 0.02, f"{v:.2g}", ha="center", va="bottom", fontsize=7,
                            color=f"C{j}", fontweight="bold")
        ax.set_xticks(list(x))
        ax.set_xticklabels(list(categorical), fontsize=7.5)
    else:
        span = float(np.ptp(np.asarray(x, float))) if len(x) > 1 else 1.0
        offs = offsets(n, 0.02 * span * (n - 1))
        for j, (name, fr) in enumerate(series.items()):
            line = band(ax, x, fr, label=name, marker=MARKERS[j % len(MARKERS)], dx=offs[j], step=True)
            if diverged is not None and name in diverged:
                ax.plot(np.asarray(x, float) + offs[j], diverged[name], ls="--", marker="x", ms=5,
                        color=line.get_color(), drawstyle="steps-mid",
                        label=f"{name}: diverged")
    ax.set_ylim(-0.04, 1.04)
    label(ax, xlabel, "share of simulations (-)", STABILISED_TITLE)


def note(ax: Axes, text: str, loc: str = "lower right", fontsize: float = 7.0) -> None:
    """A short note inside the panel (e.g. 'curves coincide within 0.3%')."""
    x, ha = (0.98, "right") if "right" in loc else (0.02, "left")
    y, va = (0.03, "bottom") if "lower" in loc else (0.5, "center") if "center" in loc else (0.97, "top")
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, fontsize=fontsize,
            bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.7", alpha=0.9))


PAPER_STYLE: dict[str, Any] = dict(marker="_", ms=16, mew=2.2, color="k", ls="none", zorder=5)
"""How a value the paper prints is drawn: a black bar across the series' position."""


def paper_marks(ax: Axes, points: Sequence[tuple[float, float]], label: str = "paper's value") -> None:
    """Draw the paper's printed values ``points`` ((x, value) pairs) on ``ax``, one
    legend entry for all; nothing when ``points`` is empty."""
    if points:
        xs, ys = zip(*points)
        ax.plot(xs, ys, label=label, **PAPER_STYLE)


def all_diverged_note(ax: Axes, where: Sequence[str], loc: str = "upper right") -> None:
    """One note naming the x positions (``where``) at which every simulation of every
    series diverged: the values drawn there are the cost of divergence."""
    if where:
        note(ax, "every simulation diverged at: " + ", ".join(where)
             + "\n(the values there are what divergence costs)", loc=loc)


def all_diverged(stabilised: Iterable[Sequence[float]], diverged: Iterable[Sequence[float]]) -> bool:
    """Whether every series stabilised no simulation and diverged every one, everywhere."""
    st = [float(v) for s in stabilised for v in s]
    dv = [float(v) for s in diverged for v in s]
    return bool(st) and all(v == 0 for v in st) and bool(dv) and all(v == 1 for v in dv)


def outcome_panel(ax: Axes, x: Sequence[float], series: Sequence[Mapping[str, Any]],
                  xlabel: str) -> bool:
    """The stabilised (steps), battery-empty (dotted) and diverged (dashed) fractions of
    each series, legend beside the panel. Where every series diverged everywhere, the
    stacked lines at 0 and 1 are drawn once in black with one note saying so.

    Args:
        x: shape (X,), the swept values shared by the series.
        series: each ``{"name", "color", "marker", "dx", "stabilised", "diverged",
            "empty"}`` (fractions shape (X,); ``diverged`` may be None), optionally its
            own ``"x"``.
        xlabel: the x-axis label with units.

    Returns:
        Whether every series diverged everywhere.
    """
    every = all_diverged([s["stabilised"] for s in series],
                         [s["diverged"] for s in series if s.get("diverged") is not None])
    xs = np.asarray(x, float)
    if every:
        ax.plot(xs, np.zeros_like(xs), color="k", marker="o", ms=4, drawstyle="steps-mid",
                label="stabilised (every series)")
        ax.plot(xs, np.ones_like(xs), color="k", ls="--", marker="x", ms=5, drawstyle="steps-mid",
                label="diverged (every series)")
        note(ax, f"every simulation of all {len(series)} series\ndiverged at every point",
             loc="center right")
    for s in series:
        own = np.asarray(s.get("x", x), float)
        xd = own + s["dx"]
        if not every:
            band(ax, own, s["stabilised"], label=s["name"] + ": stabilised", color=s["color"],
                 marker=s["marker"], dx=s["dx"], step=True)
            dv = s.get("diverged")
            if dv is not None and any(d > 0 for d in dv):
                ax.plot(xd, dv, color=s["color"], ls="--", marker="x", ms=5, drawstyle="steps-mid",
                        label=s["name"] + ": diverged")
        ax.plot(xd, s["empty"], color=s["color"], ls=":", marker="v", ms=4, drawstyle="steps-mid",
                label=s["name"] + ": battery empty")
    ax.set_ylim(-0.04, 1.04)
    label(ax, xlabel, "share of simulations (-)",
          STABILISED_TITLE + ",\nbattery empty (dotted), diverged (dashed)")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return every


def short_plant(name: str) -> str:
    """A tick-sized plant name: ``double_pendulum_cubic`` -> ``cubic``, ``cartpole`` as is."""
    return name.removeprefix("double_pendulum_")


def figure(ncols: int, nrows: int = 1, width: float = 4.0, height: float = 3.4,
           **kw: Any) -> tuple["plt.Figure", np.ndarray]:
    """A constrained-layout figure of ``nrows x ncols`` panels; axes as a flat array."""
    fig, axes = plt.subplots(nrows, ncols, layout="constrained",
                             figsize=(width * ncols, height * nrows), squeeze=False, **kw)
    return fig, axes.ravel()


# ---------------------------------------------------------------- redraw from results


def config_from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """Rebuild a frozen experiment ``Config`` from its stored JSON (lists -> tuples)."""
    names = {f.name for f in dataclasses.fields(cls)}
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in names}
    ev = kw.get("evaluation")
    if isinstance(ev, Mapping):  # an experiment's EvaluationConfig, stored as its fields
        from wncs_mj.loop import EvaluationConfig

        kw["evaluation"] = EvaluationConfig(**{k: tuple(v) if isinstance(v, list) else v
                                               for k, v in ev.items()})
    return cls(**kw)


def redraw(out_dir: Path, names: Iterable[str] | None = None) -> list[Path]:
    """Re-render the PNGs of finished experiments under ``out_dir`` from their result JSON.

    Each experiment module's ``figures_for(tables, config)`` builds its figures from the
    stored tables alone, so no closed loop runs. Returns the PNG paths written.
    """
    from wncs_apps.eval.experiments import EXPERIMENT_NAMES, base, experiment_module

    out_dir = Path(out_dir)
    written: list[Path] = []
    for name in names if names is not None else EXPERIMENT_NAMES:
        path = base.result_path(out_dir, name)
        if not path.is_file():
            continue
        stored = json.loads(path.read_text())
        module = experiment_module(name)
        config = config_from_dict(module.Config, stored["config"])
        for fig_name, fig in module.figures_for(stored["tables"], config).items():
            target = out_dir / f"{fig_name}.png"
            base.save_figure(fig, target)
            written.append(target)
    return written


__all__ = ["PERCENTILES", "SPREAD_NOTE", "STABILISED_TITLE", "MARKERS", "COINCIDE_REL",
           "percentiles", "percentile_columns", "pcols", "offsets", "coincidence", "label",
           "band", "whiskers", "stabilised_panel", "note", "figure", "config_from_dict",
           "redraw", "PAPER_STYLE", "paper_marks", "all_diverged_note", "short_plant", "all_diverged",
           "outcome_panel"]
