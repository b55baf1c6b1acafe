"""Issue 8's loop mechanisms: the clip option, CA feedback, divergence costed over T,
error-forced transmissions and the non-affine share."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wncs_mj.control import build_controller
from wncs_mj.control.base import clip_limits
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, compute_metrics, prepare_evaluation, run_evaluation
from wncs_mj.loop.closed_loop import nonaffine_controls
from wncs_mj.loop.metrics import per_simulation
from wncs_mj.plants import load_plant


def _run(**kw):
    cfg = EvaluationConfig(**{"plant": "double_pendulum_cubic", "methods": ("oracle",), "sims": 6,
                              "steps": 120, **kw})
    return cfg, run_evaluation(prepare_evaluation(cfg), progress=False)


@pytest.mark.parametrize("name,value", [("clip", "branch"), ("ca_feedback", "always"),
                                        ("divergence_cost", "cap")])
def test_new_options_are_validated(name: str, value: str) -> None:
    with pytest.raises(ConfigError, match=name):
        EvaluationConfig(**{name: value})


def test_clip_range_never_clips_inside_the_admissible_range() -> None:
    plant = load_plant("double_pendulum_cubic")
    lo, hi = clip_limits(plant, "range")
    np.testing.assert_array_equal(lo, plant.control_low)
    np.testing.assert_array_equal(hi, plant.control_high)
    assert np.all(plant.monotone_control_high < plant.control_high)  # the option differs here
    ctrl = build_controller("oracle", plant, None, 4, np.random.default_rng(0), clip="range")
    mono = build_controller("oracle", plant, None, 4, np.random.default_rng(0), clip="monotone")
    rng = np.random.default_rng(1)
    x = plant.target_state + rng.normal(scale=0.3, size=(400, plant.state_dim))
    raw = ctrl.lin.u_hold - (x - ctrl.lin.x0) @ ctrl.K.T
    ctrl.reset(x)
    mono.reset(x)
    u = ctrl.plan(1)[:, 0]
    inside = (raw > plant.control_low) & (raw < plant.control_high)
    beyond_branch = inside & (np.abs(raw) > plant.monotone_control_high)
    assert beyond_branch.sum() > 10  # the states reach where the two modes differ
    np.testing.assert_array_equal(u[inside], raw[inside])  # never clipped inside the range
    np.testing.assert_array_equal(u[~inside], np.clip(raw, plant.control_low, plant.control_high)[~inside])
    um = mono.plan(1)[:, 0]
    assert np.all(np.abs(um) <= plant.monotone_control_high + 1e-12)


def test_koopman_controller_gets_the_range_bounds() -> None:
    plant = load_plant("double_pendulum_cubic")
    for clip, attr in (("range", "control"), ("monotone", "monotone_control")):
        ctrl = build_controller("proposed", plant, None, 4, np.random.default_rng(0), clip=clip)
        np.testing.assert_array_equal(ctrl.control_low, getattr(plant, f"{attr}_low"))
        np.testing.assert_array_equal(ctrl.control_high, getattr(plant, f"{attr}_high"))


@pytest.mark.parametrize("clip", ["range", "monotone"])
def test_json_config_records_the_options(clip: str) -> None:
    cfg, res = _run(clip=clip, ca_feedback="piggyback", steps=10, sims=2)
    doc = json.loads(json.dumps(res.to_json_dict()))
    assert doc["config"]["clip"] == clip
    assert doc["config"]["ca_feedback"] == "piggyback"
    assert doc["config"]["divergence_cost"] == "hold"
    for key in ("error_bound_share", "nonaffine_share", "sc_per_step"):
        assert key in doc["methods"]["oracle"]


def test_piggyback_is_none_with_zero_delay_and_the_belief_after_a_delivery_is_the_state() -> None:
    """With zero delay the SC packet arrives with x_t, which already results from the
    applied actions it would carry: the belief after a delivery is x_t whatever the mode
    (the prediction from the applied actions over zero remaining steps), so piggyback's
    traces equal none's bit for bit."""
    _, a = _run(outage=0.2, ca_feedback="none")
    _, b = _run(outage=0.2, ca_feedback="piggyback")
    ta, tb = a.traces["oracle"], b.traces["oracle"]
    for f in ("x_true", "x_tilde", "u_planned", "u_applied", "scheduled", "sc_delivered", "cost"):
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f), err_msg=f)
    d = tb.sc_delivered
    assert d.sum() > 10 and (~tb.ca_delivered).sum() > 5
    np.testing.assert_array_equal(tb.x_tilde[d], tb.x_true[:, :-1][d])


def test_ack_advances_the_belief_with_the_applied_action_bit_for_bit() -> None:
    cfg, res = _run(outage=0.2, ca_feedback="ack")
    tr, ctrl = res.traces["oracle"], prepare_evaluation(cfg).controllers["oracle"]
    ran = tr.ran_mask()
    nxt = ran[:, 1:] & ~tr.sc_delivered[:, 1:]  # step t + 1 without delivery: belief predicted
    lost = nxt & ~tr.ca_delivered[:, :-1] & np.any(tr.u_applied[:, :-1] != tr.u_planned[:, :-1], axis=2)
    assert lost.sum() > 0  # some lost commands did change what was applied
    with np.errstate(over="ignore", invalid="ignore"):
        pred = ctrl.predict_step(tr.x_tilde[:, :-1], tr.u_applied[:, :-1])
    np.testing.assert_array_equal(tr.x_tilde[:, 1:][nxt], pred[nxt])
    # under none, the same steps were predicted with the planned action instead
    _, res_none = _run(outage=0.2, ca_feedback="none")
    tn = res_none.traces["oracle"]
    nxt_n = tn.ran_mask()[:, 1:] & ~tn.sc_delivered[:, 1:]
    with np.errstate(over="ignore", invalid="ignore"):
        pred_n = ctrl.predict_step(tn.x_tilde[:, :-1], tn.u_planned[:, :-1])
    np.testing.assert_array_equal(tn.x_tilde[:, 1:][nxt_n], pred_n[nxt_n])


def test_a_forced_divergence_counts_T_steps_of_cost() -> None:
    cfg, res = _run(noise_std=0.05, steps=150, sims=8)
    tr, m = res.traces["oracle"], res.metrics["oracle"]
    plant = load_plant(cfg.plant)
    div = np.flatnonzero(tr.diverged_at >= 0)
    assert div.size > 0 and np.all(tr.diverged_at[div] < cfg.steps)
    T = cfg.steps
    per = per_simulation(tr, cfg.lam)
    for n in div:
        k = int(tr.diverged_at[n])
        x_last = tr.x_true[n, k] if np.all(np.isfinite(tr.x_true[n, k])) else tr.x_true[n, k - 1]
        tail = float(plant.stage_cost(x_last[None], np.zeros((1, plant.control_dim)))[0])
        assert tr.tail_cost[n] == pytest.approx(tail)
        want = (np.nansum(tr.cost[n, :k]) + tail * (T - k)) / T
        assert per["control_cost_per_sim"][n] == pytest.approx(want)
        assert per["total_cost_per_sim"][n] == pytest.approx(want + cfg.lam * tr.scheduled[n].sum() / T)
        assert per["sc_rate_per_sim"][n] == pytest.approx(tr.scheduled[n].sum() / k)  # rates: steps run
    assert m["control_cost"] == pytest.approx(np.mean(per["control_cost_per_sim"]))
    old = compute_metrics(tr, cfg.lam, np.nan_to_num(tr.cost), plant.is_stabilised(tr.x_true),
                          divergence_cost="steps_run")
    assert old["control_cost"] < m["control_cost"]  # the old averaging capped it


def test_error_forced_transmissions_are_counted() -> None:
    _, tight = _run(plant="cartpole", delta=1e-6, outage=0.05)
    tr, m = tight.traces["oracle"], tight.metrics["oracle"]
    assert tr.error_forced.any() and m["error_bound_share"] > 0.5
    assert np.all(tr.scheduled[tr.error_forced]) and np.all(tr.error_estimate[tr.error_forced] > 1e-6)
    _, loose = _run(plant="cartpole", delta=1e9, outage=0.05)
    assert loose.metrics["oracle"]["error_bound_share"] == 0.0


def test_nonaffine_share_by_hand() -> None:
    cubic = load_plant("double_pendulum_cubic").transmission
    h0 = np.asarray(cubic.derivative(np.zeros(1)))
    u = np.array([[0.0], [0.3], [-0.5], [np.nan], [3.0]])
    got = nonaffine_controls(u, cubic.apply, h0, np.array([-2.0]), np.array([2.0]))
    # u^2/3 > 5%  <=>  |u| > 0.387; 3.0 is clipped to 2.0 first
    assert got[:, 0].tolist() == [False, False, True, False, True]
    _, res = _run(plant="cartpole", steps=40, sims=3)
    assert res.metrics["oracle"]["nonaffine_share"] == 0.0  # identity h: always affine
