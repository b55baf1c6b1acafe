"""Packet delays: the text forms, their round trip, refusals, and the sampled laws against
their closed forms (fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from wncs_mj.errors import ConfigError
from wncs_mj.wireless import DELAY_FORMS, DelaySpec, parse_delay


@pytest.mark.parametrize(("text", "spec", "canonical"), [
    ("0", DelaySpec(), "0"),
    (" 3 ", DelaySpec("fixed", fixed_steps=3), "3"),
    ("geometric(0.3)", DelaySpec("geometric", p=0.3), "geometric(0.3)"),
    ("  Geometric ( 1 ) ", DelaySpec("geometric", p=1.0), "geometric(1.0)"),
    ("geometric(2.5e-3)", DelaySpec("geometric", p=0.0025), "geometric(0.0025)"),
    ("uniform(2, 5)", DelaySpec("uniform", low=2, high=5), "uniform(2, 5)"),
    ("uniform( 0 ,0 )", DelaySpec("uniform", low=0, high=0), "uniform(0, 0)"),
])
def test_parse_and_round_trip(text: str, spec: DelaySpec, canonical: str) -> None:
    got = parse_delay(text)
    assert got == spec and str(got) == canonical and parse_delay(str(got)) == got


def test_round_trip_of_random_specs() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        lo = int(rng.integers(0, 50))
        for spec in (DelaySpec("fixed", fixed_steps=lo), DelaySpec("geometric", p=float(rng.uniform(1e-9, 1))),
                     DelaySpec("uniform", low=lo, high=lo + int(rng.integers(0, 9)))):
            assert parse_delay(str(spec)) == spec


@pytest.mark.parametrize("text", [
    "", "  ", "-1", "1.5", "+", "3 steps", "geometric(0)", "geometric(1.5)", "geometric(-0.1)", "geometric()",
    "geometric(nan)", "geometric(inf)", "geometric(0.3", "geometric(0.3) x", "uniform(3, 2)", "uniform(-1, 2)",
    "uniform(1.5, 2)", "uniform(1)", "uniform(1, 2, 3)", "poisson(2)",
])
def test_bad_text_is_refused_in_one_line(text: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_delay(text)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"delay {text!r}: ") and DELAY_FORMS in msg


def test_bad_values_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"delay 'geometric\(1.5\)': p=1.5: accepted a finite number > 0.0 and <= 1.0"):
        parse_delay("geometric(1.5)")
    with pytest.raises(ConfigError, match=r"delay 'uniform\(3, 2\)': high=2 < low=3: accepted low <= high"):
        parse_delay("uniform(3, 2)")
    with pytest.raises(ConfigError, match="not a text|accepted a text"):
        parse_delay(3)  # type: ignore[arg-type]
    for kw, match in [(dict(kind="poisson"), "kind='poisson': accepted are fixed, geometric, uniform"),
                      (dict(fixed_steps=-1), "fixed_steps=-1: accepted an integer >= 0"),
                      (dict(fixed_steps=True), "fixed_steps=True"),
                      (dict(p=0.5), "p=0.5 with kind='fixed': accepted None"),
                      (dict(kind="geometric"), "p=None with kind='geometric'"),
                      (dict(kind="geometric", p=0.5, fixed_steps=2), "fixed_steps=2 with kind='geometric': accepted 0"),
                      (dict(kind="uniform", low=1), "high=None: accepted an integer >= 0"),
                      (dict(kind="uniform", low=1, high=2, p=0.1), "p=0.1 with kind='uniform'")]:
        with pytest.raises(ConfigError, match=match) as info:
            DelaySpec(**kw)
        assert "\n" not in str(info.value)


def test_properties() -> None:
    assert DelaySpec().is_zero and DelaySpec().max_steps == 0 and DelaySpec().mean == 0.0
    assert parse_delay("4").max_steps == 4 and not parse_delay("4").is_zero
    g = parse_delay("geometric(0.25)")
    assert g.max_steps is None and not g.is_zero and g.mean == 3.0
    assert parse_delay("geometric(1)").is_zero and parse_delay("uniform(0, 0)").is_zero
    u = parse_delay("uniform(2, 7)")
    assert u.max_steps == 7 and u.mean == 4.5 and not u.is_zero


def test_point_masses_are_exact_and_draw_nothing() -> None:
    for text, value in [("0", 0), ("5", 5), ("geometric(1)", 0), ("uniform(3, 3)", 3)]:
        rng = np.random.default_rng(1)
        before = rng.bit_generator.state
        d = parse_delay(text).sample(rng, (4, 3))
        assert d.dtype == np.int64 and d.shape == (4, 3) and np.all(d == value)
        assert rng.bit_generator.state == before
    assert parse_delay("2").sample(np.random.default_rng(0), 5).shape == (5,)
    assert parse_delay("uniform(1, 4)").sample(np.random.default_rng(0), (0, 2)).shape == (0, 2)


def test_geometric_law() -> None:
    n = 200_000
    for p in (0.05, 0.3, 0.9):
        d = parse_delay(f"geometric({p})").sample(np.random.default_rng(2), n)
        assert d.dtype == np.int64 and d.min() == 0
        mean, var = (1 - p) / p, (1 - p) / p**2
        assert abs(d.mean() - mean) < 5 * np.sqrt(var / n)
        # chi-square over k = 0 .. kmax - 1 and the tail k >= kmax, P(k) = (1 - p)^k p
        kmax = int(np.searchsorted(np.cumsum((1 - p) ** np.arange(10_000) * p), 0.99))
        k = np.arange(kmax)
        expected = np.append((1 - p) ** k * p, (1 - p) ** kmax) * n
        observed = np.append(np.bincount(d, minlength=kmax)[:kmax], np.sum(d >= kmax))
        assert stats.chisquare(observed, expected).pvalue > 1e-3, p


def test_uniform_law() -> None:
    n = 120_000
    d = parse_delay("uniform(2, 7)").sample(np.random.default_rng(3), (n // 4, 4))
    assert d.dtype == np.int64 and d.min() == 2 and d.max() == 7
    observed = np.bincount(d.ravel(), minlength=8)[2:]
    assert observed.size == 6 and stats.chisquare(observed).pvalue > 1e-3
    assert abs(d.mean() - 4.5) < 5 * np.sqrt((6**2 - 1) / 12 / n)


def test_same_seed_same_draws() -> None:
    for text in ("geometric(0.4)", "uniform(0, 9)"):
        spec = parse_delay(text)
        a = spec.sample(np.random.default_rng(7), (3, 50))
        b = spec.sample(np.random.default_rng(7), (3, 50))
        c = spec.sample(np.random.default_rng(8), (3, 50))
        assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_sample_refuses_bad_arguments() -> None:
    spec = parse_delay("uniform(0, 3)")
    with pytest.raises(ConfigError, match="rng=.*accepted a numpy.random.Generator"):
        spec.sample(np.random.RandomState(0), 3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"shape\[1\]=-2: accepted an integer >= 0"):
        spec.sample(np.random.default_rng(0), (3, -2))
    with pytest.raises(ConfigError, match=r"shape=\[3\]: accepted an int >= 0 or a tuple"):
        spec.sample(np.random.default_rng(0), [3])  # type: ignore[arg-type]


def test_a_ca_delay_that_drops_every_command_is_refused() -> None:
    from wncs_mj.loop import EvaluationConfig

    assert [parse_delay(t).min_steps for t in ("3", "geometric(0.5)", "uniform(2, 7)")] == [3, 0, 2]
    for text in ("10", "uniform(10, 12)"):
        with pytest.raises(ConfigError, match=rf"ca_delay_steps='{text.replace('(', '[(]').replace(')', '[)]')}"
                                              r"' with nc=10: every command packet would be delayed"):
            EvaluationConfig(nc=10, ca_delay_steps=text.replace(",", ", ") if "," in text else text)
    EvaluationConfig(nc=10, ca_delay_steps="9")  # the last plan entry still arrives
    EvaluationConfig(nc=10, ca_delay_steps="geometric(0.01)")  # some packets arrive in time
