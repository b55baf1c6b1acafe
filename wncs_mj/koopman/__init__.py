"""Deep Koopman models (proposed, DKUC, DKAC), checkpoints, latent LQR, error model.

The names below load their module on first use (PEP 562), so importing a torch-free
submodule (:mod:`wncs_mj.koopman.kinds`, :mod:`wncs_mj.koopman.checkpoint`'s metadata
readers) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_HOMES: dict[str, str] = {
    "MODEL_KINDS": "kinds",
    "KoopmanConfig": "models",
    "KoopmanModel": "models",
    "build_model": "models",
    "LQRConfig": "lqr",
    "LatentLQR": "lqr",
    "dlqr_gain": "lqr",
    "PredictionErrorModel": "error_model",
    "fit_error_model": "error_model",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
}
"""Public name -> the submodule that defines it."""

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'wncs_mj.koopman' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"wncs_mj.koopman.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
