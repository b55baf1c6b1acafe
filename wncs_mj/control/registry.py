"""The one list of the built-in controller methods and where their checkpoints live.

The built-ins are registered from here in the controller registry
(:data:`wncs_mj.plugins.CONTROLLERS`), which also holds the users' controllers; a user's
controller is never learned here (it reads no checkpoint through this layout).

Every other module (the controller factory, the evaluation config, the experiments,
``wncs reproduce``, the benches) asks here which methods exist, which of them are
learned (backed by a deep-Koopman checkpoint) and where a learned method's checkpoint
folder is, instead of spelling the names or the folder layout itself.

Layout: ``<root>/<plant name>/<method>/`` (``root`` default :data:`wncs_mj.CHECKPOINTS_DIR`),
so the folder a single evaluation reads is ``plant_checkpoints(root, plant)`` and one
method's checkpoint is ``checkpoint_dir(that folder, method)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from wncs_mj import CHECKPOINTS_DIR
from wncs_mj.errors import ConfigError
from wncs_mj.koopman.kinds import MODEL_KINDS

LEARNED_METHODS: tuple[str, ...] = MODEL_KINDS
"""Methods backed by a deep-Koopman checkpoint (latent LQR): the model kinds
(:data:`wncs_mj.koopman.kinds.MODEL_KINDS`, the one list)."""

PROPOSED_METHOD: str = "proposed"
"""The paper's model (the one its claims compare with the baselines)."""

BASELINE_METHODS: tuple[str, ...] = tuple(m for m in LEARNED_METHODS if m != PROPOSED_METHOD)
"""The paper's learned baselines (DKAC, DKUC), in table order."""

REFERENCE_METHODS: tuple[str, ...] = ("oracle",)
"""Methods that need no checkpoint (LQR on MuJoCo's linearisation)."""

METHODS: tuple[str, ...] = LEARNED_METHODS + REFERENCE_METHODS
"""Every controller :func:`wncs_mj.control.build_controller` knows, in table order."""

NO_CHECKPOINT: str = "oracle (no checkpoint)"
"""The checkpoint identity recorded for a method that has none."""


def is_learned(method: str) -> bool:
    """True when ``method`` needs a checkpoint (ConfigError for an unknown name)."""
    check_method(method)
    return method in LEARNED_METHODS


def check_method(method: str, field: str = "method") -> str:
    """``method`` if it is a registered controller (:data:`METHODS` or a plug-in's,
    :data:`wncs_mj.plugins.CONTROLLERS`), else ConfigError naming the accepted ones."""
    if method in METHODS:
        return method
    from wncs_mj.plugins import CONTROLLERS

    CONTROLLERS.entry(method, field)
    return method


def registered_methods() -> tuple[str, ...]:
    """Every controller name accepted now: :data:`METHODS`, then the plug-ins' names."""
    from wncs_mj.plugins import CONTROLLERS

    return CONTROLLERS.names()


def learned(methods: Iterable[str]) -> tuple[str, ...]:
    """The learned methods among ``methods``, in their order."""
    return tuple(m for m in methods if is_learned(m))


def plant_checkpoints(root: str | Path | None, plant_name: str) -> Path:
    """The folder holding one plant's ``<method>/`` checkpoints: ``<root>/<plant>``
    (``root`` None: the shipped :data:`wncs_mj.CHECKPOINTS_DIR`)."""
    return (Path(root) if root is not None else CHECKPOINTS_DIR) / plant_name


def checkpoint_dir(plant_folder: str | Path, method: str) -> Path:
    """A learned method's checkpoint folder inside a plant's folder: ``<folder>/<method>``.

    ConfigError when ``method`` is not learned (it has no checkpoint).
    """
    if not is_learned(method):
        raise ConfigError(f"method {method!r} has no checkpoint: accepted are {', '.join(LEARNED_METHODS)}")
    return Path(plant_folder) / method


def missing_checkpoints(plant_folder: str | Path, methods: Iterable[str]) -> list[str]:
    """Learned methods among ``methods`` whose checkpoint folder does not exist."""
    return [m for m in learned(methods) if not checkpoint_dir(plant_folder, m).is_dir()]
