"""Progress bars for every command: one helper, two renderings.

On a terminal (stderr is a tty) :func:`progress` is a tqdm bar placed at its nesting
depth, so nested bars stay stacked in order and inner ones vanish when done. Otherwise
(a log file, a pipe, CI) nothing is redrawn: a bar prints one plain line per finished
unit, indented by its depth, and one line when it closes; a line inside an outer bar's
named unit (:func:`start_unit`) carries that name, so every run says what it belongs to::

    reproduce quick: 2/8 experiment total_cost started
      total_cost: 1/6 (4.1 s)
        [total_cost] double_pendulum_cubic/proposed: 1000/1000 step done (3.9 s)
    reproduce quick: 2/8 experiment total_cost (25.0 s)

A bar over many fine-grained units (simulation steps, trajectories: ``fine=True``)
prints only its closing line there. The call takes tqdm's arguments, so a module swaps
``tqdm(...)`` for ``progress(...)``.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Iterable, Iterator, TextIO

__all__ = ["progress", "is_terminal", "start_unit", "LineProgress"]

_open: list[Any] = []
"""Bars open now, outermost first (their depth is their index)."""


def is_terminal(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default stderr) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _fmt_s(s: float) -> str:
    return f"{s:.1f} s" if s < 600 else f"{s / 60:.1f} min"


class LineProgress:
    """The non-terminal rendering: a tqdm-like object that prints finished units as lines."""

    def __init__(self, iterable: Iterable[Any] | None = None, total: float | None = None,
                 desc: str = "", unit: str = "", initial: float = 0, fine: bool = False,
                 file: TextIO | None = None, disable: bool = False) -> None:
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.desc, self.unit, self.fine = total, desc, unit, fine
        self.n = initial
        self.disable = disable
        self.file = file
        self.postfix = ""
        self.unit_name = ""
        self._t0 = time.perf_counter()
        self._closed = False
        self.depth = len(_open)
        if not disable:
            _open.append(self)

    def _print(self, text: str) -> None:
        out = self.file if self.file is not None else sys.stderr
        print("  " * self.depth + self._context(text) + text, file=out, flush=True)

    def _context(self, text: str) -> str:
        """``[unit] `` naming the outer bars' current units (:func:`start_unit`) that
        ``text`` does not already start with."""
        names = [bar.unit_name for bar in _open[: self.depth]
                 if getattr(bar, "unit_name", "") and not text.startswith(bar.unit_name)]
        return f"[{' / '.join(names)}] " if names else ""

    def _count(self) -> str:
        tot = f"/{self.total:g}" if self.total is not None else ""
        return f"{self.n:g}{tot}" + (f" {self.unit}" if self.unit and self.unit != "it" else "")

    def update(self, n: float = 1) -> None:
        self.n += n
        if not self.disable and not self.fine and n:
            post = f" {self.postfix}" if self.postfix else ""
            self._print(f"{self.desc}: {self._count()}{post} ({_fmt_s(time.perf_counter() - self._t0)})")

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        items = dict(ordered_dict or {}, **kwargs)
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        self.desc = desc or ""

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.disable:
            return
        if self in _open:
            _open.remove(self)
        if self.fine:
            post = f" {self.postfix}" if self.postfix else ""
            self._print(f"{self.desc}: {self._count()} done{post} "
                        f"({_fmt_s(time.perf_counter() - self._t0)})")

    def __iter__(self) -> Iterator[Any]:
        try:
            for item in self.iterable or ():
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class _TerminalProgress:
    """tqdm on a terminal, positioned at its nesting depth (kept off ``_open`` once closed)."""

    def __new__(cls, iterable: Iterable[Any] | None = None, fine: bool = False,
                **kwargs: Any) -> Any:
        from tqdm import tqdm

        depth = len(_open)
        kwargs.setdefault("position", depth)
        kwargs.setdefault("leave", depth == 0)
        kwargs.setdefault("file", sys.stderr)
        kwargs.setdefault("dynamic_ncols", True)
        bar = tqdm(iterable, **kwargs)
        if not kwargs.get("disable"):
            _open.append(bar)
            close = bar.close

            def _close() -> None:
                if bar in _open:
                    _open.remove(bar)
                close()

            bar.close = _close  # type: ignore[method-assign]
        return bar


def start_unit(bar: Any, name: str) -> None:
    """Say that ``bar``'s next unit, ``name``, starts: off a terminal one line
    (``desc: k/total unit name started``) and the name on every line printed inside it; on a
    terminal the bar's postfix."""
    if isinstance(bar, LineProgress):
        bar.unit_name = name
        bar.postfix = name
        if not bar.disable:
            tot = f"/{bar.total:g}" if bar.total is not None else ""
            unit = f" {bar.unit}" if bar.unit and bar.unit != "it" else ""
            bar._print(f"{bar.desc}: {bar.n + 1:g}{tot}{unit} {name} started")
    else:
        bar.set_postfix_str(name)


def progress(iterable: Iterable[Any] | None = None, *, total: float | None = None,
             desc: str = "", unit: str = "it", disable: bool = False, fine: bool = False,
             initial: float = 0, file: TextIO | None = None, **tqdm_kwargs: Any) -> Any:
    """A progress bar over ``iterable`` (or ``total`` units, advanced with ``update``).

    Args:
        desc, unit, total, initial, disable, file: as in tqdm.
        fine: the units are many and small (steps, trajectories): off a terminal only the
            closing line is printed.
        **tqdm_kwargs: passed to tqdm on a terminal (``leave``, ``dynamic_ncols``, ...).
    """
    stream = file if file is not None else sys.stderr
    if disable or not is_terminal(stream):
        return LineProgress(iterable, total=total, desc=desc, unit=unit, initial=initial,
                            fine=fine, file=file, disable=disable)
    return _TerminalProgress(iterable, total=total, desc=desc, unit=unit, initial=initial,
                             file=stream, **tqdm_kwargs)
