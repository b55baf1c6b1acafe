"""Your own controller: LQR with its own Q and R
=============================================

A controller of your own: LQR with its own Q and R on MuJoCo's linearisation.

It implements the Controller protocol (:class:`wncs_mj.control.Controller`: ``reset``,
``observe``, ``plan``, ``advance`` and an ``error_model``), predicts its belief between
deliveries with the same linear model, and fits its prediction-error model with the
package's own tools, so the paper's Lyapunov sensor policy can schedule it. Results,
JSON, sweep rows and recordings carry its name, ``my-lqr``::

    wncs evaluate --plugin examples/lqr_controller.py --plant cartpole --methods oracle,my-lqr \\
        --plugin-option controller.q_scale=100

    python examples/lqr_controller.py --sims 20 --steps 500
"""

from __future__ import annotations

import argparse

import numpy as np

from wncs_mj.koopman.error_model import fit_error_model, sample_prediction_errors
from wncs_mj.plants.linearise import linearise, lqr_gain
from wncs_mj.plugins import register_controller


class MyLQR:
    """u = clip(u_hold - K (x - x0)), K = dlqr(A, B, q_scale Q, r_scale R)."""

    checkpoint_sha256 = None  # reads no checkpoint

    def __init__(self, plant, q_scale: float, r_scale: float, rng: np.random.Generator) -> None:
        self.lin = linearise(plant)  # centred differences of MuJoCo's step at the target
        self.K = lqr_gain(self.lin, q_scale * plant.state_weights, r_scale * plant.control_weights)
        self.low, self.high = plant.control_low, plant.control_high
        self.error_model = None
        x_norm, beta, error = sample_prediction_errors(self, plant, 2000, 30, rng)
        self.error_model = fit_error_model(x_norm, beta, error, rng=rng)

    def _step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        lin = self.lin
        return lin.x0 + (x - lin.x0) @ lin.A.T + (u - lin.u_hold) @ lin.B.T

    def reset(self, x_initial: np.ndarray) -> None:
        self.belief = np.array(x_initial, dtype=float)

    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        self.belief[delivered] = x[delivered]
        return self.belief.copy()

    def plan(self, horizon: int) -> np.ndarray:
        x, out = self.belief.copy(), []
        for _ in range(horizon):
            u = np.clip(self.lin.u_hold - (x - self.lin.x0) @ self.K.T, self.low, self.high)
            out.append(u)
            x = self._step(x, u)
        return np.stack(out, axis=1)

    def advance(self, u_sent: np.ndarray) -> None:
        self.belief = self._step(self.belief, u_sent)


def make_controller(plant, config, options, rng) -> MyLQR:
    return MyLQR(plant, float(options.get("q_scale", 10.0)), float(options.get("r_scale", 1.0)), rng)


register_controller("my-lqr", make_controller)


def main(argv: list[str] | None = None) -> None:
    """Run the oracle and my-lqr on the cart-pole and print their costs."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--sims", type=int, default=20)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args(argv)
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle", "my-lqr"), sims=args.sims, steps=args.steps)
    result = run_evaluation(prepare_evaluation(cfg), progress=False)
    print(f"cartpole, {args.sims} sims x {args.steps} steps")
    print(f"{'method':>8} {'total_cost':>11} {'true_cost':>10} {'sent/sim':>9} {'bounded':>8}")
    for method, m in result.metrics.items():
        print(f"{method:>8} {m['total_cost']:11.4f} {m['true_cost']:10.4f} {m['sc_scheduled']:9.1f} "
              f"{m['bounded_fraction']:8.2f}")


if __name__ == "__main__":
    main()
