"""Packet-delay distributions of a link, in whole control steps (minimal version).

``parse_delay(text)`` accepts

- ``0`` (no delay, the default) or ``d``: a fixed delay of d >= 0 steps;
- ``geometric(p)``, 0 < p <= 1: P(k) = (1 - p)^k p on k = 0, 1, 2, ... (mean (1 - p) / p);
- ``uniform(a, b)``, integers 0 <= a <= b: every k in a..b equally likely (inclusive).

``str(spec)`` is the canonical text, and ``parse_delay(str(spec)) == spec``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from wncs_mj.errors import ConfigError

__all__ = ["DelaySpec", "parse_delay", "DELAY_FORMS"]

DELAY_FORMS: str = "0, d (an integer >= 0), geometric(p) with 0 < p <= 1, uniform(a, b) with integers 0 <= a <= b"
"""The accepted spellings, for error messages."""

_CALL = re.compile(r"^\s*(geometric|uniform)\s*\((.*)\)\s*$")


@dataclass(frozen=True)
class DelaySpec:
    """One delay distribution over {0, 1, 2, ...} steps.

    Attributes:
        kind: ``fixed``, ``geometric`` or ``uniform``.
        params: (d,) for fixed, (p,) for geometric, (a, b) for uniform.
    """

    kind: str
    params: tuple[float, ...]

    @property
    def is_zero(self) -> bool:
        """Every packet arrives in the step it is sent."""
        return self.max_steps == 0

    @property
    def max_steps(self) -> int | None:
        """The largest delay that can occur (steps); None when unbounded (geometric)."""
        if self.kind == "geometric":
            return 0 if self.params[0] == 1.0 else None
        return int(self.params[-1])

    def sample(self, rng: np.random.Generator, shape: int | tuple[int, ...]) -> np.ndarray:
        """Delays (steps) of ``shape``, int64, drawn with ``rng``."""
        if self.kind == "fixed":
            return np.full(shape, int(self.params[0]), dtype=np.int64)
        if self.kind == "geometric":
            return (rng.geometric(self.params[0], size=shape) - 1).astype(np.int64)
        a, b = int(self.params[0]), int(self.params[1])
        return rng.integers(a, b + 1, size=shape, dtype=np.int64)

    def __str__(self) -> str:
        if self.kind == "fixed":
            return str(int(self.params[0]))
        if self.kind == "geometric":
            return f"geometric({self.params[0]!r})"
        return f"uniform({int(self.params[0])}, {int(self.params[1])})"


def _int(text: str) -> int | None:
    text = text.strip()
    return int(text) if re.fullmatch(r"\d+", text) else None


def parse_delay(text: str) -> DelaySpec:
    """The :class:`DelaySpec` ``text`` spells (module docstring).

    Raises:
        ConfigError: anything else, naming the text and the accepted forms.
    """
    bad = ConfigError(f"delay {text!r}: accepted are {DELAY_FORMS}")
    if isinstance(text, bool) or not isinstance(text, (str, int, np.integer)):
        raise bad
    s = str(text)
    d = _int(s)
    if d is not None:
        return DelaySpec("fixed", (d,))
    m = _CALL.match(s)
    if m is None:
        raise bad
    args = m.group(2).split(",")
    if m.group(1) == "geometric":
        try:
            p = float(args[0]) if len(args) == 1 else math.nan
        except ValueError:
            raise bad from None
        if not 0.0 < p <= 1.0:
            raise bad
        return DelaySpec("geometric", (p,))
    ab = [_int(a) for a in args] if len(args) == 2 else [None]
    if None in ab or ab[0] > ab[1]:  # type: ignore[operator]
        raise bad
    return DelaySpec("uniform", (ab[0], ab[1]))  # type: ignore[arg-type]
