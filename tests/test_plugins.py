"""Your own methods in the loop: the registries, the plug-in contracts, identity, and the
examples a user copies (each run at tiny sizes, its printed table checked)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.cli import main
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.plugins import (CHANNELS, CONTROLLERS, MEDIUM_ACCESS, SENSOR_POLICIES, call_factory, file_sha256,
                             load_plugins, parse_plugin_option, plugin_identity, register_sensor_policy)
from wncs_mj.wireless.channel import GilbertElliottChannel, GilbertElliottConfig, TraceChannel
from wncs_mj.wireless.scheduler import LyapunovScheduler, SchedulerConfig
from wncs_mj.wireless.sensor_policy import LyapunovPolicy, SensorView, read_only

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TINY = ["--sims", "3", "--steps", "40", "--no-progress"]


def _copy_example(name: str, where: Path) -> Path:
    """An example copied outside the repository (as a user's own file would be)."""
    dst = where / name
    shutil.copy(EXAMPLES / name, dst)
    return dst


# --------------------------------------------------------------------------- registries


def test_the_built_ins_go_through_the_registries() -> None:
    assert SENSOR_POLICIES.builtin_names() == ("lyapunov",)
    assert CONTROLLERS.builtin_names() == ("proposed", "dkac", "dkuc", "oracle")
    assert CHANNELS.builtin_names() == ("rician", "gilbert-elliott", "trace")
    assert MEDIUM_ACCESS.builtin_names() == ("scheduled", "tdma", "slotted-aloha", "csma")
    assert [CONTROLLERS.entry(m).learned for m in CONTROLLERS.builtin_names()] == [True, True, True, False]


def test_registering_refuses_bad_names_factories_and_taken_names() -> None:
    with pytest.raises(ConfigError, match="letters, digits"):
        register_sensor_policy("has space", lambda plant, config: None)
    with pytest.raises(ConfigError, match="not callable"):
        register_sensor_policy("fine-name", 3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'lyapunov' is a built-in"):
        register_sensor_policy("lyapunov", lambda plant, config: None)
    with pytest.raises(ConfigError, match="unknown sensor_policy 'nope': accepted are lyapunov.*--plugin"):
        EvaluationConfig(sensor_policy="nope")
    with pytest.raises(ConfigError, match="unknown channel 'nope'"):
        EvaluationConfig(channel="nope")
    with pytest.raises(ConfigError, match="KIND.KEY=VALUE"):
        parse_plugin_option("threshold=3")
    assert parse_plugin_option("sensor_policy.threshold=3") == ("sensor_policy.threshold", 3)


def test_a_factory_gets_only_the_keywords_it_takes() -> None:
    seen = {}

    def narrow(plant, config, options):  # no name, rng, ...
        seen.update(options=options, plant=plant)
        return "built"

    assert call_factory(narrow, "P", "C", name="x", options={"a": 1}, rng=None) == "built"
    assert seen == {"options": {"a": 1}, "plant": "P"}
    assert call_factory(lambda plant, config, **kw: sorted(kw), "P", "C", name="x", rng=1) == ["name", "rng"]


def test_a_plugin_that_fails_to_import_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "broken.py"
    bad.write_text("raise RuntimeError('my bug')\n")
    with pytest.raises(ConfigError, match=r"importing it raised RuntimeError: my bug"):
        load_plugins([str(bad)])
    with pytest.raises(ConfigError, match="no such file"):
        load_plugins([str(tmp_path / "absent.py")])
    with pytest.raises(ConfigError, match="cannot import module 'no_such_module_xyz'"):
        load_plugins(["no_such_module_xyz"])


def test_a_package_entry_point_registers_with_no_flag(tmp_path: Path) -> None:
    (tmp_path / "my_wncs_plugin.py").write_text(textwrap.dedent("""
        import numpy as np
        class Never:
            def decide(self, view):
                return np.zeros(view.n, dtype=bool)
        def make(plant, config):
            return Never()
    """))
    dist = tmp_path / "my_wncs_plugin-1.2.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-wncs-plugin\nVersion: 1.2.3\n")
    (dist / "entry_points.txt").write_text("[wncs_mj.sensor_policies]\nnever-send = my_wncs_plugin:make\n")
    (dist / "top_level.txt").write_text("my_wncs_plugin\n")
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(tmp_path)!r})
        from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
        from wncs_mj.plugins import SENSOR_POLICIES, plugin_identity
        cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=2, steps=30, sensor_policy="never-send")
        m = run_evaluation(prepare_evaluation(cfg), progress=False).metrics["oracle"]
        ident = plugin_identity(cfg)["sensor_policy"]["never-send"]
        print(SENSOR_POLICIES.entry("never-send").source, m["sc_scheduled"], ident["module"], ident["version"])
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "MUJOCO_GL": "disable"}).stdout.split()
    assert out == ["entry", "point", "wncs_mj.sensor_policies:", "my_wncs_plugin:make", "0.0", "my_wncs_plugin",
                   "1.2.3"]


# --------------------------------------------------------------------------- sensor policies


def test_the_lyapunov_policy_on_the_view_is_the_scheduler_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    n = 5000
    cfg = SchedulerConfig(V=10.0, delta=0.3)
    q = rng.uniform(0.0, 3.0, n) * (rng.random(n) < 0.7)
    battery = rng.uniform(0.0, 2e-3, n)
    aoi = rng.integers(1, 40, n)
    p_sc = np.full(n, 1e-3)
    error = rng.exponential(0.3, n)
    error[rng.random(n) < 0.05] = np.inf
    dec = LyapunovScheduler(cfg).schedule(q, battery, aoi, p_sc, 1e-6, error)
    view = SensorView(step=3, aoi=read_only(aoi), battery_j=read_only(battery), sc_power_w=read_only(p_sc),
                      predicted_error=read_only(error), delta=cfg.delta, x_last_norm=read_only(np.ones(n)),
                      queue=read_only(q), sensing_j=1e-6, active=read_only(np.ones(n, dtype=bool)))
    got = LyapunovPolicy(cfg).decide(view)
    assert np.array_equal(got.send, dec.a) and np.array_equal(got.gamma, dec.gamma)
    assert np.array_equal(got.error_forced, dec.a & ~dec.unbounded_a)
    assert 0.05 < dec.a.mean() < 0.95 and got.error_forced.any()  # both branches and the bound exercised
    with pytest.raises(ValueError):
        view.aoi[0] = 99  # read-only


def test_the_default_run_names_the_lyapunov_policy_and_matches_an_explicit_one() -> None:
    a = run_evaluation(prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), sims=3, steps=60)),
                       progress=False)
    b = run_evaluation(prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), sims=3, steps=60,
                                                           sensor_policy="lyapunov")), progress=False)
    assert a.metrics == b.metrics
    assert a.settings["sensor_policy"] == "lyapunov"
    assert a.settings["plugin_identity"]["sensor_policy"]["lyapunov"]["builtin"] is True


def test_a_user_policy_from_a_file_outside_the_repository_runs_from_the_cli(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plugin = _copy_example("aoi_threshold_policy.py", tmp_path)
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plugin", str(plugin), "--sensor-policy", "aoi-threshold", "--plugin-option",
               "sensor_policy.threshold=5", "--plant", "cartpole", "--methods", "oracle", *TINY, "--json", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    cfg = doc["config"]
    assert cfg["sensor_policy"] == "aoi-threshold" and cfg["plugin_options"] == {"sensor_policy.threshold": 5}
    assert cfg["plugins"] == [str(plugin)]
    ident = cfg["plugin_identity"]["sensor_policy"]["aoi-threshold"]
    assert ident["source_sha256"] == file_sha256(plugin) and ident["builtin"] is False
    # threshold 5 from AoI 1: sends at steps 4, 9, ... -> 8 of 40 per simulation (no loss at the target 0.01? the
    # default outage) -- at least the count differs from the paper's policy, which sends about every V steps
    rc = main(["evaluate", "--plant", "cartpole", "--methods", "oracle", *TINY, "--json", str(tmp_path / "l.json")])
    lyap = json.loads((tmp_path / "l.json").read_text())["methods"]["oracle"]
    assert doc["methods"]["oracle"]["sc_scheduled"] > lyap["sc_scheduled"]


def test_a_policy_returning_the_wrong_shape_is_named() -> None:
    class Bad:
        def decide(self, view):
            return np.ones(view.n + 1, dtype=bool)

    register_sensor_policy("test-bad-shape", lambda plant, config: Bad())
    try:
        with pytest.raises(ConfigError, match="test-bad-shape"):
            run_evaluation(prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), sims=2,
                                                               steps=5, sensor_policy="test-bad-shape")),
                           progress=False)
    finally:
        SENSOR_POLICIES.unregister("test-bad-shape")


# --------------------------------------------------------------------------- controllers


class _NoErrorModel:
    """A zero-input controller with no error model (a minimal Controller)."""

    checkpoint_sha256 = None
    error_model = None

    def __init__(self, plant) -> None:
        self.m = plant.control_dim

    def reset(self, x_initial):
        self.n = len(x_initial)

    def observe(self, x, delivered):
        return x

    def plan(self, horizon):
        return np.zeros((self.n, horizon, self.m))

    def advance(self, u_sent):
        pass


def test_a_factory_that_raises_is_named_in_one_line() -> None:
    def broken(plant, config):
        return {}["missing"]

    CHANNELS.register("test-broken-channel", broken)
    try:
        with pytest.raises(ConfigError, match=r"channel 'test-broken-channel': its factory .*broken raised KeyError"):
            prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), channel="test-broken-channel"))
    finally:
        CHANNELS.unregister("test-broken-channel")


def test_controller_contract_is_checked_at_prepare_in_one_line() -> None:
    class NoAdvance(_NoErrorModel):
        advance = None  # type: ignore[assignment]

    CONTROLLERS.register("test-no-advance", lambda plant, config: NoAdvance(plant))
    CONTROLLERS.register("test-no-error-model", lambda plant, config: _NoErrorModel(plant))
    try:
        cfg = EvaluationConfig(plant="cartpole", methods=("test-no-advance",), sims=2, steps=5)
        with pytest.raises(ConfigError, match=r"controller 'test-no-advance'.*advance") as err:
            prepare_evaluation(cfg)
        assert "\n" not in str(err.value)
        cfg = EvaluationConfig(plant="cartpole", methods=("test-no-error-model",), sims=2, steps=5)
        with pytest.raises(ConfigError, match=r"'test-no-error-model' has no error_model and sensor policy 'lyapunov' reads") as err:
            prepare_evaluation(cfg)
        assert "\n" not in str(err.value)
        register_sensor_policy("test-every-step", lambda plant, config: type(
            "Every", (), {"decide": lambda self, v: np.ones(v.n, dtype=bool)})())
        res = run_evaluation(prepare_evaluation(EvaluationConfig(
            plant="cartpole", methods=("test-no-error-model",), sims=2, steps=5,
            sensor_policy="test-every-step")), progress=False)
        assert res.metrics["test-no-error-model"]["sc_scheduled"] == 5.0
    finally:
        for n in ("test-no-advance", "test-no-error-model"):
            CONTROLLERS.unregister(n)
        if "test-every-step" in SENSOR_POLICIES:
            SENSOR_POLICIES.unregister("test-every-step")


def test_a_user_controller_is_reported_under_its_own_name(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    plugin = _copy_example("lqr_controller.py", tmp_path)
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plugin", str(plugin), "--plant", "cartpole", "--methods", "oracle,my-lqr", *TINY,
               "--plugin-option", "controller.q_scale=100", "--json", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert "my-lqr" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert list(doc["methods"]) == ["oracle", "my-lqr"]
    assert doc["methods"]["my-lqr"]["bounded_fraction"] == 1.0
    assert doc["config"]["plugin_identity"]["controller"]["my-lqr"]["source_sha256"] == file_sha256(plugin)
    # and as one of several loops on a shared channel
    rc = main(["evaluate", "--plugin", str(plugin), "--loops", "cartpole:my-lqr,cartpole:oracle", "--channels", "1",
               *TINY, "--json", str(tmp_path / "loops.json")])
    assert rc == 0, capsys.readouterr().err
    loops = json.loads((tmp_path / "loops.json").read_text())
    assert "cartpole:my-lqr" in json.dumps(loops)


# --------------------------------------------------------------------------- channels


def test_fixed_power_losses_follow_the_snr_threshold(tmp_path: Path) -> None:
    rates = []
    for snr_db in (20.0, 26.0, 30.0):
        cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4, steps=300, power="fixed",
                               tx_power_w=1e-7, snr_db=snr_db)
        rates.append(run_evaluation(prepare_evaluation(cfg), progress=False).metrics["oracle"]["ca_outage_rate"])
    assert rates[0] < rates[1] < rates[2], rates
    least = run_evaluation(prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), sims=4,
                                                               steps=300, snr_db=30.0, outage=0.05)),
                           progress=False).metrics["oracle"]["ca_outage_rate"]
    assert 0.02 < least < 0.09  # least power: at the target whatever the SNR
    # a user's channel from a file outside the repository, at fixed power, from the CLI
    plugin = _copy_example("gilbert_elliott_study.py", tmp_path)
    cli_rates = []
    for snr_db in ("20", "35"):
        out = tmp_path / f"ge{snr_db}.json"
        assert main(["evaluate", "--plugin", str(plugin), "--channel", "ge-deep-fade", "--power", "fixed",
                     "--tx-power-w", "1e-7", "--snr-db", snr_db, "--plant", "cartpole", "--methods", "oracle",
                     "--sims", "4", "--steps", "300", "--no-progress", "--json", str(out)]) == 0
        cli_rates.append(json.loads(out.read_text())["methods"]["oracle"]["ca_outage_rate"])
    assert 0.0 < cli_rates[0] < cli_rates[1], cli_rates
    with pytest.raises(ConfigError, match="tx_power_w"):
        EvaluationConfig(power="fixed")
    with pytest.raises(ConfigError, match="tx_power_w"):
        EvaluationConfig(tx_power_w=1.0)


def test_gilbert_elliott_is_bursty_with_its_stationary_share_and_its_quantile_inverts_its_cdf() -> None:
    ge = GilbertElliottChannel(GilbertElliottConfig(p_good_to_bad=0.05, p_bad_to_good=0.25, bad_gain_db=-20.0))
    rng = np.random.default_rng(3)
    bad = np.concatenate([ge.states(rng, 4000) for _ in range(20)])
    assert bad.mean() == pytest.approx(0.05 / 0.30, abs=0.02)
    runs = np.diff(np.flatnonzero(np.diff(bad.astype(int)) != 0))
    assert runs.mean() > 3.0  # bursts, not i.i.d. (i.i.d. at this share: mean run ~1.2)
    for p in (1e-3, 0.05, 0.5):
        assert float(ge.gain_cdf(ge.gain_quantile(p))) == pytest.approx(p, rel=1e-9)
    gains = ge.draw_gains(np.random.default_rng(5), 200_000)
    assert (gains <= ge.gain_quantile(0.05)).mean() == pytest.approx(0.05, abs=0.01)


def test_a_trace_channel_reads_windows_of_its_file_and_meets_the_outage_at_least_power(tmp_path: Path) -> None:
    trace = np.random.default_rng(0).exponential(1.0, (3, 500))
    np.save(tmp_path / "g.npy", trace)
    ch = TraceChannel.from_file(tmp_path / "g.npy")
    window = ch.draw_gains(np.random.default_rng(1), 50)
    assert any(np.allclose(window, np.take(row, s + np.arange(50), mode="wrap"))
               for row in trace for s in range(500))
    np.savetxt(tmp_path / "g.csv", 10 * np.log10(trace), delimiter=",")
    db = TraceChannel.from_file(tmp_path / "g.csv", unit="db")
    assert np.allclose(db.gains, trace)
    cfg = EvaluationConfig(plant="cartpole", methods=("oracle",), sims=6, steps=300, channel="trace", outage=0.1,
                           plugin_options=(("channel.path", str(tmp_path / "g.npy")),))
    res = run_evaluation(prepare_evaluation(cfg), progress=False)
    assert 0.04 < res.metrics["oracle"]["ca_outage_rate"] < 0.16
    assert res.settings["plugin_identity"]["option_files"]["channel.path"] == file_sha256(tmp_path / "g.npy")
    with pytest.raises(ConfigError, match="channel.path"):
        prepare_evaluation(EvaluationConfig(plant="cartpole", methods=("oracle",), channel="trace"))
    bad = tmp_path / "neg.npy"
    np.save(bad, -trace)
    with pytest.raises(ConfigError, match=">= 0"):
        TraceChannel.from_file(bad)


# --------------------------------------------------------------------------- identity and caches


def test_an_edited_plugin_changes_its_identity_and_reruns_a_sweep(tmp_path: Path) -> None:
    from wncs_apps.eval.sweep import sweep

    plugin = _copy_example("aoi_threshold_policy.py", tmp_path)
    grid = {"plant": "cartpole", "methods": ["oracle"], "sims": 2, "steps": 30, "plugins": [str(plugin)],
            "sensor_policy": "aoi-threshold"}
    rows, loaded = sweep(grid, tmp_path / "out", progress=False)
    assert loaded == 0
    _, loaded = sweep(grid, tmp_path / "out", progress=False)
    assert loaded == len(rows)  # unchanged: every point from the cache
    before = plugin_identity(EvaluationConfig(plugins=(str(plugin),), sensor_policy="aoi-threshold"))
    plugin.write_text(plugin.read_text().replace('options.get("threshold", 8)', 'options.get("threshold", 3)'))
    after = plugin_identity(EvaluationConfig(plugins=(str(plugin),), sensor_policy="aoi-threshold"))
    assert before["sensor_policy"] != after["sensor_policy"]
    rows2, loaded = sweep(grid, tmp_path / "out", progress=False)
    assert loaded == 0  # the edit invalidated the cached points
    assert rows2[0]["sc_scheduled"] > rows[0]["sc_scheduled"]  # and the edited code ran
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["plugin_identity"]["sensor_policy"]["aoi-threshold"]["source_sha256"] == file_sha256(plugin)


# --------------------------------------------------------------------------- examples


def _run_example(name: str, *args: str) -> list[str]:
    res = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                         env={**os.environ, "MUJOCO_GL": "disable"}, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout.splitlines()


def _table(lines: list[str], header_word: str) -> list[list[str]]:
    start = next(i for i, line in enumerate(lines) if header_word in line.split())
    return [line.split() for line in lines[start + 1:] if line.strip()]


def test_example_aoi_threshold_policy_prints_both_policies() -> None:
    rows = _table(_run_example("aoi_threshold_policy.py", "--sims", "3", "--steps", "80"), "policy")
    assert [r[0] for r in rows] == ["lyapunov", "aoi-threshold"]
    sent = {r[0]: float(r[1]) for r in rows}
    assert sent["aoi-threshold"] > sent["lyapunov"] > 0  # threshold 8 sends more often than V = 10
    assert all(0.0 <= float(r[4]) <= 1.0 for r in rows)


def test_example_lqr_controller_reports_its_own_name() -> None:
    rows = _table(_run_example("lqr_controller.py", "--sims", "3", "--steps", "80"), "method")
    assert [r[0] for r in rows] == ["oracle", "my-lqr"]
    assert all(float(r[4]) == 1.0 for r in rows)  # both bounded on the cart-pole


def test_example_gilbert_elliott_study_losses_follow_snr_and_bursts() -> None:
    rows = _table(_run_example("gilbert_elliott_study.py", "--sims", "3", "--steps", "150"), "channel")
    assert {r[0] for r in rows} == {"rician", "ge-deep-fade"}
    rician = [float(r[3]) for r in rows if r[0] == "rician"]
    ge = [float(r[3]) for r in rows if r[0] == "ge-deep-fade"]
    assert rician == sorted(rician) and rician[-1] > rician[0]  # the CA loss rises with the SNR threshold
    assert min(ge) > max(rician[:2])  # the bad bursts lose packets whatever the threshold


def test_example_user_mac_runs_beside_the_built_ins() -> None:
    rows = _table(_run_example("aoi_aloha_mac.py", "--sims", "3", "--steps", "150"), "mac")
    assert [r[0] for r in rows] == ["slotted-aloha", "csma", "aoi-aloha"]
    util = {r[0]: float(r[1]) for r in rows}
    assert util["aoi-aloha"] > util["slotted-aloha"]  # the random persistence breaks the lock-step
