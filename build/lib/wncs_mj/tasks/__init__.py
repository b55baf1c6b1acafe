"""dm-control domains for the plants, with a tagged registry.

Domains: ``double_pendulum`` (variants ``tanh``, ``cubic``) and ``cartpole`` (variant
``identity``), each with the task ``balance``. ``load(domain, task, **overrides)``
builds an environment (overrides: ``variant``, ``time_limit``, ``random``,
``terminate_on_divergence``, ``environment_kwargs``); ``load_from_path(xml_path,
**overrides)`` does the same for any MJCF with actuators (generic physics, the plant's
declared or default transmission, target and ranges). See :mod:`wncs_mj.tasks.base` for
the reward and the single transmission site.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

from dm_control.rl import control

from wncs_mj.errors import ConfigError
from wncs_mj.plants import load_plant
from wncs_mj.tasks import cartpole, double_pendulum
from wncs_mj.tasks.base import Balance, PlantPhysics, make_environment

__all__ = ["load", "load_from_path", "DOMAINS", "ALL_TASKS", "TASKS_BY_TAG", "VARIANTS",
           "Balance", "PlantPhysics"]

DOMAINS: dict[str, ModuleType] = {"double_pendulum": double_pendulum, "cartpole": cartpole}
ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (d, t) for d, module in DOMAINS.items() for t in module.SUITE)
VARIANTS: dict[str, tuple[str, ...]] = {d: tuple(m.VARIANTS) for d, m in DOMAINS.items()}
TASKS_BY_TAG: dict[str, tuple[tuple[str, str], ...]] = {}
for _d, _m in DOMAINS.items():
    for _tag in sorted({t for n in _m.SUITE for t in _m.SUITE.tags()} if False else ()):
        pass
for _d, _m in DOMAINS.items():
    for _tag in ("benchmarking", "paper", "affine", "non_affine"):
        for _t in _m.SUITE.tagged(_tag):
            TASKS_BY_TAG.setdefault(_tag, ())
            TASKS_BY_TAG[_tag] = TASKS_BY_TAG[_tag] + ((_d, _t),)


def load(domain: str, task: str, **overrides: Any) -> control.Environment:
    """The environment for ``domain``/``task``.

    Raises:
        ConfigError: unknown domain or task (the message lists the valid ones), or a bad
            override.
    """
    if domain not in DOMAINS:
        raise ConfigError(f"unknown domain {domain!r}: accepted {', '.join(DOMAINS)}")
    suite = DOMAINS[domain].SUITE
    if task not in suite:
        raise ConfigError(f"unknown task {task!r} for domain {domain!r}: accepted "
                          f"{', '.join(suite)}")
    try:
        return suite[task](**overrides)
    except TypeError as exc:
        raise ConfigError(f"bad override for {domain}/{task}: {exc}: accepted variant, "
                          f"time_limit, random, terminate_on_divergence, environment_kwargs"
                          ) from None


def load_from_path(xml_path: str | os.PathLike[str], **overrides: Any) -> control.Environment:
    """A balance environment for any MJCF file with actuators (generic readouts)."""
    plant = load_plant(xml_path)
    try:
        return make_environment(plant, PlantPhysics, **overrides)
    except TypeError as exc:
        raise ConfigError(f"bad override for {os.fspath(xml_path)!r}: {exc}: accepted "
                          f"time_limit, random, terminate_on_divergence, environment_kwargs"
                          ) from None
