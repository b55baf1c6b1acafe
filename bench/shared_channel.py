"""Shared-channel cost: K loops in one scenario against K separate single-loop runs.

    python bench/shared_channel.py [--loops SPEC] [--sims 100] [--steps 1000]
        [--channels 2] [--repeats 1] [--macs scheduled,csma]

Runs the scenario of ``--loops`` (default 16 loops, a mix of the three shipped plants
under the proposed controller, ``--clip monotone`` so the cubic pendulum does not diverge
and freeze: frozen simulations cost no physics and would flatter either side) with the
medium access of each of ``--macs`` (``scheduled``: the joint Lyapunov scheduler; ``csma``
and the other random-access MACs: the loops decide alone and contend) and C =
``--channels``, then each of its K loops alone (a
one-loop scenario on the same plant, method and the same pre-drawn randomness as that
loop in the shared run, so the same initial states, fading and noise), interleaved,
best of ``--repeats``. Prints wall time and us per loop-step (one loop, one simulation,
one step) of each, and the ratio shared / sum of separate (target <= 1.2), per MAC, all
in one process (on a busy machine only the ratios measured in one run compare). Only the
closed loop is timed (not building controllers or drawing randomness).

The shared run batches loops of one plant and method into one stepper
(:mod:`wncs_mj.loop.multi_loop`), so the coupling adds one vectorised joint-scheduler call
(or medium-access) call per step and no per-loop Python work; the separate runs pay the
per-step overhead once per loop.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from wncs_mj.loop import EvaluationConfig  # noqa: E402
from wncs_mj.loop.multi_loop import (LoopGroup, MultiLoopConfig, MultiLoopSetup, parse_loops,  # noqa: E402
                                     prepare_multi_loop, run_multi_loop)
from wncs_mj.wireless.link import MEDIUM_ACCESS, AccessDraws  # noqa: E402

DEFAULT_LOOPS = "double_pendulum_tanh:proposed*6,double_pendulum_cubic:proposed*5,cartpole:proposed*5"


def separate_setups(shared: MultiLoopSetup) -> list[MultiLoopSetup]:
    """One one-loop setup per loop of ``shared``, each with that loop's randomness rows."""
    n = shared.sims
    out: list[MultiLoopSetup] = []
    for g in shared.groups:
        for j, k in enumerate(g.loop_indices):
            rows = slice(j * n, (j + 1) * n)
            rnd = g.randomness.rows(rows)
            cfg = MultiLoopConfig(loops=(shared.config.loops[k],), evaluation=shared.config.evaluation,
                                  channels=1, scheduler="lyapunov", mac=shared.config.mac,
                                  backoff_window=shared.config.backoff_window)
            group = LoopGroup(plant=g.plant, method=g.method, controller=g.controller, loop_indices=(0,),
                              randomness=rnd, checkpoint_hash=g.checkpoint_hash)
            out.append(MultiLoopSetup(config=cfg, groups=(group,), links=shared.links,
                                      draws=AccessDraws(*(d[:, :, k:k + 1] for d in shared.draws)),
                                      settings=shared.settings))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", default=DEFAULT_LOOPS)
    ap.add_argument("--sims", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--channels", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--macs", default="scheduled,csma", help=f"comma-separated, of {', '.join(MEDIUM_ACCESS)}")
    args = ap.parse_args(argv)
    ev = EvaluationConfig(sims=args.sims, steps=args.steps, clip="monotone", outage=0.05)
    macs = [m.strip() for m in args.macs.split(",") if m.strip()]
    loops = parse_loops(args.loops)
    K = len(loops)
    loop_steps = K * args.sims * args.steps
    plants: dict = {}
    controllers: dict = {}
    rows: list[str] = []
    for mac in macs:
        cfg = MultiLoopConfig(loops=loops, evaluation=ev, channels=args.channels, mac=mac)
        shared = prepare_multi_loop(cfg, plants, controllers)
        alone = separate_setups(shared)
        best_shared, best_sep = float("inf"), float("inf")
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = run_multi_loop(shared, progress=False)
            best_shared = min(best_shared, time.perf_counter() - t0)
            t0 = time.perf_counter()
            for s in alone:
                run_multi_loop(s, progress=False)
            best_sep = min(best_sep, time.perf_counter() - t0)
        agg = result.aggregate
        rows.append(f"| {mac} | {K} separate single-loop runs (sum) | {best_sep:.2f} | "
                    f"{1e6 * best_sep / loop_steps:.2f} | 1.00x |")
        rows.append(f"| {mac} | one shared run | {best_shared:.2f} | {1e6 * best_shared / loop_steps:.2f} | "
                    f"**{best_shared / best_sep:.2f}x** (target <= 1.2x) |")
        print(f"{mac}: shared run stabilised share {agg['stabilised_share']:.3f}, channel utilisation "
              f"{agg['channel_utilisation']:.3f}, collision share {agg['collision_share']:.3f}")
    load = os.getloadavg()[0]
    print(f"{K} loops x {args.sims} sims x {args.steps} steps = {loop_steps:,} loop-steps, C = {args.channels}, "
          f"best of {args.repeats}, load average {load:.2f} (ratios measured in this one process)")
    print()
    print("| mac | run | wall s | us / loop-step | ratio |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
