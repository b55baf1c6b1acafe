"""Your own sensor policy: send at an AoI threshold
================================================

A sensor policy of your own: send whenever the age of information reaches a threshold.

The policy sees only the documented, read-only view of each step (``view.aoi``,
``view.battery_j``, ``view.sc_power_w``, ...; :mod:`wncs_mj.wireless.sensor_policy`) and
returns which simulations send. It reads no error model, so it also runs controllers
that have none. Use it from the command line::

    wncs evaluate --plugin examples/aoi_threshold_policy.py --sensor-policy aoi-threshold \\
        --plant cartpole --methods oracle --plugin-option sensor_policy.threshold=8

or run this file, which compares it with the paper's Lyapunov policy::

    python examples/aoi_threshold_policy.py --sims 20 --steps 500
"""

from __future__ import annotations

import argparse

import numpy as np

from wncs_mj.plugins import register_sensor_policy


class AoIThresholdPolicy:
    """Send when beta_{t-1} >= ``threshold`` and the battery can pay for the packet."""

    def __init__(self, threshold: int) -> None:
        self.threshold = threshold

    def decide(self, view) -> np.ndarray:
        return (view.aoi >= self.threshold) & (view.battery_j >= view.sc_power_w)


def make_policy(plant, config, options) -> AoIThresholdPolicy:
    return AoIThresholdPolicy(threshold=int(options.get("threshold", 8)))


register_sensor_policy("aoi-threshold", make_policy)


def main(argv: list[str] | None = None) -> None:
    """Compare the AoI-threshold policy with the paper's Lyapunov policy and print the table."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--sims", type=int, default=20)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args(argv)
    print(f"cartpole / oracle, {args.sims} sims x {args.steps} steps, outage 0.05")
    print(f"{'policy':>14} {'sent/sim':>9} {'aoi_mean':>9} {'total_cost':>11} {'bounded':>8}")
    for policy in ("lyapunov", "aoi-threshold"):
        cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=args.sims, steps=args.steps,
                               outage=0.05, sensor_policy=policy)
        m = run_evaluation(prepare_evaluation(cfg), progress=False).metrics["oracle"]
        print(f"{policy:>14} {m['sc_scheduled']:9.1f} {m['aoi_mean']:9.2f} {m['total_cost']:11.4f} "
              f"{m['bounded_fraction']:8.2f}")


if __name__ == "__main__":
    main()
