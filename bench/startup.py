"""``wncs evaluate``'s start-up: the wall time of a run of one step, cold and warm cache.

    python bench/startup.py [--plant double_pendulum_cubic] [--repeats 3]

Each row is the best of ``--repeats`` runs of ``wncs evaluate --plant P --sims 1 --steps 1``
as a fresh process (the default methods: the three learned ones and the oracle), so it is
the time to the first step plus one step and the exit: the imports (torch and the loop),
loading the checkpoints, the latent LQRs and the oracle's linearisation, LQR and
prediction-error fit. "cold" runs with an empty start-up cache (``wncs_mj.cache``: every
LQR solved with python-control, the oracle's error model fitted), "warm" with the cache
the first run filled, "off" with the cache disabled (``WNCS_CACHE_DIR=off``, as cold). The
goal is warm <= 2 s on the 2-core machine (issue "The paper's full sizes ...").
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

GOAL_S = 2.0


def run_once(plant: str, cache_dir: str) -> float:
    """Wall seconds of one ``wncs evaluate`` process of one step."""
    env = dict(os.environ, MUJOCO_GL="disable", WNCS_CACHE_DIR=cache_dir)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "wncs_apps.cli", "evaluate", "--plant", plant, "--sims", "1",
                    "--steps", "1", "--no-progress"], env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="double_pendulum_cubic")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="wncs-startup-") as tmp:
        cold = []
        for i in range(args.repeats):  # a new empty cache each time
            cold.append(run_once(args.plant, os.path.join(tmp, f"cold{i}")))
        warm_dir = os.path.join(tmp, "cold0")  # filled by the first cold run
        warm = [run_once(args.plant, warm_dir) for _ in range(args.repeats)]
        off = [run_once(args.plant, "off") for _ in range(args.repeats)]
    rows = [("cold cache", min(cold)), ("warm cache", min(warm)), ("cache off", min(off))]
    load = os.getloadavg()[0]
    print(f"wncs evaluate --plant {args.plant} --sims 1 --steps 1, best of {args.repeats} "
          f"(load average {load:.2f})\n")
    print("| start-up | wall s | vs cache off |")
    print("|---|---|---|")
    for name, s in rows:
        print(f"| {name} | {s:.2f} | {s / min(off):.2f}x |")
    print(f"\nwarm: {min(warm):.2f} s against the goal <= {GOAL_S} s: {'met' if min(warm) <= GOAL_S else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
