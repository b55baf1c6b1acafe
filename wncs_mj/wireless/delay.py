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
from typing import ClassVar

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_choice, check_finite, check_int

__all__ = ["DELAY_FORMS", "DELAY_KINDS", "DelayKind", "DelaySpec", "FixedDelay", "GeometricDelay",
           "UniformDelay", "parse_delay"]

_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_INT = r"[+-]?\d+"


class DelayKind:
    """One delay law (subclasses, registered by ``name`` in :data:`DELAY_KINDS`): how it
    validates a :class:`DelaySpec`, writes and reads it as text, and draws from it."""

    name: ClassVar[str] = ""
    parameters: ClassVar[tuple[str, ...]] = ()
    """The :class:`DelaySpec` fields among p, low, high this law uses (the rest stay None)."""
    pattern: ClassVar[re.Pattern[str]]

    def check(self, spec: "DelaySpec") -> None:
        """Validate (and normalise, via ``object.__setattr__``) the law's fields of ``spec``."""

    def from_match(self, m: re.Match[str]) -> "DelaySpec":
        """The spec a text matching :attr:`pattern` writes."""
        raise NotImplementedError  # pragma: no cover

    def text(self, spec: "DelaySpec") -> str:
        raise NotImplementedError  # pragma: no cover

    def max_steps(self, spec: "DelaySpec") -> int | None:
        raise NotImplementedError  # pragma: no cover

    def min_steps(self, spec: "DelaySpec") -> int:
        """The smallest delay that can be drawn (steps)."""
        return 0

    def mean(self, spec: "DelaySpec") -> float:
        raise NotImplementedError  # pragma: no cover

    def is_point_mass(self, spec: "DelaySpec") -> bool:
        """A single value has probability 1 (bounded laws other than uniform)."""
        return self.max_steps(spec) is not None

    def draw(self, spec: "DelaySpec", rng: np.random.Generator, dims: tuple[int, ...]) -> np.ndarray:
        """Draws where the law is not a point mass (the caller handles point masses)."""
        raise NotImplementedError  # pragma: no cover


class FixedDelay(DelayKind):
    """Every packet takes d >= 0 extra steps."""

    name = "fixed"
    pattern = re.compile(rf"({_INT})")

    def from_match(self, m: re.Match[str]) -> "DelaySpec":
        return DelaySpec("fixed", fixed_steps=int(m.group(1)))

    def text(self, spec: "DelaySpec") -> str:
        return str(spec.fixed_steps)

    def max_steps(self, spec: "DelaySpec") -> int | None:
        return spec.fixed_steps

    def min_steps(self, spec: "DelaySpec") -> int:
        return spec.fixed_steps

    def mean(self, spec: "DelaySpec") -> float:
        return float(spec.fixed_steps)


class GeometricDelay(DelayKind):
    """P(d = k) = (1 - p)^k p, k = 0, 1, ...: numpy's geometric (tries, from 1) minus 1."""

    name = "geometric"
    parameters = ("p",)
    pattern = re.compile(rf"geometric\s*\(\s*({_NUMBER})\s*\)", re.IGNORECASE)

    def check(self, spec: "DelaySpec") -> None:
        if spec.p is None:
            raise ConfigError("p=None with kind='geometric': accepted a finite number > 0 and <= 1")
        object.__setattr__(spec, "p", check_finite("p", spec.p, low=0.0, low_open=True, high=1.0))

    def from_match(self, m: re.Match[str]) -> "DelaySpec":
        return DelaySpec("geometric", p=float(m.group(1)))

    def text(self, spec: "DelaySpec") -> str:
        return f"geometric({spec.p!r})"

    def max_steps(self, spec: "DelaySpec") -> int | None:
        return 0 if spec.p == 1.0 else None

    def mean(self, spec: "DelaySpec") -> float:
        assert spec.p is not None
        return (1.0 - spec.p) / spec.p

    def draw(self, spec: "DelaySpec", rng: np.random.Generator, dims: tuple[int, ...]) -> np.ndarray:
        return rng.geometric(spec.p, size=dims).astype(np.int64) - 1


class UniformDelay(DelayKind):
    """Integers low <= d <= high, each equally likely."""

    name = "uniform"
    parameters = ("low", "high")
    pattern = re.compile(rf"uniform\s*\(\s*({_INT})\s*,\s*({_INT})\s*\)", re.IGNORECASE)

    def check(self, spec: "DelaySpec") -> None:
        check_int("low", spec.low, 0)
        check_int("high", spec.high, 0)
        assert spec.low is not None and spec.high is not None
        if spec.high < spec.low:
            raise ConfigError(f"high={spec.high!r} < low={spec.low!r}: accepted low <= high")
        object.__setattr__(spec, "low", int(spec.low))
        object.__setattr__(spec, "high", int(spec.high))

    def from_match(self, m: re.Match[str]) -> "DelaySpec":
        return DelaySpec("uniform", low=int(m.group(1)), high=int(m.group(2)))

    def text(self, spec: "DelaySpec") -> str:
        return f"uniform({spec.low}, {spec.high})"

    def max_steps(self, spec: "DelaySpec") -> int | None:
        return spec.high

    def min_steps(self, spec: "DelaySpec") -> int:
        assert spec.low is not None
        return spec.low

    def mean(self, spec: "DelaySpec") -> float:
        assert spec.low is not None and spec.high is not None
        return (spec.low + spec.high) / 2.0

    def is_point_mass(self, spec: "DelaySpec") -> bool:
        return spec.low == spec.high

    def draw(self, spec: "DelaySpec", rng: np.random.Generator, dims: tuple[int, ...]) -> np.ndarray:
        return rng.integers(spec.low, spec.high, size=dims, dtype=np.int64, endpoint=True)


_KINDS: dict[str, DelayKind] = {k.name: k for k in (FixedDelay(), GeometricDelay(), UniformDelay())}

DELAY_KINDS: tuple[str, ...] = tuple(_KINDS)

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
        law = self.law
        for name in ("p", "low", "high"):
            if name not in law.parameters and getattr(self, name) is not None:
                raise ConfigError(f"{name}={getattr(self, name)!r} with kind={self.kind!r}: accepted None")
        if self.kind != "fixed" and self.fixed_steps != 0:
            raise ConfigError(f"fixed_steps={self.fixed_steps!r} with kind={self.kind!r}: accepted 0")
        object.__setattr__(self, "fixed_steps", int(self.fixed_steps))
        law.check(self)
        for name in ("fixed_steps", "high"):
            if getattr(self, name) is not None and getattr(self, name) > MAX_DELAY_STEPS:
                raise ConfigError(f"{name}={getattr(self, name)!r}: accepted at most 2**62 steps "
                                  "(a run of T steps delivers nothing more than T steps late)")

    @property
    def law(self) -> DelayKind:
        """The :class:`DelayKind` of ``kind``."""
        return _KINDS[self.kind]

    def __str__(self) -> str:
        return self.law.text(self)

    @property
    def is_zero(self) -> bool:
        """Every draw is 0: ``0``, ``geometric(1)`` or ``uniform(0, 0)``."""
        return self.max_steps == 0

    @property
    def max_steps(self) -> int | None:
        """The largest delay that can be drawn (steps); None where unbounded (geometric
        with p < 1)."""
        return self.law.max_steps(self)

    @property
    def min_steps(self) -> int:
        """The smallest delay that can be drawn (steps): d, 0 (geometric) or a."""
        return self.law.min_steps(self)

    @property
    def mean(self) -> float:
        """E[d] in steps: d, (1 - p)/p, or (a + b)/2."""
        return self.law.mean(self)

    @property
    def is_point_mass(self) -> bool:
        """A single value has probability 1 (nothing is drawn)."""
        return self.law.is_point_mass(self)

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
        if self.is_point_mass:
            return np.full(dims, min(self.max_steps, top), dtype=np.int64)
        return np.minimum(self.law.draw(self, rng, dims), top)


def parse_delay(text: str) -> DelaySpec:
    """The :class:`DelaySpec` that ``text`` writes (module doc; white space tolerated).

    Raises:
        ConfigError: one line naming ``text`` and :data:`DELAY_FORMS`.
    """
    if not isinstance(text, str):
        raise ConfigError(f"delay {text!r}: accepted a text, one of {DELAY_FORMS}")
    body = text.strip()
    for law in _KINDS.values():
        m = law.pattern.fullmatch(body)
        if m is None:
            continue
        try:
            return law.from_match(m)
        except ConfigError as exc:
            raise ConfigError(f"delay {text!r}: {exc}; accepted forms: {DELAY_FORMS}") from None
    raise ConfigError(f"delay {text!r}: accepted forms: {DELAY_FORMS}")
