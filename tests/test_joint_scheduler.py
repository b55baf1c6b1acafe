"""Joint scheduler of K loops on a channel of C SC packets: exact Lyapunov solution against
exhaustive enumeration of all 2^K assignments and a cvxpy mixed-integer program; K = 1 and
non-binding capacity bit-identical to the single-loop scheduler; the baselines by hand.

What the references minimise (module doc of wncs_mj.wireless.joint_scheduler): over the
assignments within the capacity that send only active loops that can pay, first the number
of error-bound violations (E > delta and a = 0 on an active loop; it includes the
battery-infeasible loops, which violate in every assignment), then the total objective
sum_k min_G f_k(a_k, G). Where nothing forced is left unserved the scheduler's total must
equal that minimum; always its count of unserved loops must equal the least possible.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.wireless import (
    SCHEDULERS,
    JointSchedulerConfig,
    LyapunovScheduler,
    SchedulerConfig,
    build_joint_scheduler,
)

V, DELTA = 10.0, 0.3


def f(a, g, q, pb, beta, p_sc, p_s):
    """The per-loop drift-plus-penalty objective, written out as in the paper."""
    return V * g + q * (a - g) - pb * (a * p_sc + p_s) + beta * (1 - a)


def instances(rng: np.random.Generator, n: int, k: int) -> dict[str, np.ndarray]:
    """n random rows of k loops with the hard cases mixed in: queues at 0 and at V, AoI at
    V (f0 - f1 = p_b p_SC: decided by the smallest term), batteries that cannot pay (and
    exactly can), SC energies from 1e-12 and 3.4e-8 to above the battery, errors below, at and above
    delta and +inf, about one loop in ten inactive."""
    s = (n, k)

    def mix(*choices: np.ndarray) -> np.ndarray:
        pick = rng.integers(0, len(choices), s)
        return np.choose(pick, choices)

    q = mix(rng.uniform(0, 20, s), np.zeros(s), np.full(s, V), rng.integers(0, 25, s).astype(float))
    pb = mix(rng.uniform(0, 1, s), np.zeros(s), np.ones(s))
    beta = mix(rng.integers(1, 31, s).astype(float), np.full(s, V), np.ones(s))
    p_sc = mix(np.full(s, 3.4e-8), 3.4e-8 * rng.uniform(0.5, 2.0, s), pb * rng.uniform(0, 1.4, s),
               pb.copy(), rng.uniform(0, 2, s), np.zeros(s), np.full(s, 1e-12))
    p_s = mix(rng.uniform(0, 1e-3, s), np.full(s, 1e-5))
    err = mix(rng.uniform(0, 0.6, s), np.full(s, np.inf), np.full(s, DELTA), np.zeros(s), rng.uniform(0, 0.3, s))
    active = rng.random(s) > 0.1
    priority = rng.random(s)
    return dict(queue=q, battery_j=pb, aoi_prev=beta, sc_power_w=p_sc, sensing_j=p_s, error_if_skip=err,
                active=active, priority=priority)


def schedule(name: str, c: int, x: dict[str, np.ndarray], step: int = 0):
    sched = build_joint_scheduler(JointSchedulerConfig(name=name, channels=c, V=V, delta=DELTA))
    return sched.schedule(x["queue"], x["battery_j"], x["aoi_prev"], x["sc_power_w"], x["sensing_j"],
                          x["error_if_skip"], x["active"], step, x["priority"])


def loop_optima(x: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """min_G f(0, G) over G in [0, 1] (an end point: f is linear in G) and f(1, 1)."""
    args = (x["queue"], x["battery_j"], x["aoi_prev"], x["sc_power_w"], x["sensing_j"])
    return np.minimum(f(0.0, 0.0, *args), f(0.0, 1.0, *args)), f(1.0, 1.0, *args)


def enumerate_reference(x: dict[str, np.ndarray], c: int) -> dict[str, np.ndarray]:
    """Exhaustive search over all 2^K assignments per row (vectorised)."""
    n, k = x["queue"].shape
    A = np.array(list(itertools.product([False, True], repeat=k)))  # (M, K)
    act = x["active"][:, None, :]
    can = act & (x["sc_power_w"] <= x["battery_j"])[:, None, :]
    valid = (A.sum(1) <= c)[None, :] & np.all(~A[None] | can, axis=2)  # (n, M)
    viol = (act & (x["error_if_skip"] > DELTA)[:, None, :] & ~A[None]).sum(2)
    F0, F1 = loop_optima(x)
    idle = f(0.0, 0.0, x["queue"], x["battery_j"], x["aoi_prev"], x["sc_power_w"], x["sensing_j"])
    per = np.where(A[None], F1[:, None, :], F0[:, None, :])
    total = np.where(act, per, idle[:, None, :]).sum(2)
    min_viol = np.where(valid, viol, 10**6).min(1)
    best = valid & (viol == min_viol[:, None])
    best_total = np.where(best, total, np.inf)
    order = np.sort(best_total, axis=1)
    return dict(min_viol=min_viol, opt=order[:, 0], gap=order[:, 1] - order[:, 0] if A.shape[0] > 1 else np.inf,
                argmin=A[np.argmin(best_total, axis=1)])


def check_decision(d, x: dict[str, np.ndarray], c: int) -> None:
    """Invariants every scheduler's output keeps."""
    a, act = d.a, x["active"]
    assert a.dtype == np.bool_ and a.shape == act.shape
    assert np.all(a.sum(1) <= c)
    assert not np.any(a & ~act) and not np.any(a & (x["sc_power_w"] > x["battery_j"]))
    assert np.all((d.gamma >= a) & (d.gamma <= 1)) and np.all(d.gamma[~act] == 0)
    args = (x["queue"], x["battery_j"], x["aoi_prev"], x["sc_power_w"], x["sensing_j"])
    np.testing.assert_allclose(d.objective, f(a.astype(float), d.gamma, *args), rtol=0, atol=1e-12)
    F0, _ = loop_optima(x)  # gamma is the best Gamma for the chosen a
    np.testing.assert_allclose(np.where(a | ~act, 0.0, d.objective - F0), 0.0, atol=1e-12)
    forced = act & (x["error_if_skip"] > DELTA)
    pay = x["sc_power_w"] <= x["battery_j"]
    assert np.array_equal(d.infeasible, forced & ~pay)
    assert np.array_equal(d.unserved, forced & pay & ~a)


def groups(seed: int, per: int):
    rng = np.random.default_rng(seed)
    for k in range(1, 7):
        for c in range(1, k + 1):
            yield k, c, instances(rng, per, k)


def test_lyapunov_is_exact_against_enumeration() -> None:
    total, binding, over, unique = 0, 0, 0, 0
    for k, c, x in groups(seed=1, per=500):  # 21 (K, C) pairs: 10 500 instances
        d = schedule("lyapunov", c, x)
        check_decision(d, x, c)
        ref = enumerate_reference(x, c)
        unserved = d.unserved.sum(1)
        assert np.array_equal(unserved + d.infeasible.sum(1), ref["min_viol"])  # the least possible
        ok = unserved == 0
        ours = d.objective.sum(1)
        np.testing.assert_allclose(ours[ok], ref["opt"][ok], rtol=1e-13, atol=1e-12)
        sure = ok & (ref["gap"] > 1e-12)  # a unique optimum: the same assignment
        assert np.array_equal(d.a[sure], ref["argmin"][sure])
        # over capacity: the C forced loops with the largest errors are the ones served
        forced = x["active"] & (x["error_if_skip"] > DELTA) & (x["sc_power_w"] <= x["battery_j"])
        lo = np.where(d.a & forced, x["error_if_skip"], np.inf).min(1)
        hi = np.where(d.unserved, x["error_if_skip"], -np.inf).max(1)
        assert np.all(lo >= hi)
        assert np.all(d.a[~ok].sum(1) == c)
        total += len(ours)
        binding += int(np.sum(d.a.sum(1) == c))
        over += int(np.sum(~ok))
        unique += int(sure.sum())
    assert total >= 10_000
    assert binding > 0.3 * total and over > 0.02 * total and unique > 0.5 * total


def test_lyapunov_against_cvxpy_mip() -> None:
    cp = pytest.importorskip("cvxpy")
    solver = next((s for s in ("HIGHS", "SCIPY", "GLPK_MI") if s in cp.installed_solvers()), None)
    if solver is None:
        pytest.skip("no mixed-integer solver installed for cvxpy")
    opts = {"HIGHS": {"mip_rel_gap": 0.0}, "SCIPY": {"scipy_options": {"mip_rel_gap": 0.0}}}.get(solver, {})
    big = 1e3  # > any difference of totals here (K <= 6 loops, |f| < 60): violations come first
    rng = np.random.default_rng(2)
    problems = {}
    for k in range(1, 7):
        a, u, g = cp.Variable(k, boolean=True), cp.Variable(k, boolean=True), cp.Variable(k)
        p = {name: cp.Parameter(k) for name in ("c_g", "c_a", "const", "a_max", "g_max", "err")}
        p["cap"] = cp.Parameter(nonneg=True)
        cons = [g >= a, g <= p["g_max"], a <= p["a_max"], cp.sum(a) <= p["cap"],
                cp.multiply(1 - a - u, p["err"]) <= DELTA]
        obj = cp.Minimize(p["c_g"] @ g + p["c_a"] @ a + cp.sum(p["const"]) + big * cp.sum(u))
        problems[k] = (cp.Problem(obj, cons), p, u)
    checked = 0
    for _ in range(500):
        k = int(rng.integers(1, 7))
        c = int(rng.integers(1, k + 1))
        x = instances(rng, 1, k)
        d = schedule("lyapunov", c, x)
        prob, p, u = problems[k]
        q, pb, beta = x["queue"][0], x["battery_j"][0], x["aoi_prev"][0]
        p_sc, p_s, err, act = x["sc_power_w"][0], x["sensing_j"][0], x["error_if_skip"][0], x["active"][0]
        # f = (V - Q) G + (Q - p_b p_SC - beta) a + beta - p_b p_s; inactive loops: a = G = 0, no error bound
        p["c_g"].value, p["c_a"].value, p["const"].value = V - q, q - pb * p_sc - beta, beta - pb * p_s
        with np.errstate(divide="ignore", invalid="ignore"):
            p["a_max"].value = np.where(act, np.where(p_sc <= pb, 1.0, pb / p_sc), 0.0)
        p["g_max"].value = act.astype(float)
        p["err"].value = np.where(act, np.minimum(err, 1e6), 0.0)
        p["cap"].value = float(c)
        prob.solve(solver=solver, **opts)
        assert prob.status == "optimal", prob.status
        n_viol = int(np.round(u.value).sum())
        assert d.unserved.sum() + d.infeasible.sum() == n_viol
        if not d.unserved.any():
            ref = prob.value - big * n_viol
            assert abs(d.objective.sum() - ref) <= 1e-6 * (1 + abs(ref)), (k, c, x, d, ref)
            checked += 1
    assert checked > 300


def test_k1_is_the_single_loop_scheduler_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    single = LyapunovScheduler(SchedulerConfig(V=V, delta=DELTA))
    for c in (1, 3):
        x = instances(rng, 10_000, 1)
        x["active"][:] = True
        d = schedule("lyapunov", c, x)
        ref = single.schedule(*(x[key][:, 0] for key in ("queue", "battery_j", "aoi_prev", "sc_power_w",
                                                         "sensing_j", "error_if_skip")))
        for field in ("a", "gamma", "objective", "infeasible"):
            got, want = getattr(d, field)[:, 0], getattr(ref, field)
            assert got.dtype == want.dtype and np.array_equal(got, want), field
        assert ref.a.any() and (~ref.a).any() and ref.infeasible.any()


def test_non_binding_capacity_is_the_single_loop_scheduler_bit_for_bit() -> None:
    single = LyapunovScheduler(SchedulerConfig(V=V, delta=DELTA))
    rows = 0
    for k, c, x in groups(seed=4, per=500):
        x["active"][:] = True
        d = schedule("lyapunov", c, x)
        flat = {key: x[key].ravel() for key in ("queue", "battery_j", "aoi_prev", "sc_power_w", "sensing_j",
                                               "error_if_skip")}
        ref = single.schedule(**flat)
        want_a = ref.a.reshape(d.a.shape)
        free_rows = want_a.sum(1) <= c  # the single-loop decisions fit: capacity does not bind
        rows += int(free_rows.sum())
        for field in ("a", "gamma", "objective", "infeasible"):
            want = getattr(ref, field).reshape(d.a.shape)
            assert np.array_equal(getattr(d, field)[free_rows], want[free_rows]), (k, c, field)
        assert not d.unserved[free_rows].any()
    assert rows > 5000


@pytest.mark.parametrize("name", SCHEDULERS)
def test_every_scheduler_keeps_the_invariants(name: str) -> None:
    for k, c, x in groups(seed=5, per=200):
        for step in (0, 1, 7):
            check_decision(schedule(name, c, x, step), x, c)


# -- by hand -------------------------------------------------------------------------


def easy(k: int, **over) -> dict[str, np.ndarray]:
    """One row of k loops that can all pay, error bound slack, nothing forced."""
    x = dict(queue=np.zeros((1, k)), battery_j=np.ones((1, k)), aoi_prev=np.ones((1, k)),
             sc_power_w=np.full((1, k), 0.1), sensing_j=np.full((1, k), 1e-5), error_if_skip=np.zeros((1, k)),
             active=np.ones((1, k), bool), priority=np.zeros((1, k)))
    for key, value in over.items():
        x[key] = np.asarray(value, dtype=x[key].dtype).reshape(1, k)
    return x


def sent(name: str, c: int, x: dict[str, np.ndarray], step: int = 0) -> set[int]:
    return set(np.flatnonzero(schedule(name, c, x, step).a[0]).tolist())


def test_round_robin_by_hand() -> None:
    assert [sent("round-robin", 1, easy(3), t) for t in range(6)] == [{0}, {1}, {2}, {0}, {1}, {2}]
    assert [sent("round-robin", 2, easy(4), t) for t in range(4)] == [{0, 1}, {2, 3}, {0, 1}, {2, 3}]
    assert [sent("round-robin", 2, easy(3), t) for t in range(3)] == [{0, 1}, {2, 0}, {1, 2}]
    assert sent("round-robin", 5, easy(3), 4) == {0, 1, 2}
    # its turn, but it cannot pay / is inactive: the slot stays unused
    poor = easy(3, battery_j=[1.0, 0.05, 1.0])
    assert sent("round-robin", 1, poor, 1) == set() and sent("round-robin", 1, poor, 2) == {2}
    assert sent("round-robin", 1, easy(3, active=[True, False, True]), 1) == set()
    # it ignores the error bound: a forced loop out of turn is unserved
    d = schedule("round-robin", 1, easy(3, error_if_skip=[0.0, 0.0, np.inf]), 0)
    assert d.a[0].tolist() == [True, False, False] and d.unserved[0].tolist() == [False, False, True]


def test_greedy_aoi_by_hand() -> None:
    x = easy(4, aoi_prev=[3.0, 7.0, 7.0, 1.0])
    assert sent("greedy-aoi", 1, x) == {1} and sent("greedy-aoi", 2, x) == {1, 2}  # ties: lower index
    assert sent("greedy-aoi", 3, x) == {0, 1, 2}
    assert sent("greedy-aoi", 1, easy(4, aoi_prev=[3.0, 7.0, 7.0, 1.0], active=[True, False, True, True])) == {2}
    # the oldest cannot pay: its slot stays unused
    assert sent("greedy-aoi", 1, easy(4, aoi_prev=[3.0, 9.0, 7.0, 1.0], battery_j=[1, 0.01, 1, 1])) == set()


def test_random_by_hand() -> None:
    x = easy(3, priority=[0.2, 0.9, 0.5])
    assert sent("random", 1, x) == {1} and sent("random", 2, x) == {1, 2}
    assert sent("random", 1, easy(3, priority=[0.2, 0.9, 0.5], active=[True, False, True])) == {2}
    assert sent("random", 1, easy(3, priority=[0.2, 0.9, 0.5], battery_j=[1, 0, 1])) == set()
    s = build_joint_scheduler(JointSchedulerConfig(name="random"))
    with pytest.raises(ConfigError, match="priority=None"):
        s.schedule(*(x[key] for key in ("queue", "battery_j", "aoi_prev", "sc_power_w", "sensing_j",
                                        "error_if_skip", "active")), 0)


def test_baseline_gamma_and_objective() -> None:
    # V = 10 < Q = 12: the best Gamma at a = 0 is 1; at a = 1 it is 1
    x = easy(2, queue=[12.0, 12.0], aoi_prev=[4.0, 4.0])
    d = schedule("round-robin", 1, x, 0)
    assert d.a[0].tolist() == [True, False] and d.gamma[0].tolist() == [1.0, 1.0]
    assert d.objective[0, 0] == V - 1.0 * (0.1 + 1e-5) and d.objective[0, 1] == (V - 12.0) + 4.0 - 1e-5
    d = schedule("greedy-aoi", 1, easy(2, queue=[3.0, 3.0], aoi_prev=[1.0, 2.0]), 0)
    assert d.a[0].tolist() == [False, True] and d.gamma[0].tolist() == [0.0, 1.0]


def test_lyapunov_by_hand() -> None:
    # loop 2 forced (unknown error); loop 1 would gain most; one channel: the forced one sends
    x = easy(3, aoi_prev=[11.0, 20.0, 1.0], error_if_skip=[0.0, 0.0, np.inf])
    assert sent("lyapunov", 1, x) == {2} and sent("lyapunov", 2, x) == {1, 2} and sent("lyapunov", 3, x) == {0, 1, 2}
    # two forced, one channel: the larger error sends, the other is unserved (a = 0, best Gamma)
    d = schedule("lyapunov", 1, easy(3, error_if_skip=[0.5, 0.9, 0.1], queue=[12.0, 0.0, 0.0]))
    assert d.a[0].tolist() == [False, True, False] and d.unserved[0].tolist() == [True, False, False]
    assert d.gamma[0, 0] == 1.0 and not d.infeasible.any()
    # equal gains: the lower index; a gain of 0 (beta = V, p_SC = 0) does not send
    assert sent("lyapunov", 1, easy(3, aoi_prev=[12.0, 15.0, 15.0])) == {1}
    assert sent("lyapunov", 3, easy(2, aoi_prev=[V, V], sc_power_w=[0.0, 3.4e-8])) == {1}
    # the gain p_b p_SC = 3.4e-8 decides against an exact tie, and the larger such gain wins
    assert sent("lyapunov", 1, easy(2, aoi_prev=[V, V], sc_power_w=[3.4e-8, 6.8e-8])) == {1}
    # equal exact gains (beta - V + p_b p_SC = 1.1) whose naive f0 - f1 round apart
    # (1.0999999999999996 and 1.1000000000000014): still a tie, the lower index sends
    assert sent("lyapunov", 1, easy(2, aoi_prev=[11.0, 11.0], sensing_j=[1e-5, 1e-3])) == {0}
    # f0 - f1 = p_b p_SC = 1e-15 at beta = V, below the rounding of f0 and f1 (~2e-15): sends
    assert sent("lyapunov", 1, easy(2, aoi_prev=[V, 1.0], battery_j=[1e-3, 1.0], sc_power_w=[1e-12, 0.1])) == {0}
    # an infeasible loop (cannot pay, error too large) takes no capacity
    d = schedule("lyapunov", 1, easy(2, error_if_skip=[np.inf, np.inf], battery_j=[0.01, 1.0]))
    assert d.a[0].tolist() == [False, True] and d.infeasible[0].tolist() == [True, False] and not d.unserved.any()


def test_inactive_loops_never_send() -> None:
    x = easy(3, error_if_skip=[np.nan, np.inf, 0.0], aoi_prev=[30.0, 1.0, 30.0], active=[False, False, True],
             priority=[0.99, 0.98, 0.0])
    for name in SCHEDULERS:
        for step in range(3):
            d = schedule(name, 1, x, step)
            assert not d.a[0, :2].any() and np.all(d.gamma[0, :2] == 0.0)
            assert not d.unserved[0, :2].any() and not d.infeasible[0, :2].any()
            assert d.objective[0, 0] == 30.0 - 1e-5 and d.objective[0, 1] == 1.0 - 1e-5
    assert sent("lyapunov", 1, x) == {2} and sent("greedy-aoi", 1, x) == {2} and sent("random", 1, x) == {2}


def test_bad_input_one_line() -> None:
    def refuses(match: str, fn, *args, **kw) -> None:
        with pytest.raises(ConfigError, match=match) as info:
            fn(*args, **kw)
        assert "\n" not in str(info.value)

    refuses(r"name='edf': accepted are lyapunov, round-robin, random, greedy-aoi", JointSchedulerConfig, name="edf")
    refuses(r"channels=0: accepted an integer >= 1", JointSchedulerConfig, channels=0)
    refuses(r"channels=1.5", JointSchedulerConfig, channels=1.5)
    refuses(r"channels=True", JointSchedulerConfig, channels=True)
    refuses(r"V=-1.0", JointSchedulerConfig, V=-1.0)
    refuses(r"delta=0.0: accepted a finite number > 0", JointSchedulerConfig, delta=0.0)
    refuses(r"not a JointSchedulerConfig", build_joint_scheduler, SchedulerConfig())
    s = build_joint_scheduler(JointSchedulerConfig(channels=2))
    x = easy(3)

    def call(**over):
        y = dict(x, step=0)
        y.update(over)
        return s.schedule(**y)

    refuses(r"queue has shape \(3,\); accepted: a 2-D array \(N, K\)", call, queue=np.zeros(3))
    refuses(r"battery_j has shape \(1, 4\); accepted: \(1, 3\)", call, battery_j=np.ones((1, 4)))
    refuses(r"battery_j\[0, 1\]=-1.0: accepted finite numbers >= 0", call, battery_j=[[1.0, -1.0, 1.0]])
    refuses(r"aoi_prev\[0, 2\]=inf", call, aoi_prev=[[1.0, 1.0, np.inf]])
    refuses(r"sc_power_w has shape \(2,\); accepted: a scalar or an array broadcastable to \(1, 3\)",
            call, sc_power_w=np.ones(2))
    refuses(r"error_if_skip\[0, 1\]=nan on an active loop: accepted numbers or \+inf", call,
            error_if_skip=[[0.0, np.nan, 0.0]])
    refuses(r"error_if_skip has shape \(3, 1\)", call, error_if_skip=np.zeros((3, 1)))
    refuses(r"active has shape \(1, 3\) dtype int64; accepted: a bool array of shape \(1, 3\)", call,
            active=np.ones((1, 3), dtype=np.int64))
    refuses(r"priority\[0, 0\]=1.0: accepted finite numbers >= 0.0 and < 1.0", call, priority=[[1.0, 0.0, 0.0]])
    refuses(r"step=-1: accepted an integer >= 0", call, step=-1)
    refuses(r"config.name='random' given to the 'lyapunov' scheduler", type(s), JointSchedulerConfig(name="random"))
    # scalars and broadcastable energies are accepted
    d = call(sc_power_w=0.1, sensing_j=np.full((1, 1), 1e-5))
    assert d.a.shape == (1, 3)
