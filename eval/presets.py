"""Sizes of ``wncs reproduce`` as data: ``quick`` (default), ``paper``, and ``tiny``
(tests only).

Each preset maps an experiment name to the keyword arguments of that experiment's
``Config`` (anything left out keeps the Config default, which is the paper's value),
plus a ``_recording`` entry for the headline rerun recording. Keys naming an
``EvaluationConfig`` field (``sims``, ``steps``, ``nc``, ``path_loss_db``, ...) override
the experiment's ``evaluation`` (validated there, :func:`wncs_apps.eval.experiments.base.with_evaluation`);
the others are the experiment's own (sweeps, subject). Presets are data: the
experiments run the same code at every size.

The path loss of the power experiments (battery_usage_snr, battery_usage_k,
totalcost_k) is POWER_PATH_LOSS_DB: the loss at which the least per-packet SC power for
kappa = 3 at 40 dB and outage 1e-3 (the paper's most demanding point) equals the 1 J
battery, i.e. 10 log10(1 W / 7.724e-5 W) = 41.12 dB with the paper's N0 = -168 dBm/Hz
and W = 2.4 GHz. With the paper's own parameters (0 dB) the powers are 3.4e-8 W at
20 dB and kappa 10, far below the paper's up-to-1 W figures (README, "Reproducing the paper"; the
report's transmit-power finding), and the 1 J battery could never run out.
"""

from __future__ import annotations

from typing import Any, Mapping

from wncs_mj.control.registry import METHODS
from wncs_mj.errors import ConfigError

POWER_PATH_LOSS_DB: float = 41.12
"""Extra path loss (dB) of the power experiments; see the module docstring."""

POWER_PATH_LOSSES_MAPPED: tuple[float, ...] = (0.0, 32.0)
"""The other path losses the power sweeps are repeated at (``path_loss_dbs``): 0 dB, the
paper's own parameters (no loss stated), and 32 dB, where both totalcost_k claims hold
but the largest packet costs ~0.22 W, not the paper's "up to 1 W"."""

CHECKPOINT_SETS: tuple[tuple[str, str], ...] = (("paper-data", "checkpoints/paper_data"),)
"""total_cost's other trainings beside the shipped checkpoints: the cart-pole's three
models trained on the paper's data protocol (5000 random-action trajectories x 2000 steps;
training/ship_paper_data.sh), judged side by side with the shipped ones."""

PRESET_NAMES: tuple[str, ...] = ("quick", "paper", "tiny")
"""Accepted by ``wncs reproduce --preset`` (``tiny`` is for tests)."""

_SNR_FULL = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
_POWER_U_MAXES_PAPER = (1.0, 1.5, 3.0)
"""Input ranges the paper preset's power sweeps map besides the shipped cubic's +-2."""

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # The paper's sizes: 100 simulations of 1000 steps (T = 200 for the CA experiment),
    # 1e5 error samples, full grids.
    "paper": {
        "poly_error_vs_real_error": {"samples": 100_000},
        "total_cost": {"sims": 100, "steps": 1000, "checkpoint_sets": CHECKPOINT_SETS},
        "consecutive_ca_failure": {"sims": 100, "steps": 200,
                                   "failures": (0, 5, 10, 15, 20, 25), "failure_starts": (5, 150), "boxes": (3.0,)},
        "stat_no_of_a": {"sims": 100, "steps": 1000},
        "battery_usage_snr": {"sims": 100, "steps": 1000, "snr_dbs": _SNR_FULL,
                              "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                              "u_maxes": _POWER_U_MAXES_PAPER},
        "battery_usage_k": {"sims": 100, "steps": 1000, "snr_dbs": _SNR_FULL,
                            "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                            "u_maxes": _POWER_U_MAXES_PAPER},
        "totalcost_k": {"sims": 100, "steps": 1000, "snr_dbs": _SNR_FULL,
                        "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                        "u_maxes": _POWER_U_MAXES_PAPER},
        "nonaffine_map": {"sims": 100, "steps": 1000, "seeds": 3},
        "shared_channel": {"sims": 100, "steps": 1000},
        "medium_access": {"sims": 100, "steps": 1000},
        "_recording": {"sims": 2, "steps": 1000},
    },
    # Sized to finish well within 15 minutes on 2 cores with the shipped checkpoints:
    # measured 4 min 20 s (wall) for all seven experiments and the recording; the paper
    # preset took 7 min 9 s on the same machine (the loop's cost is mostly per step, so
    # fewer simulations save less than one might expect).
    "quick": {
        "poly_error_vs_real_error": {"samples": 50_000},
        "total_cost": {"sims": 50, "steps": 1000, "checkpoint_sets": CHECKPOINT_SETS},
        "consecutive_ca_failure": {"sims": 50, "steps": 200, "failures": (0, 5, 10, 15, 20, 25),
                                   "failure_starts": (5, 150), "boxes": (3.0,)},
        "stat_no_of_a": {"sims": 50, "steps": 1000, "delta_multiples": (1.0,)},
        # the shipped cubic (+-2, where every run diverges) and U_max = 3, where the
        # proposed model holds (nonaffine_map); the paper preset adds 1 and 1.5
        "battery_usage_snr": {"sims": 20, "steps": 1000, "snr_dbs": _SNR_FULL,
                              "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                              "delta_multiples": (1.0,),
                              "u_maxes": (3.0,)},
        "battery_usage_k": {"sims": 20, "steps": 1000, "snr_dbs": _SNR_FULL,
                            "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                            "u_maxes": (3.0,)},
        "totalcost_k": {"sims": 20, "steps": 1000, "snr_dbs": _SNR_FULL,
                        "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": POWER_PATH_LOSSES_MAPPED,
                        "u_maxes": (3.0,)},
        # All four input ranges on their retrained, corner-covering checkpoint sets
        # (checkpoints/nonaffine_map/u<tag>/) x 2 boxes x 2 links x 3 seeds x 2 decodes,
        # under the default feed-forward only (the paper preset adds the plain one: at
        # U_max = 2 it moved no cell's bounded share by more than two simulations in 15);
        # the proposed model's projection decode costs ~100x the network's per step
        # (bench/decode.py). The cubic's failures show within ~30 steps.
        "nonaffine_map": {"sims": 5, "steps": 100, "seeds": 3, "feedforwards": ("equilibrium",)},
        "shared_channel": {"sims": 20, "steps": 300},
        # K = 16 only (C = 1 scarce, C = 2 with room): the K = 4 points told nothing the
        # K = 16, C = 2 point does not, and the K = 16 scenarios are the same as with them
        # (a scenario's draws do not depend on the other points), so ~30% less work
        "medium_access": {"sims": 20, "steps": 300, "loop_counts": (16,)},
        "_recording": {"sims": 2, "steps": 500},
    },
    # Tests only: the oracle controller (no checkpoint needed), minimal grids.
    "tiny": {
        "poly_error_vs_real_error": {"method": "oracle", "samples": 600, "max_beta": 12,
                                     "betas": (3, 6)},
        "total_cost": {"plants": ("double_pendulum_cubic", "cartpole"), "methods": ("oracle",),
                       "perfect_comms_method": "oracle", "include_oracle": False,
                       "sims": 2, "steps": 20, "variant_plants": ("double_pendulum_cubic",),
                       "box_scale": 2.0},
        "consecutive_ca_failure": {"method": "oracle", "sims": 2, "steps": 30, "nc": 5,
                                   "failures": (0, 6), "ca_failure_start": 10, "failure_starts": (5,)},
        "stat_no_of_a": {"method": "oracle", "sims": 2, "steps": 30, "outages": (1e-3, 1e-1),
                         "first_steps": 10, "delta_multiples": (1.0,), "feedback_outage": 0.1},
        "battery_usage_snr": {"method": "oracle", "sims": 2, "steps": 20, "deltas": (0.05, 0.4),
                              "snr_dbs": (20.0, 40.0), "path_loss_db": POWER_PATH_LOSS_DB,
                              "delta_multiples": (1.0,), "u_maxes": (3.0,)},
        "battery_usage_k": {"method": "oracle", "sims": 2, "steps": 20, "kappas": (3.0, 10.0),
                            "snr_dbs": (20.0, 40.0), "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": (0.0,),
                            "u_maxes": (3.0,)},
        "totalcost_k": {"method": "oracle", "sims": 2, "steps": 20, "kappas": (3.0, 10.0),
                        "snr_dbs": (20.0, 40.0), "path_loss_db": POWER_PATH_LOSS_DB, "path_loss_dbs": (0.0,),
                        "u_maxes": (3.0,)},
        # the shipped cubic checkpoints stand in for U_max = 2 (their plant's range)
        "nonaffine_map": {"u_maxes": (2.0,), "boxes": (1.0,), "methods": METHODS,
                          "plant_pattern": "double_pendulum_cubic",
                          "checkpoint_pattern": "double_pendulum_cubic", "seeds": 2, "sims": 2,
                          "steps": 6, "nc": 2},
        "shared_channel": {"mix": ("cartpole:oracle", "double_pendulum_tanh:oracle"), "sims": 3,
                           "steps": 20, "loop_counts": (2, 3), "channels": (1,)},
        "medium_access": {"mix": ("cartpole:oracle", "double_pendulum_tanh:oracle"), "sims": 3,
                          "steps": 20, "loop_counts": (2, 3), "channels": (1,)},
        "_recording": {"methods": ("oracle",), "sims": 1, "steps": 10},
    },
}


def preset(name: str) -> Mapping[str, dict[str, Any]]:
    """The preset's experiment settings; ConfigError naming the valid presets."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}: valid presets are {', '.join(PRESET_NAMES)}")
    return PRESETS[name]


def experiment_config(preset_name: str, experiment: str, **overrides: Any) -> Any:
    """The experiment's ``Config`` at a preset's sizes (plus ``overrides``)."""
    from wncs_apps.eval.experiments import experiment_module
    from wncs_apps.eval.experiments.base import with_evaluation

    module = experiment_module(experiment)
    settings = dict(preset(preset_name).get(experiment, {}))
    settings.update(overrides)
    try:
        return with_evaluation(module.Config, settings)
    except TypeError as exc:
        raise ConfigError(f"preset {preset_name!r}, experiment {experiment!r}: {exc}") from None


def recording_settings(preset_name: str) -> dict[str, Any]:
    """Sizes of the headline recording (total_cost on the cubic pendulum)."""
    return dict(preset(preset_name).get("_recording", {}))
