"""The numbers the paper prints in its Results section, transcribed with their labels.

Each entry names the experiment (the paper's figure/table label), a key that the
experiment's ``summary`` uses for our own measurement of the same quantity, the value
as printed, and where the paper prints it. The report puts ours beside these.

Notes on transcription (paper ``stability_aware_wncs.tex``, Section V):

* Fig. total_cost, tanh double pendulum: "all three methods achieve stability with
  relatively low costs 0.1116, 0.1040 and 0.1052 respectively". The sentence does not
  name the order; we read it as DKAC, DKUC, proposed, the order of the paper's two
  other lists of three (cartpole and the cubic control costs).
* The cubic pendulum's DKAC/DKUC total costs are not printed; the paper prints their
  time-averaged control costs and the "99.9 %" reduction only.
* Table stat_no_of_a counts SC transmissions per simulation of T = 1000 steps; our
  summary gives the same count scaled to 1000 steps when a preset runs fewer steps
  (the key says so).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperNumber:
    """One printed number.

    Attributes:
        experiment: the experiment name (= the paper's figure/table label).
        key: the key of our matching value in that experiment's summary.
        label: what the number is, in words.
        value: the value as printed.
        where: the paper's sentence or table cell it comes from.
    """

    experiment: str
    key: str
    label: str
    value: float
    where: str


_TC = "total_cost"
_ST = "stat_no_of_a"

PAPER_NUMBERS: tuple[PaperNumber, ...] = (
    # --- Fig. total_cost (100 sims x 1000 steps, V = 10) ---
    PaperNumber(_TC, "double_pendulum_tanh/dkac/total_cost", "total cost, tanh pendulum, DKAC",
                0.1116, "Sec. V-B-2, 'costs 0.1116, 0.1040 and 0.1052 respectively' (order assumed)"),
    PaperNumber(_TC, "double_pendulum_tanh/dkuc/total_cost", "total cost, tanh pendulum, DKUC",
                0.1040, "Sec. V-B-2, same sentence (order assumed)"),
    PaperNumber(_TC, "double_pendulum_tanh/proposed/total_cost",
                "total cost, tanh pendulum, proposed", 0.1052,
                "Sec. V-B-2, same sentence (order assumed)"),
    PaperNumber(_TC, "cartpole/dkac/total_cost", "total cost, cartpole, DKAC", 0.3328,
                "Sec. V-B-2, 'DKAC and the proposed method achieve low costs of 0.3328 and 0.34'"),
    PaperNumber(_TC, "cartpole/proposed/total_cost", "total cost, cartpole, proposed", 0.34,
                "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "cartpole/dkuc/total_cost", "total cost, cartpole, DKUC", 194.8,
                "Sec. V-B-2, 'DKUC model incurs a significantly higher cost of 194.8'"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/total_cost",
                "total cost, cubic pendulum, proposed", 0.1607,
                "Sec. V-B-2, 'only the proposed method maintains a low total cost 0.1607'"),
    PaperNumber(_TC, "double_pendulum_cubic/reduction_vs_best_baseline_pct",
                "total-cost reduction of proposed vs the better of DKAC/DKUC, cubic (%)", 99.9,
                "Sec. V-B-2, 'total cost reduction is 99.9% compared to both baseline models'"),
    PaperNumber(_TC, "double_pendulum_cubic/dkac/control_cost",
                "time-averaged control cost, cubic pendulum, DKAC", 114.04,
                "Sec. V-B-2, 'control costs for DKAC, DKUC, and the proposed method are 114.04, 217.93 and 0.057'"),
    PaperNumber(_TC, "double_pendulum_cubic/dkuc/control_cost",
                "time-averaged control cost, cubic pendulum, DKUC", 217.93, "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/control_cost",
                "time-averaged control cost, cubic pendulum, proposed", 0.057,
                "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/sc_per_step",
                "time-averaged SC transmissions per step, cubic pendulum (all three methods)", 0.104,
                "Sec. V-B-2, 'number of SC transmissions remains at 0.104 across all three methods'"),
    # --- Table stat_no_of_a (tanh pendulum, V = 20, 20 dB, 100 sims x 1000 steps) ---
    PaperNumber(_ST, "outage=0.0001/aoi_mean", "mean AoI, outage 1e-4", 19.89, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.0001/aoi_var", "variance of AoI, outage 1e-4", 1.37, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.0001/sc_per_1000_steps",
                "SC transmissions per 1000 steps, outage 1e-4", 50.07, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/aoi_mean", "mean AoI, outage 1e-3", 18.53, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/aoi_var", "variance of AoI, outage 1e-3", 17.39, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/sc_per_1000_steps",
                "SC transmissions per 1000 steps, outage 1e-3", 53.45, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/aoi_mean", "mean AoI, outage 1e-2", 9.6, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/aoi_var", "variance of AoI, outage 1e-2", 44.56, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/sc_per_1000_steps",
                "SC transmissions per 1000 steps, outage 1e-2", 103.37, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/aoi_mean", "mean AoI, outage 1e-1", 2.19, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/aoi_var", "variance of AoI, outage 1e-1", 2.59, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/sc_per_1000_steps",
                "SC transmissions per 1000 steps, outage 1e-1", 454.38, "Table stat_no_of_a"),
    # --- Fig. battery_usage_k / totalcost_k (text) ---
    PaperNumber("battery_usage_k", "max_sc_power_w", "largest per-packet SC power in the figure (W)",
                1.0, "Sec. V-B-6, 'the transmission power reaches up to 1 W'"),
)


def paper_numbers_for(experiment: str) -> tuple[PaperNumber, ...]:
    """The printed numbers belonging to one experiment, in transcription order."""
    return tuple(p for p in PAPER_NUMBERS if p.experiment == experiment)


# The paper's stated wireless parameters (Table simulation_par), used by the report to
# restate DESIGN.md's transmit-power finding from the wireless layer's own formula.
PAPER_NOISE_DBM_PER_HZ: float = -168.0
PAPER_BANDWIDTH_HZ: float = 2.4e9
PAPER_SNR_DB: float = 20.0
PAPER_KAPPA: float = 10.0
PAPER_OUTAGE: float = 1e-3
PAPER_MAX_POWER_W: float = 1.0
"""The paper's figures battery_usage_snr/battery_usage_k reach about 1 W."""
