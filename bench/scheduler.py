"""Benchmark: exact vectorised scheduler vs the cvxpy reference, time per decision.

Target: the exact solver is >= 1000x faster per decision than cvxpy. Prints a table.

    python bench/scheduler.py [--n-exact 100000] [--n-cvxpy 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from wncs_mj.koopman.error_model import PredictionErrorModel
from wncs_mj.wireless import LyapunovScheduler, SchedulerConfig

TARGET_RATIO = 1000.0


@dataclass(frozen=True)
class BenchConfig:
    n_exact: int = 100_000
    n_cvxpy: int = 300
    seed: int = 0
    repeats: int = 5


def instances(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return {
        "queue": rng.uniform(0, 20, n),
        "battery_j": rng.uniform(0, 1, n),
        "aoi_prev": rng.integers(1, 31, n).astype(float),
        "sc_power_w": rng.uniform(0, 1, n),
        "sensing_j": np.full(n, 1e-5),
        "x_norm": rng.uniform(0, 3, n),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-exact", type=int, default=BenchConfig.n_exact)
    p.add_argument("--n-cvxpy", type=int, default=BenchConfig.n_cvxpy)
    p.add_argument("--seed", type=int, default=BenchConfig.seed)
    args = p.parse_args()
    cfg = BenchConfig(n_exact=args.n_exact, n_cvxpy=args.n_cvxpy, seed=args.seed)
    rng = np.random.default_rng(cfg.seed)
    sched = LyapunovScheduler(SchedulerConfig())
    rows = []
    for label, a4 in (("convex (c1>=0)", 5e-4), ("SDP (c1<0)", -5e-4)):
        model = PredictionErrorModel(2, (0.02, 0.01, 0.01, a4, 2e-3))
        inst = instances(rng, cfg.n_exact)
        err = model.predict(inst["x_norm"], inst["aoi_prev"] + 1)
        args_exact = (inst["queue"], inst["battery_j"], inst["aoi_prev"], inst["sc_power_w"], inst["sensing_j"], err)
        sched.schedule(*args_exact)  # warm
        best = np.inf
        for _ in range(cfg.repeats):
            t0 = time.perf_counter()
            sched.schedule(*args_exact)
            best = min(best, time.perf_counter() - t0)
        exact_s = best / cfg.n_exact
        # exact solver plus the error-model evaluation the loop does each step, at the
        # loop's batch size (100 sims): per-call overhead included
        small = {k: v[:100] for k, v in inst.items()}
        best_small = np.inf
        for _ in range(200):
            t0 = time.perf_counter()
            e_small = model.predict(small["x_norm"], small["aoi_prev"] + 1)
            sched.schedule(small["queue"], small["battery_j"], small["aoi_prev"], small["sc_power_w"],
                           small["sensing_j"], e_small)
            best_small = min(best_small, time.perf_counter() - t0)
        exact_with_model_s = best_small / 100
        sched.schedule_cvxpy(*(inst[k][0] for k in ("queue", "battery_j", "aoi_prev", "sc_power_w", "sensing_j", "x_norm")), model)
        t0 = time.perf_counter()
        for i in tqdm(range(cfg.n_cvxpy), desc=f"cvxpy {label}", leave=False):
            sched.schedule_cvxpy(
                inst["queue"][i], inst["battery_j"][i], inst["aoi_prev"][i], inst["sc_power_w"][i],
                inst["sensing_j"][i], inst["x_norm"][i], model,
            )
        cvx_s = (time.perf_counter() - t0) / cfg.n_cvxpy
        rows.append((label, exact_s, exact_with_model_s, cvx_s))
    print(f"{'problem':<16} {'exact us/dec':>13} {'N=100 +E_hat us':>15} {'cvxpy ms/solve':>15} {'ratio':>10} {'target':>8}")
    ok = True
    for label, ex, exm, cv in rows:
        ratio = cv / exm
        ok &= ratio >= TARGET_RATIO
        print(f"{label:<16} {ex * 1e6:13.4f} {exm * 1e6:15.4f} {cv * 1e3:15.3f} {ratio:10.0f} {'>=' + str(int(TARGET_RATIO)):>8}")
    print(f"exact us/dec at N={cfg.n_exact} vectorised; cvxpy {cfg.n_cvxpy} solves each (CLARABEL, DPP); ratio = cvxpy / (exact + E_hat at N=100)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
