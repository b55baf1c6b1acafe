"""Collection throughput: the `wncs collect` code path against raw mujoco.rollout and a
dm-control ``env.step`` loop, on the same model and thread count, in one run.

    python bench/collect.py [--plant double_pendulum_cubic] [--trajectories 2000]
        [--steps 50] [--threads K] [--repeats 3]

Prints transitions/s (control steps) of each path (best of ``--repeats``, the two batched paths interleaved) and the ratios.
Target: collection >= 0.8x raw rollout and well ahead of the env loop. The collection
path here keeps every rollout (``divergence_factor = inf``) so that all three paths do the
same number of control steps; it includes drawing states and actions, the transmission,
the divergence checks and assembling the arrays.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import math  # noqa: E402

import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402

from wncs_apps.training.collect import CollectConfig, collect_with_config  # noqa: E402
from wncs_mj.plants import force_command, load_plant  # noqa: E402
from wncs_mj.tasks import load_from_path  # noqa: E402


def best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="double_pendulum_cubic")
    ap.add_argument("--trajectories", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--env-steps", type=int, default=5000)
    args = ap.parse_args()

    plant = load_plant(args.plant, nthread=args.threads)
    n, t = args.trajectories, args.steps
    config = CollectConfig(n_trajectories=n, n_steps=t, seed=0, batch_size=min(n, 1000),
                           divergence_factor=math.inf)
    collect_with_config(plant, CollectConfig(n_trajectories=8, n_steps=2,
                                             divergence_factor=math.inf), progress=False)

    # Raw mujoco.rollout: same model, thread count, batch size, physics steps; inputs ready.
    rng = np.random.default_rng(0)
    k = plant.n_substeps
    pool = mujoco.rollout.Rollout(nthread=args.threads)
    datas = [mujoco.MjData(plant.model) for _ in range(args.threads)]
    b = config.batch_size
    init = plant.physics_initial_state(plant.sample_initial_states(rng, b))
    ctrl = np.repeat(force_command(plant, rng.uniform(plant.control_low, plant.control_high,
                                                      (b, t, plant.control_dim))), k, axis=1)
    ctrl = np.ascontiguousarray(ctrl)
    out = np.empty((b, t * k, init.shape[1]))

    def raw() -> None:
        for _ in range(math.ceil(n / b)):
            pool.rollout(plant.model, datas, init, ctrl, nstep=t * k, state=out)

    raw()
    # Interleave the two batched paths so load from other processes hits both alike.
    t_collect = t_raw = math.inf
    for _ in range(args.repeats):
        t_collect = min(t_collect, best_of(1, lambda: collect_with_config(plant, config,
                                                                          progress=False)))
        t_raw = min(t_raw, best_of(1, raw))
    pool.close()

    # dm-control env.step loop (one environment, serial by nature).
    env = load_from_path(plant.xml_path, random=0, terminate_on_divergence=False,
                         time_limit=1e9)
    actions = rng.uniform(plant.control_low, plant.control_high,
                          (args.env_steps, plant.control_dim))

    def env_loop() -> None:
        env.reset()
        for a in actions:
            env.step(a)

    t_env = best_of(args.repeats, env_loop)

    rate_collect = n * t / t_collect
    rate_raw = n * math.ceil(n / b) * b * t / n / t_raw
    rate_env = args.env_steps / t_env
    print(f"plant {plant.name}, {args.threads} threads, {n} x {t} steps, "
          f"physics {plant.n_substeps} step(s) of {plant.model.opt.timestep} s "
          f"({mujoco.mjtIntegrator(plant.model.opt.integrator).name}), best of {args.repeats}")
    print(f"{'path':<28}{'transitions/s':>16}{'vs raw rollout':>16}{'vs env loop':>14}")
    for name, rate in (("collection (wncs collect)", rate_collect),
                       ("raw mujoco.rollout", rate_raw), ("dm-control env.step", rate_env)):
        print(f"{name:<28}{rate:>16,.0f}{rate / rate_raw:>16.2f}{rate / rate_env:>14.1f}")
    ok = rate_collect >= 0.8 * rate_raw
    print(f"target collection >= 0.8x raw rollout: {'met' if ok else 'NOT met'} "
          f"({rate_collect / rate_raw:.2f}x)")


if __name__ == "__main__":
    main()
