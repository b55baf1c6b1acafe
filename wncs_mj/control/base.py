"""One interface for every controller, and the factory the evaluation uses.

A controller is batched over N simulations, numpy in and out (docs/interfaces.md,
"Controllers"). The loop calls, each step: ``observe`` (belief := delivered states; with
SC delays ``observe_delayed``: delivered states re-predicted to now),
``plan`` (N_c actions from the belief), ``advance`` (roll the belief one step under the
action it sent). ``error_model`` gives the scheduler E_hat(||x_last||, beta).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from wncs_mj.control.bounds import ClipBounds, control_range, monotone_control_limits
from wncs_mj.control.oracle import OracleController
from wncs_mj.control.registry import METHODS, check_method, checkpoint_dir, is_learned, plant_checkpoints
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.plants import Plant

@runtime_checkable
class PredictionErrorModelLike(Protocol):
    """E_hat: expected prediction error of a belief with AoI beta (beta - 1 prediction steps) from a last state of norm x_norm."""

    def predict(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """(N,) norms and (N,) AoI in, (N,) expected errors (state units) out."""
        ...


@runtime_checkable
class Controller(Protocol):
    """A batched networked controller (see docs/interfaces.md)."""

    name: str
    error_model: Any
    checkpoint_sha256: str | None
    """sha256 of the checkpoint's model file as loaded (None: the method has none)."""

    def reset(self, x_initial: np.ndarray) -> None:
        """Start the belief at the true initial states, (N, D)."""
        ...

    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        """Belief := x (N, D) where delivered (N,) bool; return the belief (N, D)."""
        ...

    def observe_delayed(self, x: np.ndarray, delivered: np.ndarray, lags: np.ndarray,
                        actions: np.ndarray) -> np.ndarray:
        """Belief := x (N, D) re-predicted lags[i] steps under actions[i, :lags[i]] where
        delivered (N,) bool; lags (N,) int >= 0, actions (N, L, D') with L >= max lag
        (a state sampled lags[i] steps ago and the actions the belief advanced with
        since). Lag 0 is :meth:`observe` exactly. Returns the belief (N, D)."""
        ...

    def plan(self, horizon: int) -> np.ndarray:
        """Planned actions (N, horizon, D') before h from the belief; [:, 0] is now."""
        ...

    def advance(self, u_sent: np.ndarray) -> None:
        """Roll the belief one control period under the sent action (N, D')."""
        ...


CLIP_CHOICES: tuple[str, ...] = ("range", "monotone")
"""``clip`` values :func:`build_controller` accepts (EvaluationConfig ``clip``)."""

DECODE_CHOICES: tuple[str, ...] = ("network", "projection")
"""``decode`` values :func:`build_controller` accepts (EvaluationConfig ``decode``), torch-free
here; :data:`wncs_mj.koopman.lqr.DECODE_MODES` is the same tuple (a test keeps them equal)."""

FEEDFORWARDS: tuple[str, ...] = ("equilibrium", "plain")
"""``feedforward`` values of the latent LQR (:mod:`wncs_mj.koopman.lqr`, "Feed-forward";
EvaluationConfig ``feedforward``): ``equilibrium`` w = w_eq - K (z - z0), ``plain`` the
paper's w = -K (z - z0). The one list (torch-free here; ``wncs_mj.koopman.lqr`` imports it)."""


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
                     decode: str = "network", feedforward: str = "equilibrium") -> Controller:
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
        return OracleController.build(plant, rng=rng, clip_bounds=clip_bounds)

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
