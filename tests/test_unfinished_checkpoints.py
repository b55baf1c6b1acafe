"""A checkpoint recording ``finished: false`` is said in one line and recorded by every
command that evaluates it: ``wncs evaluate`` (tests/test_evaluate_cli.py), ``wncs sweep``
(manifest and CSV) and ``wncs reproduce`` (each experiment's result JSON and the report's
notes), through one function (:func:`wncs_mj.notices.say_unfinished`)."""

from __future__ import annotations

import csv
import io
import json
import shutil
import types
from dataclasses import dataclass
from pathlib import Path

import pytest

from wncs_apps.eval.experiments import base
from wncs_apps.eval.sweep import sweep
from wncs_mj import CHECKPOINTS_DIR
from wncs_mj.notices import unfinished_checkpoint_line, unfinished_checkpoints

LINE = "is unfinished (finished: false"


@dataclass(frozen=True)
class _FakeConfig:
    n: int = 1


def _unfinished_copy(tmp_path: Path) -> Path:
    """``tmp/CK``: the cartpole's shipped proposed checkpoint, marked ``finished: false``."""
    ck = tmp_path / "CK"
    shutil.copytree(CHECKPOINTS_DIR / "cartpole" / "proposed", ck / "proposed")
    meta = json.loads((ck / "proposed" / "meta.json").read_text())
    meta["finished"] = False
    (ck / "proposed" / "meta.json").write_text(json.dumps(meta))
    return ck


def test_only_an_unfinished_checkpoint_is_listed(tmp_path: Path) -> None:
    ck = _unfinished_copy(tmp_path)
    found = unfinished_checkpoints(("proposed", "oracle", "dkuc"), ck)  # dkuc: no checkpoint there
    assert list(found) == ["proposed"] and found["proposed"]["checkpoint"] == str(ck / "proposed")
    assert unfinished_checkpoints(("proposed",), CHECKPOINTS_DIR / "cartpole") == {}
    line = unfinished_checkpoint_line("cartpole/proposed", found["proposed"])
    assert line.startswith("cartpole/proposed: checkpoint ") and LINE in line


def test_sweep_says_it_once_and_records_it_in_manifest_and_csv(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    ck = _unfinished_copy(tmp_path)
    grid = {"plant": "cartpole", "methods": ["proposed", "oracle"], "kappa": [3.0, 10.0],
            "sims": 2, "steps": 5, "checkpoints": str(ck)}
    rows, _ = sweep(grid, tmp_path / "out", progress=False)
    err = capsys.readouterr().err
    assert err.count(LINE) == 1, err  # two points, one checkpoint: one line
    assert "cartpole/proposed: checkpoint" in err
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["unfinished_checkpoints"]["cartpole/proposed"]["checkpoint"] == str(ck / "proposed")
    table = list(csv.DictReader(io.StringIO((tmp_path / "out" / "results.csv").read_text())))
    assert {(r["method"], r["unfinished_checkpoint"]) for r in table} == {("proposed", "1"), ("oracle", "0")}
    # a rerun loads every point and still says it
    sweep(grid, tmp_path / "out", progress=False)
    assert capsys.readouterr().err.count(LINE) == 1


def test_sweep_of_finished_checkpoints_keeps_its_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid = {"plant": "cartpole", "methods": ["proposed"], "sims": 1, "steps": 3}
    sweep(grid, tmp_path, progress=False)
    assert LINE not in capsys.readouterr().err
    assert "unfinished_checkpoint" not in (tmp_path / "results.csv").read_text().splitlines()[0]
    assert "unfinished_checkpoints" not in json.loads((tmp_path / "manifest.json").read_text())


def test_an_experiment_records_it_in_its_result_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``wncs reproduce`` runs each experiment through ``base.run_experiment``: the
    unfinished checkpoints its evaluations used land in ``<name>.result.json`` and the
    report's notes; loaded again, the result still carries them."""
    ck = _unfinished_copy(tmp_path)
    settings = dict(plant="cartpole", methods=("proposed",), sims=1, steps=3, checkpoints=str(ck))

    def run(config: object, out_dir: Path, progress: bool, cache: base.EvaluationCache) -> base.ExperimentResult:
        base.evaluate(settings, cache, progress)
        base.evaluate({**settings, "kappa": 3.0}, cache, progress)  # the same checkpoint again
        result = base.new_result("fake", "a fake experiment", config)
        result.tables["fake"] = [{"a": 1}]
        return base.finish(result, out_dir, {})

    module = types.SimpleNamespace(NAME="fake", run=run)
    cache = base.EvaluationCache.under(tmp_path)
    r = base.run_experiment(module, _FakeConfig(), tmp_path, progress=False, cache=cache)  # type: ignore[arg-type]
    assert capsys.readouterr().err.count(LINE) == 1
    assert list(r.unfinished_checkpoints) == ["cartpole/proposed"]
    assert any("Unfinished checkpoints" in n for n in r.notes)
    stored = json.loads(base.result_path(tmp_path, "fake").read_text())
    assert stored["unfinished_checkpoints"]["cartpole/proposed"]["checkpoint"] == str(ck / "proposed")
    again = base.run_experiment(module, _FakeConfig(), tmp_path, progress=False)  # type: ignore[arg-type]
    assert again.skipped and again.unfinished_checkpoints == r.unfinished_checkpoints


def test_an_oracle_only_run_reads_no_checkpoint_and_imports_no_torch() -> None:
    import subprocess
    import sys

    code = ("import sys\nfrom wncs_mj import CHECKPOINTS_DIR\nfrom wncs_mj.notices import unfinished_checkpoints\n"
            "assert unfinished_checkpoints(('oracle',), CHECKPOINTS_DIR / 'cartpole') == {}\n"
            "print('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "False", (out.stdout, out.stderr[-1000:])
