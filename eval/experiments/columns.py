"""What every column of the CSV files ``wncs reproduce`` writes means, with its unit.

Each experiment writes its tables (``ExperimentResult.tables``) as ``<name>.csv`` and
``<name>_<table>.csv`` through :func:`base.finish`, side-by-side tables made tidy by
:func:`base.tidy_rows` (the setting a column: ``delta``, or ``setting``). A column is
described here once, by name, for every table that carries it (:data:`COLUMN_DESCRIPTIONS`);
a column named like a loop metric is that metric (:func:`wncs_mj.loop.metrics.metric_descriptions`,
not repeated here); a column with a generic suffix (``_p10``, ``_ci_low``, ``_se``, ...)
is the statistic of :data:`SUFFIX_RULES` of the column before the suffix.
:func:`describe_column` looks a column up in that order; the documentation's schema page
is generated from these lists, and a test holds every column of the ``tiny`` preset's
CSVs to have a description.
"""

from __future__ import annotations

from wncs_apps.eval.figures import PERCENTILES, pcols
from wncs_mj.loop.metrics import metric_descriptions

COLUMN_DESCRIPTIONS: dict[str, str] = {
    # ---------------------------------------------------------------- settings (row keys)
    "plant": "the plant the row's runs are on: its registered name, or an MJCF file's stem (the input-range "
             "variants of the cubic pendulum, `double_pendulum_cubic_u<tag>`)",
    "method": "the controller (dkac, dkuc, proposed, oracle); in total_cost a label "
              "`<method>[_perfect_comms][@<variant>]`, the variant a clip mode, initial box (`box<s>[-<clip>]`), "
              "feed-forward or checkpoint set",
    "u_max": "the plant's admissible input range U_max: its control limits are +-U_max (control units)",
    "path_loss_db": "extra path loss of the wireless links (dB)",
    "snr_db": "SNR threshold gamma_0 (dB)",
    "kappa": "Rician K-factor kappa of the fading (-)",
    "delta": "prediction-error threshold delta of the row's runs (state units); in a `_delta_side_by_side` "
             "table the setting the row's quantities were measured at",
    "delta_multiple": "multiple of the model-scale delta (E_hat of the method's own error model at the reference "
                      "run's median ||x - x0||) that the row's delta is, in stat_no_of_a_deltas; 1 in the "
                      "ca_feedback and noise tables, which run at the paper's delta (-)",
    "outage": "outage-probability threshold O~ of the links (-)",
    "noise_std": "standard deviation of the plant's process noise (state units per step)",
    "ca_feedback": "CA-feedback mode of the run (EvaluationConfig `ca_feedback`: how the controller learns which "
                   "command packets arrived)",
    "clip": "the controllers' clip mode (EvaluationConfig `clip`: `range` clips u to the plant's admissible range, "
            "`monotone` to h's monotone branch)",
    "initial_box_scale": "scale of the plant's initial-state box about the target (EvaluationConfig "
                         "`initial_box_scale`; 1: the plant's own box) (-)",
    "feedforward": "the latent LQR's feed-forward (`equilibrium`: w_eq - K (z - z0); `plain`: the paper's "
                   "-K (z - z0)); `-` for the oracle, which has none",
    "decode": "how the latent control is decoded (`network`: g_rho; `projection`: onto the learned action image); "
              "`-` for the oracle",
    "checkpoint_set": "which training of the method's checkpoints ran: `shipped` (the main checkpoints root) or a "
                      "`checkpoint_sets` label; `-` for the oracle, which has no checkpoint",
    "link": "`perfect` (every state and command packet delivered) or `link` (the default wireless links)",
    "seeds": "number of root seeds the cell ran (its intervals are over them)",
    "setting": "the setting the row's quantities were measured at, in a tidy side-by-side table "
               "(`total_cost_settings_<plant>`: `<clip>_x<initial box scale>[_<feed-forward>]`)",
    "policy": "actuator policy on a lost command packet: `b1` (no control), `b2` (hold the last received action), "
              "`cache` (the proposed planned cache)",
    "failures": "K, the number of consecutive CA-link failures forced on every simulation (steps)",
    "failure_start": "the step the forced CA failures start at (EvaluationConfig `ca_failure_start`)",
    "loops": "K, the number of loops sharing the channel",
    "channels": "C, the channel's sub-channels: SC packets it carries per step",
    "scheduler": "the joint scheduler (`lyapunov`, `round-robin`, `random`, `greedy-aoi`); `lyapunov` throughout "
                 "medium_access",
    "mac": "the medium-access scheme: `scheduled` (the joint Lyapunov scheduler, collision-free), `tdma`, "
           "`slotted-aloha` or `csma` (loops deciding alone by their own single-loop Lyapunov decision)",
    "step": "time step t from the start of the simulation (0-based)",
    "beta": "AoI beta: steps since the last delivered state (beta - 1 open-loop prediction steps) (steps)",
    "degree": "total degree of the error polynomial E_hat(||x||, beta) (1, 2 or 3)",
    "fit_weighting": "the error fit's sample weighting (`relative`: inverse mean squared error of the sample's "
                     "||x|| bin; `plain`: the paper's least squares)",
    "group": "the samples summarised: `all`, `unsaturated`, or `saturated` (every planned input at a control "
             "limit for the whole prediction window)",
    # ---------------------------------------------------------------- costs and outcomes
    "log10_total_cost": "log10 of total_cost (NaN where it is not positive)",
    "diverged_fraction": "share of simulations that diverged (left the divergence bound) before T (-)",
    "steps_run_mean": "steps a simulation ran (T, or fewer where it diverged), mean over simulations (steps)",
    "control_cost_mean": "the paper's control cost (1/T) sum_t J_t (J on the controller's belief), mean over "
                         "simulations (-)",
    # ---------------------------------------------------------------- SC transmissions and AoI
    "sc_transmissions": "SC transmissions (steps with a_t = 1) per simulation, mean over simulations (the loop's "
                        "`sc_scheduled`)",
    "sc_per_1000_steps": "SC transmissions per 1000 steps run, mean over simulations",
    "sc_per_1000_slack_bound": "SC transmissions per 1000 steps the paper's own scheduler gives with the error "
                               "bound slack (closed form at the row's V and outage threshold)",
    "peak_aoi_slack_bound": "mean peak AoI the paper's own scheduler gives with the error bound slack (closed form "
                            "at the row's V and outage threshold) (steps)",
    "aoi_time_mean": "time mean of the AoI beta_t, mean over simulations (the loop's `aoi_mean`) (steps)",
    "aoi_time_var": "time variance of the AoI beta_t, mean over simulations (the loop's `aoi_var`) (steps^2)",
    "aoi_mean": "time mean of the AoI beta_t, mean over simulations; in shared_channel and medium_access also "
                "over the K loops (steps)",
    "scheduled_fraction": "share of simulations with a_t = 1 at this step (-)",
    "cumulative_transmissions": "SC transmissions per simulation from step 0 to this step (the running sum of "
                                "scheduled_fraction)",
    "scheduled": "1 where simulation 0 scheduled an SC transmission (a_t = 1) at this step, else 0",
    "delivered": "1 where simulation 0's state packet was delivered at this step, else 0",
    "aoi": "simulation 0's AoI beta_t at this step (steps)",
    "diverged_at": "the step simulation 0 diverged at, -1 if it did not",
    # ---------------------------------------------------------------- power and battery
    "sc_packet_power_w": "per-packet SC transmit power p_SC measured in the loop, mean over the packets sent (W; NaN "
                         "where none was sent)",
    "least_power_w": "least SC power meeting the outage threshold at the row's SNR threshold, K-factor and path loss, "
                     "from the channel formula (W)",
    "least_power_w_no_path_loss": "least_power_w with the paper's own parameters, 0 dB path loss (W)",
    "sc_energy_j": "battery energy spent on SC transmissions per simulation, sum_t a_t p_SC, mean over "
                   "simulations (J)",
    "battery_empty_fraction": "share of simulations whose battery fell below one packet's energy, after which the "
                              "sensor cannot transmit (-)",
    "battery_min_j": "the lowest battery level over the run, mean over simulations (the loop's `battery_min`) (J)",
    # ---------------------------------------------------------------- side-by-side short names (tidy tables)
    "sc_tx": "sc_transmissions at the row's delta: SC transmissions per simulation, mean over simulations",
    "sc_per_1000": "sc_per_1000_steps at the row's delta: SC transmissions per 1000 steps run, mean over simulations",
    "error_bound": "error_bound_share at the row's setting: share of steps run where E_hat > delta forced the "
                   "transmission (-)",
    "nonaffine": "nonaffine_share at the row's setting: share of applied control entries outside h's affine "
                 "range (-)",
    "stabilised": "stabilised_fraction at the row's setting: share of simulations that passed the settle test (-)",
    "diverged": "diverged_fraction at the row's setting: share of simulations that diverged (-)",
    # ---------------------------------------------------------------- consecutive_ca_failure's B1/B2 map
    "b1_control_cost": "B1's control cost (1/T) sum_t J_t at the row's start, box and K, mean over simulations (-)",
    "b2_control_cost": "B2's control cost (1/T) sum_t J_t at the row's start, box and K, mean over simulations (-)",
    "b2_minus_b1": "mean over simulations of B2's minus B1's per-simulation control cost, paired (the same "
                   "simulations; those finite in both) (-)",
    "b2_minus_b1_ci95_half": "half-width of the 95% Student-t interval of b2_minus_b1 (-)",
    "b2_against_b1": "`below` (the interval of b2_minus_b1 lies under 0), `above` (over 0) or `within` (0 inside "
                     "it: the run cannot tell them apart)",
    "b1_bounded_fraction": "B1's bounded_fraction: share of simulations that never left the divergence bound (-)",
    "b2_bounded_fraction": "B2's bounded_fraction: share of simulations that never left the divergence bound (-)",
    "held_action_norm": "B2's mechanism: mean ||u_applied|| (the held action) over its failure window at K = "
                        "mechanism_failures, over the simulations still running (control units)",
    "planned_action_norm": "mean ||u_planned|| (what the controller planned for those steps) over B2's failure "
                           "window at K = mechanism_failures (control units)",
    "held_minus_planned_norm": "mean ||u_applied - u_planned|| over B2's failure window at K = mechanism_failures "
                               "(control units)",
    "mechanism_failures": "the K the mechanism columns are measured at: the largest K > 0 below N_c (where the "
                          "cache still covers the failures; the largest K where none is below)",
    # ---------------------------------------------------------------- shares in nonaffine_map and the multi-loop tables
    "bounded_share": "share of runs that never left the divergence bound (the paper's \"stable\"): nonaffine_map, "
                     "bounded_fraction as the mean over seeds; shared_channel, 1 - diverged_share; medium_access, "
                     "mean over simulations of the share of the K loops never diverged (-)",
    "settled_share": "share that passed the settle test (stabilised at the end): nonaffine_map, stabilised_fraction "
                     "as the mean over seeds; medium_access, shared_channel's stabilised_share (-)",
    "stabilised_share": "share of the K N loop-simulations stabilised (settle test, not diverged), mean over "
                        "simulations of the share of the K loops; in shared_channel_by_plant the mean of the "
                        "stabilised fraction over that plant's loops (-)",
    "diverged_share": "share of the K N loop-simulations that diverged (-)",
    "worst_aoi_mean": "time-mean AoI of the worst loop (the largest over the K loops) (steps)",
    "energy_j_per_loop_step": "SC battery energy per loop-step: the K loops' energy per simulation, mean over "
                              "simulations, over K T (J)",
    "aoi_fairness_jain": "Jain's fairness index of the K loops' time-mean AoI, (sum x)^2 / (K sum x^2): 1 when all "
                         "are equal, 1/K when one loop has everything (-)",
    "channel_utilisation": "SC packets sent without collision over the channel's capacity C N T (-)",
    "capacity_bound_share": "share of (simulation, step) pairs where the scheduler's demand exceeded the capacity C "
                            "(-)",
    "unserved_share": "share of loop-steps where the error bound demanded a transmission the capacity did not "
                      "grant (-)",
    "collisions_per_loop_step": "SC packets sent that collided, per loop-step (-)",
    "collision_share": "share of the SC packets sent that collided (NaN where none was sent) (-)",
    "deferred_share": "share of loop-steps on which a loop wanted to send and deferred (CSMA back-off) (-)",
    "energy_j_per_delivered": "SC battery energy per delivered SC packet (J; NaN where none was delivered)",
    "delivered_per_loop_step": "SC packets delivered per loop-step (-)",
    # ---------------------------------------------------------------- poly_error_vs_real_error
    "x_norm": "||x_last - x0||: the size of the last delivered state the prediction starts from (state units)",
    "real_error": "measured prediction error ||x_hat - x|| after beta - 1 open-loop steps under the planned actions, "
                  "against MuJoCo (state units)",
    "approx_error": "the shipped error model's E_hat(x_norm, beta) (state units)",
    "plan_saturated": "1 where every planned input sat at a control limit for the whole prediction window, else 0",
    "holdout_rmse": "held-out RMSE of the degree's fit, plain (unweighted) (state units)",
    "holdout_r2": "held-out coefficient of determination under plain squared error, against the best constant (-)",
    "holdout_r2_weighted": "held-out coefficient of determination under the fit's own weighting, against the best "
                           "weighted constant (-)",
    "holdout_score": "held-out RMSE under the fit's weighting: the degree-selection score (state units)",
    "gap_to_best_pct": "holdout_rmse above the best degree's, on the split the verdict rests on (%)",
    "gap_to_best_pct_splits_p10": "10th percentile of gap_to_best_pct over 5 other random fit/held-out splits (%)",
    "gap_to_best_pct_splits_p50": "median of gap_to_best_pct over 5 other random fit/held-out splits (%)",
    "gap_to_best_pct_splits_p90": "90th percentile of gap_to_best_pct over 5 other random fit/held-out splits (%)",
    "selection_tolerance_pct": "the fit keeps the lowest degree whose held-out score is within this of the best (%)",
    "n": "number of samples in the group",
    "share": "share of the AoI's samples in the group (-)",
    "real_mean": "mean measured prediction error E over the samples (state units)",
    "approx_mean": "mean E_hat of the shipped error model over the samples (state units)",
    "refit_mean": "mean E_hat of the error model refitted on these samples (per_beta: under the first fit "
                  "weighting; fit_weightings: under the row's) (state units)",
    "mean_gap_rel": "|mean E - mean E_hat| / mean E, the paper's comparison: per_beta with the shipped model's "
                    "E_hat, fit_weightings with the refitted model's (-)",
    "abs_diff_mean": "mean per-sample |E - E_hat| of the shipped error model (state units)",
}
"""Column name -> one-line meaning, with its unit where it has one ((-): dimensionless).
Columns named like a loop metric (``total_cost``, ``bounded_fraction``, ...) are
described by :func:`wncs_mj.loop.metrics.metric_descriptions` instead, unless their
tables give the name a wider meaning (``aoi_mean``, ``diverged``)."""

SUFFIX_RULES: tuple[tuple[str, str], ...] = (
    # the percentile columns as figures.percentile_columns names them (figures.PERCENTILES)
    *((suffix, f"{q:g}th percentile over simulations of the per-simulation value of the column named before "
               "the suffix") for suffix, q in zip(pcols(""), PERCENTILES)),
    ("_ci_low", "lower end of the 95% Student-t interval of the column named before the suffix (over seeds in "
                "nonaffine_map; over simulations, of the mean over the K loops, in shared_channel and "
                "medium_access; shares clipped to [0, 1])"),
    ("_ci_high", "upper end of the 95% Student-t interval of the column named before the suffix (as `_ci_low`)"),
    ("_se", "standard error of the mean over simulations of the column named before the suffix"),
    ("_std", "standard deviation over simulations of the per-simulation value of the column named before the "
             "suffix"),
)
"""(suffix, meaning) of the generic column suffixes: ``<column><suffix>`` is that statistic
of a documented ``<column>`` (``total_cost_p90``, ``true_cost_ci_low``, ``sc_energy_j_std``)."""


def _direct(name: str) -> str | None:
    """A column's own description: :data:`COLUMN_DESCRIPTIONS`, else the loop metric's."""
    if name in COLUMN_DESCRIPTIONS:
        return COLUMN_DESCRIPTIONS[name]
    return metric_descriptions().get(name)


def describe_column(name: str) -> str | None:
    """The meaning of a CSV column of ``wncs reproduce``: its own description
    (:data:`COLUMN_DESCRIPTIONS`, else the loop metric's), or a suffix rule
    (:data:`SUFFIX_RULES`) applied to a documented base column; None when undocumented."""
    own = _direct(name)
    if own is not None:
        return own
    for suffix, meaning in SUFFIX_RULES:
        stem = name[: -len(suffix)]
        if name.endswith(suffix) and stem:
            base_text = _direct(stem)
            if base_text is not None:
                return f"{meaning.replace('the column named before the suffix', f'`{stem}`')}; `{stem}`: {base_text}"
    return None


__all__ = ["COLUMN_DESCRIPTIONS", "SUFFIX_RULES", "describe_column"]
