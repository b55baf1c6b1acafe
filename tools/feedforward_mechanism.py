"""Measure the latent LQR's feed-forward (EvaluationConfig ``feedforward``) and why it matters.

    python tools/feedforward_mechanism.py [--sims 50] [--steps 1000] [--seed 0]
        [--plants double_pendulum_cubic,double_pendulum_tanh,cartpole]
        [--links perfect,default] [--clips range] [--feedforwards equilibrium,plain] [--out FILE.json]

For each plant x link (``perfect``: perfect communication; ``default``: the paper's
default link) x clip x feed-forward (``equilibrium``, ``plain``), runs ``wncs
evaluate``'s ``prepare_evaluation`` / ``run_evaluation`` on the shipped checkpoints and
prints one markdown row per method: bounded share (the paper's "stable"), settled share,
mean true cost, total cost, ``clip_share`` (share of applied steps with an entry at the
clip bound: saturation), the share of applied steps with an entry past h's monotone
branch (|u_i| > 1 on the cubic u - u^3/3: past the fold), and the first command's |u|
(max over entries, mean over simulations) before the clip, decoded from the encoded
initial state (the belief of step 0), and after it (the applied u_0). The oracle ignores
the feed-forward, so it runs once per plant x link x clip (under ``equilibrium``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from wncs_mj.atomic import atomic_write_text  # noqa: E402
from wncs_mj.control.base import FEEDFORWARDS  # noqa: E402
from wncs_mj.control.registry import LEARNED_METHODS, METHODS  # noqa: E402
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.loop.trace import Trace  # noqa: E402
from wncs_mj.plants import Plant, load_plant  # noqa: E402

PLANTS = ("double_pendulum_cubic", "double_pendulum_tanh", "cartpole")


def past_monotone_share(trace: Trace, plant: Plant) -> float:
    """Share of applied steps (steps run) with some entry of u_applied outside h's
    monotone branch (``plant.monotone_control_low/high``; |u| > 1 on the cubic)."""
    ran = trace.ran_mask()
    u = trace.u_applied
    with np.errstate(invalid="ignore"):
        past = ((u < plant.monotone_control_low - 1e-9) | (u > plant.monotone_control_high + 1e-9)).any(axis=2)
    n = ran.sum()
    return float((past & ran).sum() / n) if n else float("nan")


def first_command(controller: Any, x_init: np.ndarray) -> float:
    """Mean over simulations of max_i |u_i| of the first command before the clip:
    w = latent_action(g_x(x_init)), u = decode_control_at(w, z) (network decode)."""
    lqr = controller.lqr
    with torch.no_grad():
        z = controller.model.encode_state(torch.as_tensor(x_init, dtype=torch.float32))
        u = controller.model.decode_control_at(lqr.latent_action(z), z)
    return float(np.abs(u.double().numpy()).max(axis=1).mean())


def measure(plant_name: str, link: str, clip: str, feedforward: str, sims: int, steps: int,
            seed: int) -> list[dict[str, Any]]:
    """One evaluation; one dict per method (module doc)."""
    plant = load_plant(plant_name)
    methods = LEARNED_METHODS if feedforward != FEEDFORWARDS[0] else METHODS  # the oracle once
    cfg = EvaluationConfig(plant=plant_name, methods=methods, sims=sims, steps=steps, seed=seed,
                           perfect_comms=link == "perfect", clip=clip, feedforward=feedforward)
    setup = prepare_evaluation(cfg, plant=plant)
    t0 = time.perf_counter()
    res = run_evaluation(setup, progress=False)
    wall = time.perf_counter() - t0
    rows = []
    for m in methods:
        met, tr = res.metrics[m], res.traces[m]
        ctrl = setup.controllers[m]
        raw = first_command(ctrl, tr.x_true[:, 0]) if hasattr(ctrl, "lqr") else float("nan")
        rows.append({
            "plant": plant_name, "link": link, "clip": clip, "feedforward": feedforward if m != "oracle" else "-",
            "method": m, "sims": sims, "steps": steps, "seed": seed,
            "bounded": met["bounded_fraction"], "settled": met["stabilised_fraction"],
            "true_cost": met["true_cost"], "total_cost": met["total_cost"],
            "sc_per_step": met["sc_per_step"], "clip_share": met["clip_share"],
            "past_fold_share": past_monotone_share(tr, plant),
            "first_u_raw": raw,
            "first_u_applied": float(np.abs(tr.u_applied[:, 0]).max(axis=1).mean()),
            "w_eq_norm": float(np.linalg.norm(ctrl.lqr.w_eq)) if hasattr(ctrl, "lqr") else float("nan"),
            "wall_s": wall,
        })
    return rows


HEADER = ("| plant | link | clip | ff | method | bounded | settled | true cost | total cost | SC/step | "
          "clip_share | past fold | first abs(u) raw | first abs(u) applied |")


def row_md(r: dict[str, Any]) -> str:
    return (f"| {r['plant']} | {r['link']} | {r['clip']} | {r['feedforward']} | {r['method']} | "
            f"{r['bounded']:.0%} | {r['settled']:.0%} | {r['true_cost']:.3g} | {r['total_cost']:.3g} | "
            f"{r['sc_per_step']:.3g} | {r['clip_share']:.1%} | {r['past_fold_share']:.1%} | "
            f"{r['first_u_raw']:.3g} | {r['first_u_applied']:.3g} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", type=int, default=50)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plants", default=",".join(PLANTS))
    ap.add_argument("--links", default="perfect,default")
    ap.add_argument("--clips", default="range")
    ap.add_argument("--feedforwards", default=",".join(FEEDFORWARDS),
                    help="feed-forwards to run (the oracle runs with the first listed, equilibrium)")
    ap.add_argument("--out", default=None, help="also write every row as JSON here")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1), flush=True)
    for plant in args.plants.split(","):
        for link in args.links.split(","):
            for clip in args.clips.split(","):
                for ff in args.feedforwards.split(","):
                    for r in measure(plant, link, clip, ff, args.sims, args.steps, args.seed):
                        rows.append(r)
                        print(row_md(r), flush=True)
                    if args.out:
                        atomic_write_text(args.out, json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
