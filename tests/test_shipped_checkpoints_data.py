"""Every shipped checkpoint was trained on data today's collection gives, and to convergence.

``data_sha256`` in each checkpoint's meta.json is the sha256 of the float64 states and
actions it was trained on (training.train.dataset_sha256). Collecting again with the
checkpoint's recorded collection settings (the quick preset; ``corner_fraction`` for the
nonaffine_map variants) must give those bytes: the default collection is bit-identical
to the one that trained the checkpoints. A checkpoint is trained to convergence when
patience ended its run (``stopped_early``) or, failing that, its best epoch is before its
last.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wncs_apps.training.collect import CollectConfig, collect_with_config
from wncs_apps.training.train import dataset_sha256
from wncs_mj.koopman.checkpoint import load_checkpoint
from wncs_mj.plants import load_plant

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.parent for p in (ROOT / "checkpoints").glob("**/meta.json"))


def _plant_spec(meta: dict, directory: Path) -> str:
    """Registered name for the shipped plants, the committed MJCF for the nonaffine_map ones."""
    if "nonaffine_map" in directory.parts:
        return str(ROOT / "models" / "nonaffine_map" / f"{meta['plant']}.xml")
    return meta["plant"]


def test_the_shipped_checkpoints_are_found() -> None:
    names = {p.relative_to(ROOT / "checkpoints").as_posix() for p in SHIPPED}
    for plant in ("double_pendulum_tanh", "double_pendulum_cubic", "cartpole"):
        for kind in ("proposed", "dkac", "dkuc"):
            assert f"{plant}/{kind}" in names


@pytest.mark.parametrize("plant_dir", sorted({p.parent for p in SHIPPED}),
                         ids=lambda p: p.relative_to(ROOT / "checkpoints").as_posix())
def test_collection_gives_every_checkpoints_data(plant_dir: Path) -> None:
    metas = {d.name: json.loads((d / "meta.json").read_text()) for d in SHIPPED if d.parent == plant_dir}
    first = next(iter(metas.values()))
    plant = load_plant(_plant_spec(first, plant_dir))
    fields = {k: v for k, v in first["data_meta"]["config"].items() if k in CollectConfig.__dataclass_fields__}
    ds = collect_with_config(plant, CollectConfig(**fields), progress=False)
    sha = dataset_sha256(ds.states, ds.actions)
    for kind, meta in metas.items():
        assert meta["data_sha256"] == sha, kind
        assert meta["plant_sha256"] == plant.file_sha256, kind


@pytest.mark.parametrize("directory", SHIPPED, ids=lambda d: d.relative_to(ROOT / "checkpoints").as_posix())
def test_checkpoint_was_trained_to_convergence_and_loads(directory: Path) -> None:
    meta = json.loads((directory / "meta.json").read_text())
    assert meta["finished"] is True
    assert meta.get("stopped_early") is True or meta["best_epoch"] < meta["epochs_run"], \
        f"best epoch {meta['best_epoch']} of {meta['epochs_run']}: stopped while still improving"
    assert not (directory / "resume.pt").exists()
    model, _ = load_checkpoint(directory, load_plant(_plant_spec(meta, directory)))
    assert model.config.kind == directory.name
