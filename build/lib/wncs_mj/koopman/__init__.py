"""Deep Koopman models (proposed, DKUC, DKAC), checkpoints, latent LQR, error model."""

from wncs_mj.koopman.checkpoint import load_checkpoint, save_checkpoint
from wncs_mj.koopman.error_model import PredictionErrorModel, fit_error_model
from wncs_mj.koopman.lqr import LatentLQR, LQRConfig, dlqr_gain
from wncs_mj.koopman.models import MODEL_KINDS, KoopmanConfig, KoopmanModel, build_model

__all__ = [
    "MODEL_KINDS",
    "KoopmanConfig",
    "KoopmanModel",
    "LQRConfig",
    "LatentLQR",
    "PredictionErrorModel",
    "build_model",
    "dlqr_gain",
    "fit_error_model",
    "load_checkpoint",
    "save_checkpoint",
]
