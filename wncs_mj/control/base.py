"""The factory the evaluation uses: a controller by method name.

Every controller implements :class:`~wncs_mj.control.interface.Controller` (docs/interfaces.md,
"Controllers"); :func:`build_controller` builds one and chooses its clip bounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wncs_mj.control.bounds import ClipBounds, control_range, monotone_control_limits
from wncs_mj.control.interface import Controller, PredictionErrorModelLike
from wncs_mj.control.oracle import OracleController
from wncs_mj.control.registry import METHODS, check_method, checkpoint_dir, is_learned, plant_checkpoints
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.koopman.kinds import DECODE_MODES, FEEDFORWARDS
from wncs_mj.plants import Plant

__all__ = ["CLIP_CHOICES", "DECODE_CHOICES", "Controller", "PredictionErrorModelLike", "build_controller",
           "check_checkpoint_kind", "clip_limits"]

CLIP_CHOICES: tuple[str, ...] = ("range", "monotone")
"""``clip`` values :func:`build_controller` accepts (EvaluationConfig ``clip``)."""

DECODE_CHOICES: tuple[str, ...] = DECODE_MODES
"""``decode`` values :func:`build_controller` accepts (EvaluationConfig ``decode``): the latent
LQR's decode modes (:data:`wncs_mj.koopman.kinds.DECODE_MODES`, torch-free)."""



def clip_limits(plant: Plant, clip: str) -> ClipBounds:
    """The (low, high) bounds, each (D',), a controller clips its u to under ``clip``.

    ``range``: the admissible control range (:func:`wncs_mj.control.bounds.control_range`,
    MJCF ctrlrange). ``monotone``: the transmission's monotone branch inside it
    (:func:`wncs_mj.control.bounds.monotone_control_limits`), knowledge of h none of the
    paper's methods has.
    """
    if clip not in CLIP_CHOICES:
        raise ConfigError(f"clip={clip!r}: accepted are {', '.join(CLIP_CHOICES)}")
    return control_range(plant) if clip == "range" else monotone_control_limits(plant)


def build_controller(method: str, plant: Plant, checkpoints_dir: str | Path | None,
                     nc: int, rng: np.random.Generator, clip: str = "range",
                     decode: str = "network", feedforward: str = "equilibrium",
                     error_model: Any = None) -> Controller:
    """Build the controller called ``method`` for ``plant``.

    Args:
        method: ``proposed``, ``dkac`` or ``dkuc`` (deep-Koopman latent LQR loaded from
            ``checkpoints_dir / method``), or ``oracle`` (LQR on MuJoCo's linearisation).
        plant: a :class:`wncs_mj.plants.Plant`.
        checkpoints_dir: folder with one sub-folder per learned method (unused by the
            oracle); ``None`` means ``wncs_mj.CHECKPOINTS_DIR / plant.name``.
        nc: number of planned actions N_c per command packet (>= 1).
        rng: generator for anything random at construction (the oracle's error-model
            samples).
        clip: what the controller clips its u to (:func:`clip_limits`): ``range``
            (default, the admissible range) or ``monotone`` (h's monotone branch).
        decode: how a learned method turns its latent control into u: ``network``
            (default, g_rho) or ``projection`` (:mod:`wncs_mj.koopman.lqr`); the oracle
            has no latent control and ignores it.
        feedforward: a learned method's latent-LQR feed-forward, one of
            :data:`FEEDFORWARDS` (default ``equilibrium``); the oracle ignores it.
        error_model: the oracle's prediction-error model as an earlier build with the
            same plant, ``rng`` seed and ``clip`` fitted it (skips the fit; None: fitted
            here); a learned method's comes with its checkpoint, so it ignores this.

    Every controller clips its actions to the bounds chosen here (:func:`clip_limits`).

    Raises:
        ConfigError: unknown method or bad nc.
        CheckpointError: a learned method's checkpoint is missing, corrupt, or belongs
            to another plant (the message names the path and how to train one).
    """
    check_method(method)
    if isinstance(nc, bool) or not isinstance(nc, int) or nc < 1:
        raise ConfigError(f"nc={nc!r}: expected an integer >= 1")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng={rng!r}: expected a numpy.random.Generator")
    if decode not in DECODE_CHOICES:
        raise ConfigError(f"decode={decode!r}: accepted are {', '.join(DECODE_CHOICES)}")
    if feedforward not in FEEDFORWARDS:
        raise ConfigError(f"feedforward={feedforward!r}: accepted are {', '.join(FEEDFORWARDS)}")
    # The one place an evaluation's clip bounds are chosen (every controller clips to them).
    clip_bounds = clip_limits(plant, clip)
    if not is_learned(method):
        return OracleController.build(plant, rng=rng, clip_bounds=clip_bounds, error_model=error_model)

    root = Path(checkpoints_dir) if checkpoints_dir is not None else plant_checkpoints(None, plant.name)
    ckpt = checkpoint_dir(root, method)
    if not ckpt.is_dir():
        raise CheckpointError(
            f"no {method} checkpoint for plant {plant.name!r} at {ckpt}: train one with "
            f"`wncs train --plant {plant.name} --model {method} --out {root}` then "
            f"`wncs fit-error --checkpoint {ckpt}`, or pass --checkpoints DIR holding {method}/"
        )
    check_checkpoint_kind(ckpt, method)
    # Lazy: koopman_lqr imports torch, which the oracle-only commands never load.
    from wncs_mj.control.koopman_lqr import KoopmanLQRController

    return KoopmanLQRController.from_checkpoint(ckpt, plant, nc, clip_bounds=clip_bounds, decode=decode,
                                                feedforward=feedforward)


def check_checkpoint_kind(ckpt: Path, method: str) -> dict[str, Any]:
    """``ckpt``'s meta.json, after checking its ``model_kind`` is ``method`` (a dkuc
    checkpoint copied into ``proposed/`` would otherwise be evaluated as ``proposed``).

    Raises:
        CheckpointError: meta.json is missing or corrupt, or records another model kind.
    """
    from wncs_mj.koopman.checkpoint import read_meta

    meta = read_meta(ckpt)
    kind = meta.get("model_kind")
    if kind != method:
        raise CheckpointError(f"checkpoint {ckpt} holds a {kind!r} model, not {method!r}: accepted is a "
                              f"{method} checkpoint in {method}/ (move it to {Path(ckpt).parent / str(kind)})")
    return meta
