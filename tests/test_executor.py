"""Executors, simulation blocks, ``wncs sweep`` and seed intervals (issue 12)."""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.eval.executor import LocalExecutor, ScenarioBlock, make_executor, split_blocks
from wncs_apps.eval.experiments import base
from wncs_apps.eval.report import seed_section, t_interval
from wncs_apps.eval.sweep import expand_grid, read_grid, sweep
from wncs_apps.cli import main
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, merge_results, prepare_evaluation, run_evaluation
from wncs_mj.loop.metrics import per_simulation
from wncs_mj.loop.multi_loop import MultiLoopConfig, parse_loops

TINY = dict(plant="double_pendulum_cubic", methods=("oracle",), sims=7, steps=25, seed=4)
"""The oracle's controller is numpy-only: its per-row results do not depend on the batch."""


def _same(a: object, b: object) -> bool:
    """Equal as canonical JSON (NaN equal to NaN): every bit of every float."""
    return json.dumps(a, sort_keys=True, allow_nan=True) == json.dumps(b, sort_keys=True, allow_nan=True)


def test_block_split_is_bit_identical_for_every_metric() -> None:
    cfg = EvaluationConfig(**TINY)
    full = run_evaluation(prepare_evaluation(cfg), progress=False)
    ranges = [(0, 3), (3, 5), (5, 7)]
    setups = [prepare_evaluation(cfg, sim_range=r) for r in ranges]
    for r, s in zip(ranges, setups):  # a block draws exactly the whole run's streams for its sims
        np.testing.assert_array_equal(s.randomness.noise, full_setup_noise(cfg)[r[0]:r[1]])
    merged = merge_results([run_evaluation(s, progress=False) for s in reversed(setups)])
    for m in cfg.methods:
        assert _same(full.metrics[m], merged.metrics[m])
        assert _same(per_simulation(full.traces[m], cfg.lam), per_simulation(merged.traces[m], cfg.lam))
        for name in ("x_true", "cost", "aoi", "diverged_at"):
            np.testing.assert_array_equal(getattr(full.traces[m], name), getattr(merged.traces[m], name))


def full_setup_noise(cfg: EvaluationConfig) -> np.ndarray:
    return prepare_evaluation(cfg).randomness.noise


def test_merge_refuses_blocks_that_do_not_tile() -> None:
    cfg = EvaluationConfig(**TINY)
    a = run_evaluation(prepare_evaluation(cfg, sim_range=(0, 3)), progress=False)
    with pytest.raises(ConfigError, match="cover 3 simulations, expected 7"):
        merge_results([a])
    with pytest.raises(ConfigError, match="sim_range"):
        prepare_evaluation(cfg, sim_range=(3, 99))


def test_split_blocks_depends_on_block_size_only() -> None:
    cfg = EvaluationConfig(**{**TINY, "methods": ("oracle", "proposed")})
    blocks = split_blocks(cfg, 3)
    assert [(b.method, b.start, b.stop) for b in blocks] == [
        ("oracle", 0, 3), ("oracle", 3, 6), ("oracle", 6, 7),
        ("proposed", 0, 3), ("proposed", 3, 6), ("proposed", 6, 7)]
    assert [(b.start, b.stop) for b in split_blocks(cfg)] == [(0, 7), (0, 7)]


def test_local_executor_gives_todays_numbers(tmp_path: Path) -> None:
    s = {**TINY, "methods": ("oracle", "proposed")}
    today = base.evaluate(s, base.EvaluationCache(None), False)
    local = base.evaluate_many([s], base.EvaluationCache(tmp_path, executor=LocalExecutor()), False)[0]
    assert _same(today, local)
    assert len(list(tmp_path.glob("*.json"))) == 1  # the driver wrote the one cache file


def test_a_reused_block_controller_runs_the_bits_of_a_fresh_one(tmp_path: Path) -> None:
    import shutil
    import time

    from wncs_apps.eval.executor import Block, block_controller, run_block
    from wncs_mj.plants import load_plant

    for method in ("oracle", "proposed"):
        cfg = EvaluationConfig(**{**TINY, "methods": (method,)})
        fresh = run_evaluation(prepare_evaluation(cfg), progress=False).traces[method]
        block = Block(cfg, method, 0, cfg.sims)
        first, again = run_block(block), run_block(block)  # the second reuses the controller
        for got in (first, again):
            for name, a in fresh.as_dict().items():
                assert np.array_equal(a, getattr(got.traces[method], name), equal_nan=a.dtype.kind == "f"), name
    # a checkpoint rewritten in place is not served from the cache
    plant = load_plant(TINY["plant"])
    ckpts = tmp_path / "ck"
    shutil.copytree(Path(__file__).resolve().parents[1] / "checkpoints" / TINY["plant"] / "proposed",
                    ckpts / "proposed")
    cfg = EvaluationConfig(**{**TINY, "methods": ("proposed",), "checkpoints": str(ckpts)})
    c1 = block_controller(cfg, plant, "proposed")
    assert block_controller(cfg, plant, "proposed") is c1
    time.sleep(0.01)
    (ckpts / "proposed" / "meta.json").write_text((ckpts / "proposed" / "meta.json").read_text())
    assert block_controller(cfg, plant, "proposed") is not c1


def test_a_block_carrying_the_oracles_fit_runs_the_bits_of_one_that_fits_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import wncs_apps.eval.executor as ex
    from wncs_mj.koopman import error_model as em

    cfg = EvaluationConfig(**{**TINY, "methods": ("oracle",), "seed": 11})
    fresh = run_evaluation(prepare_evaluation(cfg), progress=False).traces["oracle"]
    fit = ex.fit_reference_error_model(cfg, "oracle")
    monkeypatch.setattr(ex, "_LOOP_CONTROLLERS", {})  # no controller built yet in this process
    calls: list[int] = []
    real = em.fit_error_model
    monkeypatch.setattr(em, "fit_error_model", lambda *a, **k: calls.append(1) or real(*a, **k))
    got = ex.run_block(ex.Block(cfg, "oracle", 0, cfg.sims, error_model=fit)).traces["oracle"]
    assert calls == []  # the block's controller did not fit again
    for name, a in fresh.as_dict().items():
        assert np.array_equal(a, getattr(got, name), equal_nan=a.dtype.kind == "f"), name


def test_auto_runs_here_when_ray_cannot_pay_off_or_start(monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    import importlib.util

    import wncs_apps.eval.executor as ex

    assert make_executor("auto", small=True).name == "local"  # the tiny preset
    assert make_executor("auto", workers=1).name == "local"  # one CPU
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "ray" else real(n, *a))
    assert make_executor("auto", workers=2).name == "local"  # Ray not installed
    monkeypatch.setattr(importlib.util, "find_spec", real)

    def refuse(*a, **k):
        raise ConfigError("no room for Ray here")

    monkeypatch.setattr(ex, "RayExecutor", refuse)
    assert make_executor("auto", workers=2).name == "local"
    err = capsys.readouterr().err
    assert "Ray did not start (no room for Ray here); running in this process" in err
    with pytest.raises(ConfigError, match="only with --executor ray"):
        make_executor("local", "10.0.0.5:6379")


def test_ray_missing_is_a_one_line_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigError, match=r"pip install -e '\.\[ray\]'") as e:
        make_executor("ray")
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="local, ray"):
        make_executor("dask")


def test_local_and_ray_give_identical_metrics_for_a_tiny_grid(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    from wncs_apps.eval.executor import RayExecutor

    grid = {"plant": "double_pendulum_cubic", "methods": ["oracle", "proposed"], "snr_db": [10.0, 30.0],
            "sims": 5, "steps": 20}
    local_rows, _ = sweep(grid, tmp_path / "local", seeds=2, block_sims=2, progress=False)
    ex = RayExecutor(workers=2)
    try:
        where = ray.get(ray.remote(lambda: __import__("wncs_mj").__file__).remote())
        ray_rows, _ = sweep(grid, tmp_path / "ray", seeds=2, executor=ex, block_sims=2, progress=False)
        # a shared-channel scenario runs whole on a worker and gives the same summary
        scenario = ScenarioBlock(MultiLoopConfig(loops=parse_loops("cartpole:oracle*2,double_pendulum_tanh:proposed"),
                                                 evaluation=EvaluationConfig(sims=3, steps=15, outage=0.1)))
        ray_scenario = ex.run([scenario])[0]
        # map: independent calls on the workers, in order, the bits of calling them here
        from wncs_apps.eval.experiments.poly_error_vs_real_error import _fit_split
        rng = np.random.default_rng(0)
        r, b = rng.uniform(0.0, 2.0, 400), rng.integers(1, 20, 400).astype(float)
        calls = [(r, b, 0.1 * r * b + rng.normal(0.0, 0.01, 400), (1, 2), seed, 0.2) for seed in (1, 2, 3)]
        ray_fits = ex.map(_fit_split, calls)
        # a user's sensor policy from a file outside the repository, imported by every worker
        plugin = tmp_path / "policy" / "aoi_threshold_policy.py"
        plugin.parent.mkdir()
        shutil.copy(Path(base.__file__).resolve().parents[2] / "examples" / plugin.name, plugin)
        pgrid = {"plant": "cartpole", "methods": ["oracle"], "sims": 4, "steps": 80, "plugins": [str(plugin)],
                 "sensor_policy": ["lyapunov", "aoi-threshold"]}
        ray_plugin_rows, _ = sweep(pgrid, tmp_path / "plugin_ray", executor=ex, block_sims=2, progress=False)
    finally:
        ex.close()
    local_plugin_rows, _ = sweep(pgrid, tmp_path / "plugin_local", block_sims=2, progress=False)
    assert [r["sensor_policy"] for r in local_plugin_rows] == ["lyapunov", "aoi-threshold"]
    assert local_plugin_rows[0]["sc_scheduled"] != local_plugin_rows[1]["sc_scheduled"]
    assert _same(local_plugin_rows, ray_plugin_rows)
    assert ((tmp_path / "plugin_local" / "results.csv").read_bytes()
            == (tmp_path / "plugin_ray" / "results.csv").read_bytes())
    local_fits = LocalExecutor().map(_fit_split, calls)
    assert [f.holdout_rmse for f in ray_fits] == [f.holdout_rmse for f in local_fits]
    assert len({f.holdout_rmse[2] for f in local_fits}) == 3  # three different splits
    assert _same(ray_scenario, LocalExecutor().run([scenario])[0])
    assert len(ray_scenario["loops"]) == 3
    assert Path(where).resolve().parent == Path(base.__file__).resolve().parents[2] / "wncs_mj"
    assert _same(local_rows, ray_rows)
    assert (tmp_path / "local" / "results.csv").read_bytes() == (tmp_path / "ray" / "results.csv").read_bytes()


def test_sweep_grid_validation_refuses_before_running(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ConfigError, match="unknown key 'snrdb'; accepted keys are"):
        expand_grid({"plant": "cartpole", "snrdb": [1.0]})
    with pytest.raises(ConfigError, match="grid point .*sims=0"):
        expand_grid({"plant": "cartpole", "methods": ["oracle"], "sims": [3, 0]})
    with pytest.raises(ConfigError, match="empty list"):
        expand_grid({"plant": "cartpole", "kappa": []})
    bad = tmp_path / "g.toml"
    bad.write_text('plant = "cartpole"\nmethods = ["oracle"]\noutage = [0.1, 2.0]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "outage" in err
    assert not out.exists()
    assert read_grid(bad)["outage"] == [0.1, 2.0]


def test_sweep_rerun_skips_finished_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    grid = {"plant": "cartpole", "methods": ["oracle"], "kappa": [3.0, 10.0], "sims": 2, "steps": 10}
    rows, loaded = sweep(grid, tmp_path, seeds=2, progress=False)
    assert loaded == 0 and len(rows) == 4
    assert sorted({(r["kappa"], r["seed"]) for r in rows}) == [(3.0, 0), (3.0, 1), (10.0, 0), (10.0, 1)]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert set(manifest) >= {"grid", "points", "plants", "checkpoints", "code"}
    before = (tmp_path / "results.csv").read_bytes()

    def boom(*a: object, **k: object) -> None:
        raise AssertionError("a finished point ran again")

    monkeypatch.setattr("wncs_apps.eval.executor.run_block", boom)
    monkeypatch.setattr("wncs_apps.eval.executor.run_stack", boom)  # a stacked batch of points too
    rows2, loaded2 = sweep({**grid, "kappa": [3.0, 10.0]}, tmp_path, seeds=2, progress=False)
    assert loaded2 == 4 and (tmp_path / "results.csv").read_bytes() == before


def test_t_interval_of_a_known_distribution() -> None:
    rng = np.random.default_rng(0)
    covered = 0
    trials = 2000
    for _ in range(trials):
        _, lo, hi = t_interval(rng.normal(3.0, 2.0, 5).tolist())
        covered += lo <= 3.0 <= hi
    assert abs(covered / trials - 0.95) < 0.015  # binomial sd 0.005
    mean, lo, hi = t_interval([1.0, 2.0, 3.0])  # t_{0.975,2} = 4.303, s = 1
    assert mean == 2.0 and math.isclose(hi - mean, 4.302652729911275 / math.sqrt(3), rel_tol=1e-9)
    assert math.isnan(t_interval([1.0])[1])


def test_seed_section_verdicts_use_the_intervals() -> None:
    def res(seed: int, a: float, b: float) -> base.ExperimentResult:
        r = base.ExperimentResult("total_cost", "t", {"seed": seed}, "")
        r.summary = {"p/proposed/total_cost": a, "p/dkac/total_cost": b}
        return r

    apart = "\n".join(seed_section({"total_cost": [res(0, 1.0, 5.0), res(1, 1.1, 5.2), res(2, 0.9, 4.9)]}))
    assert "proposed has the lowest mean; its interval lies below" in apart
    close = "\n".join(seed_section({"total_cost": [res(0, 1.0, 1.05), res(1, 1.3, 0.95), res(2, 0.9, 1.2)]}))
    assert "do not separate them" in close
    assert seed_section({"total_cost": [res(0, 1.0, 2.0)]}) == []


# ------------------------------------------------- interrupted sweeps resume per block (issue 18)

RESUME_GRID = {"plant": "cartpole", "methods": ["oracle"], "kappa": [3.0, 10.0], "sims": 4, "steps": 10}
RESUME_BLOCKS = 8
"""2 points x 1 method x 4 simulations in blocks of 1."""

_SLOW_CHILD = """
import signal, sys, time
# a test run started in the background (`... &`) hands its children SIGINT ignored
signal.signal(signal.SIGINT, signal.default_int_handler)
import wncs_apps.eval.executor as ex
run = ex.run_block
def slow(block):
    time.sleep(1.0)  # the parent signals between blocks even on a loaded machine
    return run(block)
ex.run_block = slow
from wncs_apps.cli import main
sys.exit(main(["sweep", sys.argv[1], "--out", sys.argv[2], "--block-sims", "1", "--no-progress"]))
"""


def _block_files(out: Path) -> list[Path]:
    return sorted((out / "_evaluations").glob("*.blocks/*.pkl"))


@pytest.mark.parametrize("signum", ["SIGINT", "SIGKILL"])
def test_interrupted_sweep_keeps_finished_blocks_and_resumes(tmp_path: Path, signum: str) -> None:
    import signal
    import subprocess
    import time

    grid_file = tmp_path / "grid.json"
    grid_file.write_text(json.dumps(RESUME_GRID))
    ref_rows, _ = sweep(RESUME_GRID, tmp_path / "ref", block_sims=1, progress=False)
    out = tmp_path / "run"
    child = subprocess.Popen([sys.executable, "-c", _SLOW_CHILD, str(grid_file), str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while len(_block_files(out)) < 2:
            assert child.poll() is None, f"the sweep ended before it was interrupted: {child.communicate()}"
            assert time.monotonic() < deadline, "no block landed in time"
            time.sleep(0.02)
        child.send_signal(getattr(signal, signum))
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    if signum == "SIGINT":
        assert child.returncode == 130 and "interrupted" in err and "Traceback" not in err, \
            (child.returncode, err[-2000:], len(_block_files(out)))
    else:
        assert child.returncode == -signal.SIGKILL
    kept = len(_block_files(out))
    assert 2 <= kept < RESUME_BLOCKS, kept
    assert not (out / "results.csv").exists()
    cache = base.EvaluationCache.under(out)
    rows, loaded = sweep(RESUME_GRID, out, block_sims=1, progress=False, cache=cache)
    assert loaded == 0
    assert (cache.blocks_loaded, cache.blocks_run) == (kept, RESUME_BLOCKS - kept)
    assert (out / "results.csv").read_bytes() == (tmp_path / "ref" / "results.csv").read_bytes()
    assert _block_files(out) == [] and not list((out / "_evaluations").glob("*.blocks"))


def test_second_sweep_into_one_folder_refuses_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wncs_mj.atomic import exclusive_lock
    import os

    grid_file = tmp_path / "grid.json"
    grid_file.write_text(json.dumps({**RESUME_GRID, "sims": 1}))
    out = tmp_path / "run"
    out.mkdir()
    with exclusive_lock(out / ".sweep.lock", "first sweep"):
        rc = main(["sweep", str(grid_file), "--out", str(out), "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert "another wncs sweep is writing there" in err and f"pid {os.getpid()}" in err
        assert sorted(p.name for p in out.iterdir()) == [".sweep.lock"]
    assert not (out / ".sweep.lock").exists()


# ------------------------------------------------------------ Ray failures bounded (issue 18)


def _hanging_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """A ``ray`` whose init never returns (sleeps, as a retry loop would)."""
    import time
    import types

    fake = types.SimpleNamespace(is_initialized=lambda: False, shutdown=lambda: None,
                                 init=lambda **kw: time.sleep(120))
    monkeypatch.setitem(sys.modules, "ray", fake)


@pytest.mark.parametrize("address, says", [
    ("127.0.0.1:1", r"no Ray cluster answered \(Connection refused\)"),
    ("foo", "accepted are auto, HOST:PORT"),
    ("http://h:1", "accepted are auto, HOST:PORT"),
    ("h:70000", "accepted are auto, HOST:PORT"),
])
def test_every_address_form_is_refused_in_one_line_or_accepted(address: str, says: str) -> None:
    import time

    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=says) as info:
        make_executor("ray", address, connect_timeout_s=2.0)
    assert "\n" not in str(info.value) and time.monotonic() - t0 < 10
    assert repr(address) in str(info.value)


def test_ray_init_is_bounded_by_the_connect_timeout(monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    _hanging_ray(monkeypatch)
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"--address 'auto': Ray did not connect within 1 s.*--connect-timeout"):
        make_executor("ray", "auto", connect_timeout_s=1.0)
    assert time.monotonic() - t0 < 5
    with pytest.raises(ConfigError, match="--connect-timeout=0"):
        make_executor("ray", "auto", connect_timeout_s=0)


def test_sigterm_stops_a_hanging_ray_connect(tmp_path: Path) -> None:
    import signal
    import subprocess
    import time

    code = ("import sys, time, types\n"
            "sys.modules['ray'] = types.SimpleNamespace(is_initialized=lambda: False, shutdown=lambda: None,\n"
            "    init=lambda **kw: (print('connecting', flush=True), time.sleep(120)))\n"
            "from wncs_apps.cli import main\n"
            f"sys.exit(main(['sweep', {str(tmp_path / 'g.json')!r}, '--out', {str(tmp_path / 'o')!r},\n"
            "                '--executor', 'ray', '--address', 'auto', '--connect-timeout', '100']))\n")
    (tmp_path / "g.json").write_text(json.dumps({"plant": "cartpole", "methods": ["oracle"], "sims": 1, "steps": 2}))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [child.stdout.readline().strip() for _ in range(2)]  # the grid's estimate, then Ray
        assert lines[0].startswith("sweep: 1 point x seed run(s)") and lines[1] == "connecting", lines
        t0 = time.monotonic()
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=30)
        assert time.monotonic() - t0 < 30 and child.returncode == 130 and "interrupted" in err, err
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_an_address_that_never_answers_is_refused_within_the_timeout() -> None:
    """A port that takes the TCP connection and never answers: Ray's GCS client blocks in
    C there (its retry loop swallowed the old SIGALRM timeout), so the wait runs outside it.
    In a child process: the blocked join thread must not keep the process from exiting."""
    import socket
    import subprocess
    import time

    pytest.importorskip("ray")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(8)
        address = f"127.0.0.1:{sock.getsockname()[1]}"
        code = ("from wncs_apps.eval.executor import make_executor\n"
                "from wncs_mj.errors import ConfigError\n"
                f"try:\n    make_executor('ray', {address!r}, connect_timeout_s=3.0)\n"
                "except ConfigError as e:\n    print(e)\n")
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        took = time.monotonic() - t0
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"--address {address!r}: Ray did not connect within 3 s" in out.stdout, (out.stdout, out.stderr[-2000:])
    assert took < 60, took


def test_a_huge_grid_is_refused_with_its_estimate_before_any_config(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from wncs_apps.eval import sweep as sweep_mod

    def boom(*a: object, **k: object) -> None:
        raise AssertionError("configs were built")

    monkeypatch.setattr(sweep_mod, "expand_grid", boom)
    grid = tmp_path / "g.json"
    grid.write_text(json.dumps({"plant": "cartpole", "methods": ["oracle"], "kappa": list(range(1000)),
                                "snr_db": list(range(1000)), "sims": 2, "steps": 10}))
    assert main(["sweep", str(grid), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "1,000,000 point x seed run(s)" in err and "2e+07 sim-steps" in err
    assert "--yes" in err and not (tmp_path / "o").exists()
    assert sweep_mod.estimate_grid({"plant": "cartpole", "sims": [1000, 10], "steps": 100000,
                                    "methods": ["oracle", "proposed"], "kappa": [1.0, 2.0]}, 100) == \
        (400, 2 * 1010 * 100000 * 100 * 2, 1000 * 100000, 2)
    monkeypatch.undo()
    with pytest.raises(ConfigError, match="more than the"):
        sweep_mod._check_memory(expand_grid({"plant": "cartpole", "methods": ["oracle"], "sims": 10**6,
                                             "steps": 10**6}), None)


def test_stacked_points_give_each_points_own_numbers(tmp_path: Path) -> None:
    """Points that differ only in seed, box and noise run as batches (plan_stacks) and the
    cache gets each point's numbers bit for bit as when it runs alone; a learned method
    too, since a simulation's bits do not depend on its batch (MIN_BATCH_ROWS)."""
    from wncs_apps.eval.executor import Block, plan_stacks, stack_key

    points = [{**TINY, "methods": ("oracle", "dkuc"), "seed": s, "initial_box_scale": b, "sims": n}
              for s, b, n in ((4, 1.0, 3), (5, 2.0, 4), (4, 2.0, 3))]
    blocks = [b for p in points for b in split_blocks(EvaluationConfig(**p))]
    batches = plan_stacks(blocks)
    # dkuc's three points in one batch; the oracle's fit reads the seed: seed 4's two boxes together
    assert sorted(map(sorted, batches)) == [[0, 4], [1, 3, 5], [2]]
    assert stack_key(Block(EvaluationConfig(**{**TINY, "battery_j": 3.0}), "oracle", 0, 7)) != stack_key(blocks[0])
    assert len(plan_stacks(blocks, stack_sims=3)) == 6  # no two blocks fit in 3 simulations
    assert len(plan_stacks(blocks, tasks=6)) == 6  # cut further until every worker has one
    assert plan_stacks([], tasks=4) == []
    alone = [base.evaluate(p, base.EvaluationCache(None), False) for p in points]
    stacked = base.evaluate_many(points, base.EvaluationCache(tmp_path, executor=LocalExecutor()), False)
    for a, b in zip(alone, stacked):
        assert _same(a, b)
