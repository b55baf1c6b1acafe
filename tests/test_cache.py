"""The start-up cache (wncs_mj.cache): the same bits as computing, keyed by every input,
off on request, and never an error when its folder cannot be used."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wncs_mj import cache


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    return tmp_path / "c"


def test_dlqr_from_the_cache_is_python_control_s_bit_for_bit(folder: Path) -> None:
    import control

    A = np.array([[1.0, 0.02], [0.3, 1.0]])
    B = np.array([[0.0], [0.02]])
    Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
    K0, P0, E0 = control.dlqr(A, B, Q, R)
    first = cache.dlqr(A, B, Q, R)
    assert len(list((folder / "dlqr").iterdir())) == 1
    second = cache.dlqr(A, B, Q, R)  # read back
    for got in (first, second):
        assert np.array_equal(got[0], K0) and np.array_equal(got[1], P0) and np.array_equal(got[2], E0)
    cache.dlqr(A, B, 2 * Q, R)  # another input, another entry
    assert len(list((folder / "dlqr").iterdir())) == 2


def test_a_corrupt_entry_is_recomputed_and_a_failure_is_not_stored(folder: Path) -> None:
    calls = []

    def compute() -> list[float]:
        calls.append(1)
        return [0.1, float("inf")]

    assert cache.cached_json("k", {"a": 1}, compute) == [0.1, float("inf")]
    (entry,) = (folder / "k").iterdir()
    entry.write_text("{ not json")
    assert cache.cached_json("k", {"a": 1}, compute) == [0.1, float("inf")] and len(calls) == 2
    assert json.loads(entry.read_text())["value"][0] == 0.1  # rewritten whole
    with pytest.raises(ZeroDivisionError):
        cache.cached_json("k", {"a": 2}, lambda: 1 / 0)
    assert len(list((folder / "k").iterdir())) == 1


def test_off_or_unwritable_only_computes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    assert cache.cache_root() is None and cache.cached_json("k", {}, lambda: 3) == 3
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "below"))  # a folder under a file: cannot exist
    assert cache.cached_json("k", {}, lambda: 4) == 4


def test_the_oracle_s_cached_error_model_runs_the_same_loop(folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    ev = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4, steps=60, seed=3)
    fresh = run_evaluation(prepare_evaluation(ev), progress=False)
    assert len(list((folder / "oracle_error_model").iterdir())) == 1
    from wncs_mj.koopman import error_model

    def no_fit(*args, **kwargs):
        raise AssertionError("fitted although the cache holds the fit")

    monkeypatch.setattr(error_model, "fit_error_model", no_fit)
    again = run_evaluation(prepare_evaluation(ev), progress=False)
    assert again.metrics["oracle"] == fresh.metrics["oracle"]
    assert np.array_equal(again.traces["oracle"].x_true, fresh.traces["oracle"].x_true)


def test_a_value_json_cannot_hold_is_returned_and_not_stored(folder: Path) -> None:
    assert cache.cached_json("k", {"b": 1}, lambda: {1, 2}) == {1, 2}
    assert not (folder / "k").exists() or not list((folder / "k").iterdir())
