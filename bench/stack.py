"""Benchmark: evaluations run alone against the same evaluations stacked into one batch.

The points of a sweep that differ only in the seed, the initial box or the noise level
(``wncs_mj.loop.closed_loop.STACKABLE_SETTINGS``) run as one batch under ``wncs
reproduce`` and ``wncs sweep`` (``eval.executor.plan_stacks``). Here: ``--seeds`` seeds x
boxes x1 and x2 of one method on one plant (``--sims`` simulations x ``--steps`` steps
each, one torch thread, best of ``--repeats``), run one after the other and then as one
stacked batch (``run_stacked``); printed per method and decode: both wall times, their
ratio, and whether every trace array and metric of every point is bit-identical.

    python bench/stack.py [--plant models/nonaffine_map/double_pendulum_cubic_u3.xml]
                          [--checkpoints checkpoints/nonaffine_map/u3] [--sims 20]
                          [--steps 300] [--seeds 3] [--repeats 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.loop.closed_loop import build_loop_controller, run_stacked
from wncs_mj.loop.trace import TRACE_FIELDS
from wncs_mj.plants import load_plant


def same(a: object, b: object, method: str) -> bool:
    """Every trace array and metric of two results equal, bit for bit (NaN equal to NaN)."""
    ta, tb = a.traces[method], b.traces[method]  # type: ignore[attr-defined]
    if any(not np.array_equal(getattr(ta, f), getattr(tb, f), equal_nan=True) for f in TRACE_FIELDS):
        return False
    ma, mb = a.metrics[method], b.metrics[method]  # type: ignore[attr-defined]
    return all(ma[k] == mb[k] or (np.isnan(ma[k]) and np.isnan(mb[k])) for k in ma)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plant", default="models/nonaffine_map/double_pendulum_cubic_u3.xml")
    p.add_argument("--checkpoints", default="checkpoints/nonaffine_map/u3")
    p.add_argument("--sims", type=int, default=20)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    plant = load_plant(args.plant)
    print(f"plant {plant.name}, {args.seeds} seeds x boxes x1, x2 = {2 * args.seeds} points of {args.sims} sims x "
          f"{args.steps} steps, best of {args.repeats}")
    print(f"{'method':<9} {'decode':<11} {'alone s':>8} {'stacked s':>10} {'ratio':>6}  bit-identical")
    for method, decode in (("oracle", "network"), ("proposed", "network"), ("dkac", "network"),
                           ("dkuc", "network"), ("proposed", "projection")):
        base = EvaluationConfig(plant=args.plant, methods=(method,), checkpoints=args.checkpoints,
                                sims=args.sims, steps=args.steps, decode=decode)
        cfgs = [dataclasses.replace(base, seed=s, initial_box_scale=b) for s in range(args.seeds) for b in (1.0, 2.0)]
        ctl = build_loop_controller(base, plant, method)
        best_alone = best_stacked = np.inf
        for _ in range(args.repeats):
            setups = [prepare_evaluation(c, plant=plant, controllers={method: ctl}) for c in cfgs]
            t0 = time.perf_counter()
            alone = [run_evaluation(s, progress=False) for s in setups]
            best_alone = min(best_alone, time.perf_counter() - t0)
            setups = [prepare_evaluation(c, plant=plant, controllers={method: ctl}) for c in cfgs]
            t0 = time.perf_counter()
            stacked = run_stacked(setups)
            best_stacked = min(best_stacked, time.perf_counter() - t0)
        identical = all(same(a, b, method) for a, b in zip(alone, stacked))
        print(f"{method:<9} {decode:<11} {best_alone:>8.2f} {best_stacked:>10.2f} {best_alone / best_stacked:>6.2f}  "
              f"{'yes' if identical else 'NO'}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
