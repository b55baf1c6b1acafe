"""Plants: MJCF files plus declared transmission, target, weights and ranges.

``load_plant(name_or_path)`` takes a registered name (see :func:`registered_plants`) or
a path to any MJCF file with actuators; see :mod:`wncs_mj.plants.plant` for what a file
may declare in ``<custom>`` (or a side-car spec, :mod:`wncs_mj.plants.spec`) and the
defaults for what it does not.

``use_spec(xml_path, spec_path)`` makes every later ``load_plant`` of that file in this
process read ``spec_path`` as its side-car (the ``--plant-spec`` flag of every command).
"""

from __future__ import annotations

import os
from pathlib import Path

from wncs_mj import MODELS_DIR
from wncs_mj.errors import PlantError
from wncs_mj.plants.plant import Plant, force_command
from wncs_mj.plants.transmissions import TRANSMISSIONS, Transmission, get_transmission

__all__ = ["Plant", "load_plant", "registered_plants", "force_command", "Transmission",
           "TRANSMISSIONS", "get_transmission", "MODELS_DIR", "use_spec"]


_REGISTRY: dict[str, str] = {
    "double_pendulum_tanh": "double_pendulum_tanh.xml",
    "double_pendulum_cubic": "double_pendulum_cubic.xml",
    "cartpole": "cartpole.xml",
}


def registered_plants() -> dict[str, Path]:
    """Registered plant name -> MJCF path."""
    return {name: MODELS_DIR / fname for name, fname in _REGISTRY.items()}


_SPECS: dict[Path, Path] = {}
"""Resolved MJCF path -> side-car spec path given by :func:`use_spec`."""


def _resolve(name_or_path: str | os.PathLike[str]) -> Path:
    text = os.fspath(name_or_path)
    return (registered_plants()[text] if text in _REGISTRY else Path(text)).resolve()


def use_spec(name_or_path: str | os.PathLike[str], spec: str | os.PathLike[str] | None) -> None:
    """Read ``spec`` as the side-car of this plant in every later :func:`load_plant` call
    of this process (None forgets it, back to ``FILE.wncs.json`` if present)."""
    key = _resolve(name_or_path)
    if spec is None:
        _SPECS.pop(key, None)
    else:
        _SPECS[key] = Path(spec)


def load_plant(name_or_path: str | os.PathLike[str], nthread: int | None = None,
               spec: str | os.PathLike[str] | None = None) -> Plant:
    """A :class:`Plant` from a registered name or a path to an MJCF file.

    Args:
        name_or_path: a name from :func:`registered_plants`, or a path to an ``.xml``.
        nthread: rollout threads (default: all cores).
        spec: side-car spec JSON (default: the one set by :func:`use_spec`, else
            ``FILE.wncs.json`` beside the file if it exists).

    Raises:
        PlantError: unknown name (the message lists the registered ones), missing or
            malformed file or spec, or an unusable declaration.
    """
    text = os.fspath(name_or_path)
    if spec is None and (text in _REGISTRY or Path(text).exists()):
        spec = _SPECS.get(_resolve(text))
    if text in _REGISTRY:
        return Plant(registered_plants()[text], name=text, nthread=nthread, spec=spec)
    path = Path(text)
    if path.suffix.lower() == ".xml" or path.exists() or os.sep in text:
        return Plant(path, nthread=nthread, spec=spec)
    raise PlantError(f"unknown plant {text!r}: give one of {', '.join(_REGISTRY)} or the path "
                     f"of an MJCF .xml file")
