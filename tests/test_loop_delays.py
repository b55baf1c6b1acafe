"""Issue 13, packet delays: the SC and CA rules of :mod:`wncs_mj.loop.closed_loop`
("Packet delays") against hand-worked traces, zero delay unchanged, random delays
reproducible, bad specs refused."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.cli import main
from wncs_mj.control import build_controller
from wncs_mj.errors import ConfigError
from wncs_mj.loop import (EvaluationConfig, compute_metrics, draw_randomness, link_setup,
                          prepare_evaluation, run_evaluation)
from wncs_mj.loop.closed_loop import simulation_streams
from wncs_mj.loop.stepper import LoopStepper
from wncs_mj.plants import load_plant

E0 = np.array([1.0, 0.0, 0.0, 0.0])


class _ZeroError:
    def predict(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.asarray(x_norm, float))


class _Fake:
    """A controller of the protocol with a belief model easy to work by hand:
    one step adds (1 + u) to the first entry; the plan made at its k-th call is
    u_k[j] = 1e-3 (k + j / 10). Records every ``observe_delayed`` call."""

    name = "fake"
    checkpoint_sha256 = None
    error_model = _ZeroError()

    def reset(self, x: np.ndarray) -> None:
        self.b = np.array(x, float)
        self.k = 0
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        self.b[delivered] = x[delivered]
        return self.b.copy()

    def observe_delayed(self, x, delivered, lags, actions):
        self.calls.append((delivered.copy(), lags.copy(), actions.copy()))
        self.observe(x, delivered)
        for i in np.flatnonzero(delivered):  # a test fake: loops are fine here
            for j in range(lags[i]):
                self.b[i] += E0 * (1.0 + actions[i, j, 0])
        return self.b.copy()

    def plan(self, horizon: int) -> np.ndarray:
        u = 1e-3 * (self.k + np.arange(horizon) / 10.0)
        self.k += 1
        return np.broadcast_to(u[None, :, None], (self.b.shape[0], horizon, 1)).copy()

    def advance(self, u: np.ndarray) -> None:
        self.b = self.b + E0 * (1.0 + u[:, :1])


def plan_entry(k: int, j: int) -> float:
    """Entry j of the fake's plan made at step k."""
    return 1e-3 * (k + j / 10.0)


def _step(a, n: int, T: int, sc_delay=None, ca_delay=None, ca_lost=(), **cfg_kw):
    """Run a LoopStepper of the fake on the cartpole: SC sends where ``a`` (n, T) bool
    (every SC and CA packet survives fading except the CA ones sent at ``ca_lost``)."""
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=n, steps=T, noise_std=0.0,
                           **cfg_kw)
    plant = load_plant("cartpole")
    ctrl = _Fake()
    x_init = np.tile(plant.target_state, (n, 1)) + 0.01 * np.arange(1, n + 1)[:, None]
    ca_gain = np.ones((n, T))
    for i, t in ca_lost:
        ca_gain[i, t] = 0.0
    st = LoopStepper(cfg, plant, ctrl, 1e-6, 1e-6, 1e-7, x_init, np.ones((n, T)), ca_gain,
                     np.zeros((n, T, 4)), label="fake", sc_delay=sc_delay, ca_delay=ca_delay)
    a = np.asarray(a, bool)
    for t in range(T):
        st.begin_step()
        st.end_step(a[:, t], np.ones(n), np.zeros(n, bool))
    return st.finish(), ctrl, plant


def test_fixed_sc_delay_two_by_hand() -> None:
    T = 8
    tr, ctrl, _ = _step(np.ones((1, T)), 1, T, sc_delay=np.full((1, T), 2))
    assert tr.diverged_at[0] == -1
    # x_s arrives at s + 2: nothing at steps 0, 1, then one sample each step
    np.testing.assert_array_equal(tr.sc_delivered[0], [False, False] + [True] * 6)
    np.testing.assert_array_equal(tr.aoi[0], [2, 3, 3, 3, 3, 3, 3, 3])  # tau - s + 1 = 3
    np.testing.assert_array_equal(tr.sc_delay[0], 2)
    np.testing.assert_array_equal(tr.sc_stale[0], 0)
    x = tr.x_true[0]
    # steps 0, 1: the reset belief x_0 advanced under u_0 = plan_0[0] = 0 (ack: applied)
    np.testing.assert_array_equal(tr.x_tilde[0, 0], x[0])
    np.testing.assert_allclose(tr.x_tilde[0, 1], x[0] + E0 * 1.0)
    for t in range(2, T):  # x_{t-2} re-predicted 2 steps under u_{t-2}, u_{t-1} (u_k = 1e-3 k)
        want = x[t - 2] + E0 * (2.0 + 1e-3 * (t - 2) + 1e-3 * (t - 1))
        np.testing.assert_allclose(tr.x_tilde[0, t], want, rtol=0, atol=1e-12)
    lags = [c[1][0] for c in ctrl.calls]
    assert lags == [0, 0, 2, 2, 2, 2, 2, 2]


def test_stale_and_simultaneous_sc_packets_by_hand() -> None:
    T = 8
    a = np.zeros((2, T), bool)
    a[0, [0, 1, 2, 5]] = True
    a[1, [0, 1, 2]] = True
    d = np.zeros((2, T), np.int64)
    d[0, [0, 5]] = [3, 1]  # sim 0: x_0 arrives at 3, after x_1 and x_2 (stale); x_5 at 6
    d[1, [0, 1]] = [2, 1]  # sim 1: x_0, x_1 and x_2 all arrive at step 2: x_2 wins
    tr, _, _ = _step(a, 2, T, sc_delay=d)
    np.testing.assert_array_equal(tr.sc_delivered[0], [0, 1, 1, 0, 0, 0, 1, 0])
    np.testing.assert_array_equal(tr.sc_stale[0], [0, 0, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(tr.aoi[0], [2, 1, 1, 2, 3, 4, 2, 3])
    np.testing.assert_array_equal(tr.sc_delivered[1], [0, 0, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(tr.sc_stale[1], [0, 0, 2, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(tr.aoi[1], [2, 3, 1, 2, 3, 4, 5, 6])
    x = tr.x_true
    np.testing.assert_array_equal(tr.x_tilde[0, 2], x[0, 2])  # lag 0: the sample itself
    np.testing.assert_allclose(tr.x_tilde[0, 3], x[0, 2] + E0 * (1 + plan_entry(2, 0)), atol=1e-12)  # stale: kept
    np.testing.assert_allclose(tr.x_tilde[0, 6], x[0, 5] + E0 * (1 + plan_entry(5, 0)), atol=1e-12)
    np.testing.assert_array_equal(tr.x_tilde[1, 2], x[1, 2])
    np.testing.assert_array_equal(tr.sc_delay[0], [3, 0, 0, -1, -1, 1, -1, -1])
    m = compute_metrics(tr, 1.0, np.zeros((2, T)), np.ones(2, bool))
    assert m["sc_stale_share"] == pytest.approx(3 / 7)  # 7 packets arrived, 3 discarded
    assert m["sc_late_share"] == pytest.approx(4 / 7)
    assert m["sc_delay_mean"] == pytest.approx((3 + 0 + 0 + 1 + 2 + 1 + 0) / 7)
    assert m["sc_outage_rate"] == 0.0
    assert m["sc_delivered"] == pytest.approx((3 + 1) / 2)


def test_fixed_ca_delay_cache_indexes_by_creation_time() -> None:
    T = 10
    d = np.full((2, T), 2, np.int64)
    d[0, 6] = 5  # >= N_c = 4: dropped
    d[1] = [3, 0, 2, 1, 1, 1, 1, 1, 1, 1]  # sim 1: packet 0 overtaken by 1; 2 and 3 arrive together
    tr, _, _ = _step(np.ones((2, T)), 2, T, ca_delay=d, ca_lost=[(0, 3)], nc=4)
    p = plan_entry
    want0 = [0, 0, p(0, 2), p(1, 2), p(2, 2), p(2, 3), p(4, 2), p(5, 2), p(5, 3), p(7, 2)]
    np.testing.assert_allclose(tr.u_applied[0, :, 0], want0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tr.ca_delivered[0], [0, 0, 1, 1, 1, 0, 1, 1, 0, 1])
    np.testing.assert_array_equal(tr.ca_delay[0], [2, 2, 2, -1, 2, 2, -1, 2, 2, 2])
    want1 = [0, p(1, 0), p(1, 1), p(1, 2), p(3, 1), p(4, 1), p(5, 1), p(6, 1), p(7, 1), p(8, 1)]
    np.testing.assert_allclose(tr.u_applied[1, :, 0], want1, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tr.ca_delivered[1], [0, 1, 0, 0, 1, 1, 1, 1, 1, 1])
    m = compute_metrics(tr, 1.0, np.zeros((2, T)), np.ones(2, bool))
    assert m["ca_outage_rate"] == pytest.approx(2 / 20)  # packet 3 faded, packet 6 dropped
    # arrived in the run: sim 0 packets 0-2, 4, 5, 7 (delay 2; 8 and 9 land after T),
    # sim 1 packets 0-8 (0 ignored by the actuator and 2 beaten by 3, but they arrived)
    assert m["ca_delay_mean"] == pytest.approx((6 * 2 + 3 + 0 + 2 + 6 * 1) / 15)


@pytest.mark.parametrize("policy", ["b1", "b2"])
def test_b1_b2_under_ca_delay(policy: str) -> None:
    T = 10
    d = np.full((1, T), 2, np.int64)
    d[0, 6] = 5
    tr, _, _ = _step(np.ones((1, T)), 1, T, ca_delay=d, ca_lost=[(0, 3)], nc=4, actuator=policy)
    p = plan_entry
    if policy == "b1":  # the taken packet's entry for now, else zero
        want = [0, 0, p(0, 2), p(1, 2), p(2, 2), 0, p(4, 2), p(5, 2), 0, p(7, 2)]
    else:  # that entry, held on steps without a packet
        want = [0, 0, p(0, 2), p(1, 2), p(2, 2), p(2, 2), p(4, 2), p(5, 2), p(5, 2), p(7, 2)]
    np.testing.assert_allclose(tr.u_applied[0, :, 0], want, rtol=0, atol=1e-15)


def test_forced_ca_failures_drop_the_packets_sent_in_the_window() -> None:
    T = 10
    tr, _, _ = _step(np.ones((1, T)), 1, T, ca_delay=np.full((1, T), 1), nc=4,
                     force_ca_failures=2, ca_failure_start=3)
    p = plan_entry
    # packets 3 and 4 are dropped; at 4 and 5 the plan of step 2 is used (ages 2, 3)
    want = [0, p(0, 1), p(1, 1), p(2, 1), p(2, 2), p(2, 3), p(5, 1), p(6, 1), p(7, 1), p(8, 1)]
    np.testing.assert_allclose(tr.u_applied[0, :, 0], want, rtol=0, atol=1e-15)


@pytest.mark.parametrize("feedback", ["ack", "none"])
def test_late_states_are_repredicted_under_the_belief_actions(feedback: str) -> None:
    T = 12
    tr, ctrl, _ = _step(np.ones((1, T)), 1, T, sc_delay=np.full((1, T), 2),
                        ca_delay=np.full((1, T), 1), ca_lost=[(0, 4), (0, 5)], nc=3,
                        ca_feedback=feedback)
    used = tr.u_applied if feedback == "ack" else tr.u_planned
    assert not np.array_equal(tr.u_applied, tr.u_planned)
    for t, (delivered, lags, actions) in enumerate(ctrl.calls):
        if t >= 2:
            assert delivered[0] and lags[0] == 2
            np.testing.assert_array_equal(actions[0, :2], used[0, t - 2:t])


def test_delay_machinery_at_zero_delay_is_the_zero_delay_step() -> None:
    """Zero-filled delay arrays take the delay path; it must give today's traces bit for bit."""
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=6, steps=150, seed=4,
                           outage=0.1, force_ca_failures=4, ca_failure_start=30)
    setup = prepare_evaluation(cfg)
    assert setup.randomness.sc_delay is None and setup.randomness.ca_delay is None
    plain = run_evaluation(setup, progress=False)
    zeros = np.zeros((cfg.sims, cfg.steps), np.int64)
    rnd = dataclasses.replace(setup.randomness, sc_delay=zeros, ca_delay=zeros)
    via = run_evaluation(dataclasses.replace(setup, randomness=rnd), progress=False)
    a, b = plain.traces["oracle"].as_dict(), via.traces["oracle"].as_dict()
    assert plain.traces["oracle"].sc_delivered.sum() > 0
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k, v in plain.metrics["oracle"].items():
        assert np.array_equal(v, via.metrics["oracle"][k], equal_nan=True), k
    assert plain.metrics["oracle"]["sc_stale_share"] == 0.0
    assert plain.metrics["oracle"]["sc_delay_mean"] == 0.0


def test_delay_streams_leave_the_other_draws_unchanged() -> None:
    plant = load_plant("cartpole")
    base = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4, steps=50, seed=9)
    _, channel = link_setup(base)
    r0 = draw_randomness(base, plant, channel)
    r1 = draw_randomness(dataclasses.replace(base, sc_delay_steps="geometric(0.3)",
                                             ca_delay_steps="uniform(1, 3)"), plant, channel)
    for name in ("x_init", "sc_gain", "ca_gain", "noise"):
        np.testing.assert_array_equal(getattr(r0, name), getattr(r1, name))
    # the four streams of before: spawn(4) of each simulation's sequence
    ss = simulation_streams(9, 4)[2]
    _, s_sc, _, _ = ss.spawn(4)
    np.testing.assert_array_equal(r0.sc_gain[2], channel.draw_gains(np.random.default_rng(s_sc), 50))
    assert r0.sc_delay is None and r1.sc_delay.shape == (4, 50) and r1.sc_delay.dtype == np.int64
    assert r1.ca_delay.min() >= 1 and r1.ca_delay.max() <= 3


@pytest.mark.parametrize("method", ["oracle", "proposed"])
def test_random_delays_finish_finite_and_reproduce_by_seed(method: str) -> None:
    plant = "cartpole" if method == "oracle" else "double_pendulum_tanh"
    cfg = EvaluationConfig(plant=plant, methods=(method,), sims=6, steps=120, seed=2, outage=0.05,
                           sc_delay_steps="geometric(0.5)", ca_delay_steps="uniform(0, 3)")
    r1 = run_evaluation(prepare_evaluation(cfg), progress=False)
    r2 = run_evaluation(prepare_evaluation(cfg), progress=False)
    t1, t2 = r1.traces[method], r2.traces[method]
    for k, v in t1.as_dict().items():
        np.testing.assert_array_equal(v, t2.as_dict()[k], err_msg=k)
    ran = t1.ran_mask()
    assert np.all(np.isfinite(t1.x_tilde[ran])) and np.all(np.isfinite(t1.cost[ran]))
    assert t1.sc_stale.sum() > 0 and (t1.sc_delay >= 1).sum() > 0
    met = r1.metrics[method]
    for k in ("total_cost", "aoi_mean", "sc_late_share", "sc_stale_share", "sc_delay_mean", "ca_delay_mean"):
        assert np.isfinite(met[k]), k
    assert 0.0 < met["sc_late_share"] < 1.0 and 0.5 < met["ca_delay_mean"] < 2.5
    # the AoI on arrival is the sample's age + 1; every arrival is used or counted stale
    arrived = (t1.sc_delay >= 0) & (np.arange(cfg.steps) + t1.sc_delay < t1.steps_run()[:, None])
    assert arrived.sum() == t1.sc_delivered.sum() + t1.sc_stale.sum()


def test_koopman_and_oracle_observe_delayed_lag_zero_is_observe_and_lag_k_steps() -> None:
    plant = load_plant("double_pendulum_tanh")
    rng = np.random.default_rng(0)
    n = 5
    x = plant.target_state + 0.05 * rng.standard_normal((n, plant.state_dim))
    u = 0.1 * rng.standard_normal((n, 3, plant.control_dim))
    delivered = np.array([True, True, False, True, True])
    lags = np.array([0, 2, 3, 3, 1])
    for method in ("oracle", "proposed"):
        a = build_controller(method, plant, None, 4, np.random.default_rng(0))
        b = build_controller(method, plant, None, 4, np.random.default_rng(0))
        a.reset(x[::-1].copy())
        b.reset(x[::-1].copy())
        np.testing.assert_array_equal(a.observe_delayed(x, delivered, np.zeros(n, np.int64), u[:, :0]),
                                      b.observe(x, delivered))
        got = a.observe_delayed(x, delivered, lags, u)
        c = b
        for i in range(n):  # the same belief by reset + advance, one simulation at a time
            c.reset(x[[i]] if delivered[i] else got[[i]])
            for j in range(lags[i] if delivered[i] else 0):
                c.advance(u[[i], j])
            np.testing.assert_allclose(got[i], c.observe(x[[i]], np.array([False]))[0], rtol=0, atol=1e-6)
        with pytest.raises(ConfigError, match="actions"):
            a.observe_delayed(x, delivered, lags, u[:, :2])


@pytest.mark.parametrize("field", ["sc_delay_steps", "ca_delay_steps"])
@pytest.mark.parametrize("text", ["geometric(2)", "uniform(3, 1)", "-1", "1.5", "poisson(2)"])
def test_bad_delay_specs_are_refused(field: str, text: str) -> None:
    with pytest.raises(ConfigError, match=field) as err:
        EvaluationConfig(**{field: text})
    assert "geometric(p)" in str(err.value) and repr(text) in str(err.value)


def test_config_stores_the_canonical_spec() -> None:
    cfg = EvaluationConfig(sc_delay_steps=" uniform( 1 ,3)", ca_delay_steps="geometric(0.5)")
    assert cfg.sc_delay_steps == "uniform(1, 3)" and cfg.to_dict()["ca_delay_steps"] == "geometric(0.5)"
    assert EvaluationConfig().sc_delay_steps == "0" and EvaluationConfig().sc_delay.is_zero


SMALL = ["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "2", "--steps", "20",
         "--no-progress"]


@pytest.mark.parametrize("extra, needle", [
    (["--sc-delay-steps", "geometric(2)"], "sc_delay_steps"),
    (["--ca-delay-steps", "uniform(2)"], "ca_delay_steps"),
    (["--delay-steps", "x"], "--delay-steps"),
    (["--delay-steps", "2", "--sc-delay-steps", "1"], "disagrees"),
    (["--delay-steps", "2", "--ca-delay-steps", "0"], "disagrees"),
])
def test_cli_refuses_bad_delays_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            extra: list[str], needle: str) -> None:
    out = tmp_path / "x.json"
    assert main([*SMALL, "--json", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_delay_steps_sets_both_links(tmp_path: Path) -> None:
    import json

    out = tmp_path / "x.json"
    assert main([*SMALL, "--json", str(out), "--delay-steps", "uniform(0,2)",
                 "--sc-delay-steps", "uniform(0, 2)"]) == 0
    cfg = json.loads(out.read_text())["config"]
    assert cfg["sc_delay_steps"] == cfg["ca_delay_steps"] == "uniform(0, 2)"


def test_one_delayed_loop_of_a_scenario_is_the_single_loop_run() -> None:
    from wncs_mj.loop.multi_loop import LoopSpec, MultiLoopConfig, prepare_multi_loop, run_multi_loop

    ev = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4, steps=80, seed=5, outage=0.05,
                          sc_delay_steps="geometric(0.5)", ca_delay_steps="uniform(0, 2)")
    single = run_evaluation(prepare_evaluation(ev), progress=False).traces["oracle"]
    multi = run_multi_loop(prepare_multi_loop(MultiLoopConfig(loops=(LoopSpec("cartpole", "oracle"),),
                                                              evaluation=ev)), progress=False).traces[0]
    assert (single.sc_delay >= 1).any() and (single.ca_delay >= 1).any()
    for k, v in single.as_dict().items():
        np.testing.assert_array_equal(v, multi.as_dict()[k], err_msg=k)
