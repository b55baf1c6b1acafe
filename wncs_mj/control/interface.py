"""The controller interface: what the loop calls, and the options it sets.

A controller is batched over N simulations, numpy in and out (docs/interfaces.md,
"Controllers"). The loop calls, each step: ``observe`` (belief := delivered states; with
SC delays ``observe_delayed``: delivered states re-predicted to now),
``plan`` (N_c actions from the belief), ``advance`` (roll the belief one step under the
action it sent). ``error_model`` gives the scheduler E_hat(||x_last||, beta).

The bottom of ``wncs_mj.control``: the factory (:mod:`wncs_mj.control.base`), the
controllers (:mod:`~wncs_mj.control.oracle`, :mod:`~wncs_mj.control.koopman_lqr`) and the
loop import it, and it imports none of them.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

REPLAN_MODES: tuple[str, ...] = ("every-step", "on-news")
"""When a latent-LQR controller rolls a new plan (``set_replan``, ``EvaluationConfig.replan``;
:mod:`wncs_mj.control.koopman_lqr`, "Replanning"): every step, or only for the simulations
whose information changed."""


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


CONTROLLER_METHODS: tuple[str, ...] = ("reset", "observe", "plan", "advance")
"""The methods every controller has (``observe_delayed`` too where the SC link delays)."""

CONTROLLER_ATTRIBUTES: tuple[str, ...] = ("error_model",)
"""The attributes every controller has (``error_model`` may be None: then only a sensor
policy that does not read the predicted error can run it)."""


def check_controller(controller: Any, name: str, delayed: bool = False) -> None:
    """Refuse, in one line, a controller that lacks a method or attribute the loop calls
    (:data:`CONTROLLER_METHODS`, ``observe_delayed`` where ``delayed``,
    :data:`CONTROLLER_ATTRIBUTES`), before any simulation runs.

    Raises:
        ConfigError: naming the controller, what is missing and what is accepted.
    """
    from wncs_mj.errors import ConfigError

    methods = CONTROLLER_METHODS + (("observe_delayed",) if delayed else ())
    missing = [m for m in methods if not callable(getattr(controller, m, None))]
    missing += [a for a in CONTROLLER_ATTRIBUTES if not hasattr(controller, a)]
    if missing:
        why = " (the SC link delays packets)" if "observe_delayed" in missing else ""
        raise ConfigError(f"controller {name!r} ({type(controller).__name__}) has no {', '.join(missing)}{why}; "
                          f"accepted: an object with methods {', '.join(methods)} and attribute "
                          f"{', '.join(CONTROLLER_ATTRIBUTES)} (wncs_mj.control.Controller)")
    model = controller.error_model
    if model is not None and not callable(getattr(model, "predict", None)):
        raise ConfigError(f"controller {name!r}: its error_model {type(model).__name__} has no predict(x_norm, "
                          "beta); accepted None or an object with that method")
