"""``wncs evaluate`` through ``wncs_apps.cli.main``: output, JSON schema, bad input."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest

from wncs_apps.cli import main
from wncs_mj.loop import METRIC_KEYS, EvaluationConfig

SMALL = ["--sims", "3", "--steps", "40", "--no-progress"]


def test_oracle_run_prints_a_table_and_writes_the_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--seed", "3",
               "--lambda", "2", "--V", "5", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "oracle" in text and "total_cost" in text and "stabilised_fraction" in text
    doc = json.loads(out.read_text())
    assert set(doc) == {"schema_version", "config", "methods"}
    cfg = doc["config"]
    assert cfg["dt"] == pytest.approx(0.02)
    for f in fields(EvaluationConfig):
        assert f.name in cfg
    assert cfg["sims"] == 3 and cfg["steps"] == 40 and cfg["seed"] == 3
    assert cfg["lam"] == 2.0 and cfg["V"] == 5.0 and cfg["methods"] == ["oracle"]
    assert set(doc["methods"]["oracle"]) == set(METRIC_KEYS)
    assert not [p for p in tmp_path.iterdir() if p.name != "run.json"]  # no temp file left


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--outage", "0"], "outage"),
        (["--outage", "1.5"], "outage"),
        (["--outage", "1e-320"], "--outage"),
        (["--snr-db", "1e308"], "--snr-db"),
        (["--snr-db", "-1e308"], "--snr-db"),  # a negative exponent number is a value, not an option
        (["--path-loss-db", "1e308"], "--path-loss-db"),
        (["--kappa", "1e308"], "--kappa"),
        (["--noise-std", "1e308"], "--noise-std"),
        (["--lambda", "1e308"], "--lambda"),
        (["--nc", "1000000000"], "--nc"),
        (["--sims", "-1"], "sims"),
        (["--steps", "0"], "steps"),
        (["--battery-j", "-1"], "battery_j"),
        (["--sensing-j=-1e-5"], "sensing_j"),
        (["--delta", "0"], "delta"),
        (["--nc", "0"], "nc"),
        (["--force-ca-failures", "-2"], "force_ca_failures"),
        (["--recharge-steps", "0"], "recharge_steps"),
        (["--methods", "oracle,lqg"], "lqg"),
        (["--actuator", "b3"], "b3"),
        (["--kappa", "-1"], "kappa"),
        (["--connect"], "--record"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          extra: list[str], needle: str) -> None:
    out = tmp_path / "x.json"
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--json", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and needle in err
    assert not out.exists()


def test_unknown_plant(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--plant", "no_such_plant", "--methods", "oracle", *SMALL]) == 2
    assert "no_such_plant" in capsys.readouterr().err


def test_missing_checkpoint_names_the_path_and_how_to_train(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle,proposed", "--checkpoints",
               str(tmp_path), *SMALL])
    err = capsys.readouterr().err
    assert rc == 2 and str(tmp_path / "proposed") in err and "wncs train" in err


def test_checkpoint_of_another_plant_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch = pytest.importorskip("torch")
    from wncs_mj.koopman.checkpoint import save_checkpoint
    from wncs_mj.koopman.models import KoopmanConfig, build_model
    from wncs_mj.plants import load_plant

    cart = load_plant("cartpole")
    model = build_model(KoopmanConfig(kind="dkuc", state_dim=4, control_dim=1, latent_dim=4, hidden=(8,)))
    save_checkpoint(tmp_path / "dkuc", model, {"plant": cart.name, "plant_sha256": cart.file_sha256})
    del torch
    rc = main(["evaluate", "--plant", "double_pendulum_tanh", "--methods", "dkuc", "--checkpoints",
               str(tmp_path), *SMALL])
    err = capsys.readouterr().err
    assert rc == 2 and "cartpole" in err and len(err.strip().splitlines()) == 1


def test_record_writes_a_rerun_file(tmp_path: Path) -> None:
    pytest.importorskip("wncs_mj.recording")
    rrd = tmp_path / "run.rrd"
    rc = main(["evaluate", "--plant", "double_pendulum_cubic", "--methods", "oracle", *SMALL,
               "--record", str(rrd), "--record-sims", "2"])
    assert rc == 0 and rrd.stat().st_size > 0
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = list(RrdReader(rrd).stream())
    paths = {str(c.entity_path) for c in chunks}
    assert any(p.startswith("/oracle/sim_0/") for p in paths)
    assert any(p.startswith("/oracle/sim_1/") for p in paths)
    assert not any("sim_2" in p for p in paths)  # --record-sims 2
    steps = [int(s) for c in chunks if not c.is_static for s in c.to_record_batch().column("step").to_numpy()]
    assert min(steps) == 0 and max(steps) == 39  # every streamed block of the 40 steps


def test_record_path_must_be_rrd(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--record", str(tmp_path / "x.txt")])
    assert rc == 2 and ".rrd" in capsys.readouterr().err


def test_checkpoint_of_another_kind_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from wncs_mj import CHECKPOINTS_DIR

    ck = tmp_path / "CK"
    shutil.copytree(CHECKPOINTS_DIR / "cartpole" / "dkuc", ck / "proposed")
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "proposed", "--checkpoints", str(ck),
               "--sims", "2", "--steps", "5", "--no-progress", "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "holds a 'dkuc' model, not 'proposed'" in err and not out.exists()


def test_unfinished_checkpoint_is_said_and_recorded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from wncs_mj import CHECKPOINTS_DIR

    ck = tmp_path / "CK"
    shutil.copytree(CHECKPOINTS_DIR / "cartpole" / "proposed", ck / "proposed")
    meta = json.loads((ck / "proposed" / "meta.json").read_text())
    meta["finished"] = False
    (ck / "proposed" / "meta.json").write_text(json.dumps(meta))
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "proposed", "--checkpoints", str(ck),
               "--sims", "2", "--steps", "5", "--no-progress", "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 0
    assert "proposed: checkpoint" in err and "is unfinished (finished: false" in err
    doc = json.loads(out.read_text())
    assert doc["unfinished_checkpoints"]["proposed"]["checkpoint"] == str(ck / "proposed")


def test_one_methods_failure_keeps_the_others_results(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from wncs_mj.errors import NotStabilisableError

    out, ref = tmp_path / "run.json", tmp_path / "ref.json"
    small = ["--plant", "cartpole", "--sims", "2", "--steps", "8", "--no-progress"]
    assert main(["evaluate", *small, "--methods", "dkac", "--json", str(ref)]) == 0

    def impossible(*a: object, **k: object) -> None:
        raise NotStabilisableError("dlqr failed on the oracle's linearisation: no actuator reaches joint(s) x")

    monkeypatch.setattr("wncs_mj.control.oracle.lqr_gain", impossible)
    capsys.readouterr()
    rc = main(["evaluate", *small, "--methods", "oracle,dkac", "--json", str(out)])
    captured = capsys.readouterr()
    assert rc == 1
    assert "oracle: not evaluated: dlqr failed" in captured.err and "1 of 2 methods not evaluated" in captured.err
    assert "dkac" in captured.out
    doc = json.loads(out.read_text())
    assert set(doc["methods"]) == {"dkac"} and "no actuator reaches" in doc["failed_methods"]["oracle"]
    assert json.loads(ref.read_text())["methods"] == doc["methods"]     # the other's results unchanged


def test_unactuated_joints_are_named_where_the_oracle_cannot_stabilise(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    xml = Path(__file__).resolve().parent.parent / "docs" / "outside_plants" / "reacher.xml"
    rc = main(["evaluate", "--plant", str(xml), "--methods", "oracle", "--sims", "2", "--steps", "5", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "no actuator reaches joint(s) target_x, target_y of plant 'reacher'" in err


def test_one_file_named_twice_is_refused_before_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    both = tmp_path / "x.rrd"
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--json", str(both),
               "--record", str(both)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "name one file" in err
    assert list(tmp_path.iterdir()) == []


def test_a_second_writer_of_one_output_is_refused_in_one_line(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    from wncs_mj.atomic import output_lock

    out = tmp_path / "run.json"
    with output_lock(out, "another wncs evaluate"):
        rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "another process" in err and "run.json" in err
    assert not out.exists()
    assert main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--json", str(out)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["run.json"]  # the lock file is gone with the run


def test_an_interrupted_recording_keeps_the_complete_one_before_it(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from wncs_apps.eval import evaluate

    rec = tmp_path / "run.rrd"
    assert main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--record", str(rec)]) == 0
    before = rec.read_bytes()
    real = evaluate.run_evaluation

    def interrupted(setup, on_block=None, **kw):
        def half(*a):  # the recorder gets the first block, then the run is cut off
            on_block(*a)
            raise KeyboardInterrupt
        return real(setup, on_block=half, **kw)

    monkeypatch.setattr(evaluate, "run_evaluation", interrupted)
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", "--sims", "3", "--steps", "400",
               "--no-progress", "--record", str(rec), "--seed", "5"])
    assert rc == 130  # the console script's Ctrl-C exit
    assert rec.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]  # no partial file, no lock left


def test_an_unknown_mujoco_gl_is_set_aside_in_one_line(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "wncs_apps.cli", "plants"], capture_output=True, text=True,
                         env={**os.environ, "MUJOCO_GL": "bogus"})
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("\n") == 1 and "MUJOCO_GL='bogus'" in res.stderr and "disable" in res.stderr
    assert "cartpole" in res.stdout


def test_a_full_disk_is_one_line_after_the_results_are_printed(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from wncs_apps.eval import evaluate

    def full(path, payload):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(evaluate, "write_json_atomic", full)
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *SMALL, "--json", str(tmp_path / "r.json")])
    out, err = capsys.readouterr()
    assert rc == 2 and "total_cost" in out  # the table was printed before the write
    assert err.strip().count("\n") == 0 and "no space left writing" in err and "r.json" in err



def test_every_output_reads_into_pandas_with_no_arguments_and_carries_its_schema_version(
        tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    from wncs_apps.eval.evaluate import PER_SIM_COLUMNS
    from wncs_mj import OUTPUT_SCHEMA_VERSION

    j, per = tmp_path / "run.json", tmp_path / "per_sim.csv"
    assert main(["evaluate", "--plant", "cartpole", "--methods", "oracle,proposed", *SMALL, "--json", str(j),
                 "--per-sim", str(per)]) == 0
    doc = pd.read_json(j)
    assert set(doc["schema_version"]) == {OUTPUT_SCHEMA_VERSION}
    assert "total_cost" in doc.loc["oracle", "methods"] and doc.loc["sims", "config"] == 3
    rows = pd.read_csv(per)
    assert list(rows.columns) == ["schema_version", "method", "sim", *PER_SIM_COLUMNS]
    assert len(rows) == 2 * 3 and set(rows["method"]) == {"oracle", "proposed"}
    # the per-simulation costs average to the metrics the JSON reports
    metrics = json.loads(j.read_text())["methods"]
    for m in ("oracle", "proposed"):
        assert rows[rows["method"] == m]["total_cost"].mean() == pytest.approx(metrics[m]["total_cost"])
    loops = tmp_path / "loops.csv"
    assert main(["evaluate", "--loops", "cartpole:oracle*2", *SMALL, "--per-sim", str(loops),
                 "--json", str(tmp_path / "loops.json")]) == 0
    assert list(pd.read_csv(loops).columns)[:5] == ["schema_version", "loop", "plant", "method", "sim"]
    assert json.loads((tmp_path / "loops.json").read_text())["schema_version"] == OUTPUT_SCHEMA_VERSION
    many = pd.read_json(tmp_path / "loops.json")  # the loops keyed by index: a frame like the single-loop one
    assert many.loc["1", "loops"]["method"] == "oracle" and "mean_total_cost" in many["aggregate"].dropna()
    # Parquet by suffix: the same table as the CSV
    pq = tmp_path / "per_sim.parquet"
    assert main(["evaluate", "--plant", "cartpole", "--methods", "oracle,proposed", *SMALL, "--per-sim", str(pq)]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(pq), rows, check_dtype=False)
