"""Training presets: data, not code branches.

``TrainConfig`` holds everything a training run needs besides the plant and the model
kind. ``preset(name, plant_name)`` returns the named preset with the plant's overrides
applied (``PLANT_OVERRIDES``), and command-line flags override single fields on top
(``dataclasses.replace``).

* ``paper``: the paper's data size (5000 trajectories x 2000 steps), architecture
  (latent 20, hidden 128-128-128), Adam lr 1e-3, batch 1000.
* ``quick``: the preset the shipped checkpoints were trained with (training/ship.sh),
  sized so all nine (3 plants x 3 models) train well inside 40 min on a 2-core machine,
  two jobs at a time, one torch thread each (measured: 19 min). Same architecture and
  optimiser as the paper; N_p = 20 on 25-step trajectories.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_finite, check_int
from wncs_mj.koopman.models import config_from_dict, config_to_dict


@dataclass(frozen=True)
class TrainConfig:
    """One training run (units: steps are control periods of the plant).

    Attributes:
        n_trajectories, n_steps: dataset size collected when no --data is given.
        collect_seed: seed of that collection.
        horizon: N_p, the number of predicted steps in the loss.
        epochs: maximum number of epochs.
        samples_per_epoch: windows drawn (without replacement, all if fewer) per epoch.
        batch_size: windows per Adam step (paper 1000).
        lr: Adam learning rate (paper 1e-3).
        patience: epochs without a better validation error before stopping early.
        val_fraction: share of trajectories held out for validation.
        val_horizon: steps of the held-out open-loop state prediction (the early-stopping
            metric: mean squared normalised-state error over these steps).
        val_windows: at most this many validation windows.
        latent_dim, hidden: architecture (paper: 20, (128, 128, 128)).
        latent_decay_init: initial K_x diagonal on the learned coordinates (models.py).
        latent_weight, state_weight, control_weight: weights of the loss terms (see
            training/train.py: latent = paper's, state = extra normalised-state term,
            control = paper's reconstruction term, proposed only).
        seed: model initialisation, split and shuffling.
        corner_fraction: the collection's ``CollectConfig.corner_fraction`` (share of
            trajectories with actions uniform over the whole input box, corners included;
            0 = the default draws, bit-identical to earlier data). Used only when the data
            is collected here (no --data).
    """

    n_trajectories: int = 1000
    n_steps: int = 200
    collect_seed: int = 0
    horizon: int = 10
    epochs: int = 50
    samples_per_epoch: int = 100_000
    batch_size: int = 1000
    lr: float = 1e-3
    patience: int = 10
    val_fraction: float = 0.1
    val_horizon: int = 50
    val_windows: int = 2000
    latent_dim: int = 20
    hidden: tuple[int, ...] = (128, 128, 128)
    latent_decay_init: float = 0.5
    latent_weight: float = 1.0
    state_weight: float = 1.0
    control_weight: float = 1.0
    seed: int = 0
    corner_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("n_trajectories", "n_steps", "horizon", "epochs", "samples_per_epoch",
                     "batch_size", "patience", "val_horizon", "val_windows"):
            check_int(name, getattr(self, name))
        for name in ("collect_seed", "seed", "latent_dim"):
            check_int(name, getattr(self, name), 0)
        check_finite("lr", self.lr, 0.0, low_open=True)
        if not (isinstance(self.val_fraction, (int, float)) and 0.0 < self.val_fraction < 1.0):
            raise ConfigError(f"val_fraction={self.val_fraction!r}: must be in (0, 1)")
        hidden = tuple(self.hidden)
        if not hidden or any(isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1 for h in hidden):
            raise ConfigError(f"hidden={self.hidden!r}: must be a non-empty tuple of positive integers")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        for name in ("latent_weight", "state_weight", "control_weight"):
            check_finite(name, getattr(self, name), 0.0)
        check_finite("corner_fraction", self.corner_fraction, 0.0, 1.0)
        if self.latent_weight == 0 and self.state_weight == 0:
            raise ConfigError("latent_weight and state_weight are both 0: nothing to fit")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (tuples become lists)."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ConfigError."""
        return config_from_dict(cls, d)


PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(
        n_trajectories=5000, n_steps=2000, horizon=10, epochs=200, samples_per_epoch=1_000_000,
        patience=20, val_horizon=50,
    ),
    # training.collect's quick data (4000 trajectories x 25 steps, 0.5 s: random actions
    # make these plants fall within about 0.5 s); N_p = 20 (measured on the tanh pendulum:
    # mean open-loop error under the planned actions after 5 steps 0.024 after 55 epochs,
    # against 0.037 with N_p = 10 after 100 epochs); at most 1200 Adam steps of 1000 windows.
    "quick": dict(
        n_trajectories=4000, n_steps=25, horizon=20, epochs=500, samples_per_epoch=20_000,
        patience=15, val_horizon=25,
    ),
}
"""Preset name -> TrainConfig fields (the rest take the dataclass defaults)."""

PLANT_OVERRIDES: dict[str, dict[str, dict[str, Any]]] = {
    "quick": {},
    "paper": {},
}
"""Preset name -> plant name -> fields that differ for that plant."""


def preset(name: str, plant_name: str | None = None, **overrides: Any) -> TrainConfig:
    """The named preset for ``plant_name`` with keyword ``overrides`` applied last."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; accepted: {', '.join(sorted(PRESETS))}")
    fields = dict(PRESETS[name])
    if plant_name is not None:
        fields.update(PLANT_OVERRIDES.get(name, {}).get(plant_name, {}))
    fields.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig(**fields)
