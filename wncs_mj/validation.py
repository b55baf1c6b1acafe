"""The checks that frozen configs run in ``__post_init__``: one place for each kind.

Each raises :class:`wncs_mj.errors.ConfigError` with a one-line message naming the value
and what is accepted.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from wncs_mj.errors import ConfigError


def check_choice(name: str, value: Any, accepted: Iterable[Any]) -> None:
    """``value`` must be one of ``accepted``."""
    accepted = tuple(accepted)
    if value not in accepted:
        raise ConfigError(f"{name}={value!r}: accepted are {', '.join(map(str, accepted))}")


def check_int(name: str, value: Any, low: int = 1, optional: bool = False) -> None:
    """``value`` must be an integer (not a bool) >= ``low`` (or None with ``optional``)."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f"{name}={value!r}: accepted an integer >= {low}{' or None' if optional else ''}")


def check_nonempty_tuple(name: str, value: Any) -> None:
    """``value`` must be a non-empty tuple."""
    if not isinstance(value, tuple) or not value:
        raise ConfigError(f"{name}={value!r}: accepted a non-empty tuple")


def check_finite(name: str, value: Any, low: float | None = None,
                 high: float | None = None, low_open: bool = False, high_open: bool = False) -> float:
    """``value`` must be a finite real number, >= ``low`` (> with ``low_open``) and <= ``high``
    (< with ``high_open``); returns it as a float."""
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        bounds = ""
        if low is not None:
            bounds += f" {'>' if low_open else '>='} {low}"
        if high is not None:
            bounds += f"{' and' if low is not None else ''} {'<' if high_open else '<='} {high}"
        raise ConfigError(f"{name}={value!r}: accepted a finite number{bounds}")
    return float(value)
