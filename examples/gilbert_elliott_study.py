"""Your own channel: a Gilbert-Elliott study at fixed power
========================================================

A channel study: i.i.d. Rician fading against a bursty Gilbert–Elliott channel at fixed power.

Under ``power = fixed`` the links send at ``tx_power_w`` whatever the channel, so the
packet losses follow the SNR threshold (and kappa, the path loss, the channel's law)
instead of staying at the outage target. This file registers ``ge-deep-fade``, the
built-in Gilbert–Elliott channel with deep, rare bad bursts (the parameters are its
options: a registered variant of a built-in), and sweeps the SNR threshold::

    wncs evaluate --plugin examples/gilbert_elliott_study.py --channel ge-deep-fade \\
        --power fixed --tx-power-w 1e-7 --plant cartpole --methods oracle

    python examples/gilbert_elliott_study.py --sims 20 --steps 500
"""

from __future__ import annotations

import argparse

from wncs_mj.plugins import register_channel
from wncs_mj.wireless.channel import GilbertElliottChannel, GilbertElliottConfig


def make_channel(plant, config) -> GilbertElliottChannel:
    return GilbertElliottChannel(GilbertElliottConfig(p_good_to_bad=0.02, p_bad_to_good=0.1,
                                                      good_gain_db=0.0, bad_gain_db=-30.0,
                                                      good_kappa=config.kappa, bad_kappa=0.0))


register_channel("ge-deep-fade", make_channel)

TX_POWER_W = 1e-7
"""Both links' power: 4.7 dB above the least power of the paper's outage target at 20 dB."""


def main(argv: list[str] | None = None) -> None:
    """Sweep the SNR threshold for i.i.d. Rician fading and the bursty channel and print the losses."""
    from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--sims", type=int, default=20)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args(argv)
    print(f"cartpole / oracle, fixed power {TX_POWER_W:g} W, {args.sims} sims x {args.steps} steps")
    print(f"{'channel':>13} {'snr_db':>6} {'sc_loss':>8} {'ca_loss':>8} {'total_cost':>11} {'bounded':>8}")
    for channel in ("rician", "ge-deep-fade"):
        for snr_db in (20.0, 25.0, 30.0, 35.0):
            cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=args.sims, steps=args.steps,
                                   channel=channel, power="fixed", tx_power_w=TX_POWER_W, snr_db=snr_db)
            m = run_evaluation(prepare_evaluation(cfg), progress=False).metrics["oracle"]
            print(f"{channel:>13} {snr_db:6.0f} {m['sc_outage_rate']:8.4f} {m['ca_outage_rate']:8.4f} "
                  f"{m['total_cost']:11.4f} {m['bounded_fraction']:8.2f}")


if __name__ == "__main__":
    main()
