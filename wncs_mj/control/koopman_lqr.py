"""Koopman latent-LQR controller (proposed, DKUC or DKAC) behind the controller interface.

The belief lives in the latent space, one row per simulation:

* ``reset(x)``: z := g_x(x);
* ``observe(x, delivered)``: z := g_x(x) where a state was delivered, otherwise z is kept;
  returns x_tilde = decode_state(z) (the x part of z, de-normalised);
* ``observe_delayed(x, delivered, lags, actions)`` (SC delays): z := g_x(x) rolled lags
  latent steps under the given actions where delivered (lag 0: ``observe``);
* ``plan(h)``: h actions from the latent LQR, rolling the closed latent loop from z
  (see :mod:`wncs_mj.koopman.lqr`), decoded and clipped to the constructor's
  ``clip_bounds`` (:mod:`wncs_mj.control.bounds`; by default the plant's monotone control
  limits -- [-1, 1] for the cubic transmission, beyond which more u gives less torque),
  as the oracle controller clips;
* ``advance(u_sent)``: z := K_x z + K_u w(u_sent), the latent model under the action the
  controller sent (it cannot know which action the actuator really applied).

Keeping z (rather than re-encoding the decoded x each step) is the paper's "iteratively
predicting future embedding space states using the Koopman layer K". numpy in and out.

Plan cache (speed only, same bits): ``plan`` keeps the closed latent loop it rolled,
[z_0 = z, z_1, ...] and [u_0, u_1, ...]. ``advance(u_sent)`` with u_sent bit-equal to the
cached u_0 (the loop sends the first planned action) takes z := the cached z_1 -- the
same operations on the same inputs as computing it again -- and shifts the cache, so
while no state is delivered (``observe`` leaves z unchanged) the next plan reuses N_c - 1
cached actions and rolls one new step: 2 network evaluations instead of 2 N_c. Any other
change of z (reset, a delivery, another u_sent) drops the cache.

Replanning (:data:`wncs_mj.control.interface.REPLAN_MODES`, ``EvaluationConfig.replan``, set by the loop with
:meth:`KoopmanLQRController.set_replan`): ``every-step`` (default) is the cache above,
all-or-nothing over the batch: one delivery anywhere replans all N simulations.
``on-news`` keeps the cache per simulation: only the simulations whose information
changed (a delivered state, an applied action other than the planned one -- the ack of a
lost or altered command --, a cache shorter than the horizon) roll a new plan, as one
smaller batch; every other one keeps its shifted plan and appends one step, all N in one
batch. The plans are those of ``every-step`` bit for bit: the batch sizes of the network
evaluations differ, but a row's bits do not depend on its batch
(:data:`wncs_mj.koopman.models.MIN_BATCH_ROWS`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import numpy as np
import torch

from wncs_mj.control.bounds import ClipBounds, check_clip_bounds
from wncs_mj.control.delayed import check_delayed
from wncs_mj.control.interface import REPLAN_MODES, Controller
from wncs_mj.errors import CheckpointError, ConfigError
from wncs_mj.koopman.checkpoint import ERROR_MODEL_FILE, load_checkpoint
from wncs_mj.koopman.error_model import PredictionErrorModel
from wncs_mj.koopman.kinds import ERROR_MODEL_SETTINGS
from wncs_mj.koopman.lqr import LatentLQR, LQRConfig
from wncs_mj.koopman.models import KoopmanModel
from wncs_mj.plants import Plant


def load_error_model(directory: str | os.PathLike[str], model_sha256: str | None = None) -> PredictionErrorModel:
    """Read ``error_model.json`` from a checkpoint directory.

    ``model_sha256``: the sha256 of the checkpoint's ``model.pt``; an error model that
    records the model it was fitted for (``model_sha256``, written by ``wncs fit-error``)
    and names another is refused (a retrained model beside an old error model). One
    without the field (fitted before it existed) is read as it is.

    Raises:
        CheckpointError: missing, corrupt, or fitted for another model (one line naming the fix).
    """
    path = Path(directory) / ERROR_MODEL_FILE
    if not path.is_file():
        raise CheckpointError(
            f"no prediction-error model at {path}; run `wncs fit-error --checkpoint {directory}`"
        )
    try:
        data = json.loads(path.read_text())
        model = PredictionErrorModel.from_dict(data["model"] if "model" in data else data)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"corrupt prediction-error model {path}: {exc}") from None
    fitted_for = data.get("model_sha256") if isinstance(data, dict) else None
    if model_sha256 is not None and fitted_for is not None and fitted_for != model_sha256:
        raise CheckpointError(f"{path} was fitted for another model.pt (sha256 {str(fitted_for)[:12]}..., this "
                              f"one {model_sha256[:12]}...): refit with `wncs fit-error --checkpoint {directory}`")
    return model


LEGACY_ERROR_MODEL_SETTINGS: dict[str, str] = {"clip": "monotone", "decode": "network", "feedforward": "equilibrium"}
"""What an ``error_model.json`` without ``controller_settings`` was fitted under: before
``wncs fit-error --clip`` existed it built its controller with the default clip bounds of
:class:`KoopmanLQRController`, the monotone branch (and the default decode and feed-forward)."""


def error_model_settings(directory: str | os.PathLike[str]) -> dict[str, str]:
    """The loop settings (:data:`ERROR_MODEL_SETTINGS`) ``directory``'s error model was
    fitted under: its recorded ``controller_settings``, else
    :data:`LEGACY_ERROR_MODEL_SETTINGS`; {} where there is no readable error model."""
    try:
        data = json.loads((Path(directory) / ERROR_MODEL_FILE).read_text())
    except (OSError, ValueError):
        return {}
    recorded = data.get("controller_settings") if isinstance(data, dict) else None
    base = dict(LEGACY_ERROR_MODEL_SETTINGS)
    if isinstance(recorded, dict):
        base.update({k: str(recorded[k]) for k in ERROR_MODEL_SETTINGS if k in recorded})
    return base


class KoopmanLQRController:
    """Batched latent-LQR controller.

    Args:
        model: trained :class:`KoopmanModel` (its ``kind`` is the controller's ``name``).
        plant: the plant (target_state, state_weights, control_weights, control limits).
        error_model: E_hat for the scheduler (None only while fitting it).
        nc: default planning horizon N_c (plan(horizon) may ask for any positive number).
        feedforward: "equilibrium" (w_eq - K (z - z0), default) or "plain" (-K (z - z0)).
        eps: weight of the learned latent coordinates in Q_hat.
        checkpoint_sha256: sha256 of the checkpoint's ``model.pt`` the model was loaded
            from (set by :meth:`from_checkpoint`; None for a model built in memory).
        clip_bounds: (low (D',), high (D',)) the decoded actions are clipped to
            (:mod:`wncs_mj.control.bounds`; None: the plant's monotone control limits).
        decode: "network" (clip(g_rho(w*)), default) or "projection" (the admissible u
            nearest w* in the LQR's one-step cost; :mod:`wncs_mj.koopman.lqr`).
    """

    def __init__(
        self,
        model: KoopmanModel,
        plant: Plant,
        error_model: PredictionErrorModel | None,
        nc: int = 10,
        feedforward: str = "equilibrium",
        eps: float = 1e-3,
        checkpoint_sha256: str | None = None,
        clip_bounds: ClipBounds | None = None,
        decode: str = "network",
    ) -> None:
        if not isinstance(nc, (int, np.integer)) or nc < 1:
            raise ConfigError(f"nc={nc!r}: must be a positive integer")
        if model.state_dim != plant.state_dim or model.control_dim != plant.control_dim:
            raise ConfigError(
                f"model dims {model.state_dim}/{model.control_dim} do not match plant "
                f"{plant.name!r} dims {plant.state_dim}/{plant.control_dim}"
            )
        self.model = model.eval()
        self.plant = plant
        self.nc = int(nc)
        self._error_model = error_model
        low, high = check_clip_bounds(clip_bounds, plant)
        self.control_low, self.control_high = low, high
        self.lqr = LatentLQR(
            model,
            plant.target_state,
            plant.state_weights,
            plant.control_weights,
            low,
            high,
            LQRConfig(eps=eps, feedforward=feedforward, decode=decode),
        )
        self.name: str = model.kind
        self.checkpoint_sha256: str | None = checkpoint_sha256
        self._z: torch.Tensor | None = None
        # Closed latent loop rolled from self._z (module docstring): _zs[0] is self._z.
        self._zs: list[torch.Tensor] = []
        self._us: list[torch.Tensor] = []
        self.replan: str = "every-step"
        # on-news: (N,) simulations whose cache entries are not theirs (news since planned)
        self._news: np.ndarray | None = None

    @classmethod
    def from_checkpoint(
        cls,
        directory: str | os.PathLike[str],
        plant: Plant,
        nc: int = 10,
        feedforward: str = "equilibrium",
        require_error_model: bool = True,
        clip_bounds: ClipBounds | None = None,
        decode: str = "network",
    ) -> "KoopmanLQRController":
        """Load model (+ ``error_model.json``) from a checkpoint directory for ``plant``."""
        model, meta = load_checkpoint(directory, plant)
        sha = str(meta["model_sha256"])
        error_model = load_error_model(directory, sha) if require_error_model else None
        if error_model is None and (Path(directory) / ERROR_MODEL_FILE).is_file():
            try:
                error_model = load_error_model(directory, sha)
            except CheckpointError:  # optional (fit-error): a stale or corrupt one is what it replaces
                error_model = None
        # load_checkpoint verified meta's model_sha256 against model.pt's bytes.
        return cls(model, plant, error_model, nc=nc, feedforward=feedforward,
                   checkpoint_sha256=str(meta["model_sha256"]), clip_bounds=clip_bounds,
                   decode=decode)

    @property
    def error_model(self) -> PredictionErrorModel:
        """E_hat(||x_last||, beta) for the scheduler."""
        if self._error_model is None:
            raise ConfigError(f"controller {self.name!r} has no prediction-error model (run wncs fit-error)")
        return self._error_model

    @property
    def latent_state(self) -> np.ndarray:
        """(N, q) current latent belief."""
        return self._require().double().numpy().copy()

    def _require(self) -> torch.Tensor:
        if self._z is None:
            raise ConfigError("controller used before reset(x_initial)")
        return self._z

    def _check_states(self, x: np.ndarray, n: int | None) -> torch.Tensor:
        x = np.asarray(x, dtype=np.float64)
        D = self.model.state_dim
        if x.ndim != 2 or x.shape[1] != D or (n is not None and x.shape[0] != n):
            want = f"({n if n is not None else 'N'}, {D})"
            raise ConfigError(f"states have shape {x.shape}; accepted {want}")
        return torch.as_tensor(x, dtype=torch.float32)

    def set_replan(self, mode: str) -> None:
        """When to roll a new plan: one of :data:`wncs_mj.control.interface.REPLAN_MODES`
        (module docstring, "Replanning")."""
        if mode not in REPLAN_MODES:
            raise ConfigError(f"replan={mode!r}: accepted are {', '.join(REPLAN_MODES)}")
        self.replan = mode
        self._zs, self._us, self._news = [], [], None

    def _rebase(self, z: torch.Tensor, changed: np.ndarray) -> None:
        """on-news: the belief is now z, rows ``changed`` (N,) bool new; the cache of the
        other rows stays (it was rolled from their unchanged z)."""
        if self.replan == "on-news" and self._zs and self._zs[0] is self._z and self._news is not None:
            self._zs = [z] + self._zs[1:]
            self._news = self._news | changed
        else:
            self._zs, self._us, self._news = [], [], None
        self._z = z

    @torch.no_grad()
    def reset(self, x_initial: np.ndarray) -> None:
        """Start the belief at the true initial states (N, D)."""
        self._z = self.model.encode_belief(self._check_states(x_initial, None))
        self._zs, self._us, self._news = [], [], None

    accepts_batch_with: bool = True
    """``observe``/``observe_delayed`` take ``batch_with`` (the loop's frozen simulations)."""
    plans_prefix_stable: bool = True
    """``plan(h)`` is the first h entries of ``plan(h')`` for h <= h', bit for bit (the policy
    rolled forward through the belief), so the loop asks only for the entries an actuator
    can apply (:mod:`wncs_mj.loop.stepper`, "Plans")."""

    @torch.no_grad()
    def observe(self, x: np.ndarray, delivered: np.ndarray, *,
                batch_with: np.ndarray | None = None) -> np.ndarray:
        """Belief := g_x(x) where delivered (N,) bool; returns x_tilde (N, D) float64.

        ``batch_with`` (N,) bool: rows encoded in the same batch as the delivered ones and
        then discarded (the belief there is kept). The loop passes its frozen simulations,
        whose target states it once wrote here each step: the encoder's float32 rounding
        of a row depends on the batch it runs in, so this keeps the delivered rows' bits.
        """
        z = self._require()
        xt = self._check_states(x, z.shape[0])
        d = np.asarray(delivered, dtype=bool)
        if d.shape != (z.shape[0],):
            raise ConfigError(f"delivered has shape {d.shape}; accepted ({z.shape[0]},)")
        if batch_with is None and d.all():  # every row delivered: the batch is all of them
            z = self.model.encode_belief(xt)
            self._rebase(z, d)
        elif d.any():
            rows = np.flatnonzero(d if batch_with is None else d | batch_with)
            enc = self.model.encode_belief(xt[torch.as_tensor(rows)])
            keep = d[rows]
            z = z.clone()
            z[torch.as_tensor(rows[keep])] = enc[torch.as_tensor(keep)]
            self._rebase(z, d)
        return self.model.decode_state(z).double().numpy()

    @torch.no_grad()
    def observe_delayed(self, x: np.ndarray, delivered: np.ndarray, lags: np.ndarray,
                        actions: np.ndarray, *, batch_with: np.ndarray | None = None) -> np.ndarray:
        """Belief := g_x(x) rolled lags[i] latent steps (``step_belief``) under
        actions[i, :lags[i]] (N, L, D') where delivered (N,) bool; lag 0 is :meth:`observe`
        (``batch_with`` as there). Returns x_tilde (N, D) float64."""
        x_tilde = self.observe(x, delivered, batch_with=batch_with)
        z = self._require()
        d, lag, u, steps = check_delayed(z.shape[0], self.model.control_dim, delivered, lags, actions)
        if steps == 0:
            return x_tilde
        z = z.clone()
        for j in range(steps):  # over lag steps, each vectorised over simulations
            rows = np.flatnonzero(d & (lag > j))
            idx = torch.as_tensor(rows)
            z[idx] = self.lqr.step_belief(z[idx], torch.as_tensor(u[rows, j], dtype=torch.float32))
        self._rebase(z, d)
        return self.model.decode_state(z).double().numpy()

    @torch.no_grad()
    def plan(self, horizon: int | None = None) -> np.ndarray:
        """(N, horizon, D') planned u (before h) from the belief; [:, 0] is now."""
        h = self.nc if horizon is None else horizon
        if not isinstance(h, (int, np.integer)) or h < 1:
            raise ConfigError(f"plan horizon={h!r}: must be a positive integer")
        z = self._require()
        if not self._zs or self._zs[0] is not z:
            self._zs, self._us = [z], []
            self._news = None
        if self.replan == "on-news":
            self._plan_news(int(h))
        while len(self._us) < h:
            u, z_next = self.lqr.act_step(self._zs[-1])
            self._us.append(u)
            self._zs.append(z_next)
        return torch.stack(self._us[: int(h)], dim=1).double().numpy()

    @torch.no_grad()
    def advance(self, u_sent: np.ndarray) -> None:
        """Roll the latent belief one step under the sent actions (N, D')."""
        z = self._require()
        u = np.asarray(u_sent, dtype=np.float64)
        if u.shape != (z.shape[0], self.model.control_dim):
            raise ConfigError(f"u_sent has shape {u.shape}; accepted ({z.shape[0]}, {self.model.control_dim})")
        ut = torch.as_tensor(u, dtype=torch.float32)
        if (self._us and self._zs[0] is z
                and torch.equal(ut.view(torch.int32), self._us[0].view(torch.int32))):
            self._zs, self._us = self._zs[1:], self._us[1:]  # z_1 = step_belief(z, u_0), cached
            self._z = self._zs[0]
            return
        if self.replan == "on-news" and self._us and self._zs[0] is z and len(self._zs) > 1:
            # per simulation: the planned action sent -> the cached z_1; else news
            other = ~torch.all(ut.view(torch.int32) == self._us[0].view(torch.int32), dim=1).numpy()
            rows = torch.as_tensor(np.flatnonzero(other))
            z1 = self._zs[1].clone()
            z1[rows] = self.lqr.step_belief(z[rows], ut[rows])
            news = (self._news if self._news is not None else np.zeros(other.shape, bool)) | other
            self._zs, self._us, self._news = [z1] + self._zs[2:], self._us[1:], news
            self._z = z1
            return
        self._zs, self._us, self._news = [], [], None
        self._z = self.lqr.step_belief(z, ut)

    def _plan_news(self, h: int) -> None:
        """on-news: roll a new plan for the simulations with news (one batch of those
        rows) into the cache, so that the first ``len(self._us)`` entries are every row's
        own; :meth:`plan` then appends the missing steps for all N at once."""
        news = self._news
        cached = len(self._us)
        if news is None or cached == 0 or news.all():  # no per-row cache: plan from scratch
            self._zs, self._us, self._news = [self._zs[0]], [], np.zeros(self._zs[0].shape[0], bool)
            return
        if news.any():
            idx = torch.as_tensor(np.flatnonzero(news))
            z = self._zs[0][idx]
            for k in range(min(cached, h)):
                u, z = self.lqr.act_step(z)
                self._us[k] = self._us[k].clone()
                self._us[k][idx] = u
                self._zs[k + 1] = self._zs[k + 1].clone()
                self._zs[k + 1][idx] = z
            if cached > h:  # entries past the horizon are not these rows' own
                self._zs, self._us = self._zs[:h + 1], self._us[:h]
        self._news = np.zeros(news.shape, bool)


def perfect_communication_rollout(
    controller: Controller, plant: Plant, x_initial: np.ndarray, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop with perfect links: the true state every step, first planned action applied.

    Args:
        controller: any controller of the interface (reset/observe/plan/advance).
        x_initial: (N, D) initial states; steps: T control periods.

    Returns:
        (states (N, T+1, D), controls (N, T, D')) from MuJoCo (``plant.step``).
    """
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ConfigError(f"steps={steps!r}: must be a positive integer")
    x = np.asarray(x_initial, dtype=np.float64)
    n = x.shape[0]
    states = np.empty((n, steps + 1, plant.state_dim))
    controls = np.empty((n, steps, plant.control_dim))
    states[:, 0] = x
    controller.reset(x)
    delivered = np.ones(n, dtype=bool)
    for t in range(steps):
        controller.observe(x, delivered)
        u = controller.plan(1)[:, 0]
        controller.advance(u)
        x = plant.step(x, u)
        states[:, t + 1] = x
        controls[:, t] = u
    return states, controls
