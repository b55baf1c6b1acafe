"""The oracle: LQR on MuJoCo's own linearisation of the plant at its target.

Not a learned model: it knows the true physics to first order, so it bounds what the
learned controllers can hope for, and it lets the closed loop be built and tested
without any checkpoint.

Linearisation: :func:`wncs_mj.plants.linearise.linearise` (its module docstring: centred
differences of MuJoCo's step at x0 under the holding control, over one control period, B
with respect to u through h'(u_hold)); it lives with the plants because the plant's own
noise floor reads it too. The tests check that its two routes agree on an Euler copy of
the plant.

Control: K from python-control ``dlqr(A, B_u, Q, R)`` with the plant's Q and R;
u = clip(u_hold - K (x - x0)) to the constructor's ``clip_bounds``
(:mod:`wncs_mj.control.bounds`; by default the control limits narrowed to where h is
increasing: |u| <= 1 for the cubic, whose force folds back beyond).
A delayed state (``observe_delayed``, SC delays) is stepped forward with the same model.
Prediction (``advance``) and planning use the same linearised physics with the
transmission kept exact (the oracle knows h): x' = x0 + A (x - x0) + B (h(u) - h(u_hold)),
B with respect to the force command; the plan rolls that closed loop. (A model linear
in u would overestimate the cubic's torque wherever the LQR saturates.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wncs_mj.control.bounds import ClipBounds, check_clip_bounds
from wncs_mj.control.delayed import check_delayed
from wncs_mj.errors import ConfigError, NotStabilisableError
from wncs_mj.plants import Plant
from wncs_mj.plants.linearise import Linearisation, actuator_indices, linearise, lqr_gain, unreachable_states

DEFAULT_ERROR_SAMPLES: int = 4000
"""Prediction-error samples drawn to fit the oracle's error model at construction.

The Koopman models use 1e5 (the paper); the oracle's error is smooth in (||x||, beta)
and a linear model is cheap to roll, so 4000 samples (134 trajectories x beta 1..30,
about 0.2 s here) fit the degree-1..3 polynomial to well under the scheduler's delta.
Not cached: the samples depend on the generator passed in, and the fit is fast.
"""

DEFAULT_MAX_BETA: int = 30
"""Largest AoI in the error-model samples (the paper's beta <= 30)."""


class OracleController:
    """Batched LQR on the true linearisation (see module docstring).

    Args:
        plant: a :class:`wncs_mj.plants.Plant`.
        error_model: the scheduler's E_hat (an object with ``predict(x_norm, beta)``);
            ``None`` leaves it unset (use :meth:`build` to fit one).
        lin: a precomputed :class:`Linearisation` (default: :func:`linearise`).
        clip_bounds: (low (D',), high (D',)) the policy clips u to
            (:mod:`wncs_mj.control.bounds`; None: the plant's monotone control limits).
    """

    name = "oracle"
    checkpoint_sha256: str | None = None
    """The oracle reads no checkpoint."""
    plans_prefix_stable: bool = True
    """``plan(h)`` is the first h entries of ``plan(h')`` for h <= h', bit for bit (the policy
    rolled forward through the belief), so the loop asks only for the entries an actuator
    can apply (:mod:`wncs_mj.loop.stepper`, "Plans")."""

    def __init__(self, plant: Plant, error_model: Any = None, lin: Linearisation | None = None,
                 clip_bounds: ClipBounds | None = None) -> None:
        self.plant = plant
        self.lin = lin if lin is not None else linearise(plant)
        try:
            self.K = lqr_gain(self.lin, np.asarray(plant.state_weights), np.asarray(plant.control_weights))
        except NotStabilisableError as exc:
            states = unreachable_states(self.lin.A, self.lin.B, plant.state_names)
            if not states:
                raise
            names = set(plant.state_names)  # a velocity "d<joint>" names its joint
            stuck = list(dict.fromkeys(n[1:] if n.startswith("d") and n[1:] in names else n for n in states))
            raise NotStabilisableError(
                f"{exc}: no actuator reaches joint(s) {', '.join(stuck)} of plant {plant.name!r} (a mode with "
                f"|eigenvalue| >= 1 there is uncontrollable, e.g. an unactuated joint), so no LQR-based "
                f"method can stabilise it: accepted is a plant whose unstable or marginal joints are "
                f"actuated (remove or weld those joints in the MJCF)") from None
        self.error_model = error_model
        self._low, self._high = check_clip_bounds(clip_bounds, plant)
        if self.lin.B_force is not None:
            self._B_force = self.lin.B_force
        else:
            self._B_force = self.lin.B / np.asarray(plant.transmission.derivative(self.lin.u_hold))[None, :]
        self._plant_force = plant.force_command
        self._c_hold = plant.force_command(self.lin.u_hold)
        self._belief: np.ndarray | None = None

    @classmethod
    def build(cls, plant: Plant, rng: np.random.Generator, n_samples: int = DEFAULT_ERROR_SAMPLES,
              max_beta: int = DEFAULT_MAX_BETA, clip_bounds: ClipBounds | None = None,
              error_model: Any = None) -> "OracleController":
        """Linearise, design the LQR, and fit its prediction-error model.

        The error model is fitted exactly as the Koopman models' (
        ``wncs_mj.koopman.error_model.sample_prediction_errors`` then
        ``wncs_mj.koopman.error_model.fit_error_model``) on ``n_samples`` samples drawn
        with ``rng``. ``error_model``: that fit, already made by an earlier build with the
        same plant, ``rng`` seed and clip bounds (an executor fits it once for all the
        blocks that need it); ``rng`` is then not drawn from.
        """
        from wncs_mj.cache import array_digest, cached_json
        from wncs_mj.koopman.error_model import PredictionErrorModel, fit_error_model, sample_prediction_errors
        from wncs_mj.numerics import machine_kind

        ctrl = cls(plant, clip_bounds=clip_bounds)
        if error_model is not None:
            ctrl.error_model = error_model
            return ctrl

        def fit() -> dict[str, Any]:
            x_norm, beta, error = sample_prediction_errors(ctrl, plant, n_samples, max_beta, rng)
            return fit_error_model(x_norm, beta, error, rng=rng).to_dict()

        # the fit depends on the plant, the controller (its linearisation, gain and clip),
        # the generator's state and the sizes: kept on disk under all of them
        # (wncs_mj.cache), so a second run with the same ones skips ~1 s of rollouts and a
        # cvxpy solve; the generator is then not drawn from, as with ``error_model``
        key = {"plant": [plant.mjcf_sha256, plant.spec_sha256], "machine": machine_kind(),
               "controller": array_digest(ctrl.lin.A, ctrl.lin.B, ctrl.K, ctrl._low, ctrl._high),
               "rng": rng.bit_generator.state, "n_samples": int(n_samples), "max_beta": int(max_beta)}
        ctrl.error_model = PredictionErrorModel.from_dict(cached_json(
            "oracle_error_model", key, fit, libraries=("numpy", "scipy", "mujoco", "cvxpy", "clarabel"),
            modules=("wncs_mj.koopman.error_model", "wncs_mj.control.oracle", "wncs_mj.plants.plant",
                     "wncs_mj.plants.transmissions", "wncs_mj.plants.linearise")))
        return ctrl

    # -- the Controller interface -------------------------------------------------
    def reset(self, x_initial: np.ndarray) -> None:
        x = np.asarray(x_initial, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.plant.state_dim:
            raise ConfigError(f"x_initial has shape {x.shape}: expected (N, {self.plant.state_dim})")
        self._belief = x.copy()

    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray:
        b = self._require()
        delivered = np.asarray(delivered, dtype=bool)
        b[delivered] = np.asarray(x, dtype=np.float64)[delivered]
        return b.copy()

    def observe_delayed(self, x: np.ndarray, delivered: np.ndarray, lags: np.ndarray,
                        actions: np.ndarray) -> np.ndarray:
        """Belief := x (N, D) stepped lags[i] times with :meth:`predict_step` under
        actions[i, :lags[i]] (N, L, D') where delivered (N,); lag 0 is :meth:`observe`."""
        b = self.observe(x, delivered)
        d, lag, u, steps = check_delayed(b.shape[0], self.plant.control_dim, delivered, lags, actions)
        for j in range(steps):  # over lag steps, each vectorised over simulations
            m = d & (lag > j)
            with np.errstate(over="ignore", invalid="ignore"):
                b[m] = self.predict_step(b[m], u[m, j])
        self._belief = b
        return b.copy()

    def policy(self, x: np.ndarray) -> np.ndarray:
        """u = clip(u_hold - K (x - x0)) for states (..., D) -> (..., D').

        Clipped to the constructor's ``clip_bounds``."""
        u = self.lin.u_hold - (np.asarray(x) - self.lin.x0) @ self.K.T
        return np.clip(u, self._low, self._high)

    def predict_step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state x0 + A (x - x0) + B_force (h(u) - h(u_hold)), (..., D).

        The physics linearised, the (known) transmission exact: where the LQR saturates
        the cubic's h, a model linear in u would overestimate the torque.
        """
        dc = self._plant_force(u) - self._c_hold
        return self.lin.x0 + (np.asarray(x) - self.lin.x0) @ self.lin.A.T + dc @ self._B_force.T

    def plan(self, horizon: int) -> np.ndarray:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ConfigError(f"horizon={horizon!r}: expected an integer >= 1")
        x = self._require().copy()
        out = np.empty((x.shape[0], horizon, self.plant.control_dim))
        for k in range(horizon):
            u = self.policy(x)
            out[:, k] = u
            if k + 1 < horizon:
                x = self.predict_step(x, u)
        return out

    def advance(self, u_sent: np.ndarray) -> None:
        b = self._require()
        with np.errstate(over="ignore", invalid="ignore"):
            self._belief = self.predict_step(b, u_sent)

    def predict(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop prediction (B, D), (B, T, D') -> (B, T+1, D) with the linear model."""
        x = np.asarray(x0, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        out = np.empty((x.shape[0], u.shape[1] + 1, x.shape[1]))
        out[:, 0] = x
        for t in range(u.shape[1]):
            out[:, t + 1] = self.predict_step(out[:, t], u[:, t])
        return out

    def _require(self) -> np.ndarray:
        if self._belief is None:
            raise ConfigError("controller used before reset(x_initial)")
        return self._belief


def closed_loop_spectral_radius(ctrl: OracleController) -> float:
    """max |eig(A - B K)| of the oracle's linear closed loop (< 1 when stabilising)."""
    return float(np.max(np.abs(np.linalg.eigvals(ctrl.lin.A - ctrl.lin.B @ ctrl.K))))


__all__ = ["Linearisation", "OracleController", "linearise", "lqr_gain", "actuator_indices",
           "closed_loop_spectral_radius", "unreachable_states", "DEFAULT_ERROR_SAMPLES", "DEFAULT_MAX_BETA"]
