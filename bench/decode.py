"""Benchmark: per-step cost of projection decoding against network decoding.

One step of the latent loop (:meth:`wncs_mj.koopman.lqr.LatentLQR.act_step`: w* from the
latent LQR, decode to u, re-encode) for each learned method of a plant's shipped
checkpoints, at batch N (default 100 and 1000 simulations), from latent states encoded
from the plant's initial box (scaled by ``--box``). Time: best of ``--repeats`` runs of
``--steps`` consecutive steps, one torch thread (as the closed loop runs). Prints, per
method and N, the time per step of each decode and their ratio. The machine's load
enters both decodes alike only when they are measured in one run: compare ratios, not
absolute times across runs.

    python bench/decode.py [--plant double_pendulum_cubic] [--batches 100,1000]
                           [--steps 10] [--repeats 3] [--box 1] [--seed 0]

After the per-step table, the same methods in whole closed loops (``--loop-sims`` x
``--loop-steps``, over the default link, from the initial box): the wall time of each
decode and their ratio, what the experiments pay (most steps start near the holding
control, where the projection converges in a few iterations).

``--warm-start`` instead measures the warm start the projection does not use: the
proposed model's projection started at the action last sent to each simulation (and
every later plan entry at the entry before it) against the cold start at u_hold, in the
closed loop of ``--sims`` x ``--study-steps`` per cell (U_max x box x link on the
nonaffine_map sets), printing the bounded and settled shares, the total cost and the
wall time of each.

``--study`` instead measures why projection decoding does or does not help over the
link (README, "Decoding the latent control"): where the proposed model puts the fold
of its torque map against the plant's, and closed-loop runs of the proposed model
(``--sims`` x ``--study-steps``, clip ``range``, box ``--box``) under each decode with
perfect communication and over the default link at each V in ``--vs``, printing the
bounded and settled shares, the share of applied control entries with 1 < |u| (past
the true fold), the belief error ||x_tilde - x|| before divergence against the
scheduler's E_hat, and the share of sends that E_hat forced. Also the same with the
monotone clip (|u| <= 1). Each line is one run's measurement.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from wncs_mj.control.base import clip_limits
from wncs_mj.control.koopman_lqr import KoopmanLQRController
from wncs_mj.control.registry import LEARNED_METHODS, checkpoint_dir, plant_checkpoints
from wncs_mj.koopman.lqr import DECODE_MODES
from wncs_mj.plants import load_plant


def initial_states(plant: object, n: int, box: float, rng: np.random.Generator) -> np.ndarray:
    """(n, D) states uniform in the plant's initial box scaled by ``box`` about x0."""
    x0 = np.asarray(plant.target_state, float)  # type: ignore[attr-defined]
    return x0 + box * (plant.sample_initial_states(rng, n) - x0)  # type: ignore[attr-defined]


def time_steps(ctl: KoopmanLQRController, x: np.ndarray, steps: int, repeats: int) -> float:
    """Best-of-``repeats`` seconds per act_step over ``steps`` steps from g_x(x)."""
    z0 = ctl.model.encode_state(torch.as_tensor(x, dtype=torch.float32)).detach()
    ctl.lqr.act_step(z0)  # warm
    best = np.inf
    for _ in range(repeats):
        z = z0
        t0 = time.perf_counter()
        for _ in range(steps):
            _, z = ctl.lqr.act_step(z)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def loop_table(plant_name: str, folder: object, sims: int, steps: int, seed: int) -> list[str]:
    """Whole closed loops per learned method under each decode (module docstring)."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    lines = [f"closed loop, {sims} sims x {steps} steps over the default link, seed {seed} "
             "(a diverged simulation is frozen: compare walls where the bounded shares agree)",
             f"{'method':<9} " + " ".join(f"{d + ' s':>14} {'bounded':>8}" for d in DECODE_MODES) + f" {'ratio':>8}"]
    for method in LEARNED_METHODS:
        wall, bounded = {}, {}
        for d in DECODE_MODES:
            cfg = EvaluationConfig(plant=plant_name, methods=(method,), checkpoints=folder, sims=sims,
                                   steps=steps, seed=seed, decode=d)
            prepared = prepare_evaluation(cfg)
            t0 = time.perf_counter()
            res = run_evaluation(prepared, progress=False)
            wall[d] = time.perf_counter() - t0
            bounded[d] = res.metrics[method]["bounded_fraction"]
        lines.append(f"{method:<9} " + " ".join(f"{wall[d]:>14.2f} {bounded[d]:>8.2f}" for d in DECODE_MODES)
                     + f" {wall['projection'] / wall['network']:>8.1f}")
    return lines


class WarmStartController(KoopmanLQRController):
    """The warm start ``--warm-start`` measures (module docstring): each plan's first
    entry is decoded from the action last sent to that simulation, every later entry
    from the entry before it (``replan="every-step"`` only)."""

    _u_sent: torch.Tensor | None = None

    @torch.no_grad()
    def plan(self, horizon: int | None = None) -> np.ndarray:
        h = self.nc if horizon is None else int(horizon)
        z = self._require()
        if not self._zs or self._zs[0] is not z:
            self._zs, self._us, self._news = [z], [], None
        while len(self._us) < h:
            start = self._us[-1] if self._us else self._u_sent
            if start is not None and start.shape[0] != z.shape[0]:
                start = None
            u, z_next = self.lqr.act_step(self._zs[-1], start)
            self._us.append(u)
            self._zs.append(z_next)
        return torch.stack(self._us[:h], dim=1).double().numpy()

    def advance(self, u_sent: np.ndarray) -> None:
        self._u_sent = torch.as_tensor(np.asarray(u_sent), dtype=torch.float32)
        super().advance(u_sent)


def warm_start_study(args: argparse.Namespace) -> int:
    """Cold (u_hold) against warm starts of the proposed model's projection (module docstring)."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
    from wncs_mj.loop.closed_loop import build_loop_controller

    print(f"proposed, projection decode, {args.sims} sims x {args.study_steps} steps, seed {args.seed}")
    print(f"{'U_max':<6} {'box':>4} {'link':<8} {'start':<6} {'bounded':>8} {'settled':>8} {'total':>9} {'wall_s':>7}")
    for tag, u_max in (("u3", 3.0), ("u1p5", 1.5)):
        for box in (1.0, 2.0):
            for link in ("perfect", "link"):
                cfg = EvaluationConfig(plant=f"models/nonaffine_map/double_pendulum_cubic_{tag}.xml",
                                       methods=("proposed",), checkpoints=f"checkpoints/nonaffine_map/{tag}",
                                       sims=args.sims, steps=args.study_steps, seed=args.seed,
                                       perfect_comms=link == "perfect", decode="projection",
                                       initial_box_scale=box)
                for start in ("cold", "warm"):
                    ctl = build_loop_controller(cfg, load_plant(cfg.plant), "proposed")
                    if start == "warm":  # the same controller, its plans warm-started
                        ctl.__class__ = WarmStartController
                    prepared = prepare_evaluation(cfg, controllers={"proposed": ctl})
                    t0 = time.perf_counter()
                    res = run_evaluation(prepared, progress=False)
                    wall = time.perf_counter() - t0
                    m = res.metrics["proposed"]
                    print(f"{u_max:<6g} {box:>4g} {link:<8} {start:<6} {m['bounded_fraction']:>8.2f} "
                          f"{m['stabilised_fraction']:>8.2f} {m['total_cost']:>9.4g} {wall:>7.1f}", flush=True)
    return 0


def fold_table(plant: object, folder: object) -> list[str]:
    """Where the proposed model's one-step velocity response to u_j peaks, against MuJoCo's.

    From the target state, u = s e_j for s on [0, U_max]: the change of joint j's
    velocity over one control period, predicted (model.predict) and true (plant.step).
    """
    from wncs_mj.koopman.checkpoint import load_checkpoint

    model, _ = load_checkpoint(checkpoint_dir(folder, "proposed"), plant)
    x0 = np.asarray(plant.target_state, float)  # type: ignore[attr-defined]
    D, Dp = len(x0), plant.control_dim  # type: ignore[attr-defined]
    s = np.linspace(0.0, float(np.max(plant.control_high)), 201)  # type: ignore[attr-defined]
    lines = []
    for j in range(Dp):
        u = np.zeros((len(s), Dp))
        u[:, j] = s
        x = np.tile(x0, (len(s), 1))
        v = D // 2 + j  # joint j's velocity
        # the response to u: the velocity change less the one at u = 0
        true = plant.step(x, u)[:, v] - plant.step(x, 0 * u)[:, v]  # type: ignore[attr-defined]
        pred = (model.predict_numpy(x, u[:, None, :])[:, 1, v]
                - model.predict_numpy(x, 0 * u[:, None, :])[:, 1, v])
        # the fold: where the response in the small-u direction is largest
        at_t = s[np.argmax(true * np.sign(true[5]))]
        at_p = s[np.argmax(pred * np.sign(pred[5]))]
        k = int(np.argmin(np.abs(s - 1.75)))
        lines.append(f"u_{j + 1}: true fold at |u| = {at_t:.3f}, model's at {at_p:.3f}; at u = 1.75 the "
                     f"velocity change is {true[k]:.4g} (true) against {pred[k]:.4g} (model)")
    return lines


def study(args: argparse.Namespace) -> int:
    """The over-the-link measurements (module docstring, ``--study``)."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    plant = load_plant(args.plant)
    folder = args.checkpoints or plant_checkpoints(None, plant.name)
    for line in fold_table(plant, folder):
        print(line)
    runs = [("perfect", True, 10.0, "range")] + [(f"V={v:g}", False, v, "range") for v in args.vs]
    runs += [("perfect", True, 10.0, "monotone"), ("V=10", False, 10.0, "monotone")]
    if args.link_only:
        runs = [r for r in runs if not r[1]]
    print(f"proposed, {args.sims} sims x {args.study_steps} steps, box x{args.box:g}, seed {args.seed}")
    print(f"{'decode':<11} {'clip':<9} {'link':<8} {'bounded':>8} {'settled':>8} {'|u|>1':>7} "
          f"{'err_p90':>8} {'Ehat_med|err>d':>15} {'forced':>7} {'sc/step':>8} {'wall_s':>7}")
    for label, perfect, V, clip in runs:
        for decode in DECODE_MODES:
            cfg = EvaluationConfig(plant=args.plant, methods=("proposed",), checkpoints=folder,
                                   sims=args.sims, steps=args.study_steps, seed=args.seed, V=V,
                                   perfect_comms=perfect, clip=clip, decode=decode,
                                   initial_box_scale=args.box)
            t0 = time.perf_counter()
            res = run_evaluation(prepare_evaluation(cfg), progress=False)
            wall = time.perf_counter() - t0
            tr = res.traces["proposed"]
            T = tr.scheduled.shape[1]
            div = np.asarray(tr.diverged_at)
            ran = np.arange(T)[None, :] < np.where(div < 0, T, div)[:, None]
            u = np.asarray(tr.u_applied)[ran]
            err = np.asarray(tr.error_true)[ran]
            est = np.asarray(tr.error_estimate)[ran]
            big = err > cfg.delta
            sched = np.asarray(tr.scheduled)[ran]
            forced = np.asarray(tr.error_forced)[ran]
            print(f"{decode:<11} {clip:<9} {label:<8} {np.mean(div < 0):>8.2f} "
                  f"{res.metrics['proposed']['stabilised_fraction']:>8.2f} "
                  f"{np.mean(np.abs(u) > 1.0 + 1e-9):>7.3f} {np.percentile(err, 90):>8.3g} "
                  f"{(np.median(est[big]) if big.any() else float('nan')):>15.3g} "
                  f"{(forced.sum() / max(sched.sum(), 1)):>7.3f} {np.mean(sched):>8.3f} {wall:>7.0f}",
                  flush=True)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plant", default="double_pendulum_cubic")
    p.add_argument("--checkpoints", default=None, help="folder holding <method>/ (default: shipped)")
    p.add_argument("--batches", default="100,1000")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--box", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--study", action="store_true", help="the over-the-link study instead of the timing")
    p.add_argument("--warm-start", action="store_true", help="the warm-start study instead of the timing")
    p.add_argument("--loop-sims", type=int, default=100)
    p.add_argument("--loop-steps", type=int, default=300, help="0: no closed-loop table")
    p.add_argument("--sims", type=int, default=20)
    p.add_argument("--study-steps", type=int, default=500)
    p.add_argument("--link-only", action="store_true", help="--study: leave out the perfect-comms runs")
    p.add_argument("--vs", type=lambda t: [float(v) for v in t.split(",") if v.strip()], default=[1.0, 2.0, 10.0])
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.study:
        return study(args)
    if args.warm_start:
        return warm_start_study(args)
    plant = load_plant(args.plant)
    folder = args.checkpoints or plant_checkpoints(None, plant.name)
    bounds = clip_limits(plant, "range")
    batches = [int(b) for b in args.batches.split(",") if b.strip()]
    print(f"plant {plant.name}, box x{args.box:g}, {args.steps} steps, best of {args.repeats}, 1 torch thread")
    print(f"{'method':<9} {'N':>6} " + " ".join(f"{d + ' ms/step':>20}" for d in DECODE_MODES) + f" {'ratio':>8}")
    for method in LEARNED_METHODS:
        ctls = {d: KoopmanLQRController.from_checkpoint(checkpoint_dir(folder, method), plant,
                                                        clip_bounds=bounds, decode=d)
                for d in DECODE_MODES}
        for n in batches:
            x = initial_states(plant, n, args.box, np.random.default_rng(args.seed))
            t = {d: time_steps(c, x, args.steps, args.repeats) for d, c in ctls.items()}
            ratio = t["projection"] / t["network"]
            print(f"{method:<9} {n:>6} " + " ".join(f"{1e3 * t[d]:>20.3f}" for d in DECODE_MODES)
                  + f" {ratio:>8.1f}")
    if args.loop_steps > 0:
        for line in loop_table(args.plant, folder, args.loop_sims, args.loop_steps, args.seed):
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
