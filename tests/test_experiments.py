"""The paper's experiments at the ``tiny`` preset (oracle controller, no checkpoint):
CSV columns and finite values, the physics and arithmetic they report, the report's
headings, and skipping finished work on a rerun."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "disable")

from wncs_apps.eval.experiments import EXPERIMENT_NAMES, base, experiment_module  # noqa: E402
from wncs_apps.eval.presets import POWER_PATH_LOSS_DB, experiment_config  # noqa: E402
from wncs_mj.errors import ConfigError  # noqa: E402

EXPECTED_COLUMNS: dict[str, dict[str, set[str]]] = {
    "poly_error_vs_real_error": {
        "poly_error_vs_real_error": {"beta", "x_norm", "real_error", "approx_error"},
        "degrees": {"degree", "holdout_rmse"},
    },
    "total_cost": {"total_cost": {"plant", "method", "total_cost", "log10_total_cost", "control_cost",
                                  "true_cost", "sc_per_step", "stabilised_fraction"}},
    "consecutive_ca_failure": {"consecutive_ca_failure": {"policy", "failures", "control_cost_mean",
                                                          "control_cost_std"}},
    "stat_no_of_a": {"stat_no_of_a": {"outage", "peak_aoi_mean", "peak_aoi_var", "sc_transmissions"},
                     "a_vs_time": {"outage", "step", "scheduled_fraction", "cumulative_transmissions"}},
    "battery_usage_snr": {"battery_usage_snr": {"delta", "snr_db", "sc_packet_power_w", "sc_energy_j",
                                                "least_power_w"}},
    "battery_usage_k": {"battery_usage_k": {"kappa", "snr_db", "sc_packet_power_w", "sc_energy_j",
                                            "least_power_w"}},
    "totalcost_k": {"totalcost_k": {"kappa", "snr_db", "total_cost", "log10_total_cost",
                                    "battery_empty_fraction"}},
    "nonaffine_map": {"nonaffine_map": {"u_max", "initial_box_scale", "link", "decode", "feedforward", "method",
                                        "bounded_share", "bounded_share_ci_low", "settled_share",
                                        "true_cost", "total_cost", "total_cost_ci_high", "clip_share"}},
    "shared_channel": {"shared_channel": {"loops", "channels", "scheduler", "stabilised_share",
                                          "stabilised_share_ci_low", "total_cost", "true_cost", "aoi_mean",
                                          "worst_aoi_mean", "aoi_fairness_jain", "channel_utilisation",
                                          "unserved_share", "energy_j_per_loop_step"}},
    "medium_access": {"medium_access": {"loops", "channels", "mac", "bounded_share", "bounded_share_ci_low",
                                        "settled_share", "true_cost", "aoi_mean", "aoi_fairness_jain",
                                        "collision_share", "deferred_share", "energy_j_per_delivered"}},
}
TEXT_COLUMNS = {"plant", "method", "policy", "clip", "ca_feedback", "setting", "scheduler", "link",
                "decode", "feedforward", "mac", "checkpoint_set", "b2_against_b1"}
UNDEFINED_WITHOUT = {"medium_access": {"energy_j_per_delivered": "delivered_per_loop_step"}}
"""Ratio columns that are NaN (a ratio of nothing) exactly where their denominator column is 0."""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory):
    from wncs_apps.eval.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce-tiny")
    inputs = reproduce("tiny", out, progress=False)
    return out, inputs


def _csv(out: Path, result: base.ExperimentResult, table: str) -> list[dict[str, str]]:
    return base.read_csv(out / result.files[f"csv:{table}"])


def test_every_experiment_ran(tiny_run) -> None:
    out, inputs = tiny_run
    assert inputs.failures == {}
    assert list(inputs.results) == list(EXPERIMENT_NAMES)


@pytest.mark.parametrize("name", EXPERIMENT_NAMES)
def test_csv_columns_and_finite_values(tiny_run, name: str) -> None:
    out, inputs = tiny_run
    r = inputs.results[name]
    for table, cols in EXPECTED_COLUMNS[name].items():
        rows = _csv(out, r, table)
        assert rows, f"{name}/{table} is empty"
        assert cols <= set(rows[0]), f"{name}/{table} lacks {cols - set(rows[0])}"
        for row in rows:
            for k, v in row.items():
                if k in UNDEFINED_WITHOUT.get(name, {}) and float(row[UNDEFINED_WITHOUT[name][k]]) == 0:
                    assert math.isnan(float(v)), f"{name}/{table}: {k}={v} with nothing to divide by"
                elif k not in TEXT_COLUMNS:
                    assert math.isfinite(float(v)), f"{name}/{table}: {k}={v}"
    for key, fname in r.files.items():
        assert (out / fname).is_file(), key
        if key.startswith("png:"):
            assert (out / fname).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_lists_every_experiment_under_its_label(tiny_run) -> None:
    from wncs_apps.eval.report import md_text

    out, inputs = tiny_run
    text = (out / "report.md").read_text()
    headings = [ln for ln in text.splitlines() if ln.startswith("## ")]
    for name in EXPERIMENT_NAMES:
        assert f"## {name}" in headings
    assert "### a_vs_time" in text
    assert [h[3:] for h in headings if h[3:] in EXPERIMENT_NAMES] == list(EXPERIMENT_NAMES)
    assert "3.41e-08 W" in text  # the transmit-power finding, recomputed
    assert f"Path loss used: **{POWER_PATH_LOSS_DB:g} dB**" in text
    for r in inputs.results.values():
        for fname in r.files.values():
            if fname.endswith(".png"):
                assert f"]({fname})" in text
        for v in r.verdicts:
            assert md_text(v) in text  # (a "<tag" placeholder written as text)


def test_rerun_skips_finished_and_changed_config_reruns(tiny_run) -> None:
    from wncs_apps.eval.reproduce import reproduce

    out, first = tiny_run
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("*.csv")}
    again = reproduce("tiny", out, progress=False)
    assert all(r.skipped for r in again.results.values())
    assert {p: p.stat().st_mtime_ns for p in out.glob("*.csv")} == mtimes
    for name in EXPERIMENT_NAMES:
        assert again.results[name].summary == pytest.approx(first.results[name].summary, nan_ok=True)

    module = experiment_module("stat_no_of_a")
    changed = experiment_config("tiny", "stat_no_of_a", steps=31)
    r = base.run_experiment(module, changed, out, progress=False)
    assert not r.skipped
    stored = json.loads(base.result_path(out, "stat_no_of_a").read_text())
    assert stored["config"]["evaluation"]["steps"] == 31
    assert base.load_finished(module, experiment_config("tiny", "stat_no_of_a"), out) is None


def test_power_sweep_matches_channel_formula(tiny_run) -> None:
    from wncs_apps.eval.experiments.power_sweep import least_power_w

    out, inputs = tiny_run
    rows = inputs.results["battery_usage_k"].tables["battery_usage_k"]
    for r in rows:
        # the loop's per-packet power is the least power meeting the outage threshold
        assert r["sc_packet_power_w"] == pytest.approx(r["least_power_w"], rel=1e-9)
        # the path loss multiplies the power by 10^(L/10) (the row's own: the sweep maps it)
        assert r["path_loss_db"] in (POWER_PATH_LOSS_DB, 0.0)
        assert r["least_power_w"] / r["least_power_w_no_path_loss"] == pytest.approx(
            10 ** (r["path_loss_db"] / 10), rel=1e-9)
        # energy spent on SC transmissions cannot exceed the battery
        assert r["sc_energy_j"] <= 1.0 + 1e-12
        assert r["sc_energy_j"] == pytest.approx(r["sc_packet_power_w"] * r["sc_transmissions"], rel=1e-9)
    by = {(r["kappa"], r["snr_db"]): r["least_power_w"] for r in rows if r["path_loss_db"] == POWER_PATH_LOSS_DB}
    assert by[(3.0, 40.0)] > by[(10.0, 40.0)]  # weaker LOS needs more power
    assert by[(3.0, 40.0)] / by[(3.0, 20.0)] == pytest.approx(100.0, rel=1e-9)  # p ~ gamma0
    # the chosen path loss makes the paper's most demanding packet cost the whole 1 J battery
    assert least_power_w(40.0, 3.0, 1e-3, POWER_PATH_LOSS_DB) == pytest.approx(1.0, rel=1e-3)
    # and the paper's own parameters give DESIGN.md's 3.4e-8 W
    assert least_power_w(20.0, 10.0, 1e-3, 0.0) == pytest.approx(3.4e-8, rel=0.01)


def test_total_cost_rows_are_consistent(tiny_run) -> None:
    out, inputs = tiny_run
    rows = inputs.results["total_cost"].tables["total_cost"]
    for r in rows:
        # total = control + lambda * transmissions per step (lambda = 1)
        assert r["total_cost"] == pytest.approx(r["control_cost"] + r["sc_per_step"], rel=1e-9)
        assert r["log10_total_cost"] == pytest.approx(math.log10(r["total_cost"]))
        if r["method"].endswith("_perfect_comms"):
            assert r["sc_per_step"] == pytest.approx(1.0)  # a_t = 1 every step
            # every state delivered: the belief is the true state, so both costs agree
            assert r["control_cost"] == pytest.approx(r["true_cost"], rel=1e-6)


def test_consecutive_failures_policies_agree_without_failures(tiny_run) -> None:
    out, inputs = tiny_run
    rows = inputs.results["consecutive_ca_failure"].tables["consecutive_ca_failure"]
    k0 = [r for r in rows if r["failures"] == 0]
    assert {r["policy"] for r in k0} == {"b1", "b2", "cache"}
    if all(r["ca_failures"] == 0 for r in k0):  # no CA loss at all: policies are identical
        assert len({r["control_cost_mean"] for r in k0}) == 1
    forced = [r for r in rows if r["failures"] > 0]
    assert all(r["ca_failures"] >= r["failures"] for r in forced)
    # B2 against B1 mapped over the failure start (tiny: 10, the evaluation's, and 5), K = 0 left out
    res = inputs.results["consecutive_ca_failure"]
    grid = res.tables["b1_b2_map"]
    assert {(r["failure_start"], r["initial_box_scale"]) for r in grid} == {(10, 1.0), (5, 1.0)}
    assert all(r["failures"] > 0 and r["held_action_norm"] >= 0 for r in grid)
    base_rows = {r["failures"]: r for r in rows if r["policy"] == "b1"}
    for r in grid:
        if r["failure_start"] == 10:  # the evaluation's own setting: the same runs as the main sweep
            assert r["b1_control_cost"] == pytest.approx(base_rows[r["failures"]]["control_cost_mean"])
    labels = [v for v in res.verdicts if "B2 is below B1" in v]
    assert [v.split(":")[0].split(" [")[1] for v in labels] == ["failures from step 10, box x1]",
                                                                "failures from step 5, box x1]"]


def test_a_vs_time_is_cumulative(tiny_run) -> None:
    out, inputs = tiny_run
    r = inputs.results["stat_no_of_a"]
    steps = r.tables["a_vs_time"]
    for o in {s["outage"] for s in steps}:
        sub = sorted((s for s in steps if s["outage"] == o), key=lambda s: s["step"])
        frac = np.array([s["scheduled_fraction"] for s in sub])
        assert np.all((frac >= 0) & (frac <= 1))
        assert np.allclose(np.cumsum(frac), [s["cumulative_transmissions"] for s in sub])
    for row in r.tables["stat_no_of_a"]:
        nominal = 1000 * row["sc_transmissions"] / r.config["evaluation"]["steps"]
        # the rate is over the steps each simulation ran (fewer if it diverged)
        assert row["sc_per_1000_steps"] >= nominal - 1e-9
        if row["diverged_fraction"] == 0:
            assert row["steps_run_mean"] == r.config["evaluation"]["steps"]
            assert row["sc_per_1000_steps"] == pytest.approx(nominal)


def test_poly_degrees_are_compared_on_held_out_samples(tiny_run) -> None:
    out, inputs = tiny_run
    r = inputs.results["poly_error_vs_real_error"]
    degrees = r.tables["degrees"]
    assert [d["degree"] for d in degrees] == [1, 2, 3]
    assert all(d["holdout_rmse"] >= 0 for d in degrees)
    assert r.summary["best_holdout_degree"] == min(degrees, key=lambda d: d["holdout_rmse"])["degree"]
    assert {row["beta"] for row in r.tables["poly_error_vs_real_error"]} <= {3, 6}
    assert all(row["real_error"] >= 0 and row["approx_error"] >= 0
               for row in r.tables["poly_error_vs_real_error"])
    # the fit weighting is mapped: both claims judged under each, labelled; the gaps recomputable
    fits = r.tables["fit_weightings"]
    assert {row["fit_weighting"] for row in fits} == {"relative", "plain"}
    for row in fits:
        assert row["mean_gap_rel"] == pytest.approx(abs(row["real_mean"] - row["refit_mean"]) / row["real_mean"])
    for w in ("relative", "plain"):
        labelled = [v for v in r.verdicts if f"[fit weighting {w}]" in v]
        assert len(labelled) == 2 and any("held-out RMSE" in v for v in labelled)
    assert r.config["fit_weightings"] == ["relative", "plain"]


def test_summarise_trace_matches_loop_metrics() -> None:
    """Our per-simulation costs agree with the loop's metrics on a hand-made trace."""
    from wncs_mj.loop import Trace, compute_metrics
    from wncs_mj.loop.metrics import per_simulation

    rng = np.random.default_rng(3)
    n, t = 3, 12
    tr = Trace.empty(n, t, 2, 1)
    tr.x_true[:] = 0.0
    tr.cost[:] = rng.uniform(0, 2, (n, t))
    tr.scheduled[:] = rng.uniform(size=(n, t)) < 0.3
    tr.sc_power_w[:] = np.where(tr.scheduled, 0.25, 0.0)
    tr.aoi[:] = 1.0
    tr.battery_j[:] = 1.0
    tr.diverged_at[1] = 7  # frozen after 7 steps
    tr.cost[1, 7:] = np.nan
    tr.scheduled[1, 7:] = False
    met = compute_metrics(tr, 1.0, np.zeros((n, t)), np.ones(n, bool))
    s = per_simulation(tr, 1.0, first_steps=5)
    assert np.mean(s["total_cost_per_sim"]) == pytest.approx(met["total_cost"])
    assert np.mean(s["control_cost_per_sim"]) == pytest.approx(met["control_cost"])
    assert np.mean(s["sc_count_per_sim"]) == pytest.approx(met["sc_scheduled"])
    assert s["sc_energy_j_per_sim"] == pytest.approx(0.25 * np.array(s["sc_count_per_sim"]))
    assert len(s["scheduled_first"]) == 5


def test_configs_reject_bad_values() -> None:
    with pytest.raises(ConfigError, match="outages"):
        experiment_config("tiny", "stat_no_of_a", outages=(1.5,))
    with pytest.raises(ConfigError, match="failures"):
        experiment_config("tiny", "consecutive_ca_failure", failures=(0, 40))
    with pytest.raises(ConfigError, match="method"):
        experiment_config("tiny", "battery_usage_k", method="lqr")
    with pytest.raises(ConfigError, match="unknown experiment"):
        experiment_module("nope")
    with pytest.raises(ConfigError, match="valid presets"):
        experiment_config("huge", "total_cost")


def test_csv_write_is_all_or_nothing(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        base.write_csv(tmp_path / "a.csv", [{"x": 1.0}, {"y": 2.0}])
    assert list(tmp_path.iterdir()) == []
    base.write_csv(tmp_path / "a.csv", [{"x": 0.1}, {"x": 2.0}])
    assert base.read_csv(tmp_path / "a.csv") == [{"x": "0.1"}, {"x": "2.0"}]
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]


def test_headline_recording_is_complete(tiny_run) -> None:
    from wncs_apps.eval.presets import recording_settings
    from wncs_apps.eval.reproduce import RECORDING_NAME
    from wncs_mj.recording import summarize_recording

    out, inputs = tiny_run
    assert inputs.recording == RECORDING_NAME
    summary = summarize_recording(out / RECORDING_NAME)
    rec = recording_settings("tiny")
    assert summary.complete
    assert set(summary.methods) == set(rec["methods"])
    assert all(len(sims) == rec["sims"] for sims in summary.methods.values())
    assert summary.steps == (0, rec["steps"] - 1)
    assert not list(out.glob(".partial-*"))


def test_shared_channel_recording_is_complete_and_in_the_report(tiny_run) -> None:
    from wncs_apps.eval.reproduce import SHARED_RECORDING_NAME
    from wncs_mj.recording import summarize_recording

    out, inputs = tiny_run
    assert [name for name, _ in inputs.more_recordings] == [SHARED_RECORDING_NAME]
    summary = summarize_recording(out / SHARED_RECORDING_NAME)
    k = max(experiment_config("tiny", "shared_channel").loop_counts)
    assert summary.complete
    assert set(summary.methods) == {f"loop{i}" for i in range(k)} | {"channel"}
    assert f"]({SHARED_RECORDING_NAME})" in (out / "report.md").read_text()
    assert not list(out.glob(".partial-*"))


def test_power_sweeps_map_the_input_range(tiny_run) -> None:
    """``u_maxes`` repeats the sweep on nonaffine_map's plant variant of each range: its
    rows, figure, summary keys and verdicts are its own, named by U_max after the verdict
    word (so the report still reads each verdict's status), and the fingerprint reads its
    checkpoint set."""
    from wncs_apps.eval.experiments import power_sweep
    from wncs_apps.eval.paper_numbers import verdict_label, verdict_status

    out, inputs = tiny_run
    for name in ("battery_usage_snr", "battery_usage_k", "totalcost_k"):
        r = inputs.results[name]
        cfg = experiment_config("tiny", name)
        assert cfg.u_maxes == (3.0,)
        rows = r.tables[name]
        plants = {(row["plant"], row["u_max"]) for row in rows}
        assert plants == {("double_pendulum_cubic", 2.0), ("double_pendulum_cubic_u3", 3.0)}
        param = "delta" if name == "battery_usage_snr" else "kappa"
        losses = (cfg.path_loss_db,) + cfg.path_loss_dbs
        assert {row["path_loss_db"] for row in rows} == set(losses)
        for u, pl in [(u, pl) for u in (2.0, 3.0) for pl in losses]:
            mine = [row for row in rows if row["u_max"] == u and row["path_loss_db"] == pl]
            values = {row[param] for row in mine}
            assert len(mine) == len(values) * len(cfg.snr_dbs)
            if param == "kappa":
                assert values == set(cfg.kappas)
        if name == "battery_usage_snr":  # its side-by-side table: one per input range
            assert {"delta_side_by_side", "delta_side_by_side_u3"} <= set(r.tables)
        assert r.files[f"png:{name}_u3"] == f"{name}_u3.png" and (out / f"{name}_u3.png").is_file()
        assert any(k.startswith("u3/") for k in r.summary) and r.summary["u3/plant"] == "double_pendulum_cubic_u3"
        ranged = [v for v in r.verdicts if verdict_status(v) is not None]
        assert ranged and len(ranged) % 2 == 0
        ranges = ("U_max = 2, double_pendulum_cubic", "U_max = 3, double_pendulum_cubic_u3")
        assert {verdict_label(v) for v in ranged} == (
            {f"{u}, path loss {pl:g} dB" for u in ranges for pl in losses} if cfg.path_loss_dbs else set(ranges))
        assert f"### {name}_u3" in (out / "report.md").read_text()
    folders, methods, root = power_sweep.checkpoints_read(experiment_config("tiny", "battery_usage_k"))
    assert folders == ["double_pendulum_cubic", "nonaffine_map/u3"] and root is None


@pytest.mark.parametrize("u_maxes,needle", [((0.0,), "u_maxes entry"), ((3.0, 3.0), "at most once")])
def test_power_sweep_input_ranges_are_validated(u_maxes, needle) -> None:
    with pytest.raises(ConfigError, match=needle):
        experiment_config("tiny", "battery_usage_k", u_maxes=u_maxes)


def test_changed_experiment_code_invalidates_stored_results(tiny_run, monkeypatch) -> None:
    out, inputs = tiny_run
    module = experiment_module("battery_usage_k")
    cfg = experiment_config("tiny", "battery_usage_k")
    assert base.load_finished(module, cfg, out) is not None
    monkeypatch.setattr(base, "code_hash", lambda: "edited")
    assert base.load_finished(module, cfg, out) is None


def test_experiment_configs_carry_an_evaluation_config() -> None:
    """Loop settings live once, in the experiment's EvaluationConfig; presets override
    them as flat data, validated there, and the configs read them through."""
    from wncs_mj.loop import EvaluationConfig

    cfg = experiment_config("quick", "consecutive_ca_failure")
    assert isinstance(cfg.evaluation, EvaluationConfig)
    assert (cfg.sims, cfg.steps, cfg.nc) == (50, 200, 25)
    assert not {"sims", "steps", "seed", "V", "outage", "kappa", "nc"} & {
        f.name for f in dataclasses.fields(cfg)}
    stat = experiment_config("quick", "stat_no_of_a")
    assert stat.V == 20.0 and stat.evaluation.V == 20.0
    settings = experiment_module("stat_no_of_a")._settings(stat, 0.01, 0.05)
    assert EvaluationConfig(**settings) == EvaluationConfig(
        plant="double_pendulum_tanh", methods=("proposed",), sims=50, steps=1000, V=20.0,
        outage=0.01, delta=0.05)
    with pytest.raises(ConfigError, match="sims"):
        experiment_config("tiny", "total_cost", sims=0)
    with pytest.raises(ConfigError, match="unknown evaluation setting"):
        base.run_settings(stat.evaluation, sim=3)


def test_wilson_interval() -> None:
    lo, hi = base.wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)
    lo, hi = base.wilson_interval(15, 20)
    assert lo == pytest.approx(0.5313, abs=1e-4) and hi == pytest.approx(0.8881, abs=1e-4)
    assert base.share_text(0.75, 20) == "15/20 [0.53, 0.89]"


def test_shared_channel_compares_every_scheduler_within_capacity(tiny_run) -> None:
    from wncs_mj.wireless.joint_scheduler import SCHEDULERS

    out, inputs = tiny_run
    r = inputs.results["shared_channel"]
    rows = _csv(out, r, "shared_channel")
    points = {(row["loops"], row["channels"]) for row in rows}
    for point in points:
        assert sorted(row["scheduler"] for row in rows if (row["loops"], row["channels"]) == point) == sorted(SCHEDULERS)
    for row in rows:
        assert 0.0 <= float(row["channel_utilisation"]) <= 1.0
        assert 0.0 <= float(row["stabilised_share_ci_low"]) <= float(row["stabilised_share"])
    assert any(v.startswith(f"K = {k} loops, C = {c}:") for v in r.verdicts for k, c in points)
    text = (out / "report.md").read_text()
    assert "**What the numbers say** (the paper has no such experiment):" in text


def test_medium_access_compares_every_mac_on_the_same_draws(tiny_run) -> None:
    from wncs_mj.wireless.link import MEDIUM_ACCESS

    out, inputs = tiny_run
    r = inputs.results["medium_access"]
    rows = _csv(out, r, "medium_access")
    points = {(row["loops"], row["channels"]) for row in rows}
    for point in points:
        assert sorted(row["mac"] for row in rows if (row["loops"], row["channels"]) == point) == sorted(MEDIUM_ACCESS)
    for row in rows:
        assert 0.0 <= float(row["bounded_share_ci_low"]) <= float(row["bounded_share"]) <= 1.0
        assert float(row["settled_share"]) <= float(row["bounded_share"]) + 1e-12  # settled implies bounded
        if row["mac"] in ("scheduled", "tdma"):
            assert float(row["collision_share"]) == 0.0 and float(row["deferred_share"]) == 0.0
    # the scheduled + lyapunov rows are shared_channel's lyapunov rows (one cache, the same draws)
    shared = {(row["loops"], row["channels"]): row for row in _csv(out, inputs.results["shared_channel"],
                                                                   "shared_channel")
              if row["scheduler"] == "lyapunov"}
    for row in rows:
        key = (row["loops"], row["channels"])
        if row["mac"] == "scheduled" and key in shared:
            assert row["true_cost"] == shared[key]["true_cost"]
    assert r.verdicts[0].startswith("When does central knowledge of the errors beat loops that decide alone?")


def test_power_stability_caveat_reads_the_bounded_share_and_the_battery() -> None:
    """The power sweeps' stability sentence is in the paper's terms (bounded share), and
    tells runs that fell because their battery emptied (the paper's mechanism) from runs
    that fell with a charged battery."""
    from types import SimpleNamespace

    from wncs_apps.eval.experiments.power_sweep import stability_caveat

    cfg = SimpleNamespace(sims=20, clip="range")

    def row(snr: float, bounded: float, empty: float) -> dict:
        return {"snr_db": snr, "bounded_fraction": bounded, "stabilised_fraction": 0.0,
                "battery_empty_fraction": empty, "nonaffine_share": 0.3}

    held = [row(5.0, 1.0, 0.0), row(40.0, 0.95, 0.0)]
    assert stability_caveat(held, cfg) is None  # settled 0, yet bounded: no caution
    emptied = stability_caveat(held + [row(35.0, 0.0, 1.0)], cfg)
    assert emptied and not emptied.startswith("caution") and "from 35 dB" in emptied
    fell = stability_caveat(held + [row(10.0, 0.5, 0.0), row(35.0, 0.0, 1.0)], cfg)
    assert fell and fell.startswith("caution") and "1 of 4 runs" in fell and "0.5 to 0.5" in fell


def test_plant_label_names_a_file_by_its_stem() -> None:
    assert base.plant_label("double_pendulum_cubic") == "double_pendulum_cubic"
    assert base.plant_label("/a/b/double_pendulum_cubic_u3.xml") == "double_pendulum_cubic_u3"
    assert base.plant_label("rel/Plant.XML") == "Plant"


def test_power_stability_caveat_does_not_call_emptied_batteries_charged() -> None:
    from types import SimpleNamespace

    from wncs_apps.eval.experiments.power_sweep import stability_caveat

    rows = [{"snr_db": s, "bounded_fraction": 0.0, "stabilised_fraction": 0.0,
             "battery_empty_fraction": 1.0, "nonaffine_share": 0.3} for s in (35.0, 40.0)]
    said = stability_caveat(rows, SimpleNamespace(sims=20, clip="range"))
    assert said and said.startswith("caution") and "charged" not in said and "2 of 2 runs" in said


@pytest.mark.parametrize("name", ["total_cost", "stat_no_of_a", "consecutive_ca_failure"])
def test_prefetching_through_an_executor_writes_the_same_csvs(tmp_path: Path, name: str) -> None:
    """base.prefetch hands an experiment's points to the executor together; its rows, read
    back from the cache one by one, are the in-process run's byte for byte."""
    from wncs_apps.eval.executor import LocalExecutor

    module = experiment_module(name)
    config = experiment_config("tiny", name)
    here = base.run_experiment(module, config, tmp_path / "here", progress=False)
    cache = base.EvaluationCache.under(tmp_path / "executor")
    cache.executor = LocalExecutor()
    result = base.run_experiment(module, config, tmp_path / "executor", progress=False, cache=cache)
    assert cache.blocks_run > 0
    csvs = [k for k in here.files if k.startswith("csv:")]
    assert csvs and csvs == [k for k in result.files if k.startswith("csv:")]
    for key in csvs:
        assert (tmp_path / "executor" / result.files[key]).read_bytes() == \
            (tmp_path / "here" / here.files[key]).read_bytes(), key


def test_every_reproduce_csv_and_result_reads_into_pandas(tiny_run) -> None:
    pd = pytest.importorskip("pandas")
    import json as _json

    from wncs_mj import OUTPUT_SCHEMA_VERSION

    out, inputs = tiny_run
    csvs = sorted(out.glob("*.csv"))
    assert len(csvs) >= 10
    for path in csvs:
        assert len(pd.read_csv(path).columns) >= 2, path.name
    for name in inputs.results:
        doc = _json.loads((out / f"{name}.result.json").read_text())
        assert doc["schema_version"] == OUTPUT_SCHEMA_VERSION, name



def test_side_by_side_tables_are_tidy_in_their_csv() -> None:
    rows = [{"outage": 0.1, "sc@delta=0.3": 50.0, "err@delta=0.3": 0.0, "sc@delta=0.001": 60.0, "err@delta=0.001": 0.2},
            {"outage": 0.2, "sc@delta=0.3": 51.0, "err@delta=0.3": 0.0, "sc@delta=0.001": 61.0, "err@delta=0.001": 0.3}]
    tidy = base.tidy_rows(rows)
    assert tidy[0] == {"outage": 0.1, "delta": 0.3, "sc": 50.0, "err": 0.0}
    assert [(r["outage"], r["delta"]) for r in tidy] == [(0.1, 0.3), (0.1, 0.001), (0.2, 0.3), (0.2, 0.001)]
    named = base.tidy_rows([{"k": 4, "stabilised@cartpole": 1.0, "stabilised@tanh": 0.5}])
    assert named == [{"k": 4, "setting": "cartpole", "stabilised": 1.0}, {"k": 4, "setting": "tanh", "stabilised": 0.5}]
    plain = [{"a": 1, "b": 2}]
    assert base.tidy_rows(plain) == plain


def test_total_cost_judges_the_cartpole_claim_per_checkpoint_set(tmp_path) -> None:
    """A second training of the compared methods (here a copy of the shipped cartpole
    set) runs beside the shipped one: its rows are <method>@<label>, and the cartpole's
    claim is judged once per set, labelled, so the report maps it over the sets."""
    import shutil

    from wncs_apps.eval.experiments import total_cost as tc
    from wncs_apps.eval.paper_numbers import claim_status_per_setting
    from wncs_mj import CHECKPOINTS_DIR
    from wncs_mj.loop import EvaluationConfig

    shutil.copytree(Path(CHECKPOINTS_DIR) / "cartpole", tmp_path / "set" / "cartpole")
    cfg = tc.Config(evaluation=EvaluationConfig(sims=3, steps=30), plants=("cartpole",), include_oracle=False,
                    perfect_comms_method=None, variant_plants=(),
                    checkpoint_sets=(("copy", str(tmp_path / "set")), ("absent", str(tmp_path / "none"))))
    res = tc.run(cfg, tmp_path / "out", progress=False)
    rows = {r["method"]: r for r in res.tables[tc.NAME]}
    assert set(rows) == {"dkac", "dkuc", "proposed", "dkac@copy", "dkuc@copy", "proposed@copy"}
    for m in ("dkac", "dkuc", "proposed"):
        assert rows[m]["total_cost"] == rows[f"{m}@copy"]["total_cost"]  # the same models, the same numbers
        assert (rows[m]["checkpoint_set"], rows[f"{m}@copy"]["checkpoint_set"]) == ("shipped", "copy")
    cart = [v for v in res.verdicts if "on the cartpole DKUC's total cost" in v]
    assert set(claim_status_per_setting(cart)) == {"checkpoints: shipped", "checkpoints: copy"}
    assert any("checkpoint set 'absent'" in n and "does not exist" in n for n in res.notes)
    with pytest.raises(ConfigError, match="checkpoint_sets label 'a@b'"):
        tc.Config(checkpoint_sets=(("a@b", "x"),))


def test_every_csv_column_the_experiments_write_is_documented(tiny_run) -> None:
    """Every column of every CSV ``wncs reproduce`` wrote has a description on the schema
    page (:func:`wncs_apps.eval.experiments.columns.describe_column`)."""
    import csv

    from wncs_apps.eval.experiments.columns import describe_column

    out, _ = tiny_run
    files = sorted(Path(out).glob("*.csv"))
    assert files, f"no CSV under {out}"
    undocumented = []
    for path in files:
        with open(path, newline="") as f:
            header = next(csv.reader(f))
        undocumented += [f"{path.name}: {col}" for col in header if describe_column(col) is None]
    assert undocumented == [], "columns without a description in eval/experiments/columns.py: " + ", ".join(undocumented)
