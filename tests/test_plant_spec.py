"""Any MJCF plant a user brings: the equilibrium found (not assumed), the side-car spec and
its hash, defaults from the plant's own joint scales, ``wncs plants --describe``, and a
collection that keeps its word (exactly N or a clear, fast error; counts that add up)."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import dm_control
import numpy as np
import pytest

from wncs_apps.cli import main
from wncs_mj.errors import CheckpointError, DatasetError, PlantError
from wncs_mj.plants import load_plant, registered_plants
from wncs_mj.plants.equilibrium import EQUILIBRIUM_SEARCH_RADIUS
from wncs_mj.plants.spec import SPEC_KEYS
from wncs_apps.training.collect import collect, load_dataset, save_dataset

SUITE = Path(dm_control.__file__).resolve().parent / "suite"
DM_PLANTS = [SUITE / "cartpole.xml", SUITE / "pendulum.xml", SUITE / "acrobot.xml"]


def offaxis_cartpole(offset: float = 0.001, custom: str = "") -> str:
    """dm_control-style cart-pole whose pole geom sits ``offset`` m off the hinge axis."""
    return f"""<mujoco model="offaxis">
  <option timestep="0.01" integrator="RK4"><flag contact="disable"/></option>
  {'<custom>' + custom + '</custom>' if custom else ''}
  <worldbody>
    <body name="cart" pos="0 0 1">
      <joint name="slider" type="slide" limited="true" axis="1 0 0" range="-1.8 1.8"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1" mass="1"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom name="pole" type="capsule" fromto="{offset} 0 0 {offset} 0 1" size="0.045" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor name="slide" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/></actuator>
</mujoco>"""


@pytest.fixture()
def offaxis(tmp_path: Path) -> Path:
    path = tmp_path / "offaxis.xml"
    path.write_text(offaxis_cartpole())
    return path


# ---------------------------------------------------------------------- equilibrium
def test_offaxis_target_is_found_at_the_analytic_upright(offaxis: Path) -> None:
    p = load_plant(offaxis, nthread=1)
    # The pole's centre of mass (0.001, 0, 0.5) in the pole frame is above the hinge when
    # 0.001 cos(theta) + 0.5 sin(theta) = 0.
    upright = -math.atan(0.001 / 0.5)
    assert p.provenance["target_state"] == "found"
    assert abs(p.target_state[p.state_index["hinge"]] - upright) < 1e-6
    assert p.target_state[p.state_index["slider"]] == 0.0      # actuated: left at qpos0
    assert p.equilibrium_distance == pytest.approx(abs(upright), abs=1e-6)
    traj = p.rollout(p.target_state[None], np.tile(p.holding_control, (1, 100, 1)))
    assert np.abs(traj - p.target_state).max() < 1e-8           # it really rests there
    # qpos0 itself is not held: the pole falls from it.
    x = p.target_state.copy()
    x[p.state_index["hinge"]] = 0.0
    assert np.abs(p.rollout(x[None], np.zeros((1, 100, 1)))[0, -1, 2]) > 1e-3


def test_offaxis_collect_train_evaluate(offaxis: Path, tmp_path: Path) -> None:
    data, out, report = tmp_path / "d.npz", tmp_path / "ckpt", tmp_path / "r.json"
    assert main(["collect", "--plant", str(offaxis), "--trajectories", "200", "--steps", "20",
                 "--out", str(data), "--no-progress"]) == 0
    meta = load_dataset(data).meta
    assert meta["plant_provenance"]["target_state"] == "found"
    assert meta["target_state"][2] == pytest.approx(-math.atan(0.002), abs=1e-6)
    assert main(["train", "--plant", str(offaxis), "--model", "proposed", "--data", str(data),
                 "--out", str(out), "--epochs", "1", "--horizon", "3", "--no-progress"]) == 0
    assert main(["fit-error", "--checkpoint", str(out / "proposed"), "--samples", "300",
                 "--max-beta", "10", "--no-progress"]) == 0
    assert main(["evaluate", "--plant", str(offaxis), "--methods", "proposed,oracle",
                 "--checkpoints", str(out), "--sims", "4", "--steps", "300", "--perfect-comms",
                 "--json", str(report), "--no-progress"]) == 0
    result = json.loads(report.read_text())
    # The oracle's LQR on the found upright catches the default initial box.
    assert result["methods"]["oracle"]["stabilised_fraction"] == 1.0


def test_no_holdable_pose_within_the_radius_is_refused_in_one_line(tmp_path: Path,
                                                                   capsys) -> None:
    # An unactuated vertical slide under gravity: no rest pose anywhere can be held.
    path = tmp_path / "falling.xml"
    path.write_text("""<mujoco><worldbody><body name="b">
      <joint name="drop" type="slide" axis="0 0 1"/><geom type="sphere" size="0.1" mass="1"/>
      <body name="arm"><joint name="q" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/></body>
      </body></worldbody>
      <actuator><motor name="tau" joint="q"/></actuator></mujoco>""")
    with pytest.raises(PlantError) as info:
        load_plant(path, nthread=1)
    msg = str(info.value)
    assert "\n" not in msg and f"within {EQUILIBRIUM_SEARCH_RADIUS}" in msg
    assert "declare target_state" in msg and "falling.wncs.json" in msg and "--plant-spec" in msg
    assert main(["plants", "--describe", str(path)]) == 2
    assert "falling.wncs.json" in capsys.readouterr().err


# ---------------------------------------------------------------------- side-car spec
def test_side_car_precedence_and_hashing(tmp_path: Path) -> None:
    xml = tmp_path / "arm.xml"
    xml.write_text(offaxis_cartpole(custom='<numeric name="control_weights" data="0.5"/>'))
    bare = load_plant(xml, nthread=1)
    assert bare.spec is None and bare.file_sha256 == hashlib.sha256(xml.read_bytes()).hexdigest()

    side = tmp_path / "arm.wncs.json"
    side.write_text(json.dumps({"control_weights": [7.0], "state_weights": [1, 2, 3, 4],
                                "target_state": [0, 0, -0.002, 0]}, indent=4))
    with pytest.raises(PlantError, match=r"side-car arm.wncs.json sets control_weights, which <custom> in "
                                         r"arm.xml declares with another value .*remove it from the side-car") as info:
        load_plant(xml, nthread=1)                            # a key in both places is refused
    assert "\n" not in str(info.value)
    side.write_text(json.dumps({"state_weights": [1, 2, 3, 4], "target_state": [0, 0, -0.002, 0]}, indent=4))
    p = load_plant(xml, nthread=1)
    assert p.provenance["control_weights"] == "declared"
    np.testing.assert_array_equal(p.control_weights, [[0.5]])
    assert p.provenance["state_weights"] == "side-car"
    np.testing.assert_array_equal(np.diag(p.state_weights), [1, 2, 3, 4])
    assert p.provenance["target_state"] == "side-car"
    assert p.spec_path == side.resolve() and p.mjcf_sha256 == bare.file_sha256
    assert p.file_sha256 not in (bare.file_sha256, p.spec_sha256)

    side.write_text(json.dumps(json.loads(side.read_text())))  # re-indented: same identity
    assert load_plant(xml, nthread=1).file_sha256 == p.file_sha256
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"state_weights": [1, 2, 3, 5]}))
    q = load_plant(xml, nthread=1, spec=other)                # --plant-spec beats the default
    assert q.spec == {"state_weights": [1.0, 2.0, 3.0, 5.0]}
    assert q.file_sha256 != p.file_sha256

    # Data and checkpoints refuse the plant once its spec changed.
    ds = collect(p, 10, 5, seed=0, progress=False)
    assert ds.meta["plant_spec"] == p.spec and ds.meta["plant_spec_sha256"] == p.spec_sha256
    save_dataset(tmp_path / "d.npz", ds)
    load_dataset(tmp_path / "d.npz", p)
    with pytest.raises(DatasetError, match="sha256"):
        load_dataset(tmp_path / "d.npz", q)
    from wncs_mj.koopman.checkpoint import check_plant
    meta = {"plant": p.name, "plant_sha256": p.file_sha256}
    check_plant(meta, p, tmp_path)
    with pytest.raises(CheckpointError):
        check_plant(meta, q, tmp_path)

    side.write_text(json.dumps({"target_state": [0, 0, 0]}))
    with pytest.raises(PlantError, match="side-car 'target_state'.*has 3 values: declare 4"):
        load_plant(xml, nthread=1)
    side.write_text(json.dumps({"target": [0, 0, 0, 0]}))
    with pytest.raises(PlantError, match="unknown keys \\['target'\\]"):
        load_plant(xml, nthread=1)
    with pytest.raises(PlantError, match="does not exist"):
        load_plant(xml, nthread=1, spec=tmp_path / "nope.json")


def test_plant_spec_flag_reaches_every_command(tmp_path: Path, offaxis: Path, capsys) -> None:
    spec = tmp_path / "mine.json"
    spec.write_text(json.dumps({"divergence_bound": [1.5, 5, 0.3, 5]}))
    assert main(["plants", "--describe", str(offaxis), "--plant-spec", str(spec), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["provenance"]["divergence_bound"] == "side-car" and d["spec_file"] == str(spec.resolve())
    out = tmp_path / "d.npz"
    assert main(["collect", "--plant", str(offaxis), "--plant-spec", str(spec), "--trajectories",
                 "5", "--steps", "5", "--out", str(out), "--no-progress"]) == 0
    assert load_dataset(out).meta["plant_spec"] == {"divergence_bound": [1.5, 5.0, 0.3, 5.0]}


# ---------------------------------------------------------------------- defaults, describe
def _ranges_hold(p) -> None:
    m = p.model
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            name = p.state_names[int(np.flatnonzero(p._src == m.jnt_qposadr[j])[0])]
            i = p.state_index[name]
            lo, hi = m.jnt_range[j]
            assert lo <= p.target_state[i] - p.divergence_bound[i] + 1e-12
            assert p.target_state[i] + p.divergence_bound[i] <= hi + 1e-12
            # the collection's 3x widened box stays inside too
            half = 1.5 * (p.initial_state_high[i] - p.initial_state_low[i])
            assert lo <= p.target_state[i] - half and p.target_state[i] + half <= hi


@pytest.mark.parametrize("plant", list(registered_plants()) + [str(f) for f in DM_PLANTS])
def test_describe_every_plant(plant: str, capsys) -> None:
    assert main(["plants", "--describe", plant]) == 0
    text = capsys.readouterr().out
    for key in SPEC_KEYS + ("holding_control", "integrator", "sub-steps", "state ("):
        assert key in text
    assert main(["plants", "--describe", plant, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["spec"]) == set(SPEC_KEYS) == set(d["provenance"])
    p = load_plant(plant, nthread=1)
    np.testing.assert_array_equal(d["spec"]["target_state"], p.target_state)
    assert d["state_names"] == list(p.state_names) and d["n_substeps"] == p.n_substeps
    if plant in registered_plants():
        # shipped plants keep their identity: the MJCF bytes' hash, nothing folded in
        assert d["file_sha256"] == hashlib.sha256(p.xml_path.read_bytes()).hexdigest()
        assert d["provenance"]["target_state"] == "declared"
    else:
        assert set(d["provenance"].values()) == {"default"}     # dm_control declares nothing
        bound = np.array(d["spec"]["divergence_bound"])
        np.testing.assert_allclose(np.diag(np.reshape(d["spec"]["state_weights"],
                                                      (p.state_dim, p.state_dim))), bound ** -2)
        _ranges_hold(p)
    # The JSON spec is a valid side-car as it stands and reproduces the plant.
    side = Path(os.environ.get("TMPDIR", "/tmp")) / f"wncs_describe_{os.getpid()}.json"
    side.write_text(json.dumps(d["spec"]))
    try:
        q = load_plant(plant, nthread=1, spec=side)
        np.testing.assert_allclose(q.state_weights, p.state_weights)
        np.testing.assert_allclose(q.initial_state_low, p.initial_state_low)
    finally:
        side.unlink()


def test_defaults_stay_inside_short_joint_ranges_and_refuse_free_joints(tmp_path: Path) -> None:
    short = tmp_path / "short.xml"
    short.write_text(offaxis_cartpole().replace('range="-1.8 1.8"', 'range="-0.1 0.3"'))
    p = load_plant(short, nthread=1)
    i = p.state_index["slider"]
    assert p.divergence_bound[i] == pytest.approx(0.1)            # room to the nearer end
    assert p.initial_state_high[i] - p.initial_state_low[i] == pytest.approx(0.05)  # 2 x room/4
    _ranges_hold(p)
    free = tmp_path / "free.xml"
    free.write_text("""<mujoco><worldbody><body name="b"><freejoint name="f"/>
      <geom type="sphere" size="0.1" mass="1"/></body></worldbody>
      <actuator><motor name="m" joint="f" gear="0 0 1 0 0 0"/></actuator></mujoco>""")
    with pytest.raises(PlantError, match="free/ball joints \\['f'\\].*declare them"):
        load_plant(free, nthread=1)


# ---------------------------------------------------------------------- collection's word
def test_exactly_n_or_a_clear_error_and_counts_that_add_up() -> None:
    cart = load_plant("cartpole", nthread=1)
    ds = collect(cart, 13, 30, seed=0, progress=False)
    m = ds.meta
    assert ds.states.shape[0] == m["n_trajectories"] == 13
    assert m["n_trajectories"] + m["dropped"] == m["attempted"]
    assert m["dropped"] == m["dropped_nonfinite"] + m["dropped_beyond_bound"] > 0
    with pytest.raises(DatasetError, match=r"16 trajectories cannot be had.*would work: "
                                           r"--steps \d+") as info:
        collect(cart, 16, 40, seed=0, progress=False)
    # only checked suggestions: fewer trajectories cannot help (the try cap scales with
    # them), and the suggested horizon works, with the training horizon it needs
    import re

    from wncs_apps.training.presets import preset as train_preset

    msg = str(info.value)
    assert "--trajectories" not in msg
    steps = int(re.search(r"--steps (\d+)", msg).group(1))
    assert collect(cart, 16, steps, seed=0, progress=False).states.shape == (16, steps + 1, 4)
    horizon = train_preset("quick", "cartpole").horizon
    assert (f"wncs train --horizon {steps}" in msg) == (steps < horizon)


def test_a_hopeless_request_fails_after_one_batch() -> None:
    cubic = load_plant("double_pendulum_cubic", nthread=1)
    calls = []
    rollout = cubic.rollout
    cubic.rollout = lambda x0, u: calls.append(len(x0)) or rollout(x0, u)  # type: ignore[method-assign]
    with pytest.raises(DatasetError, match=r"0 of 1000 rollouts of 500 steps.*--steps \d+"):
        collect(cubic, 4000, 500, seed=0, progress=False)
    assert calls == [1000]          # stopped after the first batch, not 40 of them


@pytest.mark.slow
def test_dm_control_cartpole_whole_pipeline_quick(tmp_path: Path) -> None:
    xml = str(SUITE / "cartpole.xml")
    data, out, report = tmp_path / "d.npz", tmp_path / "ckpt", tmp_path / "r.json"
    assert main(["collect", "--plant", xml, "--preset", "quick", "--out", str(data),
                 "--no-progress"]) == 0
    assert main(["train", "--plant", xml, "--model", "proposed", "--data", str(data),
                 "--preset", "quick", "--out", str(out), "--no-progress"]) == 0
    assert main(["fit-error", "--checkpoint", str(out / "proposed"), "--samples", "20000",
                 "--no-progress"]) == 0
    assert main(["evaluate", "--plant", xml, "--methods", "proposed", "--checkpoints", str(out),
                 "--sims", "20", "--perfect-comms", "--json", str(report),
                 "--no-progress"]) == 0
    frac = json.loads(report.read_text())["methods"]["proposed"]["stabilised_fraction"]
    assert frac >= 0.9


def two_pole_cartpole(tmp_path: Path) -> Path:
    """dm_control's suite cart-pole with two poles (its own generator), written with the
    suite's common assets beside it; nothing declared."""
    from dm_control.suite import cartpole

    xml, assets = cartpole.get_model_and_assets(num_poles=2)
    for name, data in assets.items():
        out = tmp_path / name
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data if isinstance(data, bytes) else data.encode())
    path = tmp_path / "cartpole_two_poles.xml"
    path.write_bytes(xml if isinstance(xml, bytes) else xml.encode())
    return path


def test_default_settle_tolerance_clears_the_noise_floor(tmp_path: Path) -> None:
    """On a two-pole cart-pole the 0.4 x box rule (0.02) sits under the spread the default
    plant noise keeps up even with the oracle holding the plant: the noise-derived default
    counts it settled (measured: 2/10 settled under the old rule over the link), and a
    declared tolerance is kept exactly as declared."""
    from wncs_mj.loop.closed_loop import prepare_evaluation, run_evaluation
    from wncs_mj.loop.config import EvaluationConfig
    from wncs_mj.plants.plant import SETTLE_NOISE_SIGMAS, SETTLE_TOLERANCE_OF_HALF_WIDTH

    path = two_pole_cartpole(tmp_path)
    plant = load_plant(str(path))
    box_rule = SETTLE_TOLERANCE_OF_HALF_WIDTH * 0.5 * (plant.initial_state_high - plant.initial_state_low)
    floor = plant.settle_noise_floor(1e-4)
    tol = plant.settle_tolerance_at(1e-4)
    np.testing.assert_allclose(tol, np.maximum(box_rule, SETTLE_NOISE_SIGMAS * floor))
    assert np.any(tol > box_rule)                          # the noise floor is what binds here
    np.testing.assert_array_equal(plant.settle_tolerance_at(0.0), box_rule)
    np.testing.assert_allclose(plant.settle_noise_floor(2e-4), 2 * floor)  # linear in the std
    for perfect in (False, True):
        cfg = EvaluationConfig(plant=str(path), methods=("oracle",), sims=10, steps=1000,
                               perfect_comms=perfect)
        res = run_evaluation(prepare_evaluation(cfg, plant=plant), progress=False)
        met, x = res.metrics["oracle"], res.traces["oracle"].x_true
        assert met["bounded_fraction"] == 1.0
        assert met["stabilised_fraction"] >= 0.8, (perfect, met["stabilised_fraction"])
        if not perfect:
            assert plant.is_stabilised(x).mean() <= 0.5      # the old rule called it unsettled
    # over a sparser link (V = 15: a state every ~13 steps) the perfect-comms floor is too
    # tight; the run's own link's floor counts the oracle's bounded runs settled
    cfg = EvaluationConfig(plant=str(path), methods=("oracle",), sims=20, steps=1000, V=15.0)
    res = run_evaluation(prepare_evaluation(cfg, plant=plant), progress=False)
    met, x = res.metrics["oracle"], res.traces["oracle"].x_true
    assert met["bounded_fraction"] == 1.0 and met["stabilised_fraction"] >= 0.9, met["stabilised_fraction"]
    assert plant.is_stabilised(x, cfg.noise_std).mean() <= 0.5  # the floor with every state delivered
    declared = load_plant("double_pendulum_cubic")
    assert declared.provenance["settle_tolerance"] == "declared"
    np.testing.assert_array_equal(declared.settle_tolerance_at(1e-4), declared.settle_tolerance)
    with pytest.raises(Exception, match="noise_std"):
        plant.settle_tolerance_at(-1.0)


# ------------------------------------------------- outside plants without dead ends (issue 18)
def test_only_training_keys_enter_the_identity_and_a_mismatch_names_the_part(tmp_path: Path) -> None:
    xml = tmp_path / "arm.xml"
    xml.write_text(offaxis_cartpole())
    bare = load_plant(xml, nthread=1)
    side = tmp_path / "arm.wncs.json"
    side.write_text(json.dumps({"settle_tolerance": [0.1, 0.1, 0.1, 0.1], "state_weights": [1, 2, 3, 4]}))
    assert load_plant(xml, nthread=1).file_sha256 == bare.file_sha256 == bare.mjcf_sha256
    side.write_text(json.dumps({"target_state": [0, 0, -0.002, 0]}))
    p = load_plant(xml, nthread=1)
    assert p.file_sha256 != bare.file_sha256
    ds = collect(p, 10, 5, seed=0, progress=False)
    save_dataset(tmp_path / "d.npz", ds)
    side.write_text(json.dumps({"target_state": [0, 0, -0.002, 0], "settle_tolerance": [0.1, 0.1, 0.1, 0.1]}))
    same = load_plant(xml, nthread=1)
    assert same.file_sha256 == p.file_sha256
    load_dataset(tmp_path / "d.npz", same)                    # an evaluation-only key: still usable
    side.write_text(json.dumps({"target_state": [0, 0, -0.002, 0], "divergence_bound": [3, 3, 3, 3]}))
    with pytest.raises(DatasetError, match=r"differs in side-car key divergence_bound \(\[3.0, 3.0, 3.0, 3.0\] here, "
                                           r"not set recorded\)"):
        load_dataset(tmp_path / "d.npz", load_plant(xml, nthread=1))
    side.write_text(json.dumps({"target_state": [0, 0, -0.002, 0], "transmission": "tanh"}))
    with pytest.raises(DatasetError, match=r"differs in .*transmission \(tanh here, identity recorded\)"):
        load_dataset(tmp_path / "d.npz", load_plant(xml, nthread=1))
    from wncs_mj.koopman.checkpoint import check_plant

    side.write_text(json.dumps({"target_state": [0, 0, -0.002, 0], "divergence_bound": [3, 3, 3, 3]}))
    with pytest.raises(CheckpointError, match="differs in side-car key divergence_bound"):
        check_plant({"plant": p.name, "plant_sha256": p.file_sha256, "data_meta": ds.meta}, load_plant(xml, nthread=1),
                    tmp_path)


def test_a_declared_range_beyond_a_limited_ctrlrange_is_refused(tmp_path: Path) -> None:
    xml = tmp_path / "arm.xml"
    xml.write_text(offaxis_cartpole())
    spec = tmp_path / "wide.json"
    spec.write_text(json.dumps({"control_low": [-5], "control_high": [5]}))
    with pytest.raises(PlantError, match=r"declared control range slide \[-5, 5\] beyond ctrlrange \[-1, 1\] "
                                         r"\(MuJoCo clamps") as info:
        load_plant(xml, nthread=1, spec=spec)
    assert "\n" not in str(info.value)
    spec.write_text(json.dumps({"control_low": [-0.5], "control_high": [0.5]}))
    assert load_plant(xml, nthread=1, spec=spec).control_high.tolist() == [0.5]


def test_fit_error_applies_plant_spec_without_plant(tmp_path: Path, capsys) -> None:
    import shutil

    from wncs_mj import CHECKPOINTS_DIR

    ck = tmp_path / "proposed"
    shutil.copytree(CHECKPOINTS_DIR / "cartpole" / "proposed", ck)
    before = (ck / "error_model.json").read_bytes()
    spec = tmp_path / "wide.json"
    spec.write_text(json.dumps({"divergence_bound": [3, 3, 3, 3]}))
    rc = main(["fit-error", "--checkpoint", str(ck), "--plant-spec", str(spec), "--samples", "600", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    # the spec is read (before: ignored without --plant); the shipped plant declares the key
    assert "side-car wide.json sets divergence_bound, which <custom> in cartpole.xml declares" in err
    assert (ck / "error_model.json").read_bytes() == before


def test_describe_prints_the_state_layout_when_it_refuses_a_default(tmp_path: Path, capsys) -> None:
    path = tmp_path / "floating.xml"
    path.write_text("""<mujoco><worldbody><body name="base" pos="0 0 1"><freejoint name="root"/>
      <geom type="sphere" size="0.1" mass="1"/><body name="arm"><joint name="elbow" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" mass="0.1"/></body></body></worldbody>
      <actuator><motor name="tau" joint="elbow"/></actuator></mujoco>""")
    assert main(["plants", "--describe", str(path)]) == 2
    captured = capsys.readouterr()
    assert "state (15): root[0], root[1], root[2], root[3], root[4], root[5], root[6], droot[0], droot[1], droot[2], droot[3], droot[4], droot[5], elbow, delbow" in captured.out
    assert "controls (1): tau" in captured.out
    assert len(captured.err.strip().splitlines()) == 1 and "free/ball joints" in captured.err


def test_a_full_weight_matrix_in_a_side_car_as_rows_or_flat(tmp_path: Path) -> None:
    xml = tmp_path / "arm.xml"
    xml.write_text(offaxis_cartpole())
    full = [[1.0, 0.5, 0, 0], [0.5, 2, 0, 0], [0, 0, 3, 0], [0, 0, 0, 4]]
    side = tmp_path / "arm.wncs.json"
    side.write_text(json.dumps({"state_weights": full}))
    rows = load_plant(xml, nthread=1)
    np.testing.assert_array_equal(rows.state_weights, full)
    side.write_text(json.dumps({"state_weights": [v for r in full for v in r]}))
    flat = load_plant(xml, nthread=1)
    assert flat.spec_sha256 == rows.spec_sha256  # the same matrix, the same spec
    side.write_text(json.dumps({"state_weights": [[1, 0, 0], [0, 1, 0, 0]]}))
    with pytest.raises(PlantError, match=r"rows of lengths \[3, 4\]: a matrix written as rows must be square"):
        load_plant(xml, nthread=1)
    side.write_text(json.dumps({"state_weights": [[1, "a"], [0, 1]]}))
    with pytest.raises(PlantError, match=r"D rows \[\[\.\.\.\], \.\.\.\] or one flat row-major list of D\*D"):
        load_plant(xml, nthread=1)
    side.write_text(json.dumps({"target_state": [[0, 0], [0, 0]]}))  # only the weights take rows
    with pytest.raises(PlantError, match="target_state"):
        load_plant(xml, nthread=1)


def test_the_settle_floor_over_a_periodic_link_matches_a_simulation_of_it(tmp_path: Path) -> None:
    """settle_noise_floor(noise, 1 / L): the largest per-phase std of the linearised oracle
    loop with a state delivered every L steps, against a Monte-Carlo run of that loop."""
    from wncs_mj.plants.linearise import linearise, lqr_gain

    plant = load_plant(str(two_pole_cartpole(tmp_path)))
    lin = linearise(plant)
    k = lqr_gain(lin, plant.state_weights, plant.control_weights)
    period, sigma, chains, steps = 6, 1e-3, 400, 3000
    rng = np.random.default_rng(0)
    x = np.zeros((chains, plant.state_dim))
    x_hat = np.zeros_like(x)
    peak = np.zeros(plant.state_dim)
    for t in range(steps):
        if t % period == 0:
            x_hat = x.copy()
        u = -x_hat @ k.T
        x_hat = x_hat @ lin.A.T + u @ lin.B.T
        x = x @ lin.A.T + u @ lin.B.T + rng.normal(0.0, sigma, x.shape)
        if t >= steps - 50 * period:
            peak = np.maximum(peak, x.std(axis=0))
    floor = plant.settle_noise_floor(sigma, 1.0 / period)
    np.testing.assert_allclose(floor, peak, rtol=0.15)
    assert np.all(floor > plant.settle_noise_floor(sigma))  # wider than with every state delivered
    np.testing.assert_allclose(plant.settle_noise_floor(sigma, 1.0), plant.settle_noise_floor(sigma))
    with pytest.raises(Exception, match="delivery_share"):
        plant.settle_noise_floor(sigma, 1.5)
