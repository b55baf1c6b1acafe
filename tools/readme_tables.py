"""Re-measure the README's closed-loop tables on the shipped checkpoints, as markdown.

    python tools/readme_tables.py [--sims 50] [--steps 1000] [--seed 0] [--only perfect,default]

``perfect``: perfect communication (true state every step, every command delivered), per
plant and learned method and the oracle: bounded share (never left the divergence
bound: the paper's "stable"), settled share (the settle test), mean stage cost on the
true state, each under the equilibrium feed-forward and under the paper's plain one.
``default``: the paper's default setting on the cubic pendulum (``wncs evaluate
--plant double_pendulum_cubic``, 100 sims), every metric per method.

Everything runs through the same ``prepare_evaluation`` / ``run_evaluation`` as ``wncs
evaluate``, the feed-forward set by EvaluationConfig ``feedforward`` (``--feedforward``).
(Before, the plain controllers were built by hand without clip bounds, so they clipped to
the monotone branch |u| <= 1 while the equilibrium ones clipped to the range: the plain
column measured the clip, not the feed-forward.)
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")

from wncs_mj.control.base import FEEDFORWARDS  # noqa: E402
from wncs_mj.control.registry import LEARNED_METHODS  # noqa: E402
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.plants import load_plant  # noqa: E402

PLANTS = ("double_pendulum_tanh", "double_pendulum_cubic", "cartpole")
DEFAULT_ROWS = ("total_cost", "control_cost", "true_cost", "sc_scheduled", "sc_delivered", "aoi_mean",
                "peak_aoi_mean", "ca_failures", "bounded_fraction", "stabilised_fraction", "diverged",
                "error_bound_share")


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def perfect_table(sims: int, steps: int, seed: int) -> str:
    """The perfect-communication table (module doc)."""
    lines = ["| plant | method | " + " | ".join(f"{col} ({ff} ff)" for ff in FEEDFORWARDS
                                               for col in ("bounded", "settled", "mean true cost")) + " |",
             "|---|---|" + "---|" * 3 * len(FEEDFORWARDS)]
    for name in PLANTS:
        plant = load_plant(name)
        res = {ff: run_evaluation(prepare_evaluation(EvaluationConfig(
                   plant=name, methods=(*LEARNED_METHODS, "oracle") if ff == FEEDFORWARDS[0] else LEARNED_METHODS,
                   sims=sims, steps=steps, seed=seed, perfect_comms=True, feedforward=ff), plant=plant),
                   progress=False)
               for ff in FEEDFORWARDS}
        for m in (*LEARNED_METHODS, "oracle"):
            cells = []
            for ff in FEEDFORWARDS:  # the oracle has no feed-forward: its cells once
                met = res[ff].metrics.get(m)
                cells += ([f"{met['bounded_fraction']:.0%}", f"{met['stabilised_fraction']:.0%}",
                           _fmt(met["true_cost"])] if met else ["", "", ""])
            lines.append(f"| {name} | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def default_table(seed: int) -> str:
    """The paper's default setting on the cubic pendulum (module doc)."""
    cfg = EvaluationConfig(plant="double_pendulum_cubic", seed=seed)
    res = run_evaluation(prepare_evaluation(cfg), progress=False)
    methods = list(res.metrics)
    lines = ["| metric | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for key in DEFAULT_ROWS:
        lines.append(f"| {key} | " + " | ".join(_fmt(res.metrics[m][key]) for m in methods) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sims", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", default="perfect,default")
    args = parser.parse_args()
    for part in args.only.split(","):
        t0 = time.perf_counter()
        table = perfect_table(args.sims, args.steps, args.seed) if part == "perfect" else default_table(args.seed)
        print(f"## {part} ({time.perf_counter() - t0:.0f} s)\n\n{table}\n", flush=True)


if __name__ == "__main__":
    main()
