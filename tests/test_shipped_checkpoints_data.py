"""Every shipped checkpoint was trained on data today's collection gives, and to convergence.

``data_sha256`` in each checkpoint's meta.json is the sha256 of the float64 states and
actions it was trained on (training.train.dataset_sha256). Collecting again with the
checkpoint's recorded collection settings (the quick preset; ``corner_fraction`` for the
nonaffine_map variants) must give those bytes: the default collection is bit-identical
to the one that trained the checkpoints. A checkpoint is trained to convergence when
patience ended its run (``stopped_early``) or, failing that, its best epoch is before its
last.

Those bytes were collected on a machine whose numpy runs float64 ``power`` with SVML
(AVX512, :mod:`wncs_mj.numerics`). For the cubic plants (``u**3``) a machine without
AVX512 collects other last bits: there the test holds the collection to the sha256 it was
measured to give on such a machine (AMD EPYC, AVX2, 2026-12-22, this commit's collection),
:data:`COLLECTED_ON_BASELINE`; the checkpoints' own bytes reproduce on an AVX512 machine
only. The tanh pendulum and the cart-pole give their checkpoints' bytes on both.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wncs_apps.training.collect import CollectConfig, collect_with_config
from wncs_apps.training.train import dataset_sha256
from wncs_mj.koopman.checkpoint import load_checkpoint
from wncs_mj.numerics import BASELINE_KIND, float64_ufunc_kind
from wncs_mj.plants import load_plant

ROOT = Path(__file__).resolve().parents[1]

COLLECTED_ON_BASELINE: dict[str, str] = {
    # plant folder -> sha256 of today's collection on a machine without AVX512
    "double_pendulum_cubic": "18951b3f1b76875b463e304ae0b6980a40aef092aaf117bb40ccf62ea52ef619",
    "nonaffine_map/u1": "f6d1d907a5858430062f1901fa6f76eee75f5008afa8945a82ff7ab97d7950a9",
    "nonaffine_map/u1p5": "47cb72f7a8259c3f35bcdb53808b847215630fe670dcc0dd38e0cecdb839dd4c",
    "nonaffine_map/u2": "a2e1392411244c4ce07e9b5d0385d005074f2e6322e53ce15c76f58b1e8f25e0",
    "nonaffine_map/u3": "a6d95cfda1b9ad906956b7e0df01e2a4de991bea0d0c9fcee157067590bb43cc",
}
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


LARGE_COLLECTION_STEPS = 2_000_000
"""A set whose data is larger than this many steps (the paper-protocol cartpole set's 10^7:
~75 s and 400 MB to collect here) is re-collected by the slow tests only."""


def _collection_param(plant_dir: Path) -> object:
    meta = json.loads(next(d for d in SHIPPED if d.parent == plant_dir).joinpath("meta.json").read_text())
    cfg = meta["data_meta"]["config"]
    large = cfg.get("n_trajectories", 0) * cfg.get("n_steps", 0) > LARGE_COLLECTION_STEPS
    return pytest.param(plant_dir, marks=pytest.mark.slow) if large else plant_dir


@pytest.mark.parametrize("plant_dir", [_collection_param(d) for d in sorted({p.parent for p in SHIPPED})],
                         ids=lambda p: p.relative_to(ROOT / "checkpoints").as_posix())
def test_collection_gives_every_checkpoints_data(plant_dir: Path) -> None:
    metas = {d.name: json.loads((d / "meta.json").read_text()) for d in SHIPPED if d.parent == plant_dir}
    first = next(iter(metas.values()))
    plant = load_plant(_plant_spec(first, plant_dir))
    fields = {k: v for k, v in first["data_meta"]["config"].items() if k in CollectConfig.__dataclass_fields__}
    if fields.get("divergence_factor", 0.0) is None:  # strict JSON writes the paper preset's inf as null
        fields["divergence_factor"] = float("inf")
    ds = collect_with_config(plant, CollectConfig(**fields), progress=False)
    sha = dataset_sha256(ds.states, ds.actions)
    folder = plant_dir.relative_to(ROOT / "checkpoints").as_posix()
    if float64_ufunc_kind() == BASELINE_KIND and folder in COLLECTED_ON_BASELINE:
        assert sha == COLLECTED_ON_BASELINE[folder]  # the checkpoints' own bytes: AVX512 only
        assert plant.transmission.name == "cubic"  # the one plant whose bytes depend on the kind
    else:
        for kind, meta in metas.items():
            assert meta["data_sha256"] == sha, kind
    for kind, meta in metas.items():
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
