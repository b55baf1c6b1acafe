"""Frozen simulations cost nothing, and plans computed once per piece of news.

The captured digests below were computed with the loop as it was before frozen
simulations stopped being re-observed every step (commit c475a8d, this machine's numpy,
torch and MuJoCo): sha256 over every trace field, in ``Trace`` field order, of the
shipped checkpoints' runs in which most simulations diverge early. The learned methods'
two were re-captured when the cubic pendulum's error models were refitted under the loop's
``--clip range`` (they had been fitted on the monotone branch), on a loop whose oracle
digest, which no error-model file touches, stayed the same.

Those runs are of the cubic pendulum, whose ``u**3`` numpy computes with SVML on an
AVX512 machine and with the C library elsewhere (:mod:`wncs_mj.numerics`), so each digest
is kept per machine kind: the ``avx512`` ones are the captures above, the ``no-avx512``
ones were captured on an AMD EPYC (AVX2) machine on 2026-12-22 with the loop the avx512
digests had last passed on (no loop change since). A kind with no capture skips, naming
itself.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

pytest.importorskip("torch")

from wncs_mj.errors import ConfigError  # noqa: E402
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.loop.trace import Trace  # noqa: E402
from wncs_mj.numerics import AVX512_KIND, BASELINE_KIND, float64_ufunc_kind  # noqa: E402

CAPTURED: dict[str, tuple[dict, str, dict[str, str]]] = {
    # name: (config, method, {machine kind: digest}) -- every proposed simulation diverges by step ~30
    "default_all_proposed": (dict(sims=12, steps=120), "proposed",
                             {AVX512_KIND: "fc34360ca17e53b5b67da802", BASELINE_KIND: "1de41f791544736827159c8a"}),
    "default_all_oracle": (dict(sims=12, steps=120), "oracle",
                           {AVX512_KIND: "d8a41410f255d5e61fc522a3", BASELINE_KIND: "b934756878a48ec289b5e0b2"}),
    # SC and CA delays, 7 of 8 diverge
    "delays_div_dkuc": (dict(sims=8, steps=100, sc_delay_steps="2", ca_delay_steps="1"), "dkuc",
                        {AVX512_KIND: "e4af7212180ba90979c2e649", BASELINE_KIND: "19bbed1c40db1f8c74ec9531"}),
}


def trace_digest(tr: Trace) -> str:
    """sha256 over the per-field sha256 prefixes of every trace array (field order)."""
    parts = [hashlib.sha256(np.ascontiguousarray(getattr(tr, f.name)).tobytes()).hexdigest()[:16]
             for f in dataclasses.fields(Trace)]
    return hashlib.sha256("".join(parts).encode()).hexdigest()[:24]


@pytest.mark.parametrize("name", sorted(CAPTURED))
def test_many_early_divergences_leave_the_live_traces_bit_identical(name: str) -> None:
    kw, method, digests = CAPTURED[name]
    kind = float64_ufunc_kind()
    if kind not in digests:
        pytest.skip(f"no digest captured on a {kind!r} machine (captured: {', '.join(digests)})")
    digest = digests[kind]
    res = run_evaluation(prepare_evaluation(EvaluationConfig(methods=(method,), **kw)), progress=False)
    tr = res.traces[method]
    assert (tr.diverged_at >= 0).sum() >= kw["sims"] // 2  # the case under test: many frozen
    assert trace_digest(tr) == digest


def test_all_frozen_blocks_are_recorded_in_bulk_with_every_block_reported() -> None:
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
    last = int(tr.diverged_at.max())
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


def test_on_news_departs_from_every_step_by_rounding_only() -> None:
    # outage 0.2: SC losses desynchronise the deliveries, so news reaches some rows only
    a, b = _runs("every-step", sims=12, steps=150, outage=0.2), _runs("on-news", sims=12, steps=150, outage=0.2)
    for m in a:
        assert (a[m].diverged_at == b[m].diverged_at).all(), m
        du = np.nanmax(np.abs(a[m].u_applied - b[m].u_applied))
        assert du < 1e-2, (m, du)  # float32 rounding grown through the closed loop (~2e-4 here)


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
