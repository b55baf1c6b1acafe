"""Controllers behind one batched interface (docs/interfaces.md, "Controllers").

- :class:`OracleController`: LQR on MuJoCo's linearisation of the true plant.
- ``KoopmanLQRController`` (:mod:`wncs_mj.control.koopman_lqr`): latent LQR of a
  deep-Koopman checkpoint (proposed, dkac, dkuc); imported lazily (it needs torch).

:func:`build_controller` picks one by method name.
"""

from typing import Any

from wncs_mj.control.base import build_controller
from wncs_mj.control.interface import Controller, PredictionErrorModelLike
from wncs_mj.control.oracle import Linearisation, OracleController, linearise, lqr_gain
from wncs_mj.control.registry import METHODS

__all__ = ["METHODS", "Controller", "KoopmanLQRController", "Linearisation",
           "OracleController", "PredictionErrorModelLike", "build_controller", "linearise",
           "lqr_gain"]


def __getattr__(name: str) -> Any:
    if name == "KoopmanLQRController":
        from wncs_mj.control.koopman_lqr import KoopmanLQRController

        return KoopmanLQRController
    raise AttributeError(f"module 'wncs_mj.control' has no attribute {name!r}")
