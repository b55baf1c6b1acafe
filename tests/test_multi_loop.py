"""K loops sharing one channel (wncs_mj.loop.multi_loop): the single-loop identity,
the capacity on every step, stream independence, aggregates, the JSON schema and the
CLI's refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from wncs_apps.cli import main
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.loop.multi_loop import (AGGREGATE_KEYS, LoopSpec, MultiLoopConfig, jain_index, parse_loops,
                                     prepare_multi_loop, run_multi_loop)
from wncs_mj.loop.metrics import METRIC_KEYS
from wncs_mj.wireless.joint_scheduler import SCHEDULERS

EV = dict(sims=6, steps=60, seed=5, outage=0.1)


def _traces_equal(a, b) -> list[str]:
    da, db = a.as_dict(), b.as_dict()
    return [k for k in da if not np.array_equal(da[k], db[k], equal_nan=True)]


@pytest.mark.parametrize("plant,method", [("cartpole", "oracle"), ("double_pendulum_tanh", "proposed")])
@pytest.mark.parametrize("channels", [1, 3])
def test_one_loop_reproduces_the_single_loop_run_bit_for_bit(plant: str, method: str, channels: int) -> None:
    ev = EvaluationConfig(plant=plant, methods=(method,), **EV)
    single = run_evaluation(prepare_evaluation(ev), progress=False)
    multi = run_multi_loop(prepare_multi_loop(MultiLoopConfig(loops=(LoopSpec(plant, method),), evaluation=ev,
                                                              channels=channels)), progress=False)
    assert _traces_equal(single.traces[method], multi.traces[0]) == []
    assert multi.loops[0]["metrics"] == single.metrics[method]
    assert np.array_equal(multi.grants[:, :, 0], single.traces[method].scheduled)


def test_one_loop_is_the_single_loop_run_at_a_batch_torch_threads_round() -> None:
    """Ten simulations: a batch the encoder splits over torch's intra-op threads if the
    controller is reset outside the loop's single-thread block (the bits then differed
    at step 0, total cost at 1e-8 relative)."""
    ev = EvaluationConfig(plant="double_pendulum_tanh", methods=("proposed",), sims=10, steps=30, seed=2)
    old = torch.get_num_threads()
    torch.set_num_threads(2)  # the CLI's default here (conftest runs the tests on one)
    try:
        single = run_evaluation(prepare_evaluation(ev), progress=False)
        multi = run_multi_loop(prepare_multi_loop(MultiLoopConfig(loops=(LoopSpec(ev.plant, "proposed"),),
                                                                  evaluation=ev)), progress=False)
    finally:
        torch.set_num_threads(old)
    assert _traces_equal(single.traces["proposed"], multi.traces[0]) == []
    assert multi.loops[0]["metrics"] == single.metrics["proposed"]


@pytest.mark.parametrize("scheduler", SCHEDULERS)
@pytest.mark.parametrize("channels", [1, 2])
def test_the_channel_never_carries_more_than_c_packets(scheduler: str, channels: int) -> None:
    ev = EvaluationConfig(**EV, delta=0.02)  # a tight bound: forced transmissions contend
    cfg = MultiLoopConfig(loops=parse_loops("cartpole:oracle*3,double_pendulum_tanh:oracle"), evaluation=ev,
                          channels=channels, scheduler=scheduler)
    r = run_multi_loop(prepare_multi_loop(cfg), progress=False)
    per_step = r.grants.sum(axis=2)
    assert per_step.max() <= channels
    assert per_step.max() == channels  # the channel is used, or the test proves nothing
    for k, tr in enumerate(r.traces):  # each loop's trace records exactly its grants
        assert np.array_equal(tr.scheduled, r.grants[:, :, k])
    assert r.aggregate["channel_utilisation"] == pytest.approx(per_step.sum() / (channels * ev.sims * ev.steps))
    assert list(r.aggregate) == list(AGGREGATE_KEYS)
    # four loops at delta = 0.02 want more than C packets at times (the baselines: all four always)
    assert 0.0 < r.aggregate["capacity_bound_share"] <= 1.0


def test_adding_a_loop_changes_no_other_loop_s_draws() -> None:
    ev = EvaluationConfig(**EV)
    small = prepare_multi_loop(MultiLoopConfig(loops=parse_loops("cartpole:oracle*2"), evaluation=ev))
    big = prepare_multi_loop(MultiLoopConfig(loops=parse_loops("cartpole:oracle*2,double_pendulum_tanh:oracle,"
                                                               "cartpole:oracle"), evaluation=ev))
    n = ev.sims
    a, b = small.groups[0].randomness, big.groups[0].randomness
    assert big.groups[0].loop_indices == (0, 1, 3)
    for name in ("x_init", "sc_gain", "ca_gain", "noise"):
        assert np.array_equal(getattr(a, name), getattr(b, name)[:2 * n])
    # and loops draw differently from each other
    assert not np.array_equal(a.x_init[:n], a.x_init[n:])
    # the random scheduler's keys too
    r_small = prepare_multi_loop(MultiLoopConfig(loops=parse_loops("cartpole:oracle*2"), evaluation=ev,
                                                 scheduler="random"))
    r_big = prepare_multi_loop(MultiLoopConfig(loops=parse_loops("cartpole:oracle*3"), evaluation=ev,
                                               scheduler="random"))
    assert np.array_equal(r_small.priority, r_big.priority[:, :, :2])


def test_jain_index_closed_forms() -> None:
    assert jain_index(np.array([3.0, 3.0, 3.0])) == pytest.approx(1.0)
    assert jain_index(np.array([5.0, 0.0, 0.0, 0.0])) == pytest.approx(0.25)
    assert jain_index(np.array([1.0, 2.0])) == pytest.approx(9 / 10)
    assert np.isnan(jain_index(np.array([1.0, np.nan])))


def test_json_schema_and_per_loop_metrics(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.json"
    rc = main(["evaluate", "--loops", "cartpole:oracle,double_pendulum_tanh:oracle", "--channels", "1",
               "--sims", "3", "--steps", "20", "--json", str(out), "--no-progress"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert list(d) == ["schema_version", "config", "loops", "aggregate"]
    assert list(d["loops"]) == ["0", "1"]  # keyed by index, in --loops order (pandas reads it)
    assert [(x["plant"], x["method"]) for x in d["loops"].values()] == [("cartpole", "oracle"),
                                                                ("double_pendulum_tanh", "oracle")]
    assert set(d["loops"]["0"]["metrics"]) == set(METRIC_KEYS)
    assert d["aggregate"]["bounded_share"] == pytest.approx(
        sum(x["metrics"]["bounded_fraction"] for x in d["loops"].values()) / 2)
    assert d["aggregate"]["bounded_share"] >= d["aggregate"]["stabilised_share"]
    assert d["config"]["loops"] == ["cartpole:oracle", "double_pendulum_tanh:oracle"]
    assert d["config"]["channels"] == 1 and d["config"]["scheduler"] == "lyapunov"
    assert "plant" not in d["config"] and "methods" not in d["config"]
    assert "aggregate over loops" in capsys.readouterr().out


def test_parse_loops() -> None:
    assert parse_loops("cartpole:oracle*2, models/x.xml:proposed") == (
        LoopSpec("cartpole", "oracle"), LoopSpec("cartpole", "oracle"), LoopSpec("models/x.xml", "proposed"))
    assert parse_loops("C:/plants/a.xml:dkac") == (LoopSpec("C:/plants/a.xml", "dkac"),)


@pytest.mark.parametrize("argv,needle", [
    (["--loops", "cartpole"], "PLANT:METHOD"),
    (["--loops", "cartpole:nope"], "'nope'"),
    (["--loops", "cartpole:oracle,"], "PLANT:METHOD"),
    (["--loops", "cartpole:oracle", "--channels", "0"], "channels=0"),
    (["--loops", "cartpole:oracle", "--scheduler", "fifo"], "fifo"),
    (["--loops", "cartpole:oracle", "--plant", "cartpole"], "--plant"),
    (["--loops", "cartpole:oracle", "--perfect-comms"], "perfect_comms"),
    (["--plant", "cartpole", "--scheduler", "random"], "--loops"),
    (["--methods", "oracle"], "--plant is required"),
])
def test_bad_multi_loop_input_is_one_line_and_writes_nothing(argv: list[str], needle: str, tmp_path: Path,
                                                              capsys) -> None:
    out = tmp_path / "x.json"
    rc = main(["evaluate", *argv, "--sims", "2", "--steps", "5", "--no-progress", "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_config_refuses_a_checkpoint_folder_for_several_plants() -> None:
    with pytest.raises(ConfigError, match="different plants"):
        MultiLoopConfig(loops=parse_loops("cartpole:oracle,double_pendulum_tanh:oracle"),
                        evaluation=EvaluationConfig(checkpoints=Path("/tmp/ck")))


def test_plants_of_different_control_periods_are_refused(tmp_path: Path) -> None:
    from wncs_mj import MODELS_DIR

    text = (Path(MODELS_DIR) / "cartpole.xml").read_text()
    fast = tmp_path / "cartpole_fast.xml"
    fast.write_text(text.replace('timestep="0.02"', 'timestep="0.01"')
                    .replace('<numeric name="control_period_s" data="0.02"/>',
                             '<numeric name="control_period_s" data="0.01"/>'))
    with pytest.raises(ConfigError, match="control periods differ"):
        prepare_multi_loop(MultiLoopConfig(loops=parse_loops(f"cartpole:oracle,{fast}:oracle"),
                                           evaluation=EvaluationConfig(sims=1, steps=2)))
