"""Closed-loop evaluation speed: the batched loop against raw MuJoCo and a naive loop.

    python bench/evaluate.py [--plant double_pendulum_cubic] [--method proposed]
        [--sims 100] [--steps 1000] [--naive-sims 2] [--naive-steps 100]
        [--cvxpy-decisions 200] [--seed 0] [--skip-naive]
    python bench/evaluate.py --scaling [--scaling-sims 100,1000,10000] [--steps 100]
        [--repeats 2] [--raw-max-sims 1000]

``--skip-naive`` leaves out the naive loop and the cvxpy scheduler rows (the slow part)
while iterating on the batched loop.

Rows (all for the same sims x steps control steps of the same plant):

- batched loop: ``run_evaluation`` of one method (proposed; the oracle, with a printed
  note, while no proposed checkpoint exists), closed-loop time only (building the
  controller excluded): scheduler, links, sensor, controller, actuator, physics, trace;
  split into the controller's calls, ``plant.step`` and the rest.
- raw mj_step: the physics alone, like for like: the same controls the batched loop
  applied (``u_applied`` of its trace), one Python ``mj_step(m, d, nstep=n_substeps)``
  per control step after setting ``ctrl = h(u)`` (sub-steps counted the same way as
  ``plant.step``: a control period is ``n_substeps`` physics steps).
- mujoco.rollout: the same controls as one open-loop ``mujoco.rollout`` call, all
  threads (the physics floor, no Python per step).
- naive loop: one dm-control environment per simulation (``wncs_mj.tasks``), the
  controller run on one simulation at a time (N = 1), the cvxpy reference scheduler,
  the wireless layer at N = 1; measured on ``--naive-sims`` x ``--naive-steps`` and
  scaled linearly to sims x steps.

and the scheduler alone, per decision: the exact vectorised solver (N = sims per call)
against the cvxpy reference (one decision per solve). Targets: batched loop within 3x
of raw mj_step; exact scheduler >= 1000x faster than cvxpy. Prints one table.

``--scaling`` prints instead one row per batch size N in ``--scaling-sims``, in us per
simulation-step (wall time / (N x steps)): the batched loop, its ``plant.step`` and
controller shares, one ``mujoco.rollout`` call of the loop's applied controls on all
threads (the physics floor), raw Python ``mj_step`` (only for N <= ``--raw-max-sims``:
it is one thread and slow), and the ratios loop / rollout, step / rollout and loop / raw.
Each N runs loop, rollout and raw ``--repeats`` times interleaved in one process and keeps
the best of each (the machine is shared: compare the ratios, not the absolute numbers).
Targets: loop / rollout <= 2 at N = 1000, loop / raw <= 3 at N = 100.

``--breakdown`` prints, per N in ``--scaling-sims`` (``--steps`` steps, ``--clip``): the
whole loop (``run_evaluation``), physics alone (``plant.step`` over the loop's states and
applied controls, batch N), controller alone (the loop's observe / plan / advance calls
replayed on its delivered states and applied actions), the two beside each other
(``ctrl|ph`` and ``ph|ctrl``: the same replay with each step's ``plant.step`` run between
its plan and its advance, as in the loop, the controller's calls and the physics timed
apart: each leaves the caches cold for the other), the scheduler alone (replayed on
the loop's queue, battery, AoI and error estimates) and the rest inside the loop (links,
sensor, actuator, trace: loop - its controller calls - its plant.step calls - scheduler);
the ratio loop / (physics + controller) (goal <= 1.25), the same with the two beside each
other (``loop/(beside)``: loop / (ph|ctrl + ctrl|ph)); and a frozen run: every
simulation frozen after step 10 (its actions turned non-finite) over ``--steps`` steps
against a 10-step run (goal <= 1.1x). Best of ``--repeats``, interleaved.

``--table TREE`` prints the issue's four rows (100 x 3000 and 1000 x 200, ``--clip
monotone`` and the default, proposed), this tree against the source tree TREE (another
checkout, e.g. main's), each row run in a fresh process per tree (``--table-row``),
interleaved over ``--repeats`` and the best kept. ``--table-checkpoints DIR`` makes both
trees evaluate the same checkpoint folder (the code's speed alone): each tree's shipped
error model sets how often the sensor sends off the common beat, and a send anywhere
replans the whole batch (``--replan every-step``).

``--frozen-table TREE`` prints, the same way (fresh processes, TREE before, this tree
after), runs of 100 and 1000 simulations x 1000 steps with every simulation frozen after
step 10 against 10-step runs, and their ratio (goal <= 1.1x).

``--overlap`` times, per N in ``--scaling-sims`` (``--steps``, ``--clip``), the loop with
each step's physics in a worker thread beside the controller's belief update
(``wncs_mj.loop.stepper.OVERLAP_PHYSICS``) against the sequential loop, in one process,
interleaved, best of ``--repeats``, and checks the traces are equal.

``--idle-core`` times, per N in ``--scaling-sims``, one ``plant.step`` after the calling
thread has been busy in Python for a gap of 0, 0.5, 1 and 3 ms (the loop's other work
between two steps is about 1.3 ms at N = 100): inline on the calling thread, inline on a
worker thread woken after the gap (asleep for the gap, a core left idle; its wake-up
time printed apart, not counted), and on MuJoCo's thread pool (``plant.nthread`` threads).
Each way 100 calls in a row, the ways interleaved ``--repeats`` times; medians, and the
ratios to the calling thread's.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from wncs_mj.control.registry import (LEARNED_METHODS, REFERENCE_METHODS, checkpoint_dir, missing_checkpoints,  # noqa: E402
                                      plant_checkpoints)
from wncs_mj.loop import EvaluationConfig, link_setup, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.loop.closed_loop import single_thread_torch  # noqa: E402

try:  # absent in older trees, which --table / --frozen-table run this file on
    from wncs_mj.loop.closed_loop import build_loop_controller  # noqa: E402
except ImportError:
    build_loop_controller = None
from wncs_mj.plants import force_command, load_plant  # noqa: E402

BENCH_CLIP = "monotone"
"""The bench times a loop that holds its plants: under the default ``clip="range"`` the cubic
pendulum's simulations diverge within steps and are frozen, and a frozen simulation costs
no physics, which would flatter every ratio."""

TARGET_VS_RAW = 3.0
TARGET_SCHEDULER = 1000.0
TARGET_VS_ROLLOUT_1000 = 2.0


@dataclass(frozen=True)
class BenchConfig:
    """Settings of one bench run (see module docstring)."""

    plant: str = "double_pendulum_cubic"
    method: str = "proposed"
    sims: int = 100
    steps: int = 1000
    naive_sims: int = 2
    naive_steps: int = 100
    cvxpy_decisions: int = 200
    seed: int = 0


class _Timed:
    """Delegating proxy that adds up the wall time of the named methods."""

    def __init__(self, inner, names: tuple[str, ...]) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "_names", names)
        object.__setattr__(self, "seconds", 0.0)

    def __getattr__(self, name: str):
        attr = getattr(self._inner, name)
        if name not in self._names:
            return attr

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return attr(*a, **k)
            finally:
                object.__setattr__(self, "seconds", self.seconds + time.perf_counter() - t0)
        return timed


def raw_mj_step(plant, u: np.ndarray, x0: np.ndarray) -> float:
    """Seconds for sims x steps control periods with Python mj_step, same controls."""
    m = plant.model
    d = mujoco.MjData(m)
    ctrl = force_command(plant, u)  # (N, T, D'), h applied once up front
    k = plant.n_substeps
    t0 = time.perf_counter()
    for i in range(u.shape[0]):
        mujoco.mj_resetData(m, d)
        plant.write_state(d, x0[i])
        ci = ctrl[i]
        for t in range(u.shape[1]):
            d.ctrl[:] = ci[t]
            mujoco.mj_step(m, d, k)
    return time.perf_counter() - t0


def raw_rollout(plant, u: np.ndarray, x0: np.ndarray) -> float:
    """Seconds for one open-loop mujoco.rollout of the same controls, all threads."""
    m = plant.model
    nthread = os.cpu_count() or 1
    ctrl = np.repeat(force_command(plant, u), plant.n_substeps, axis=1)
    init = plant.physics_initial_state(x0)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    with mujoco.rollout.Rollout(nthread=nthread) as r:
        r.rollout(m, datas, init[:2], ctrl[:2, :2], nstep=2)  # warm the pool
        t0 = time.perf_counter()
        r.rollout(m, datas, init, np.ascontiguousarray(ctrl), nstep=ctrl.shape[1])
        return time.perf_counter() - t0


def naive_loop(cfg: BenchConfig, ev: EvaluationConfig, plant, method: str) -> float:
    """Seconds for naive_sims x naive_steps of the unbatched loop (module docstring)."""
    from wncs_mj.tasks import load_from_path
    from wncs_mj.wireless import ActuatorCache, LyapunovScheduler, SchedulerConfig, Sensor, SensorConfig

    small = EvaluationConfig(**{**ev.to_dict(), "sims": cfg.naive_sims, "steps": cfg.naive_steps,
                                "methods": (method,), "checkpoints": ev.checkpoints})
    setup = prepare_evaluation(small, plant=plant)
    links, rnd, ctrl = setup.links, setup.randomness, setup.controllers[method]
    _, channel = link_setup(small)  # the naive loop draws its fading on the fly
    sch = LyapunovScheduler(SchedulerConfig(V=small.V, delta=small.delta))
    x0 = plant.target_state
    total = 0.0
    for i in range(cfg.naive_sims):
        env = load_from_path(plant.xml_path, random=i, terminate_on_divergence=False,
                             time_limit=2.0 * cfg.naive_steps * plant.control_period_s)
        env.reset()
        sensor = Sensor(SensorConfig(small.battery_j, small.sensing_j, small.recharge_steps), 1)
        act = ActuatorCache(small.actuator, 1, small.nc, plant.control_dim)
        rng = np.random.default_rng(i)
        t0 = time.perf_counter()
        env.physics.set_state_vector(rnd.x_init[i])
        x = env.physics.state()[None]
        ctrl.reset(x)
        x_last = x.copy()
        for t in range(cfg.naive_steps):
            dec = sch.schedule_cvxpy(sensor.queue[0], sensor.battery_j[0], sensor.aoi[0], links.sc_power_w,
                                     small.sensing_j, float(np.linalg.norm(x_last - x0)), ctrl.error_model)
            a = np.array([np.isfinite(dec.a) and dec.a > 0.5])
            gamma = np.array([1.0 if a[0] else (dec.gamma if np.isfinite(dec.gamma) else 0.0)])
            gamma = np.clip(gamma, a.astype(float), 1.0)
            delivered = a & channel.transmit(rng, np.where(a, links.sc_power_w, 0.0))
            sensor.step(a, delivered, gamma, links.sc_power_w)
            ctrl.observe(x, delivered)
            if delivered[0]:
                x_last = x.copy()
            plan = ctrl.plan(small.nc)
            ca = channel.transmit(rng, np.array([links.ca_power_w]))
            u = act.apply(plan, ca)
            env.step(u[0])
            x = (env.physics.state() + rnd.noise[i, t])[None]
            env.physics.set_state_vector(x[0])
            ctrl.advance(plan[:, 0])
        total += time.perf_counter() - t0
    return total


def scheduler_per_decision(cfg: BenchConfig, error_model) -> tuple[float, float]:
    """(exact s/decision at N = sims per call, cvxpy s/decision)."""
    from wncs_mj.wireless import LyapunovScheduler, SchedulerConfig

    rng = np.random.default_rng(cfg.seed)
    n = cfg.sims
    sch = LyapunovScheduler(SchedulerConfig())
    q, pb = rng.uniform(0, 20, n), rng.uniform(0.5, 1, n)
    beta = rng.integers(1, 31, n).astype(float)
    r = rng.uniform(0, 0.1, n)
    err = error_model.predict(r, beta + 1)
    reps = 2000
    t0 = time.perf_counter()
    for _ in range(reps):
        sch.schedule(q, pb, beta, 3.4e-8, 1e-5, err)
    exact = (time.perf_counter() - t0) / (reps * n)
    sch.schedule_cvxpy(q[0], pb[0], beta[0], 3.4e-8, 1e-5, r[0], error_model)  # build once
    m = cfg.cvxpy_decisions
    t0 = time.perf_counter()
    for j in tqdm(range(m), desc="cvxpy scheduler", leave=False):
        sch.schedule_cvxpy(q[j % n], pb[j % n], beta[j % n], 3.4e-8, 1e-5, r[j % n], error_model)
    return exact, (time.perf_counter() - t0) / m


@dataclass(frozen=True)
class LoopTiming:
    """One timed closed loop: wall seconds of the loop and of its parts, and what it applied.

    Attributes:
        loop_s: ``run_evaluation`` closed-loop wall time (building the controller excluded).
        ctrl_s: seconds inside the controller's reset/observe/plan/advance.
        step_s: seconds inside ``plant.step``.
        u: (N, T, D') applied controls (non-finite replaced by 0), for the raw rows.
        x0: (N, D) initial states.
        diverged: how many simulations diverged (frozen in the loop; the raw rows step all).
    """

    loop_s: float
    ctrl_s: float
    step_s: float
    u: np.ndarray
    x0: np.ndarray
    diverged: int


def timed_loop(plant, method: str, sims: int, steps: int, seed: int, progress: bool) -> LoopTiming:
    """Run one method's closed loop with timed controller and plant (module docstring)."""
    ev = EvaluationConfig(plant=plant.name, methods=(method,), sims=sims, steps=steps, seed=seed,
                          clip=BENCH_CLIP)
    ctrl = _Timed(build_loop_controller(ev, plant, method), ("reset", "observe", "plan", "advance"))
    timed_plant = _Timed(plant, ("step",))
    res = run_evaluation(prepare_evaluation(ev, plant=timed_plant, controllers={method: ctrl}), progress=progress)
    tr = res.traces[method]
    u = np.where(np.isfinite(tr.u_applied), tr.u_applied, 0.0)
    return LoopTiming(res.wall_s[method], ctrl.seconds, timed_plant.seconds, u, tr.x_true[:, 0].copy(),
                      int((tr.diverged_at >= 0).sum()))


def scaling(cfg: BenchConfig, plant, method: str, sizes: tuple[int, ...], repeats: int,
            raw_max_sims: int) -> None:
    """Print the scaling table (module docstring): best of ``repeats`` interleaved runs per N."""
    print(f"{plant.name}, {method}: {cfg.steps} steps per simulation, {plant.n_substeps} physics "
          f"step(s) per control step, {mujoco.mjtIntegrator(int(plant.model.opt.integrator)).name}, "
          f"plant.nthread = {plant.nthread}, {os.cpu_count()} cores, load average at start "
          f"{os.getloadavg()[0]:.1f}")
    head = (f"{'N':>6}  {'loop':>7}  {'step':>7}  {'ctrl':>7}  {'rest':>7}  {'rollout':>7}  {'raw':>7}  "
            f"{'loop/roll':>9}  {'step/roll':>9}  {'loop/raw':>8}")
    rows = []
    for n in sizes:
        best: dict[str, float] = {}
        parts: LoopTiming | None = None
        for _ in range(repeats):
            lt = timed_loop(plant, method, n, cfg.steps, cfg.seed, progress=False)
            if parts is None or lt.loop_s < parts.loop_s:
                parts = lt
            roll = raw_rollout(plant, lt.u, lt.x0)
            best["rollout"] = min(best.get("rollout", np.inf), roll)
            if n <= raw_max_sims:
                best["raw"] = min(best.get("raw", np.inf), raw_mj_step(plant, lt.u, lt.x0))
        assert parts is not None
        per = 1e6 / (n * cfg.steps)
        loop, step, ctrl = parts.loop_s * per, parts.step_s * per, parts.ctrl_s * per
        roll = best["rollout"] * per
        raw_us, vs_raw = ((f"{best['raw'] * per:7.2f}", f"{parts.loop_s / best['raw']:7.2f}x") if "raw" in best
                          else (f"{'-':>7}", f"{'-':>8}"))
        if parts.diverged:
            print(f"note: N = {n}: {parts.diverged} simulations diverged (frozen; raw rows step all)")
        rows.append(f"{n:>6}  {loop:7.2f}  {step:7.2f}  {ctrl:7.2f}  {loop - step - ctrl:7.2f}  {roll:7.2f}  "
                    f"{raw_us}  {loop / roll:8.2f}x  {step / roll:8.2f}x  {vs_raw}")
        print(rows[-1] if len(rows) > 1 else head + "\n" + rows[-1], flush=True)
    print(f"(us per simulation-step, best of {repeats}; loop = step + ctrl + rest; load average at end "
          f"{os.getloadavg()[0]:.1f}; targets: loop/roll <= {TARGET_VS_ROLLOUT_1000:g}x at N = 1000, "
          f"loop/raw <= {TARGET_VS_RAW:g}x at N = 100)")


class _FreezeAfter:
    """Delegating controller whose planned actions turn non-finite from step ``after`` - 1
    on: every x_after is non-finite, so every simulation runs steps 0 .. after - 1 and is
    frozen after them."""

    def __init__(self, inner, after: int) -> None:
        self._inner, self._after, self._t = inner, after, 0

    def __getattr__(self, name: str):
        return getattr(self._inner, name)

    def plan(self, horizon: int) -> np.ndarray:
        out = np.array(self._inner.plan(horizon), dtype=np.float64)
        if self._t >= self._after - 1:
            out[:] = np.nan
        self._t += 1
        return out


def _controller(plant, method: str, ev: EvaluationConfig):
    if build_loop_controller is None:  # an older tree: the controller prepare_evaluation builds
        return prepare_evaluation(ev, plant=plant).controllers[method]
    return build_loop_controller(ev, plant, method)


def frozen_ratio(plant, method: str, sims: int, steps: int, seed: int, clip: str) -> tuple[float, float]:
    """(seconds of ``steps`` steps with every simulation frozen after step 10, seconds of 10 steps)."""
    out = []
    for t in (steps, 10):
        ev = EvaluationConfig(plant=plant.name, methods=(method,), sims=sims, steps=t, seed=seed, clip=clip)
        ctrl = _FreezeAfter(_controller(plant, method, ev), 10)
        res = run_evaluation(prepare_evaluation(ev, plant=plant, controllers={method: ctrl}), progress=False)
        if t == steps and not bool((res.traces[method].diverged_at >= 0).all()):
            raise RuntimeError("frozen bench: not every simulation froze")
        out.append(res.wall_s[method])
    return out[0], out[1]


def replay_parts(plant, method: str, lt: LoopTiming, tr, ev: EvaluationConfig) -> tuple[float, ...]:
    """(physics alone, controller alone, controller beside physics, physics beside the
    controller, scheduler alone) seconds, replayed on a loop's trace; "beside": the same
    controller calls with each step's ``plant.step`` run between its plan and its
    advance, as in the loop, the two timed apart (what each costs the other in caches)."""
    from wncs_mj.wireless import LyapunovScheduler, SchedulerConfig

    T = tr.u_applied.shape[1]
    xs, us = tr.x_true, np.where(np.isfinite(tr.u_applied), tr.u_applied, 0.0)
    t0 = time.perf_counter()
    for t in range(T):
        plant.step(xs[:, t], us[:, t])
    phys = time.perf_counter() - t0
    ctrl = _controller(plant, method, ev)
    delivered = tr.sc_delivered
    horizons = [ev.nc] * T  # the entries the loop asked for (wncs_mj.loop.stepper, "Plans")
    from wncs_mj.wireless import ActuatorCache

    if getattr(ctrl, "plans_prefix_stable", False) and hasattr(ActuatorCache, "entries_read") \
            and ev.ca_delay_steps == "0":
        horizons = ActuatorCache(ev.actuator, tr.sims, ev.nc, plant.control_dim).entries_read(
            tr.ca_delivered, T).tolist()
    with single_thread_torch():
        t0 = time.perf_counter()
        ctrl.reset(xs[:, 0])
        for t in range(T):
            ctrl.observe(xs[:, t], delivered[:, t])
            ctrl.plan(horizons[t])
            ctrl.advance(us[:, t])
        ctl = time.perf_counter() - t0
        beside = _Timed(_controller(plant, method, ev), ("reset", "observe", "plan", "advance"))
        stepped = _Timed(plant, ("step",))
        beside.reset(xs[:, 0])
        for t in range(T):
            beside.observe(xs[:, t], delivered[:, t])
            beside.plan(horizons[t])
            stepped.step(xs[:, t], us[:, t])
            beside.advance(us[:, t])
    links, _ = link_setup(ev)
    sch = LyapunovScheduler(SchedulerConfig(V=ev.V, delta=ev.delta))
    aoi_prev = np.concatenate([np.zeros((tr.sims, 1)), tr.aoi[:, :-1]], axis=1)
    err = np.where(np.isfinite(tr.error_estimate), tr.error_estimate, np.inf)
    t0 = time.perf_counter()
    for t in range(T):
        sch.schedule(tr.queue[:, t], tr.battery_j[:, t], aoi_prev[:, t], links.sc_power_w, ev.sensing_j, err[:, t])
    return phys, ctl, beside.seconds, stepped.seconds, time.perf_counter() - t0


def breakdown(cfg: BenchConfig, plant, method: str, sizes: tuple[int, ...], repeats: int, clip: str) -> None:
    """Print the breakdown table (module docstring)."""
    print(f"{plant.name}, {method}, clip={clip}: {cfg.steps} steps, {os.cpu_count()} cores, "
          f"load average at start {os.getloadavg()[0]:.1f}")
    print(f"{'N':>6}  {'loop':>7}  {'physics':>7}  {'ctrl':>7}  {'ctrl|ph':>7}  {'ph|ctrl':>7}  {'sched':>7}  "
          f"{'links+':>7}  {'loop/(phys+ctrl)':>16}  {'loop/(beside)':>19}  {'frozen/10':>9}   "
          f"(us per simulation-step; frozen: ratio)")
    for n in sizes:
        best: dict[str, float] = {}
        for _ in range(repeats):
            ev = EvaluationConfig(plant=plant.name, methods=(method,), sims=n, steps=cfg.steps, seed=cfg.seed,
                                  clip=clip)
            ctrl = _Timed(_controller(plant, method, ev), ("reset", "observe", "plan", "advance"))
            timed_plant = _Timed(plant, ("step",))
            res = run_evaluation(prepare_evaluation(ev, plant=timed_plant, controllers={method: ctrl}),
                                 progress=False)
            tr = res.traces[method]
            lt = LoopTiming(res.wall_s[method], ctrl.seconds, timed_plant.seconds, tr.u_applied, tr.x_true[:, 0],
                            int((tr.diverged_at >= 0).sum()))
            phys, ctl, beside, phys_beside, sched = replay_parts(plant, method, lt, tr, ev)
            fz, ten = frozen_ratio(plant, method, n, cfg.steps, cfg.seed, clip)
            for k, v in (("loop", lt.loop_s), ("in_ctrl", lt.ctrl_s), ("in_step", lt.step_s), ("phys", phys),
                         ("ctrl", ctl), ("beside", beside), ("phys_beside", phys_beside), ("sched", sched),
                         ("frozen", fz / ten)):
                best[k] = min(best.get(k, np.inf), v)
        per = 1e6 / (n * cfg.steps)
        rest = best["loop"] - best["in_ctrl"] - best["in_step"] - best["sched"]
        print(f"{n:>6}  {best['loop'] * per:7.2f}  {best['phys'] * per:7.2f}  {best['ctrl'] * per:7.2f}  "
              f"{best['beside'] * per:7.2f}  {best['phys_beside'] * per:7.2f}  {best['sched'] * per:7.2f}  "
              f"{rest * per:7.2f}  "
              f"{best['loop'] / (best['phys'] + best['ctrl']):15.2f}x  "
              f"{best['loop'] / (best['phys_beside'] + best['beside']):18.2f}x  {best['frozen']:8.2f}x", flush=True)
    print(f"(best of {repeats}; load average at end {os.getloadavg()[0]:.1f}; goals: loop/(phys+ctrl) <= 1.25x, "
          f"frozen/10 <= 1.1x)")


def replan_diff(plants: tuple[str, ...], sims: int, steps: int, seed: int, clip: str) -> None:
    """Print, per plant and learned method on the shipped checkpoints, how far
    ``replan="on-news"`` departs from ``every-step``: the largest |difference| in applied u
    and in stage cost over sims x steps (steps both ran), diverged counts, and whether
    every metric agrees as ``wncs evaluate`` prints it (``format_table``)."""
    from wncs_apps.eval.evaluate import _fmt

    print(f"replan on-news against every-step: {sims} sims x {steps} steps, clip={clip}, seed {seed}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'plant':24s} {'method':9s} {'max|du|':>9s} {'max|dJ|':>9s} {'div e/n':>8s} "
          f"{'t every':>8s} {'t news':>7s}  metrics differing as printed")
    for name in plants:
        plant = load_plant(name)
        runs = {}
        for mode in ("every-step", "on-news"):
            ev = EvaluationConfig(plant=name, methods=LEARNED_METHODS, sims=sims, steps=steps,
                                  seed=seed, clip=clip, replan=mode)
            runs[mode] = run_evaluation(prepare_evaluation(ev, plant=plant), progress=False)
        a, b = runs["every-step"], runs["on-news"]
        for m in a.traces:
            ta, tb = a.traces[m].padded(), b.traces[m].padded()  # the same T steps
            both = ta.ran_mask() & tb.ran_mask()
            with np.errstate(invalid="ignore"):
                du = np.abs(ta.u_applied - tb.u_applied)[both]
                dj = np.abs(ta.cost - tb.cost)[both]
            differ = [k for k in a.metrics[m] if _fmt(a.metrics[m][k]) != _fmt(b.metrics[m].get(k, float("nan")))]
            print(f"{name:24s} {m:9s} {du.max(initial=0.0):9.2e} {dj.max(initial=0.0):9.2e} "
                  f"{int((ta.diverged_at >= 0).sum()):>3d}/{int((tb.diverged_at >= 0).sum()):<4d} "
                  f"{a.wall_s[m]:7.1f}s {b.wall_s[m]:6.1f}s  "
                  + (", ".join(f"{k} {_fmt(a.metrics[m][k])}->{_fmt(b.metrics[m][k])}" for k in differ) or "none"),
                  flush=True)


TABLE_ROWS: tuple[tuple[int, int, str], ...] = ((100, 3000, "monotone"), (100, 3000, "range"),
                                                (1000, 200, "monotone"), (1000, 200, "range"))
"""The issue's rows: (sims, steps, clip); ``range`` is the default clip."""


def table_row(plant_name: str, sims: int, steps: int, clip: str, seed: int, frozen_after: int = 0,
              checkpoints: str | None = None) -> tuple[float, float]:
    """(closed-loop seconds of the proposed controller, seconds of the whole
    ``run_evaluation``: the loop and its metrics), building excluded, this process's tree;
    ``frozen_after`` > 0: every simulation frozen after that step (:class:`_FreezeAfter`);
    ``checkpoints``: the plant's folder of ``<method>/`` checkpoints (None: the tree's shipped)."""
    plant = load_plant(plant_name)
    kw = {"checkpoints": Path(checkpoints)} if checkpoints else {}
    run_evaluation(prepare_evaluation(EvaluationConfig(plant=plant_name, methods=("proposed",), sims=2, steps=5,
                                                       **kw), plant=plant), progress=False)  # warm-up
    ev = EvaluationConfig(plant=plant_name, methods=("proposed",), sims=sims, steps=steps, seed=seed, clip=clip,
                          **kw)
    given = {"proposed": _FreezeAfter(_controller(plant, "proposed", ev), frozen_after)} if frozen_after else None
    setup = prepare_evaluation(ev, plant=plant, controllers=given)
    t0 = time.perf_counter()
    res = run_evaluation(setup, progress=False)
    return res.wall_s["proposed"], time.perf_counter() - t0


def _row_in(tree: str, row: str, cfg: "BenchConfig", checkpoints: str | None = None) -> tuple[float, float]:
    """(loop, whole run_evaluation) seconds of one ``--table-row`` run in a fresh process on the source tree ``tree``
    (``checkpoints``: the same checkpoint folder for every tree; None: each tree's shipped)."""
    import subprocess
    import sys
    env = {**os.environ, "PYTHONPATH": tree}
    extra = ["--table-checkpoints", os.path.abspath(checkpoints)] if checkpoints else []
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--table-row", row, "--plant", cfg.plant,
                          "--seed", str(cfg.seed), *extra], env=env, cwd=tree, capture_output=True, text=True,
                         check=True)
    loop_s, whole_s = out.stdout.strip().splitlines()[-1].split()
    return float(loop_s), float(whole_s)


FROZEN_ROWS: tuple[tuple[int, int], ...] = ((100, 1000), (1000, 1000))
"""(sims, steps) of the frozen rows: every simulation frozen after step 10, against 10 steps."""


def frozen_table(cfg: "BenchConfig", other: str, repeats: int, checkpoints: str | None = None) -> None:
    """Print, per (sims, steps) of :data:`FROZEN_ROWS` and per tree (TREE before, this one
    after), the seconds of a run frozen after step 10 and of a 10-step run, and their
    ratio (goal <= 1.1x), for the closed loop and for the whole ``run_evaluation`` (the
    loop and its metrics); fresh processes, interleaved, best of ``repeats``."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"before": os.path.abspath(other), "after": here}
    best: dict[tuple[str, int, int, int], float] = {}
    print(f"load average at start {os.getloadavg()[0]:.1f}; before = {trees['before']}, after = {here}", flush=True)
    for _ in range(repeats):
        for n, t in FROZEN_ROWS:
            for name, tree in trees.items():
                for steps, row in ((t, f"{n},{t},monotone,10"), (10, f"{n},10,monotone")):
                    both = _row_in(tree, row, cfg, checkpoints)
                    for j, s in enumerate(both):
                        best[(name, n, steps, j)] = min(best.get((name, n, steps, j), np.inf), s)
                    print(f"  {name:6s} {n} x {steps}{' frozen after 10' if steps == t else ''}: loop {both[0]:.3f} s, "
                          f"with metrics {both[1]:.3f} s", flush=True)
    print("\n| run | part | before: frozen / 10 steps | after: frozen / 10 steps |\n|---|---|---|---|")
    for n, t in FROZEN_ROWS:
        for j, part in enumerate(("loop", "loop and metrics")):
            cells = [f"{best[(k, n, t, j)]:.3f} s / {best[(k, n, 10, j)]:.3f} s = "
                     f"{best[(k, n, t, j)] / best[(k, n, 10, j)]:.2f}x" for k in trees]
            print(f"| {n} sims x {t} steps, all frozen after step 10 | {part} | {cells[0]} | {cells[1]} |")
    print(f"(best of {repeats}, interleaved; load average at end {os.getloadavg()[0]:.1f})")


def table(cfg: BenchConfig, other: str, repeats: int, checkpoints: str | None = None) -> None:
    """Print the four rows, the tree TREE (before) against this one (after), interleaved
    (``checkpoints``: one checkpoint folder both trees evaluate; None: each its shipped)."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"before": os.path.abspath(other), "after": here}
    best: dict[tuple[str, int], float] = {}
    print(f"load average at start {os.getloadavg()[0]:.1f}; before = {trees['before']}, after = {here}", flush=True)
    for _ in range(repeats):
        for i, (n, t, clip) in enumerate(TABLE_ROWS):
            for name, tree in trees.items():
                s = _row_in(tree, f"{n},{t},{clip}", cfg, checkpoints)[0]
                best[(name, i)] = min(best.get((name, i), np.inf), s)
                print(f"  {name:6s} {n} x {t} {clip}: {s:.2f} s", flush=True)
    print("\n| run | before | after | before / after |\n|---|---|---|---|")
    for i, (n, t, clip) in enumerate(TABLE_ROWS):
        b, a = best[("before", i)], best[("after", i)]
        label = "`--clip monotone`" if clip == "monotone" else "default"
        print(f"| {n} sims x {t} steps, {label} | {b:.2f} s | {a:.2f} s | {b / a:.2f}x |")
    print(f"(best of {repeats}, interleaved; load average at end {os.getloadavg()[0]:.1f})")


def overlap(cfg: BenchConfig, plant, method: str, sizes: tuple[int, ...], repeats: int, clip: str) -> None:
    """Print, per N in ``--scaling-sims``, the closed loop with the physics in a worker
    thread beside the belief update (``stepper.OVERLAP_PHYSICS``) against without, in one
    process, interleaved, best of ``repeats``; the traces must be equal."""
    from wncs_mj.loop import stepper

    print(f"{plant.name}, {method}, clip={clip}: {cfg.steps} steps, {os.cpu_count()} cores, "
          f"load average at start {os.getloadavg()[0]:.1f}")
    for n in sizes:
        ev = EvaluationConfig(plant=plant.name, methods=(method,), sims=n, steps=cfg.steps, seed=cfg.seed, clip=clip)
        best = {False: np.inf, True: np.inf}
        traces = {}
        for _ in range(repeats):
            for on in (False, True):
                stepper.OVERLAP_PHYSICS = on
                try:
                    res = run_evaluation(prepare_evaluation(ev, plant=plant), progress=False)
                finally:
                    stepper.OVERLAP_PHYSICS = False
                best[on] = min(best[on], res.wall_s[method])
                traces[on] = res.traces[method]
        same = all(np.array_equal(getattr(traces[False], k), getattr(traces[True], k), equal_nan=True)
                   for k in ("x_true", "u_applied", "cost"))
        print(f"N = {n}: sequential {best[False]:.2f} s, overlapped {best[True]:.2f} s, "
              f"sequential / overlapped {best[False] / best[True]:.2f}x, traces equal: {same}", flush=True)
    print(f"(best of {repeats}, interleaved; load average at end {os.getloadavg()[0]:.1f})")


def idle_core(plant, sizes: tuple[int, ...], repeats: int, seed: int) -> None:
    """Print the ``--idle-core`` table (module docstring)."""
    import threading

    import wncs_mj.plants.plant as plant_module

    def busy(gap_s: float) -> None:  # the calling thread in Python, holding the GIL
        t = time.perf_counter()
        while time.perf_counter() - t < gap_s:
            pass

    inline_max = plant_module._INLINE_STEP_MAX
    go, done = threading.Semaphore(0), threading.Semaphore(0)
    job: dict = {}
    wake: list[float] = []  # the woken thread's wake-up times (s), per gap

    def worker() -> None:  # waits on a semaphore (asleep, its core idle), then one inline step
        while True:
            go.acquire()
            if "x" not in job:
                return
            t0 = time.perf_counter()
            plant.step(job["x"], job["u"])
            job["start"], job["end"] = t0, time.perf_counter()
            done.release()

    def on_caller(x, u) -> float:
        plant_module._INLINE_STEP_MAX = 1 << 62
        t0 = time.perf_counter()
        plant.step(x, u)
        return time.perf_counter() - t0

    def on_worker(x, u) -> float:
        plant_module._INLINE_STEP_MAX = 1 << 62
        job.update(x=x, u=u)
        t0 = time.perf_counter()
        go.release()
        done.acquire()
        wake.append(job["start"] - t0)
        return job["end"] - job["start"]

    def on_pool(x, u) -> float:
        plant_module._INLINE_STEP_MAX = 1
        t0 = time.perf_counter()
        plant.step(x, u)
        return time.perf_counter() - t0

    print(f"{plant.name}: {plant.n_substeps} physics step(s) a call, plant.nthread = {plant.nthread}, "
          f"{os.cpu_count()} cores, load average at start {os.getloadavg()[0]:.1f}")
    print(f"{'N':>6}  {'gap ms':>6}  {'caller':>8}  {'thread':>8}  {'wake':>6}  {'pool':>8}  "
          f"{'thread/caller':>13}  {'pool/caller':>11}   (us per call, medians)")
    rng = np.random.default_rng(seed)
    thread = threading.Thread(target=worker, name="idle-core-bench", daemon=True)
    thread.start()
    try:
        for n in sizes:
            x = 0.1 * rng.standard_normal((n, plant.state_dim))
            u = 0.1 * rng.standard_normal((n, plant.control_dim))
            for gap_ms in (0.0, 0.5, 1.0, 3.0):
                times: dict = {way: [] for way in (on_caller, on_worker, on_pool)}
                wake.clear()
                for _ in range(repeats):  # each way 100 calls in a row, the ways interleaved
                    for way, out in times.items():
                        for _ in range(100):
                            busy(gap_ms / 1e3)
                            out.append(way(x, u))
                c, w, p = (float(np.median(v)) * 1e6 for v in times.values())
                print(f"{n:>6}  {gap_ms:6.1f}  {c:8.0f}  {w:8.0f}  {float(np.median(wake)) * 1e6:6.0f}  {p:8.0f}  "
                      f"{w / c:12.2f}x  {p / c:10.2f}x", flush=True)
    finally:
        plant_module._INLINE_STEP_MAX = inline_max
        job.clear()
        go.release()
        thread.join()
    print(f"(load average at end {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    d = BenchConfig()
    for f, v in d.__dict__.items():
        ap.add_argument("--" + f.replace("_", "-"), type=type(v), default=v)
    ap.add_argument("--skip-naive", action="store_true",
                    help="skip the naive loop and the scheduler rows (fast iteration)")
    ap.add_argument("--scaling", action="store_true",
                    help="print the scaling table over --scaling-sims instead (module docstring)")
    ap.add_argument("--scaling-sims", default="100,1000,10000",
                    help="comma-separated batch sizes N for --scaling")
    ap.add_argument("--repeats", type=int, default=2, help="best-of runs per N for --scaling")
    ap.add_argument("--raw-max-sims", type=int, default=1000,
                    help="largest N that also times raw Python mj_step in --scaling")
    ap.add_argument("--breakdown", action="store_true",
                    help="print the loop's parts over --scaling-sims instead (module docstring)")
    ap.add_argument("--clip", default=BENCH_CLIP, help="clip of the --breakdown runs")
    ap.add_argument("--table", metavar="TREE", default=None,
                    help="print the issue's four rows, TREE's code (before) against this tree's (after)")
    ap.add_argument("--frozen-table", metavar="TREE", default=None,
                    help="print the frozen runs (all frozen after step 10) against 10 steps, TREE's code against this tree's")
    ap.add_argument("--overlap", action="store_true",
                    help="time the loop with the physics overlapped in a thread against without, over --scaling-sims")
    ap.add_argument("--idle-core", action="store_true",
                    help="time plant.step after idle gaps: calling thread, a woken thread, the pool (over --scaling-sims)")
    ap.add_argument("--table-row", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--table-checkpoints", metavar="DIR", default=None,
                    help="with --table / --frozen-table: the plant's checkpoint folder both trees evaluate "
                         "(default: each tree's shipped; their error models can differ, and with them how "
                         "often the plan cache replans)")
    ap.add_argument("--replan-diff", default=None, metavar="PLANTS",
                    help="comma-separated plants: print how far replan=on-news departs from every-step")
    args = vars(ap.parse_args())
    if args["table_row"] is not None:
        n, t, clip, *after = args["table_row"].split(",")
        print(*table_row(args["plant"], int(n), int(t), clip, args["seed"], int(after[0]) if after else 0,
                         args["table_checkpoints"]))
        return
    do_table, do_breakdown, clip = args.pop("table"), args.pop("breakdown"), args.pop("clip")
    do_frozen = args.pop("frozen_table")
    do_overlap = args.pop("overlap")
    do_idle_core = args.pop("idle_core")
    args.pop("table_row")
    table_checkpoints = args.pop("table_checkpoints")
    diff_plants = args.pop("replan_diff")
    if diff_plants is not None:
        replan_diff(tuple(diff_plants.split(",")), args["sims"], args["steps"], args["seed"], clip)
        return
    skip_naive = args.pop("skip_naive")
    do_scaling = args.pop("scaling")
    sizes = tuple(int(v) for v in args.pop("scaling_sims").split(","))
    repeats, raw_max_sims = args.pop("repeats"), args.pop("raw_max_sims")
    cfg = BenchConfig(**args)
    if do_table is not None:
        table(cfg, do_table, repeats, table_checkpoints)
        return
    if do_frozen is not None:
        frozen_table(cfg, do_frozen, repeats, table_checkpoints)
        return

    plant = load_plant(cfg.plant)
    method = cfg.method
    if missing_checkpoints(plant_checkpoints(None, plant.name), (method,)):
        print(f"note: no {method} checkpoint at {checkpoint_dir(plant_checkpoints(None, plant.name), method)}; "
              f"benchmarking the {REFERENCE_METHODS[0]} controller instead")
        method = REFERENCE_METHODS[0]
    ev = EvaluationConfig(plant=cfg.plant, methods=(method,), sims=cfg.sims, steps=cfg.steps, seed=cfg.seed,
                          clip=BENCH_CLIP)
    run_evaluation(prepare_evaluation(EvaluationConfig(plant=cfg.plant, methods=(method,), sims=2, steps=5),
                                      plant=plant), progress=False)  # warm-up (imports, thread pool)
    if do_scaling:
        scaling(cfg, plant, method, sizes, repeats, raw_max_sims)
        return
    if do_breakdown:
        breakdown(cfg, plant, method, sizes, repeats, clip)
        return
    if do_overlap:
        overlap(cfg, plant, method, sizes, repeats, clip)
        return
    if do_idle_core:
        idle_core(plant, sizes, repeats, cfg.seed)
        return
    lt = timed_loop(plant, method, cfg.sims, cfg.steps, cfg.seed, progress=True)
    loop_s, ctrl_s, step_s, u, x0 = lt.loop_s, lt.ctrl_s, lt.step_s, lt.u, lt.x0
    if lt.diverged:
        print(f"note: {lt.diverged} simulations diverged (frozen; raw rows step all)")
    raw_s = raw_mj_step(plant, u, x0)
    roll_s = raw_rollout(plant, u, x0)
    if not skip_naive:
        with single_thread_torch():  # same torch threading as the batched loop
            naive_meas = naive_loop(cfg, ev, plant, method)
        scale = (cfg.sims * cfg.steps) / (cfg.naive_sims * cfg.naive_steps)
        naive_s = naive_meas * scale
        exact_s, cvx_s = scheduler_per_decision(cfg, error_model_of(plant, method, ev))

    n_steps = cfg.sims * cfg.steps
    print()
    print(f"{plant.name}, {method}: {cfg.sims} sims x {cfg.steps} steps = {n_steps} control steps "
          f"({plant.n_substeps} physics step(s) each, {plant.model.opt.timestep} s, "
          f"{mujoco.mjtIntegrator(int(plant.model.opt.integrator)).name}), {os.cpu_count()} cores")
    rows = [
        ("batched loop (run_evaluation)", loop_s, "1.00x"),
        ("  of which controller calls", ctrl_s, f"{ctrl_s / loop_s:.0%} of the loop"),
        ("  of which plant.step calls", step_s, f"{step_s / loop_s:.0%} of the loop"),
        ("  of which the rest (wireless, trace)", loop_s - ctrl_s - step_s,
         f"{(loop_s - ctrl_s - step_s) / loop_s:.0%} of the loop"),
        ("raw mj_step, same controls", raw_s, f"loop / raw = {loop_s / raw_s:.2f}x (target <= {TARGET_VS_RAW:g}x)"),
        ("mujoco.rollout, same controls", roll_s, f"loop / rollout = {loop_s / roll_s:.2f}x"),
    ]
    if not skip_naive:
        rows.append((f"naive loop (scaled from {cfg.naive_sims}x{cfg.naive_steps})", naive_s,
                     f"naive / loop = {naive_s / loop_s:.1f}x"))
    w = max(len(r[0]) for r in rows)
    print(f"{'path'.ljust(w)}  {'wall s':>9}  {'us/step':>9}  ratio")
    for name, s, ratio in rows:
        print(f"{name.ljust(w)}  {s:9.3f}  {s / n_steps * 1e6:9.2f}  {ratio}")
    if skip_naive:
        print("(naive loop and scheduler rows skipped: --skip-naive)")
        return
    print(f"{'scheduler exact, per decision'.ljust(w)}  {'':>9}  {exact_s * 1e6:9.3f}  "
          f"cvxpy / exact = {cvx_s / exact_s:.0f}x (target >= {TARGET_SCHEDULER:g}x)")
    print(f"{'scheduler cvxpy, per decision'.ljust(w)}  {'':>9}  {cvx_s * 1e6:9.1f}")


def error_model_of(plant, method: str, ev: EvaluationConfig):
    """The error model of the benchmarked controller (rebuilt the same way)."""
    return build_loop_controller(ev, plant, method).error_model


if __name__ == "__main__":
    main()
