"""bench/shared_channel.py runs and times each loop alone on the same draws as in the
shared run (the numbers it prints are for the README; nothing here is timed)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from wncs_mj.loop import EvaluationConfig
from wncs_mj.loop.multi_loop import MultiLoopConfig, parse_loops, prepare_multi_loop, run_multi_loop

BENCH = Path(__file__).resolve().parents[1] / "bench" / "shared_channel.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_shared_channel", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_separate_runs_use_each_loop_s_own_draws() -> None:
    bench = _bench()
    cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*2,double_pendulum_tanh:oracle"),
                          evaluation=EvaluationConfig(sims=3, steps=12, outage=0.1), channels=3)
    shared = prepare_multi_loop(cfg)
    alone = bench.separate_setups(shared)
    assert [s.config.loops[0] for s in alone] == [cfg.loops[0], cfg.loops[1], cfg.loops[2]]
    whole = run_multi_loop(shared, progress=False)
    for k, s in zip((0, 1, 2), alone):  # C = K: the capacity never binds, so each loop runs as alone
        tr = run_multi_loop(s, progress=False).traces[0]
        assert np.array_equal(tr.x_true, whole.traces[k].x_true, equal_nan=True)


def test_bench_prints_its_table(capsys) -> None:
    assert _bench().main(["--loops", "cartpole:oracle*2", "--sims", "2", "--steps", "5"]) == 0
    out = capsys.readouterr().out
    assert "separate single-loop runs" in out and "shared run" in out and "target <= 1.2x" in out
