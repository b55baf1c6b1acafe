"""Packet delays, in whole control steps (0 = delivered in the step it was sent).

Three laws, written as text on the command line and in configs (:func:`parse_delay`):

    d              fixed: every packet takes d >= 0 extra steps; ``0`` (the default) is
                   no delay
    geometric(p)   P(d = k) = (1 - p)^k p for k = 0, 1, 2, ..., p in (0, 1]: the number of
                   failed tries before a success; mean (1 - p)/p, variance (1 - p)/p^2,
                   unbounded for p < 1 (numpy's geometric counts the tries, support from
                   1: this is that minus 1)
    uniform(a, b)  integers a <= d <= b, each with probability 1/(b - a + 1), 0 <= a <= b

``str(spec)`` writes the text back, and ``parse_delay(str(spec)) == spec``.

:meth:`DelaySpec.sample` draws from the generator only where the law is not a point
mass (geometric with p < 1, uniform with a < b): ``0``, ``geometric(1)`` and
``uniform(0, 0)`` give the same all-zero draws and leave the generator alike.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_choice, check_finite, check_int

__all__ = ["DELAY_FORMS", "DELAY_KINDS", "DelaySpec", "parse_delay"]

DELAY_KINDS: tuple[str, ...] = ("fixed", "geometric", "uniform")

MAX_DELAY_STEPS = 2**62
"""The largest delay a law may name (steps): t + d stays within int64. A draw is capped
by :meth:`DelaySpec.sample` ``cap`` anyway (a run of T steps never delivers a packet
more than T steps late, so ``cap = T + 1`` changes no delivery)."""

DELAY_FORMS = ("0 (no delay), d (fixed, an integer d >= 0 of steps), geometric(p) (P(d = k) = (1 - p)^k p, "
               "k = 0, 1, ...; p in (0, 1]), uniform(a, b) (integers a <= d <= b, 0 <= a)")


@dataclass(frozen=True)
class DelaySpec:
    """A delay law in control steps (module doc).

    Attributes:
        kind: one of :data:`DELAY_KINDS`.
        fixed_steps: d for ``fixed`` (int >= 0); must stay 0 for the other kinds.
        p: success probability of ``geometric``, in (0, 1] (stored as a float); None
            for the other kinds.
        low, high: bounds of ``uniform``, ints 0 <= low <= high (inclusive); None for
            the other kinds.
    """

    kind: str = "fixed"
    fixed_steps: int = 0
    p: float | None = None
    low: int | None = None
    high: int | None = None

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, DELAY_KINDS)
        check_int("fixed_steps", self.fixed_steps, 0)
        unused = {"fixed": ("p", "low", "high"), "geometric": ("low", "high"), "uniform": ("p",)}[self.kind]
        for name in unused:
            if getattr(self, name) is not None:
                raise ConfigError(f"{name}={getattr(self, name)!r} with kind={self.kind!r}: accepted None")
        if self.kind != "fixed" and self.fixed_steps != 0:
            raise ConfigError(f"fixed_steps={self.fixed_steps!r} with kind={self.kind!r}: accepted 0")
        object.__setattr__(self, "fixed_steps", int(self.fixed_steps))
        for name in ("fixed_steps", "high"):
            if getattr(self, name) is not None and getattr(self, name) > MAX_DELAY_STEPS:
                raise ConfigError(f"{name}={getattr(self, name)!r}: accepted at most 2**62 steps "
                                  "(a run of T steps delivers nothing more than T steps late)")
        if self.kind == "geometric":
            if self.p is None:
                raise ConfigError("p=None with kind='geometric': accepted a finite number > 0 and <= 1")
            object.__setattr__(self, "p", check_finite("p", self.p, low=0.0, low_open=True, high=1.0))
        if self.kind == "uniform":
            check_int("low", self.low, 0)
            check_int("high", self.high, 0)
            assert self.low is not None and self.high is not None
            if self.high < self.low:
                raise ConfigError(f"high={self.high!r} < low={self.low!r}: accepted low <= high")
            object.__setattr__(self, "low", int(self.low))
            object.__setattr__(self, "high", int(self.high))

    def __str__(self) -> str:
        if self.kind == "geometric":
            return f"geometric({self.p!r})"
        if self.kind == "uniform":
            return f"uniform({self.low}, {self.high})"
        return str(self.fixed_steps)

    @property
    def is_zero(self) -> bool:
        """Every draw is 0: ``0``, ``geometric(1)`` or ``uniform(0, 0)``."""
        return self.max_steps == 0

    @property
    def max_steps(self) -> int | None:
        """The largest delay that can be drawn (steps); None where unbounded (geometric
        with p < 1)."""
        if self.kind == "geometric":
            return 0 if self.p == 1.0 else None
        if self.kind == "uniform":
            return self.high
        return self.fixed_steps

    @property
    def mean(self) -> float:
        """E[d] in steps: d, (1 - p)/p, or (a + b)/2."""
        if self.kind == "geometric":
            assert self.p is not None
            return (1.0 - self.p) / self.p
        if self.kind == "uniform":
            assert self.low is not None and self.high is not None
            return (self.low + self.high) / 2.0
        return float(self.fixed_steps)

    def sample(self, rng: np.random.Generator, shape: int | tuple[int, ...],
               cap: int | None = None) -> np.ndarray:
        """Delays of ``shape`` (int64, steps) drawn from ``rng`` (nothing drawn for a point mass),
        each at most ``cap`` (None: :data:`MAX_DELAY_STEPS`); the draws themselves do not
        depend on ``cap``. A run of T steps passes ``cap = T + 1``: every packet later than
        that is as undelivered as at T + 1, and its ring needs at most T + 2 slots.

        Raises:
            ConfigError: ``rng`` is not a numpy Generator, or ``shape`` not ints >= 0.
        """
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r}: accepted a numpy.random.Generator")
        dims = (shape,) if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool) else shape
        if not isinstance(dims, tuple):
            raise ConfigError(f"shape={shape!r}: accepted an int >= 0 or a tuple of them")
        for i, n in enumerate(dims):
            check_int(f"shape[{i}]", n, 0)
        dims = tuple(int(n) for n in dims)
        check_int("cap", cap, 0, optional=True)
        top = MAX_DELAY_STEPS if cap is None else min(int(cap), MAX_DELAY_STEPS)
        if self.max_steps is not None and (self.kind != "uniform" or self.low == self.high):
            return np.full(dims, min(self.max_steps, top), dtype=np.int64)
        if self.kind == "geometric":
            d = rng.geometric(self.p, size=dims).astype(np.int64) - 1
        else:
            d = rng.integers(self.low, self.high, size=dims, dtype=np.int64, endpoint=True)
        return np.minimum(d, top)


_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_INT = r"[+-]?\d+"
_FORMS = (
    (re.compile(rf"({_INT})"), "fixed"),
    (re.compile(rf"geometric\s*\(\s*({_NUMBER})\s*\)", re.IGNORECASE), "geometric"),
    (re.compile(rf"uniform\s*\(\s*({_INT})\s*,\s*({_INT})\s*\)", re.IGNORECASE), "uniform"),
)


def parse_delay(text: str) -> DelaySpec:
    """The :class:`DelaySpec` that ``text`` writes (module doc; white space tolerated).

    Raises:
        ConfigError: one line naming ``text`` and :data:`DELAY_FORMS`.
    """
    if not isinstance(text, str):
        raise ConfigError(f"delay {text!r}: accepted a text, one of {DELAY_FORMS}")
    body = text.strip()
    for pattern, kind in _FORMS:
        m = pattern.fullmatch(body)
        if m is None:
            continue
        try:
            if kind == "fixed":
                return DelaySpec("fixed", fixed_steps=int(m.group(1)))
            if kind == "geometric":
                return DelaySpec("geometric", p=float(m.group(1)))
            return DelaySpec("uniform", low=int(m.group(1)), high=int(m.group(2)))
        except ConfigError as exc:
            raise ConfigError(f"delay {text!r}: {exc}; accepted forms: {DELAY_FORMS}") from None
    raise ConfigError(f"delay {text!r}: accepted forms: {DELAY_FORMS}")
