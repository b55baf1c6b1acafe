"""The batched closed loop: stabilisation, wireless recursions, determinism, divergence."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from wncs_mj.control.oracle import OracleController
from wncs_mj.errors import ConfigError
from wncs_mj.koopman.error_model import PredictionErrorModel
from wncs_mj.loop import (
    METRIC_KEYS,
    TRACE_FIELDS,
    EvaluationConfig,
    Trace,
    compute_metrics,
    draw_randomness,
    link_setup,
    prepare_evaluation,
    run_evaluation,
)
from wncs_mj.plants import load_plant, registered_plants
from wncs_mj.wireless import LyapunovScheduler, SchedulerConfig

# The loop-mechanics tests use the oracle with the monotone clip: under the default range
# clip the oracle does not stabilise the cubic pendulum (its LQR saturates into the fold).
SMALL = dict(methods=("oracle",), sims=8, steps=200, clip="monotone")


def _run(plant: str = "double_pendulum_cubic", **kw):
    cfg = EvaluationConfig(plant=plant, **{**SMALL, **kw})
    return cfg, run_evaluation(prepare_evaluation(cfg), progress=False)


@pytest.mark.parametrize("name", sorted(registered_plants()))
def test_perfect_comms_stabilises_every_plant(name: str) -> None:
    cfg, res = _run(name, perfect_comms=True)
    tr, m = res.traces["oracle"], res.metrics["oracle"]
    assert m["stabilised_fraction"] == 1.0 and m["diverged"] == 0
    assert tr.scheduled.all() and tr.sc_delivered.all() and tr.ca_delivered.all()
    np.testing.assert_array_equal(tr.aoi, 1.0)
    np.testing.assert_array_equal(tr.x_tilde, tr.x_true[:, :-1])  # belief = truth every step
    assert np.all(tr.error_true == 0)
    assert m["sc_scheduled"] == cfg.steps and m["ca_failures"] == 0
    # the total cost adds lambda per step when every step transmits
    assert m["total_cost"] == pytest.approx(m["control_cost"] + cfg.lam)


def test_wireless_recursions_hold_in_the_trace() -> None:
    # a loose outage threshold makes SC and CA failures frequent
    cfg, res = _run(outage=0.2, V=3.0, recharge_steps=37, sensing_j=1e-3, battery_j=0.05)
    tr = res.traces["oracle"]
    p_sc = res.links.sc_power_w
    assert np.all(tr.diverged_at == -1)
    sched, deliv = tr.scheduled, tr.sc_delivered
    assert deliv.sum() > 0 and (sched & ~deliv).sum() > 0 and (~tr.ca_delivered).sum() > 0
    assert not np.any(deliv & ~sched)
    # AoI: beta_t = 1 + (1 - d_t) beta_{t-1}, beta_{-1} = 1
    prev = np.concatenate([np.ones((cfg.sims, 1)), tr.aoi[:, :-1]], axis=1)
    np.testing.assert_array_equal(tr.aoi, np.where(deliv, 1.0, prev + 1.0))
    # battery: [p_b - a p_SC - p_s]^+, refilled every T' steps
    expect = np.maximum(tr.battery_j[:, :-1] - sched * p_sc - cfg.sensing_j, 0.0)
    refill = (np.arange(1, cfg.steps + 1) % cfg.recharge_steps) == 0
    expect[:, refill] = cfg.battery_j
    np.testing.assert_allclose(tr.battery_j[:, 1:], expect, rtol=0, atol=1e-15)
    assert tr.battery_j[:, 36].min() < cfg.battery_j and np.all(tr.battery_j[:, 37] == cfg.battery_j)
    # virtual queue: Q_{t+1} = max(Q_t - Gamma_t, 0) + a_t
    np.testing.assert_allclose(tr.queue[:, 1:], np.maximum(tr.queue[:, :-1] - tr.gamma, 0) + sched)
    # the scheduler's decision, recomputed from the recorded state
    sch = LyapunovScheduler(SchedulerConfig(V=cfg.V, delta=cfg.delta))
    for t in range(cfg.steps):
        d = sch.schedule(tr.queue[:, t], tr.battery_j[:, t], prev[:, t], p_sc, cfg.sensing_j,
                         tr.error_estimate[:, t])
        np.testing.assert_array_equal(d.a, sched[:, t])
    # the links succeed exactly when p |h|^2 reaches gamma0 N0 W L with the drawn fading
    plant = load_plant(cfg.plant)
    links, channel = link_setup(cfg)
    rnd = draw_randomness(cfg, plant, channel)
    np.testing.assert_array_equal(deliv, sched & (p_sc * rnd.sc_gain >= links.reference_power_w))
    np.testing.assert_array_equal(tr.ca_delivered, links.ca_power_w * rnd.ca_gain >= links.reference_power_w)
    np.testing.assert_array_equal(tr.x_true[:, 0], rnd.x_init)
    # belief: exact where delivered; J_t on (x_tilde, u_applied)
    assert np.all(tr.error_true[deliv] == 0) and np.all(tr.error_true[:, 0] == 0)  # reset = truth
    assert np.all(tr.error_true[:, 1:][~deliv[:, 1:]] > 0)  # predictions are never exact (noise)
    np.testing.assert_allclose(tr.cost, plant.stage_cost(tr.x_tilde, tr.u_applied))
    np.testing.assert_allclose(tr.sc_power_w, sched * p_sc)


def test_outage_rate_of_the_links_matches_the_threshold() -> None:
    cfg, res = _run(outage=0.1, sims=16, steps=400)
    tr = res.traces["oracle"]
    rate = 1.0 - tr.ca_delivered.mean()
    n = tr.ca_delivered.size
    assert abs(rate - 0.1) < 4 * np.sqrt(0.1 * 0.9 / n)


@pytest.mark.parametrize("policy", ["cache", "b1", "b2"])
def test_forced_ca_failures_apply_the_actuator_policy(policy: str) -> None:
    k, start, nc = 14, 50, 10
    cfg, res = _run(perfect_comms=True, force_ca_failures=k, actuator=policy, nc=nc, steps=120)
    tr = res.traces["oracle"]
    window = np.zeros(cfg.steps, bool)
    window[start:start + k] = True
    np.testing.assert_array_equal(tr.ca_delivered, ~window[None, :].repeat(cfg.sims, 0))
    got = tr.u_applied[:, start:start + k]
    if policy == "cache":
        ctrl = OracleController(load_plant(cfg.plant))
        ctrl.reset(tr.x_tilde[:, start - 1])
        plan = ctrl.plan(nc)  # what was sent at t' = start - 1
        np.testing.assert_allclose(got[:, : nc - 1], plan[:, 1:], atol=1e-12)
        np.testing.assert_array_equal(got[:, nc - 1:], 0.0)  # t - t' >= N_c: nothing cached
    elif policy == "b1":
        np.testing.assert_array_equal(got, 0.0)
    else:
        np.testing.assert_array_equal(got, np.repeat(tr.u_planned[:, start - 1:start], k, axis=1))
    # outside the window every command arrives and is applied
    np.testing.assert_array_equal(tr.u_applied[:, ~window], tr.u_planned[:, ~window])


def test_forced_failure_window_must_fit() -> None:
    with pytest.raises(ConfigError, match="force_ca_failures"):
        EvaluationConfig(steps=60, force_ca_failures=20)


def test_same_seed_same_trace_and_sims_do_not_depend_on_n() -> None:
    _, a = _run(outage=0.05, steps=120)
    _, b = _run(outage=0.05, steps=120)
    _, c = _run(outage=0.05, steps=120, sims=3)
    _, d = _run(outage=0.05, steps=120, seed=1)
    ta, tb, tc, td = (r.traces["oracle"] for r in (a, b, c, d))
    for f in TRACE_FIELDS:
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f), err_msg=f)
        np.testing.assert_allclose(getattr(ta, f)[:3], getattr(tc, f), rtol=0, atol=1e-12, err_msg=f)
    assert not np.array_equal(ta.x_true, td.x_true)
    assert a.metrics == b.metrics


def test_divergence_is_frozen_and_counted_not_crashed() -> None:
    cfg, res = _run(noise_std=0.05, steps=150)  # kicks far beyond what |h| <= 2/3 can catch
    tr, m = res.traces["oracle"], res.metrics["oracle"]
    div = tr.diverged_at >= 0
    assert div.sum() > 0 and m["diverged"] == div.sum()
    plant = load_plant(cfg.plant)
    for n in np.flatnonzero(div):
        t = tr.diverged_at[n]
        assert plant.is_diverged(tr.x_true[n, t]) and not plant.is_diverged(tr.x_true[n, t - 1])
        assert np.all(tr.x_true[n, t:] == tr.x_true[n, t])  # frozen
        assert np.all(np.isnan(tr.cost[n, t:])) and np.all(np.isfinite(tr.cost[n, :t]))
        assert not tr.scheduled[n, t:].any()
        assert np.all(tr.battery_j[n, t:] == tr.battery_j[n, t])
    assert m["stabilised_fraction"] <= 1 - div.mean()
    for key in ("total_cost", "control_cost", "true_cost"):
        assert np.isfinite(m[key])


class _NaNController(OracleController):
    """Breaks after a few steps: non-finite actions must freeze, not crash, the run."""

    def plan(self, horizon: int) -> np.ndarray:
        out = super().plan(horizon)
        self._calls = getattr(self, "_calls", 0) + 1
        if self._calls > 5:
            out[::2] = np.nan
        return out


def test_non_finite_actions_diverge_the_simulation() -> None:
    plant = load_plant("cartpole")
    ctrl = _NaNController(plant, PredictionErrorModel(degree=1, coefficients=(0.1, 0.001)))
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4, steps=30)
    res = run_evaluation(prepare_evaluation(cfg, controllers={"oracle": ctrl}, plant=plant), progress=False)
    tr = res.traces["oracle"]
    assert list(tr.diverged_at) == [6, -1, 6, -1]
    assert res.metrics["oracle"]["diverged"] == 2


def test_on_block_streams_contiguous_blocks() -> None:
    seen: list[tuple[str, int, int, dict]] = []
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=3, steps=55)
    res = run_evaluation(prepare_evaluation(cfg), on_block=lambda m, a, b, arr: seen.append((m, a, b, arr)),
                         block_steps=20, progress=False)
    assert [(m, a, b) for m, a, b, _ in seen] == [("oracle", 0, 20), ("oracle", 20, 40), ("oracle", 40, 55)]
    tr = res.traces["oracle"]
    for _, a, b, arr in seen:
        assert set(arr) == set(TRACE_FIELDS)
        assert arr["cost"].shape == (3, b - a) and arr["x_true"].shape == (3, b - a + 1, 4)
        np.testing.assert_array_equal(arr["cost"], tr.cost[:, a:b])


def test_json_schema() -> None:
    cfg, res = _run(plant="cartpole", sims=2, steps=20)
    doc = json.loads(json.dumps(res.to_json_dict()))
    assert set(doc) == {"schema_version", "config", "methods"}
    assert doc["config"]["dt"] == pytest.approx(0.02)
    for f in fields(EvaluationConfig):
        assert f.name in doc["config"], f.name
    assert doc["config"]["sc_power_w"] > 0
    assert set(doc["methods"]) == {"oracle"}
    assert set(doc["methods"]["oracle"]) == set(METRIC_KEYS)


def test_metrics_by_hand() -> None:
    n, T = 2, 4
    tr = Trace.empty(n, T, 1, 1)
    tr.x_true[:] = 0.0
    tr.cost[:] = [[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, np.nan, np.nan]]
    tr.scheduled[:] = [[True, False, True, False], [True, True, False, False]]
    tr.sc_delivered[:] = [[True, False, False, False], [True, True, False, False]]
    tr.ca_delivered[:] = [[True, True, False, True], [False, True, False, False]]
    tr.aoi[:] = [[1, 2, 3, 4], [1, 1, np.nan, np.nan]]
    tr.battery_j[:] = [[1, 0.9, 0.9, 0.8, 0.8], [1, 0.5, 0.2, 0.2, 0.2]]
    tr.diverged_at[:] = [-1, 2]
    true = np.ones((n, T))
    tr.tail_cost[:] = [0.0, 7.0]
    hold = compute_metrics(tr, lam=2.0, stage_cost_true=true, stabilised=np.array([True, True]))
    # hold: the diverged simulation pays 7 for each of its 2 missing steps, all over T = 4
    assert hold["control_cost"] == pytest.approx((10 / 4 + (10 + 2 * 7) / 4) / 2)
    assert hold["total_cost"] == pytest.approx(((10 + 2 * 2) / 4 + (10 + 14 + 2 * 2) / 4) / 2)
    assert hold["true_cost"] == pytest.approx((1.0 + (2 + 14) / 4) / 2)
    assert hold["sc_per_step"] == pytest.approx((2 / 4 + 2 / 2) / 2)  # rates: per step run
    m = compute_metrics(tr, lam=2.0, stage_cost_true=true, stabilised=np.array([True, True]),
                        divergence_cost="steps_run")
    assert m["total_cost"] == pytest.approx(((10 + 2 * 2) / 4 + (10 + 2 * 2) / 2) / 2)
    assert m["control_cost"] == pytest.approx((2.5 + 5.0) / 2)
    assert m["true_cost"] == pytest.approx(1.0)
    assert m["sc_scheduled"] == 2.0 and m["sc_delivered"] == 1.5
    assert m["ca_failures"] == pytest.approx((1 + 1) / 2)
    assert m["aoi_mean"] == pytest.approx((2.5 + 1.0) / 2)
    assert m["aoi_var"] == pytest.approx((1.25 + 0.0) / 2)
    assert m["peak_aoi_mean"] == 1.0  # deliveries at t = 0 (after beta_{-1} = 1) and t = 1
    assert m["peak_aoi_var"] == 0.0
    assert m["stabilised_fraction"] == 0.5 and m["diverged"] == 1.0
    assert m["bounded_fraction"] == 0.5                       # the diverged one left the bound
    unsettled = compute_metrics(tr, lam=2.0, stage_cost_true=true, stabilised=np.array([False, False]))
    assert unsettled["stabilised_fraction"] == 0.0 and unsettled["bounded_fraction"] == 0.5
    assert m["battery_min"] == pytest.approx((0.8 + 0.2) / 2)


def test_every_metric_is_described_once_for_the_schema_page() -> None:
    from wncs_mj.loop.metrics import METRIC_KEYS, metric_descriptions

    d = metric_descriptions()
    assert list(d) == list(METRIC_KEYS)
    assert all(len(v) > 10 for v in d.values())
    assert d["stabilised_fraction"].endswith("stricter than the paper's \"stable\".")
    assert d["aoi_mean"] == d["aoi_var"]  # one shared entry
