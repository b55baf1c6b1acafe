"""Koopman checkpoints: one directory per trained model.

Layout of ``<dir>`` (e.g. ``checkpoints/<plant>/<model>/``):

    model.pt          {"config": KoopmanConfig dict, "state_dict": ...} (torch, weights only)
    meta.json         plant name and file sha256, model kind, configs, data sha256,
                      loss curves, best epoch, model.pt sha256
    error_model.json  prediction-error model (written by ``wncs fit-error``)
    resume.pt         optimiser + RNG state of an unfinished run (not shipped)
    *.png             figures

Every file is written atomically (temporary file in the same directory, then
``os.replace``). :func:`load_checkpoint` refuses a checkpoint that is missing, corrupt,
or was trained on another plant (different name or MJCF sha256).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import torch

from wncs_mj.atomic import atomic_write_bytes
from wncs_mj.errors import CheckpointError
from wncs_mj.koopman.models import KoopmanConfig, KoopmanModel

MODEL_FILE = "model.pt"
META_FILE = "meta.json"
ERROR_MODEL_FILE = "error_model.json"
RESUME_FILE = "resume.pt"
FORMAT_VERSION = 1


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Atomic JSON write (indent 1, sorted keys off so curves stay readable)."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


def atomic_torch_save(path: str | os.PathLike[str], obj: Any) -> bytes:
    """torch.save ``obj`` atomically; returns the bytes written (for hashing)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return data


def atomic_savefig(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> None:
    """Save a matplotlib figure atomically as PNG."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


def save_checkpoint(directory: str | os.PathLike[str], model: KoopmanModel, meta: dict[str, Any]) -> None:
    """Write ``model.pt`` then ``meta.json`` (with the model file's sha256) into ``directory``.

    ``meta`` must hold at least ``plant`` and ``plant_sha256``.
    """
    for key in ("plant", "plant_sha256"):
        if key not in meta:
            raise CheckpointError(f"checkpoint meta needs {key!r}")
    directory = Path(directory)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    data = atomic_torch_save(directory / MODEL_FILE, {"config": model.config.to_dict(), "state_dict": state})
    full = dict(meta)
    full.update(
        format_version=FORMAT_VERSION,
        model_kind=model.kind,
        model_config=model.config.to_dict(),
        model_sha256=sha256_bytes(data),
    )
    atomic_write_json(directory / META_FILE, full)


def read_meta(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse ``meta.json``; CheckpointError if missing or not valid JSON."""
    path = Path(directory) / META_FILE
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {directory}: {META_FILE} is missing")
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"corrupt checkpoint {path}: {exc}") from None
    if not isinstance(meta, dict) or "plant" not in meta or "plant_sha256" not in meta:
        raise CheckpointError(f"corrupt checkpoint {path}: plant / plant_sha256 missing")
    return meta


def check_plant(meta: dict[str, Any], plant: Any, directory: str | os.PathLike[str]) -> None:
    """Raise CheckpointError unless ``meta`` was made for ``plant`` (name and identity
    sha256); the message says which part differs (the MJCF file, a side-car key the
    training read, or the transmission) where the checkpoint's data record says."""
    if meta["plant"] != plant.name or meta["plant_sha256"] != plant.file_sha256:
        from wncs_mj.plants.spec import identity_difference

        data = meta.get("data_meta") if isinstance(meta.get("data_meta"), dict) else {}
        what = identity_difference(data, plant) if meta["plant"] == plant.name else ""
        raise CheckpointError(
            f"checkpoint {directory} was trained on plant {meta['plant']!r} "
            f"(sha256 {str(meta['plant_sha256'])[:12]}), not on {plant.name!r} "
            f"(sha256 {plant.file_sha256[:12]})" + (f": differs in {what}" if what else "")
            + ": accepted is the plant it was trained on, or retrain on this one"
        )


def load_checkpoint(
    directory: str | os.PathLike[str], plant: Any, device: str | torch.device = "cpu"
) -> tuple[KoopmanModel, dict[str, Any]]:
    """Load (model in eval mode on ``device``, meta) from ``directory`` for ``plant``.

    ``model.pt`` always holds CPU tensors (:func:`save_checkpoint`), and it is read with
    ``map_location="cpu"``, so a checkpoint trained on any device loads on any other.

    Raises CheckpointError if the directory or a file is missing, a file is corrupt or
    does not match the sha256 recorded in meta.json, or the checkpoint belongs to
    another plant (the message names both plants).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"no checkpoint directory {directory}")
    meta = read_meta(directory)
    check_plant(meta, plant, directory)
    model_path = directory / MODEL_FILE
    if not model_path.is_file():
        raise CheckpointError(f"no checkpoint at {directory}: {MODEL_FILE} is missing")
    data = model_path.read_bytes()
    if meta.get("model_sha256") != sha256_bytes(data):
        raise CheckpointError(f"corrupt checkpoint {model_path}: sha256 differs from {META_FILE}")
    try:
        blob = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        config = KoopmanConfig.from_dict(blob["config"])
        model = KoopmanModel(config)
        model.load_state_dict(blob["state_dict"])
    except Exception as exc:  # any failure to rebuild the model means a bad file
        raise CheckpointError(f"corrupt checkpoint {model_path}: {exc}") from None
    if config.state_dim != plant.state_dim or config.control_dim != plant.control_dim:
        raise CheckpointError(
            f"checkpoint {directory} has state/control dims {config.state_dim}/{config.control_dim}, "
            f"plant {plant.name!r} has {plant.state_dim}/{plant.control_dim}"
        )
    model.eval()
    return model.to(device), meta
