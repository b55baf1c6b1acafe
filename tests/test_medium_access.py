"""Medium access (wncs_mj.wireless.link): ground truth for slotted ALOHA and CSMA against
Monte Carlo of the implementation, TDMA against the round-robin scheduler, and what a
collision or a deferral does to a loop's battery, AoI and trace."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.cli import main
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig
from wncs_mj.loop.multi_loop import MultiLoopConfig, parse_loops, prepare_multi_loop, run_multi_loop
from wncs_mj.wireless.link import (AccessDraws, AccessRequests, MediumAccessConfig, build_medium_access,
                                   draw_access, unique_earliest_probability)

Z = 3.89  # two-sided 99.99% normal quantile: a correct implementation fails 1 in 10^4 runs


def _requests(want: np.ndarray) -> AccessRequests:
    """(N, K) requests whose single-loop Lyapunov decision is exactly ``want``: the error
    bound forces a send (E = inf) where True; elsewhere E = 0 and sending does not pay
    (gain = beta - V + p_b p_SC < 0 at Q = 0, beta = 1, V = 10)."""
    shape = want.shape
    return AccessRequests(queue=np.zeros(shape), battery_j=np.ones(shape), aoi_prev=np.ones(shape),
                          error_if_skip=np.where(want, np.inf, 0.0), active=np.ones(shape, bool),
                          sc_power_w=1e-3, sensing_j=1e-5)


def _draws(rng: np.random.Generator, n: int, k: int, window: int) -> AccessDraws:
    shape = (n, 1, k)
    return AccessDraws(priority=np.zeros(shape), channel_u=rng.random(shape),
                       backoff=rng.integers(0, window, size=shape))


@pytest.mark.parametrize("loops,p,channels", [(4, 0.2, 1), (8, 0.1, 1), (6, 0.5, 1), (8, 0.3, 2)])
def test_slotted_aloha_delivers_k_p_one_minus_p_to_the_k_minus_1(loops: int, p: float, channels: int) -> None:
    rng = np.random.default_rng(11)
    n = 40_000
    want = rng.random((n, loops)) < p
    mac = build_medium_access(MediumAccessConfig(name="slotted-aloha", channels=channels), loops)
    out = mac.access(_requests(want), 0, _draws(rng, n, loops, 8))
    assert np.array_equal(out.sent, want)  # every loop that wants to send sends
    through = (out.sent & ~out.collided).sum(axis=1)
    q = p / channels  # a loop's chance to send on a given sub-channel
    expected = channels * loops * q * (1 - q) ** (loops - 1)
    half = Z * through.std(ddof=1) / math.sqrt(n)
    assert abs(through.mean() - expected) <= half, (through.mean(), expected, half)
    assert not out.deferred.any()


def test_the_csma_closed_form_is_the_enumerated_probability() -> None:
    for n, w in [(1, 4), (2, 3), (3, 4), (4, 2), (5, 3)]:
        unique = 0
        for draw in itertools.product(range(w), repeat=n):
            unique += draw.count(min(draw)) == 1
        assert unique_earliest_probability(n, w) == pytest.approx(unique / w ** n, abs=1e-12)
    assert unique_earliest_probability(0, 8) == 0.0


@pytest.mark.parametrize("contenders,window", [(2, 8), (4, 8), (8, 8), (16, 8), (5, 3)])
def test_csma_gives_the_unique_earliest_probability(contenders: int, window: int) -> None:
    rng = np.random.default_rng(7)
    n = 40_000
    want = np.ones((n, contenders), bool)
    mac = build_medium_access(MediumAccessConfig(name="csma", channels=1, backoff_window=window), contenders)
    out = mac.access(_requests(want), 0, _draws(rng, n, contenders, window))
    success = ((out.sent & ~out.collided).sum(axis=1) == 1)
    p = unique_earliest_probability(contenders, window)
    half = Z * math.sqrt(p * (1 - p) / n)
    assert abs(success.mean() - p) <= half, (success.mean(), p, half)
    # every contender either sent (won or collided) or deferred; a success leaves no collision
    assert np.array_equal(out.sent | out.deferred, want) and not (out.sent & out.deferred).any()
    assert not (out.collided[success]).any()
    assert np.all(out.sent.sum(axis=1)[~success] >= 2)


def test_tdma_equals_the_round_robin_scheduler_exactly() -> None:
    ev = EvaluationConfig(sims=4, steps=50, seed=2, outage=0.1, delta=0.02, battery_j=0.05)
    loops = parse_loops("cartpole:oracle*3,double_pendulum_tanh:oracle*2")
    for channels in (1, 2):
        rr = run_multi_loop(prepare_multi_loop(MultiLoopConfig(loops=loops, evaluation=ev, channels=channels,
                                                               scheduler="round-robin")), progress=False)
        td = run_multi_loop(prepare_multi_loop(MultiLoopConfig(loops=loops, evaluation=ev, channels=channels,
                                                               mac="tdma")), progress=False)
        assert np.array_equal(rr.grants, td.grants)
        assert rr.grants.any()
        for a, b in zip(rr.traces, td.traces):
            for key, val in a.as_dict().items():
                assert np.array_equal(val, b.as_dict()[key], equal_nan=True), key
        assert td.aggregate["collisions"] == 0 and td.aggregate["deferred_share"] == 0


@pytest.mark.parametrize("mac", ["slotted-aloha", "csma"])
def test_collisions_cost_the_battery_and_keep_the_aoi_deferrals_cost_nothing(mac: str) -> None:
    ev = EvaluationConfig(sims=3, steps=60, seed=4, outage=0.1, delta=0.02)
    cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*4"), evaluation=ev, channels=1, mac=mac,
                          backoff_window=2)
    r = run_multi_loop(prepare_multi_loop(cfg), progress=False)
    assert r.collided is not None and r.deferred is not None
    assert r.collided.any(), "the test proves nothing without a collision"
    for k, tr in enumerate(r.traces):
        col, dfr = r.collided[:, :, k], r.deferred[:, :, k]
        assert np.array_equal(tr.scheduled, r.grants[:, :, k])
        assert tr.scheduled[col].all() and not tr.sc_delivered[col].any()
        assert np.all(tr.sc_power_w[col] > 0)  # the sender's battery paid
        aoi_before = np.concatenate([np.ones((tr.sims, 1)), tr.aoi[:, :-1]], axis=1)
        assert np.array_equal(tr.aoi[col], aoi_before[col] + 1)  # no AoI reset
        assert not tr.scheduled[dfr].any() and np.all(tr.sc_power_w[dfr] == 0)
        assert np.array_equal(tr.aoi[dfr], aoi_before[dfr] + 1)
        ma = r.loops[k]["medium_access"]
        assert ma["collisions"] == col.sum()
        assert ma["collision_share"] == pytest.approx(col.sum() / tr.scheduled.sum())
    agg = r.aggregate
    assert agg["collisions"] == r.collided.sum()
    assert agg["deferred_share"] == pytest.approx(r.deferred.sum() / r.deferred.size)
    if mac == "slotted-aloha":
        assert agg["deferred_share"] == 0
    else:
        assert agg["deferred_share"] > 0


def test_access_draws_are_per_loop_streams() -> None:
    cfg = MediumAccessConfig(name="csma", channels=2)
    small = draw_access(cfg, 3, 4, 30, 2)
    big = draw_access(cfg, 3, 4, 30, 5)
    for a, b in zip(small, big):
        assert np.array_equal(a, b[:, :, :2])
    assert not np.array_equal(big.backoff[:, :, 0], big.backoff[:, :, 1])
    assert big.backoff.min() >= 0 and big.backoff.max() <= cfg.backoff_window - 1
    # the same draws for every random-access MAC (the comparison sees the same randomness)
    aloha = draw_access(MediumAccessConfig(name="slotted-aloha", channels=2), 3, 4, 30, 5)
    assert np.array_equal(aloha.channel_u, big.channel_u)


def test_a_joint_scheduler_only_serves_scheduled_access() -> None:
    with pytest.raises(ConfigError, match="only serves mac='scheduled'"):
        MultiLoopConfig(loops=parse_loops("cartpole:oracle"), mac="csma", scheduler="random")
    with pytest.raises(ConfigError, match="'token'"):
        MultiLoopConfig(loops=parse_loops("cartpole:oracle"), mac="token")
    with pytest.raises(ConfigError, match="backoff_window"):
        MultiLoopConfig(loops=parse_loops("cartpole:oracle"), mac="csma", backoff_window=0)


def test_cli_records_the_mac_and_refuses_a_bad_one(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.json"
    rc = main(["evaluate", "--loops", "cartpole:oracle*3", "--mac", "csma", "--backoff-window", "4",
               "--sims", "2", "--steps", "15", "--json", str(out), "--no-progress"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["config"]["mac"] == "csma" and d["config"]["backoff_window"] == 4
    assert {"collisions", "collision_share"} <= set(d["loops"]["0"]["medium_access"])
    assert "deferred_share" in d["aggregate"]
    capsys.readouterr()
    bad = tmp_path / "bad.json"
    rc = main(["evaluate", "--loops", "cartpole:oracle", "--mac", "fdma", "--sims", "2", "--steps", "5",
               "--json", str(bad), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "fdma" in err and not bad.exists()
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--mac", "csma", "--sims", "2",
               "--steps", "5", "--no-progress"])
    assert rc == 2 and "--loops" in capsys.readouterr().err


def test_the_decide_alone_group_is_read_from_the_link_registry() -> None:
    """The experiment's decide-alone MACs are the link's random-access classes, no list kept twice."""
    from wncs_apps.eval.experiments import medium_access as ma
    from wncs_mj.wireless.link import MEDIUM_ACCESS, RANDOM_ACCESS, MediumAccessConfig, build_medium_access

    contenders = tuple(n for n in MEDIUM_ACCESS
                       if build_medium_access(MediumAccessConfig(name=n, channels=1), 3).random_access)
    assert RANDOM_ACCESS == contenders == ("slotted-aloha", "csma")
    assert ma.DECIDE_ALONE == RANDOM_ACCESS


def test_a_backoff_window_with_a_mac_that_has_none_is_refused(capsys) -> None:
    from wncs_apps.cli import main
    from wncs_mj.wireless.link import BACKOFF_ACCESS

    assert BACKOFF_ACCESS == ("csma",)
    rc = main(["evaluate", "--loops", "cartpole:oracle*2", "--mac", "tdma", "--backoff-window", "4",
               "--sims", "2", "--steps", "5", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "--backoff-window 4 with --mac tdma" in err
