"""Batched closed-loop evaluation: config, the loop, its trace and metrics.

``run_evaluation(prepare_evaluation(EvaluationConfig(...)))`` runs every method's N
simulations in lockstep and returns an :class:`EvaluationResult` (metrics, traces, ``to_json_dict()``).
"""

from wncs_mj.loop.closed_loop import (
    EvaluationResult,
    EvaluationSetup,
    LinkSetup,
    Randomness,
    checkpoint_label,
    config_controller,
    controller_rng,
    prepare_evaluation,
    settings_dict,
    draw_randomness,
    link_setup,
    merge_results,
    resolve_checkpoints,
    run_evaluation,
)
from wncs_mj.loop.config import (ACTUATOR_POLICIES, CA_FEEDBACK_MODES, CLIP_CHOICES, DIVERGENCE_COST_MODES,
                                 LEARNED_METHODS, METHODS, EvaluationConfig)
from wncs_mj.loop.metrics import METRIC_KEYS, compute_metrics
from wncs_mj.loop.trace import TRACE_FIELDS, Trace

__all__ = [
    "ACTUATOR_POLICIES", "CA_FEEDBACK_MODES", "CLIP_CHOICES", "DIVERGENCE_COST_MODES", "EvaluationConfig", "EvaluationResult", "EvaluationSetup", "LEARNED_METHODS", "LinkSetup",
    "METHODS", "METRIC_KEYS", "TRACE_FIELDS", "Trace", "Randomness", "checkpoint_label", "config_controller", "prepare_evaluation", "compute_metrics", "controller_rng", "settings_dict", "draw_randomness",
    "link_setup", "merge_results", "resolve_checkpoints", "run_evaluation",
]
