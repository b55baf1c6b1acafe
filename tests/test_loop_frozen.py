"""Frozen simulations cost nothing, and plans computed once per piece of news.

The captured digests below were computed with the loop as it was before frozen
simulations stopped being re-observed every step (commit c475a8d, this machine's numpy,
torch and MuJoCo): sha256 over every trace field, in ``Trace`` field order, of the
shipped checkpoints' runs in which most simulations diverge early. The learned methods'
two were re-captured when the cubic pendulum's error models were refitted under the loop's
``--clip range`` (they had been fitted on the monotone branch), on a loop whose oracle
digest, which no error-model file touches, stayed the same.

Those runs are of the cubic pendulum, whose ``u**3`` numpy computes with SVML on an
AVX512 machine and with the C library elsewhere, and they go through BLAS (OpenBLAS under
numpy, MKL inside torch), which picks its kernels by CPU vendor too
(:func:`wncs_mj.numerics.machine_kind`), so each digest is kept per machine kind: the
``avx512-intel`` ones are the captures above; the ``no-avx512-amd`` ones were captured on an
AMD EPYC (AVX2) machine on 2026-12-22 with the loop the avx512 digests had last passed on;
the ``avx512-amd`` ones on an AMD EPYC with AVX512 on 2026-12-25, at the commit the other
two pass on (the same digests from numpy 2.0.2 to 2.4.6 and at the commit of the learned
captures; forcing OpenBLAS's SkylakeX kernels and MKL's Intel path there gives the
``avx512-intel`` digests, which shows the vendor is the whole difference). A kind with no
capture skips, naming itself.

All three were re-captured on the ``avx512-amd`` machine on 2026-12-25 when a
simulation's bits stopped depending on its batch (the networks evaluate at least
``MIN_BATCH_ROWS`` rows; the error model's polynomial is summed column by column instead
of by BLAS's matrix-vector kernel): the ``avx512-intel`` and ``no-avx512-amd`` captures
were of the loop before that, so those kinds skip until captured again there.
"""

from __future__ import annotations

import hashlib
import json
import warnings

import numpy as np
import pytest

pytest.importorskip("torch")

from wncs_mj.errors import ConfigError  # noqa: E402
from wncs_mj.loop import EvaluationConfig, merge_results, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.loop.metrics import compute_metrics, per_simulation, summed_steps  # noqa: E402
from wncs_mj.loop import trace as trace_module  # noqa: E402
from wncs_mj.loop.trace import TRACE_FIELDS, Trace, storage_steps  # noqa: E402
from wncs_mj.numerics import machine_kind  # noqa: E402

AMD = "avx512-amd"

CAPTURED: dict[str, tuple[dict, str, dict[str, str]]] = {
    # name: (config, method, {machine kind: digest}) -- every proposed simulation diverges by step ~30
    "default_all_proposed": (dict(sims=12, steps=120), "proposed", {AMD: "9cc5512807d0c3c825e6e618"}),
    "default_all_oracle": (dict(sims=12, steps=120), "oracle", {AMD: "33e01d3b69ea0f408cb5b3ff"}),
    # SC and CA delays, 7 of 8 diverge
    "delays_div_dkuc": (dict(sims=8, steps=100, sc_delay_steps="2", ca_delay_steps="1"), "dkuc",
                        {AMD: "9e653ee139f17cf4e79191d0"}),
}


def trace_digest(tr: Trace) -> str:
    """sha256 over the per-field sha256 prefixes of every trace array (field order), all
    T steps written out (:meth:`Trace.padded`)."""
    tr = tr.padded()
    parts = [hashlib.sha256(np.ascontiguousarray(getattr(tr, name)).tobytes()).hexdigest()[:16]
             for name in TRACE_FIELDS]
    return hashlib.sha256("".join(parts).encode()).hexdigest()[:24]


@pytest.mark.parametrize("name", sorted(CAPTURED))
def test_many_early_divergences_leave_the_live_traces_bit_identical(name: str) -> None:
    kw, method, digests = CAPTURED[name]
    kind = machine_kind()
    if kind not in digests:
        pytest.skip(f"no digest captured on a {kind!r} machine (captured: {', '.join(digests)})")
    digest = digests[kind]
    res = run_evaluation(prepare_evaluation(EvaluationConfig(methods=(method,), **kw)), progress=False)
    tr = res.traces[method]
    assert (tr.diverged_at >= 0).sum() >= kw["sims"] // 2  # the case under test: many frozen
    assert trace_digest(tr) == digest


def test_all_frozen_blocks_are_skipped_with_every_block_reported() -> None:
    cfg = EvaluationConfig(methods=("proposed",), sims=6, steps=90)
    blocks: list[tuple[int, int, dict]] = []
    res = run_evaluation(prepare_evaluation(cfg), progress=False, block_steps=7,
                         on_block=lambda m, a, b, arr: blocks.append((a, b, arr)))
    tr = res.traces["proposed"]
    assert (tr.diverged_at >= 0).all() and tr.diverged_at.max() < 60  # frozen well before the end
    assert [(a, b) for a, b, _ in blocks] == [(a, min(a + 7, 90)) for a in range(0, 90, 7)]
    for key in ("cost", "u_applied", "sc_delay", "scheduled"):
        joined = np.concatenate([arr[key] for _, _, arr in blocks], axis=1)
        want = tr.slice_steps(0, 90)[key]
        assert np.array_equal(joined, want, equal_nan=joined.dtype.kind == "f")
    last = int(tr.diverged_at.max())  # every simulation frozen from here: nothing more stored
    assert (tr.stored_steps, tr.steps, tr.horizon_steps, tr.cost.shape[1]) == (last, 90, 90, last)
    tr = tr.padded()
    assert np.isnan(tr.cost[:, last:]).all() and (tr.sc_delay[:, last:] == -1).all()
    held = tr.x_true[:, last:]
    assert np.array_equal(held, np.broadcast_to(held[:, :1], held.shape), equal_nan=True)


def _runs(replan: str, **kw) -> dict[str, Trace]:
    cfg = EvaluationConfig(methods=("proposed", "dkac", "dkuc"), replan=replan, clip="monotone", **kw)
    res = run_evaluation(prepare_evaluation(cfg), progress=False)
    assert res.settings["replan"] == replan
    return res.traces


def test_on_news_is_every_step_exactly_under_perfect_comms() -> None:
    a, b = _runs("every-step", sims=6, steps=60, perfect_comms=True), _runs("on-news", sims=6, steps=60,
                                                                          perfect_comms=True)
    for m in a:
        assert trace_digest(a[m]) == trace_digest(b[m]), m


def test_on_news_is_every_step_exactly_over_a_lossy_link() -> None:
    # outage 0.2: SC losses desynchronise the deliveries, so news reaches some rows only and
    # those replan as a smaller batch; a row's bits do not depend on its batch
    # (MIN_BATCH_ROWS), so the traces are every-step's bit for bit (they departed by float32
    # rounding, ~2e-4 in u, before the networks padded batches of 1 to 3 rows)
    a, b = _runs("every-step", sims=12, steps=150, outage=0.2), _runs("on-news", sims=12, steps=150, outage=0.2)
    for m in a:
        assert trace_digest(a[m]) == trace_digest(b[m]), m


def test_on_news_replans_only_the_simulations_with_news(monkeypatch: pytest.MonkeyPatch) -> None:
    from wncs_mj.koopman.lqr import LatentLQR

    rows: dict[str, int] = {}
    real = LatentLQR.act_step

    def counting(self, z):
        rows[mode] = rows.get(mode, 0) + int(z.shape[0])
        return real(self, z)

    monkeypatch.setattr(LatentLQR, "act_step", counting)
    for mode in ("every-step", "on-news"):
        cfg = EvaluationConfig(methods=("proposed",), replan=mode, clip="monotone", sims=20, steps=80,
                               outage=0.2)
        run_evaluation(prepare_evaluation(cfg), progress=False)
    assert rows["on-news"] < 0.6 * rows["every-step"], rows  # 3355 against 7000 here


def test_replan_rejects_an_unknown_mode() -> None:
    with pytest.raises(ConfigError, match="replan='sometimes': accepted are every-step, on-news"):
        EvaluationConfig(replan="sometimes")


@pytest.mark.parametrize("horizon", [9, 128, 129, 1000, 3001])
def test_summed_steps_give_numpys_full_row_sums(horizon: int) -> None:
    rng = np.random.default_rng(horizon)
    for stored in sorted({0, 1, 7, 8, 9, 17, 120, 121, 500, horizon // 2, horizon - 1} & set(range(horizon))):
        full = np.zeros((5, horizon))
        full[:, :stored] = rng.random((5, stored)) * 10.0 ** rng.uniform(-3, 3, (5, stored))
        cut = np.ascontiguousarray(full[:, :summed_steps(stored, horizon)])
        assert np.array_equal(full.sum(axis=1), cut.sum(axis=1)), stored
        nan_full, nan_cut = np.where(full == 0, np.nan, full), np.where(cut == 0, np.nan, cut)
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for f in (np.nanmean, np.nanvar):
                assert np.array_equal(f(nan_full, axis=1), f(nan_cut, axis=1), equal_nan=True), (stored, f)


def test_an_all_frozen_run_stores_its_steps_only_with_the_metrics_of_all_t() -> None:
    cfg = EvaluationConfig(methods=("proposed",), sims=6, steps=300)
    res = run_evaluation(prepare_evaluation(cfg), progress=False)
    tr = res.traces["proposed"]
    assert (tr.diverged_at >= 0).all() and tr.stored_steps == tr.diverged_at.max() < 100 and tr.steps == 300
    full, true_cost = tr.padded(), res.true_cost["proposed"]
    true_full = np.concatenate([true_cost, np.full((6, 300 - tr.stored_steps), np.nan)], axis=1)
    want = compute_metrics(full, cfg.lam, true_full, res.stabilised["proposed"], target=res.target_state,
                           clip_bounds=res.clip_bounds)
    got = res.metrics["proposed"]
    assert got.keys() == want.keys()
    for k in want:
        assert np.array_equal(got[k], want[k], equal_nan=True), (k, got[k], want[k])
    assert json.dumps(per_simulation(tr, cfg.lam)) == json.dumps(per_simulation(full, cfg.lam))  # NaN-aware
    # blocks that store different numbers of steps merge into the metrics of all T
    blocks = [run_evaluation(prepare_evaluation(cfg, sim_range=r), progress=False) for r in ((0, 2), (2, 6))]
    assert len({b.traces["proposed"].stored_steps for b in blocks}) == 2
    merged = merge_results(blocks)
    whole = Trace.concatenate([b.traces["proposed"].padded() for b in blocks])
    true_whole = np.concatenate([np.pad(b.true_cost["proposed"], ((0, 0), (0, 300 - b.traces["proposed"].stored_steps)),
                                        constant_values=np.nan) for b in blocks])
    want = compute_metrics(whole, cfg.lam, true_whole, np.concatenate([b.stabilised["proposed"] for b in blocks]),
                           target=res.target_state, clip_bounds=res.clip_bounds)
    for k in want:
        assert np.array_equal(merged.metrics["proposed"][k], want[k], equal_nan=True), k


def test_the_growing_trace_stores_the_same_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = EvaluationConfig(methods=("proposed",), sims=5, steps=40, clip="monotone")
    want = run_evaluation(prepare_evaluation(cfg), progress=False).traces["proposed"]
    monkeypatch.setattr(trace_module, "TRACE_FIRST_STEPS", 3)
    monkeypatch.setattr(trace_module, "TRACE_GROWTH", 2)
    assert [storage_steps(40)] + [storage_steps(40, s) for s in (3, 6, 12)] == [3, 6, 12, 40]
    got = run_evaluation(prepare_evaluation(cfg), progress=False).traces["proposed"]
    assert (got.stored_steps, want.stored_steps) == (40, 40)
    assert trace_digest(got) == trace_digest(want)


def test_a_run_diverged_from_the_start_stores_no_step() -> None:
    cfg = EvaluationConfig(methods=("oracle",), sims=3, steps=50)
    setup = prepare_evaluation(cfg)
    setup.randomness.x_init[:] = 1e9  # beyond the divergence bound before the first step
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no mean of an empty slice
        res = run_evaluation(setup, progress=False)
    tr = res.traces["oracle"]
    assert (tr.stored_steps, tr.steps, tr.diverged_at.tolist()) == (0, 50, [0, 0, 0])
    full = tr.padded()
    want = compute_metrics(full, cfg.lam, np.full((3, 50), np.nan), res.stabilised["oracle"],
                           target=res.target_state, clip_bounds=res.clip_bounds)
    for k, v in want.items():
        assert np.array_equal(res.metrics["oracle"][k], v, equal_nan=True), k
