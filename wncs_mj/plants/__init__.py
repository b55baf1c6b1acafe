"""Plants: MJCF files plus declared transmission, target, weights and ranges.

``load_plant(name_or_path)`` takes a registered name (see :func:`registered_plants`) or
a path to any MJCF file with actuators; see :mod:`wncs_mj.plants.plant` for what a file
may declare in ``<custom>`` and the defaults for what it does not.
"""

from __future__ import annotations

import os
from pathlib import Path

from wncs_mj.errors import PlantError
from wncs_mj.plants.plant import Plant, force_command
from wncs_mj.plants.transmissions import TRANSMISSIONS, Transmission, get_transmission

__all__ = ["Plant", "load_plant", "registered_plants", "force_command", "Transmission",
           "TRANSMISSIONS", "get_transmission", "MODELS_DIR"]

MODELS_DIR: Path = Path(__file__).resolve().parents[2] / "models"
"""The repository's ``models/`` folder holding the registered MJCF files."""

_REGISTRY: dict[str, str] = {
    "double_pendulum_tanh": "double_pendulum_tanh.xml",
    "double_pendulum_cubic": "double_pendulum_cubic.xml",
    "cartpole": "cartpole.xml",
}


def registered_plants() -> dict[str, Path]:
    """Registered plant name -> MJCF path."""
    return {name: MODELS_DIR / fname for name, fname in _REGISTRY.items()}


def load_plant(name_or_path: str | os.PathLike[str], nthread: int | None = None) -> Plant:
    """A :class:`Plant` from a registered name or a path to an MJCF file.

    Args:
        name_or_path: a name from :func:`registered_plants`, or a path to an ``.xml``.
        nthread: rollout threads (default: all cores).

    Raises:
        PlantError: unknown name (the message lists the registered ones), missing or
            malformed file, or an unusable declaration.
    """
    text = os.fspath(name_or_path)
    if text in _REGISTRY:
        return Plant(registered_plants()[text], name=text, nthread=nthread)
    path = Path(text)
    if path.suffix.lower() == ".xml" or path.exists() or os.sep in text:
        return Plant(path, nthread=nthread)
    raise PlantError(f"unknown plant {text!r}: accepted {', '.join(_REGISTRY)} or a path to an "
                     f"MJCF .xml file")
