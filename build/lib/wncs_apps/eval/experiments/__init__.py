"""The paper's experiments, one module per figure or table, in the paper's order.

Each module defines ``NAME`` (the paper's figure/table label), ``TITLE``, a frozen
``Config`` dataclass, ``checkpoints_read(config)`` and
``run(config, out_dir, progress) -> ExperimentResult`` writing a CSV and a PNG.
Sizes for the presets (``tiny`` for tests, ``quick``, ``paper``) are data in
:mod:`wncs_apps.eval.presets`.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from wncs_mj.errors import ConfigError

EXPERIMENT_NAMES: tuple[str, ...] = (
    "poly_error_vs_real_error",
    "total_cost",
    "consecutive_ca_failure",
    "stat_no_of_a",
    "battery_usage_snr",
    "battery_usage_k",
    "totalcost_k",
    "nonaffine_map",
    "shared_channel",
    "medium_access",
)
"""Registered experiments in the paper's order (Section V), then those beyond the paper."""

BEYOND_PAPER: tuple[str, ...] = ("shared_channel", "medium_access")
"""Experiments the paper does not have (no claim of its own to test)."""

EXPERIMENT_FIGURES: dict[str, tuple[str, ...]] = {
    "stat_no_of_a": ("stat_no_of_a", "a_vs_time"),
}
"""Paper labels an experiment covers beyond its own name (table + figure)."""


def experiment_module(name: str) -> ModuleType:
    """The module of a registered experiment; ConfigError naming the valid ones."""
    if name not in EXPERIMENT_NAMES:
        raise ConfigError(f"unknown experiment {name!r}: valid names are {', '.join(EXPERIMENT_NAMES)}")
    return importlib.import_module(f"wncs_apps.eval.experiments.{name}")


def registry() -> dict[str, ModuleType]:
    """name -> module for every experiment, in the paper's order."""
    return {name: experiment_module(name) for name in EXPERIMENT_NAMES}


__all__ = ["BEYOND_PAPER", "EXPERIMENT_NAMES", "EXPERIMENT_FIGURES", "experiment_module", "registry"]
