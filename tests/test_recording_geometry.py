"""Geometry for recordings on a model with every drawable geom kind, several joint types and a
pulley tendon: shapes, the plant's state units, body poses and tendon paths against MuJoCo."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader

from wncs_mj.plants import load_plant
from wncs_mj.recording import RecordingHeader, RunRecorder
from wncs_mj.recording.geometry import (
    INFINITE_PLANE_HALF_M,
    body_poses_and_tendons,
    geom_shapes,
    quat_to_mat,
    spatial_tendons,
)

XML = """
<mujoco model="zoo">
  <option gravity="0 0 0"/>
  <asset>
    <mesh name="tet" vertex="0 0 0  0.2 0 0  0 0.1 0  0 0 0.3"/>
    <material name="green" rgba="0 1 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.9 0.9 0.9 1"/>
    <geom name="mat" type="plane" size="1 0.5 0.1" pos="0 0 -1"/>
    <site name="anchor" pos="0 0 2"/>
    <site name="anchor2" pos="1 0 2"/>
    <body name="cart" pos="0 0 0.5">
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom name="cart_box" type="box" size="0.2 0.1 0.05" rgba="1 0 0 1"/>
      <site name="cart_site" pos="0 0 0.05"/>
      <body name="arm" pos="0 0 0.05">
        <joint name="th" type="hinge" axis="0 1 0"/>
        <geom name="arm_cyl" type="cylinder" size="0.02 0.3" pos="0 0 0.3"/>
        <geom name="arm_ell" type="ellipsoid" size="0.05 0.04 0.03" pos="0 0 0.6" material="green"/>
        <geom name="arm_tet" type="mesh" mesh="tet" pos="0.1 0 0.2" euler="0.3 0.2 0.1"/>
        <site name="arm_tip" pos="0 0 0.6"/>
      </body>
    </body>
    <body name="ballbody" pos="1 0 1">
      <joint name="b" type="ball"/>
      <geom type="sphere" size="0.07" pos="0 0 -0.2"/>
    </body>
    <body name="freebody" pos="-1 0 1">
      <freejoint name="f"/>
      <geom name="cap" type="capsule" fromto="0 0 0 0.3 0 0.4" size="0.03"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="rope" width="0.01">
      <site site="anchor"/>
      <site site="cart_site"/>
      <pulley divisor="2"/>
      <site site="anchor2"/>
      <site site="arm_tip"/>
    </spatial>
    <fixed name="coupling"><joint joint="x" coef="1"/><joint joint="th" coef="1"/></fixed>
  </tendon>
  <actuator>
    <motor name="ux" joint="x"/>
    <motor name="uth" joint="th"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def zoo_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("zoo") / "zoo.xml"
    path.write_text(XML)
    # Free and ball joints have no default scales: declare them in a side-car (issue 9).
    import json

    import mujoco
    m = mujoco.MjModel.from_xml_path(str(path))
    x0 = []
    for j in range(m.njnt):
        q_end = m.jnt_qposadr[j + 1] if j + 1 < m.njnt else m.nq
        v_end = m.jnt_dofadr[j + 1] if j + 1 < m.njnt else m.nv
        x0 += list(m.qpos0[m.jnt_qposadr[j]:q_end]) + [0.0] * int(v_end - m.jnt_dofadr[j])
    path.with_name("zoo.wncs.json").write_text(json.dumps(
        {"initial_state_low": x0, "initial_state_high": x0, "divergence_bound": [1e3] * len(x0)}))
    return path


@pytest.fixture(scope="module")
def zoo(zoo_path):
    return load_plant(zoo_path)


def random_states(plant, rng: np.random.Generator, n: int) -> np.ndarray:
    """States with unit quaternions for the ball and free joints."""
    x = rng.uniform(-0.5, 0.5, (n, plant.state_dim))
    for jname, nq in (("b", 4), ("f", 7)):
        i = plant.state_names.index(f"{jname}[0]")
        q = slice(i + nq - 4, i + nq)
        x[:, q] /= np.linalg.norm(x[:, q], axis=1, keepdims=True)
    return x


def test_geom_shapes_cover_every_kind_with_model_sizes_and_colours(zoo):
    shapes, skipped = geom_shapes(zoo.model)
    by_name = {s.name: s for s in shapes}
    assert skipped == []
    assert {s.kind for s in shapes} == {"plane", "box", "cylinder", "ellipsoid", "mesh", "sphere", "capsule"}
    np.testing.assert_allclose(by_name["floor"].size[:2], [INFINITE_PLANE_HALF_M] * 2)
    np.testing.assert_allclose(by_name["mat"].size[:2], [1.0, 0.5])
    assert by_name["cart_box"].body == "cart"
    np.testing.assert_array_equal(by_name["cart_box"].rgba_u8, [255, 0, 0, 255])
    np.testing.assert_array_equal(by_name["arm_ell"].rgba_u8, [0, 255, 0, 255])  # from its material
    cap = by_name["cap"]
    length = np.linalg.norm([0.3, 0, 0.4])
    assert 2 * cap.half_length_m == pytest.approx(length)
    # capsule start + rotated z * length = other end: the fromto points in the body frame
    q = cap.quat_xyzw
    z = quat_to_mat(np.array([q[3], q[0], q[1], q[2]]))[:, 2]
    ends = sorted([tuple(np.round(cap.capsule_start(), 9)), tuple(np.round(cap.capsule_start() + z * length, 9))])
    np.testing.assert_allclose(ends, [(0, 0, 0), (0.3, 0, 0.4)], atol=1e-9)
    assert any(s.body == "ballbody" and s.name.startswith("geom_") for s in shapes)  # unnamed geom


def test_mesh_vertices_in_body_frame_match_mujoco_world_vertices(zoo):
    model = zoo.model
    data = mujoco.MjData(model)
    data.qpos[:] = zoo.qpos_qvel_from_state(random_states(zoo, np.random.default_rng(0), 1)[0])[0]
    mujoco.mj_kinematics(model, data)
    tet = {s.name: s for s in geom_shapes(model)[0]}["arm_tet"]
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "arm_tet")
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm")
    mid = model.geom_dataid[gid]
    local = model.mesh_vert[model.mesh_vertadr[mid]: model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
    world_mj = local @ data.geom_xmat[gid].reshape(3, 3).T + data.geom_xpos[gid]
    world_ours = tet.vertices @ data.xmat[bid].reshape(3, 3).T + data.xpos[bid]
    np.testing.assert_allclose(world_ours, world_mj, atol=1e-12)
    assert tet.faces.shape == (model.mesh_facenum[mid], 3)


def test_state_units_per_joint_type(zoo):
    """The plant's state map gives each entry's unit (the recording's views group by it)."""
    units = dict(zip(zoo.state_names, zoo.state_units(), strict=True))
    assert units["x"] == "m" and units["dx"] == "m/s" and units["th"] == "rad" and units["dth"] == "rad/s"
    assert [units[f"b[{i}]"] for i in range(4)] == ["1"] * 4
    assert [units[f"db[{i}]"] for i in range(3)] == ["rad/s"] * 3
    assert [units[f"f[{i}]"] for i in range(7)] == ["m"] * 3 + ["1"] * 4
    assert [units[f"df[{i}]"] for i in range(6)] == ["m/s"] * 3 + ["rad/s"] * 3


def test_body_poses_and_pulley_tendon_against_mujoco(zoo):
    model = zoo.model
    x = random_states(zoo, np.random.default_rng(3), 4)
    qpos = zoo.qpos_qvel_from_state(x)[0]
    names = ["cart", "arm", "ballbody", "freebody"]
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    tendons = spatial_tendons(model)
    assert [t.name for t in tendons] == ["rope"]  # the fixed tendon has no path
    kin = body_poses_and_tendons(model, mujoco.MjData(model), qpos, ids, tendons)
    ref = mujoco.MjData(model)
    site = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)
            for n in ("anchor", "cart_site", "anchor2", "arm_tip")}
    rope = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "rope")
    for i in range(len(x)):
        ref.qpos[:] = qpos[i]
        mujoco.mj_fwdPosition(model, ref)
        np.testing.assert_allclose(kin.pos[i], ref.xpos[ids], atol=1e-12)
        np.testing.assert_allclose(kin.quat_xyzw[i], ref.xquat[ids][:, [1, 2, 3, 0]], atol=1e-12)
        branches = kin.tendon_strips[0][i]
        assert len(branches) == 2
        np.testing.assert_allclose(branches[0], ref.site_xpos[[site["anchor"], site["cart_site"]]], atol=1e-12)
        np.testing.assert_allclose(branches[1], ref.site_xpos[[site["anchor2"], site["arm_tip"]]], atol=1e-12)
        # MuJoCo's tendon length: first branch + second branch / divisor
        lengths = [np.linalg.norm(np.diff(b, axis=0), axis=1).sum() for b in branches]
        assert lengths[0] + lengths[1] / 2 == pytest.approx(ref.ten_length[rope], rel=1e-12)


def test_recorder_draws_every_kind_and_poses_free_body(tmp_path, zoo):
    x = random_states(zoo, np.random.default_rng(4), 2 * 11).reshape(2, 11, zoo.state_dim)
    path = tmp_path / "zoo.rrd"
    with RunRecorder(path, RecordingHeader(zoo, {"delta": 0.1}, ["m"], {}, 0.1), [1]) as rec:
        rec.on_block("m", 0, 10, {"x_true": x[:, :11]})  # (N, n+1, D) accepted, last row ignored
    archetypes: dict[str, set[str]] = {}
    free: list = []
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        archetypes.setdefault(chunk.entity_path, set()).update(
            n.split(":")[0] for n in rb.schema.names if ":" in n)
        if chunk.entity_path == "/m/sim_1/plant/bodies/freebody" and not chunk.is_static:
            free += [(s, t[0]) for s, t in zip(rb.column("step").to_pylist(),
                                               rb.column("Transform3D:translation").to_pylist())]
    root = "/m/sim_1/plant/bodies"
    assert "Boxes3D" in archetypes[f"{root}/world/floor"]
    assert "Boxes3D" in archetypes[f"{root}/cart/cart_box"]
    assert "Cylinders3D" in archetypes[f"{root}/arm/arm_cyl"]
    assert "Ellipsoids3D" in archetypes[f"{root}/arm/arm_ell"]
    assert "Mesh3D" in archetypes[f"{root}/arm/arm_tet"]
    assert "Capsules3D" in archetypes[f"{root}/freebody/cap"]
    assert "LineStrips3D" in archetypes["/m/sim_1/plant/tendons/rope"]
    free.sort()
    assert [s for s, _ in free] == list(range(10))
    i = zoo.state_names.index("f[0]")
    np.testing.assert_allclose([t for _, t in free], x[1, :10, i:i + 3], atol=1e-6)
