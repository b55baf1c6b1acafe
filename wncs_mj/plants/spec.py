"""Declarations of a plant: MJCF ``<custom>`` first, then the side-car spec file.

A file a user may not edit (one shipped inside another package, say) takes its
declarations from a side-car JSON object holding the same keys as ``<custom>``:
``FILE.wncs.json`` beside ``FILE.xml`` is read automatically, or any path given with
``--plant-spec`` (:func:`wncs_mj.plants.load_plant`'s ``spec``). A key declared in both
with different values is refused in one line (the side-car's value would never be used);
with the same value it changes nothing (nor the identity). ``transmission`` is a string, ``control_period_s`` a number,
every other key a list of numbers (or one number for a single entry); a weight key
(``state_weights``, ``control_weights``) holds the diagonal, or the full matrix as D rows
of D numbers or one flat row-major list of D*D::

    {"target_state": [0, 0, 0, 0], "state_weights": [1, 0.1, 10, 0.1]}

The spec's sha256 is that of its canonical JSON (sorted keys, no whitespace), so
re-indenting the file keeps it. The plant's identity (:func:`identity_sha256`) hashes only
the :data:`TRAINING_KEYS` among them: changing ``settle_tolerance`` or a weight keeps the
identity (and the checkpoints trained on it), changing a training key changes it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from wncs_mj.errors import PlantError

__all__ = ["SPEC_KEYS", "NUMERIC_KEYS", "TRAINING_KEYS", "EVALUATION_KEYS", "SideCar", "side_car_path",
           "load_side_car", "custom_text", "custom_numeric", "identity_sha256", "identity_difference"]

NUMERIC_KEYS: tuple[str, ...] = (
    "control_period_s", "target_state", "state_weights", "control_weights", "control_low",
    "control_high", "initial_state_low", "initial_state_high", "divergence_bound",
    "settle_tolerance")
"""The ``<numeric>`` names a plant reads."""

SPEC_KEYS: tuple[str, ...] = ("transmission",) + NUMERIC_KEYS
"""Every key a plant reads from ``<custom>`` or a side-car, in documentation order."""

TRAINING_KEYS: tuple[str, ...] = (
    "transmission", "control_period_s", "target_state", "control_low", "control_high",
    "initial_state_low", "initial_state_high", "divergence_bound")
"""The keys data collection and training read: only these enter the plant's identity."""

EVALUATION_KEYS: tuple[str, ...] = ("state_weights", "control_weights", "settle_tolerance")
"""Keys only the evaluation reads (LQR weights, the settled test): changing them keeps the
plant's identity, so its datasets and checkpoints stay usable."""

MATRIX_KEYS: tuple[str, ...] = ("state_weights", "control_weights")
"""Keys that may hold a full matrix: the diagonal, D rows of D numbers, or a flat D*D list."""

SIDE_CAR_SUFFIX = ".wncs.json"


def identity_sha256(mjcf_sha256: str, spec: dict[str, Any] | None) -> str:
    """A plant's identity: the MJCF's sha256 when the side-car sets no
    :data:`TRAINING_KEYS` (so the shipped plants, and a side-car of evaluation-only keys,
    keep the plain file hash), else sha256 of ``mjcf_sha256 + ":" +`` the sha256 of the
    canonical JSON of those keys."""
    train = {k: v for k, v in (spec or {}).items() if k in TRAINING_KEYS}
    if not train:
        return mjcf_sha256
    return hashlib.sha256(f"{mjcf_sha256}:{hashlib.sha256(canonical_json(train)).hexdigest()}".encode()).hexdigest()


def identity_difference(recorded: dict[str, Any], plant: Any) -> str:
    """Which part of a plant's identity differs from what a dataset or checkpoint recorded
    (``recorded``: a dataset's meta, with ``plant_mjcf_sha256``, ``plant_spec`` and
    ``transmission``): "the MJCF file", "transmission A here, B recorded", "side-car key
    K", or "" where the record does not say."""
    parts = []
    mjcf = recorded.get("plant_mjcf_sha256")
    if mjcf is not None and mjcf != plant.mjcf_sha256:
        parts.append(f"the MJCF file (sha256 {plant.mjcf_sha256[:12]} here, {str(mjcf)[:12]} recorded)")
    if "plant_spec" in recorded:
        mine = {k: v for k, v in getattr(plant, "applied_spec", plant.spec or {}).items() if k in TRAINING_KEYS}
        theirs = {k: v for k, v in (recorded.get("plant_spec") or {}).items() if k in TRAINING_KEYS}
        for k in TRAINING_KEYS:
            if mine.get(k) != theirs.get(k):
                if k == "transmission" or (k not in mine and k not in theirs):
                    continue
                parts.append(f"side-car key {k} ({mine.get(k, 'not set')} here, {theirs.get(k, 'not set')} recorded)")
    tr = recorded.get("transmission")
    if tr is not None and tr != plant.transmission.name:
        parts.append(f"transmission ({plant.transmission.name} here, {tr} recorded)")
    return "; ".join(parts)


def custom_text(model: mujoco.MjModel, name: str) -> str | None:
    """The data of ``<text name=name>`` in ``<custom>``, or None when undeclared."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    adr, size = int(model.text_adr[i]), int(model.text_size[i])
    return bytes(model.text_data[adr: adr + size]).split(b"\x00", 1)[0].decode()


def custom_numeric(model: mujoco.MjModel, name: str) -> np.ndarray | None:
    """The data (k,) of ``<numeric name=name>`` in ``<custom>``, or None when undeclared."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    return np.array(model.numeric(i).data, dtype=np.float64)


@dataclass(frozen=True)
class SideCar:
    """A parsed side-car spec.

    Attributes:
        path: the JSON file (resolved).
        values: key -> ``str`` (transmission) or float64 array (k,) (numerics).
        spec: the canonical JSON-ready dict (numerics as lists of floats).
        sha256: sha256 hex of ``canonical_json(spec)``.
    """

    path: Path
    values: dict[str, Any]
    spec: dict[str, Any]
    sha256: str


def canonical_json(spec: dict[str, Any]) -> bytes:
    """Sorted-key, whitespace-free JSON bytes of ``spec`` (what :attr:`SideCar.sha256` hashes)."""
    return json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()


def side_car_path(xml_path: Path) -> Path:
    """``FILE.wncs.json`` beside ``FILE.xml``."""
    return xml_path.with_name(xml_path.stem + SIDE_CAR_SUFFIX)


def load_side_car(xml_path: Path, spec_path: str | os.PathLike[str] | None) -> SideCar | None:
    """The side-car for ``xml_path``: ``spec_path`` if given, else ``FILE.wncs.json`` if present.

    Raises:
        PlantError: a given ``spec_path`` is missing; the file is not a JSON object of
            known keys with values of the right kind.
    """
    if spec_path is not None:
        path = Path(spec_path)
        if not path.is_file():
            raise PlantError(f"plant spec {str(path)!r} does not exist: give the path of a "
                             f"JSON file with keys of <custom>, or leave --plant-spec out")
    else:
        path = side_car_path(xml_path)
        if not path.is_file():
            return None
    where = f"plant spec {str(path)!r}"
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        first = " ".join(str(exc).split())
        raise PlantError(f"{where} is not readable JSON ({first}): write one JSON object, e.g. "
                         f'{{"target_state": [0, 0, 0, 0]}}') from None
    if not isinstance(raw, dict):
        raise PlantError(f"{where} holds a {type(raw).__name__}, not a JSON object: write one "
                         f'object of <custom> keys, e.g. {{"target_state": [0, 0, 0, 0]}}')
    unknown = sorted(set(raw) - set(SPEC_KEYS))
    if unknown:
        raise PlantError(f"{where}: unknown keys {unknown}: the keys a plant reads are "
                         f"{', '.join(SPEC_KEYS)}")
    values: dict[str, Any] = {}
    spec: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "transmission":
            if not isinstance(value, str):
                raise PlantError(f"{where}: transmission {value!r} is not a string: write the "
                                 f"name, e.g. \"identity\"")
            values[key] = spec[key] = value.strip()
            continue
        items = value if isinstance(value, list) else [value]
        matrix = key in MATRIX_KEYS and bool(items) and all(isinstance(r, list) for r in items)
        if matrix:  # a full weight matrix written as its rows: stored row-major, as a flat D*D list
            if any(len(r) != len(items) for r in items):
                raise PlantError(f"{where}: {key} {value!r} has rows of lengths {[len(r) for r in items]}: a "
                                 f"matrix written as rows must be square (D rows of D numbers)")
            items = [v for r in items for v in r]
        ok = bool(items) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 and math.isfinite(v) for v in items)
        if not ok:
            accepted = ("the diagonal [w1, ..., wD], or the full D x D matrix as D rows [[...], ...] or one "
                        "flat row-major list of D*D numbers" if key in MATRIX_KEYS else "e.g. [0.1, 0.1]")
            raise PlantError(f"{where}: {key} {value!r} is not a finite number or a non-empty "
                             f"list of finite numbers: write {accepted}")
        arr = np.array(items, dtype=np.float64)
        values[key] = arr
        spec[key] = arr.tolist()
    digest = hashlib.sha256(canonical_json(spec)).hexdigest()
    return SideCar(path=path.resolve(), values=values, spec=spec, sha256=digest)
