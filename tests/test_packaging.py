"""The installed packages: every package folder is listed, and the command modules live
under the project's namespace (wncs_apps.training, wncs_apps.eval), not as top-level
``training``/``eval`` that would shadow a user's own."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_folder_is_installed_under_its_name() -> None:
    cfg = _setuptools()
    folder_of = {name: ROOT / rel for name, rel in cfg["package-dir"].items()}
    expected = set()
    for init in ROOT.glob("*/**/__init__.py"):
        rel = init.parent.relative_to(ROOT)
        if rel.parts[0] in ("tests", "bench", "tools", "runs") or rel.parts[0].startswith("."):
            continue
        name = ".".join(rel.parts)
        for mapped, folder in folder_of.items():  # eval/x -> wncs_apps.eval.x
            if init.parent == folder or folder in init.parent.parents:
                name = mapped + "".join("." + p for p in init.parent.relative_to(folder).parts)
        expected.add(name)
    assert set(cfg["packages"]) == expected


def test_no_top_level_training_or_eval_is_installed() -> None:
    packages = _setuptools()["packages"]
    assert not any(p.split(".")[0] in ("training", "eval") for p in packages)
