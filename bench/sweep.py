"""Sweep throughput: the same small grid with the local executor and with Ray.

    PYTHONPATH=. python bench/sweep.py [--workers 2] [--sims 40] [--steps 500]
        [--snr-dbs 10,20,30,40] [--methods proposed,dkac] [--block-sims B]
        [--cores 16,64,256] [--no-project]

Runs ``wncs_apps.eval.sweep.sweep`` on the grid (cubic pendulum, methods x SNR points, fresh output
folders so nothing is cached) once with ``local`` (in this process, one block after the
other) and once with ``ray`` started here with ``--workers`` CPUs, checks the two
``results.csv`` are byte-identical, and prints wall time, Ray's start-up time (separate:
``ray.init`` plus a warm-up sweep in which every worker imports torch and MuJoCo once),
us per simulation-step and the ratio local / ray (target >= 1.6 with 2 workers).

The projection: the paper preset's closed-loop work (every evaluation the experiments
ask for, counted by running each experiment with its evaluations shrunk to 1 simulation
and at most 100 steps, recording the real sizes) in simulation-steps, times 3 seeds,
times the measured local cost per simulation-step, divided by C cores, for each C in
``--cores``. It assumes the paper's runs cost what the bench grid's runs cost per
simulation-step (N = 100 batches cost less per simulation-step than the bench's, so it
is an upper bound there) and perfect spreading (at least C blocks: use ``--block-sims``
on a cluster). It leaves out the error-model experiment (no closed loop) and Ray's
start-up.

torch runs single-threaded in every worker (the loop sets it; OMP/MKL threads are 1).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

torch.set_num_threads(1)

from wncs_apps.eval.executor import RayExecutor  # noqa: E402
from wncs_apps.eval.sweep import sweep  # noqa: E402


def grid(args: argparse.Namespace) -> dict:
    return {"plant": "double_pendulum_cubic", "methods": args.methods.split(","),
            "snr_db": [float(x) for x in args.snr_dbs.split(",")], "sims": args.sims, "steps": args.steps}


def paper_sim_steps() -> tuple[int, int]:
    """(simulation-steps, evaluations) of the paper preset's closed-loop runs, one seed."""
    from wncs_apps.eval.experiments import EXPERIMENT_NAMES, base, experiment_module
    from wncs_apps.eval.presets import experiment_config

    seen: dict[str, int] = {}
    real = base.evaluate

    def counting(settings, cache, progress, on_block=None, **kwargs):  # type: ignore[no-untyped-def]
        cfg = base.EvaluationConfig(**settings)
        seen[base.stable_hash(cfg.to_dict())] = cfg.sims * cfg.steps * len(cfg.methods)
        small = dict(settings, sims=1, steps=min(cfg.steps, 100))
        return real(small, cache, False, on_block, **kwargs)

    base.evaluate = counting  # type: ignore[assignment]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name in EXPERIMENT_NAMES:
                if name == "poly_error_vs_real_error":
                    continue
                module = experiment_module(name)
                module.run(experiment_config("paper", name), Path(tmp) / name, False,
                           base.EvaluationCache.under(Path(tmp)))
    finally:
        base.evaluate = real  # type: ignore[assignment]
    return sum(seen.values()), len(seen)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--sims", type=int, default=40)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--snr-dbs", default="10,20,30,40")
    p.add_argument("--methods", default="proposed,dkac")
    p.add_argument("--block-sims", type=int, default=None)
    p.add_argument("--cores", default="16,64,256")
    p.add_argument("--no-project", action="store_true")
    args = p.parse_args()
    g = grid(args)
    runs = len(g["methods"]) * len(g["snr_db"])
    sim_steps = runs * args.sims * args.steps
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        sweep(g, Path(tmp) / "local", block_sims=args.block_sims, progress=False)
        local_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ex = RayExecutor(workers=args.workers)
        start_s = time.perf_counter() - t0
        try:
            # warm-up (counted with the start-up): every worker imports torch/MuJoCo and
            # loads the plant once, as a long-lived cluster's workers have done already
            sweep(dict(g, sims=1, steps=2, snr_db=[0.5 + i for i in range(2 * args.workers)]),
                  Path(tmp) / "warm", executor=ex, progress=False)
            start_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            sweep(g, Path(tmp) / "ray", executor=ex, block_sims=args.block_sims, progress=False)
            ray_s = time.perf_counter() - t0
        finally:
            ex.close()
        same = (Path(tmp) / "local" / "results.csv").read_bytes() == (Path(tmp) / "ray" / "results.csv").read_bytes()
    us = 1e6 * local_s / sim_steps
    print(f"grid: {runs} (point x method) runs of {args.sims} sims x {args.steps} steps "
          f"({sim_steps} simulation-steps), block_sims={args.block_sims}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("| executor | workers | wall (s) | Ray start (s) | us / sim-step | local / this |")
    print("|---|---|---|---|---|---|")
    print(f"| local | 1 | {local_s:.1f} | - | {us:.1f} | 1.00 |")
    print(f"| ray | {args.workers} | {ray_s:.1f} | {start_s:.1f} | {1e6 * ray_s / sim_steps:.1f} | "
          f"{local_s / ray_s:.2f} (target >= 1.6; {local_s / (ray_s + start_s):.2f} with start-up) |")
    print(f"results.csv local == ray: {same}")
    if args.no_project:
        return
    total, evals = paper_sim_steps()
    work_s = 3 * total * us * 1e-6
    print(f"paper preset: {evals} evaluations, {total} simulation-steps per seed; at 3 seeds and "
          f"{us:.1f} us / sim-step (measured above, one worker): {work_s / 60:.1f} CPU-minutes")
    print("| cores C | projected wall (min) |")
    print("|---|---|")
    for c in (int(x) for x in args.cores.split(",")):
        print(f"| {c} | {work_s / c / 60:.2f} |")


if __name__ == "__main__":
    main()
