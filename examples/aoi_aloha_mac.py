"""Your own medium access: age-threshold ALOHA
===========================================

A medium access of your own: age-threshold ALOHA on C shared sub-channels.

Once its age of information reaches a threshold (and its battery can pay), each loop
sends with probability 1/W per step (W the back-off window: it sends when its drawn
back-off is 0), on a sub-channel it picks at random; two or more senders on one
sub-channel collide (the battery pays, the AoI does not reset). The random persistence
breaks the lock-step of loops that start alike, which makes deterministic senders
collide every time. ``random_access = True`` asks the loop for the per-(loop,
simulation) draws (``draws.channel_u``, ``draws.backoff``), the same ones the built-in
random accesses use::

    wncs evaluate --plugin examples/aoi_aloha_mac.py --loops cartpole:oracle*4 --channels 1 \\
        --mac aoi-aloha --plugin-option medium_access.threshold=4

    python examples/aoi_aloha_mac.py --sims 10 --steps 500
"""

from __future__ import annotations

import argparse

import numpy as np

from wncs_mj.plugins import register_medium_access
from wncs_mj.wireless.link import AccessOutcome


class AoIAloha:
    random_access = True  # draw sub-channels and back-offs for us

    def __init__(self, channels: int, threshold: int) -> None:
        self.channels, self.threshold = channels, threshold

    def access(self, req, t, draws) -> AccessOutcome:
        ready = req.active & (req.aoi_prev >= self.threshold) & (req.battery_j >= req.sc_power_w)
        want = ready & (draws.backoff[:, t] == 0)  # persistence 1/W
        channel = np.minimum((draws.channel_u[:, t] * self.channels).astype(int), self.channels - 1)
        onehot = want[..., None] & (channel[..., None] == np.arange(self.channels))  # (N, K, C)
        senders_there = np.take_along_axis(onehot.sum(axis=1), channel, axis=1)  # (N, K)
        none = np.zeros_like(want)
        return AccessOutcome(sent=want, gamma=want.astype(float), collided=want & (senders_there >= 2),
                             deferred=ready & ~want, error_forced=none, unserved=none, demand=ready)


def make_mac(plant, config, options) -> AoIAloha:
    return AoIAloha(config.channels, int(options.get("threshold", 4)))


register_medium_access("aoi-aloha", make_mac)


def main(argv: list[str] | None = None) -> None:
    """Compare slotted ALOHA, CSMA and age-threshold ALOHA on one sub-channel and print the table."""
    from wncs_mj.loop import EvaluationConfig
    from wncs_mj.loop.multi_loop import MultiLoopConfig, parse_loops, prepare_multi_loop, run_multi_loop

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--sims", type=int, default=10)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args(argv)
    ev = EvaluationConfig(sims=args.sims, steps=args.steps)
    print(f"4 cartpole:oracle loops on 1 sub-channel, back-off window 4, {args.sims} sims x {args.steps} steps")
    print(f"{'mac':>14} {'utilisation':>11} {'collisions':>10} {'aoi_mean':>9} {'bounded':>8}")
    for mac in ("slotted-aloha", "csma", "aoi-aloha"):
        cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*4"), evaluation=ev, channels=1, mac=mac,
                              backoff_window=4)
        agg = run_multi_loop(prepare_multi_loop(cfg), progress=False).aggregate
        print(f"{mac:>14} {agg['channel_utilisation']:11.3f} {agg['collision_share']:10.3f} "
              f"{agg['mean_aoi_mean']:9.2f} {agg['bounded_share']:8.2f}")


if __name__ == "__main__":
    main()
