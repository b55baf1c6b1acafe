"""Plant geometry for recordings: MuJoCo geoms, body poses and tendon paths, by name.

Everything here is pure MuJoCo/numpy (no rerun), so it can be checked on its own:

- :func:`geom_shapes` reads every geom of a model into a :class:`GeomShape` (its body,
  its pose in the body frame, its sizes and colour), skipping only geom types that have
  no simple rerun counterpart (height fields, SDFs).
- :func:`body_poses_and_tendons` sets qpos from a batch of configurations (the plant's
  state map, ``Plant.qpos_qvel_from_state``, gives them), runs
  ``mj_kinematics`` (and ``mj_comPos`` + ``mj_tendon`` when the model has spatial
  tendons) per state and returns the world poses of the bodies and the tendon paths.

Quaternions are returned in rerun's (x, y, z, w) order; MuJoCo stores (w, x, y, z).
Lengths are in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np


#: Geom kinds this module draws, by MuJoCo geom type.
GEOM_KINDS: dict[int, str] = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}

#: Half-extent (m) used to draw an infinite plane (MuJoCo size 0 means infinite).
INFINITE_PLANE_HALF_M = 2.0


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder quaternions (..., 4) from MuJoCo's (w, x, y, z) to rerun's (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_to_mat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (4,) in MuJoCo's (w, x, y, z) order."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q_wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


def object_name(model: mujoco.MjModel, obj: mujoco.mjtObj, index: int, prefix: str) -> str:
    """The element's MJCF name, or ``f"{prefix}_{index}"`` for an unnamed element."""
    name = mujoco.mj_id2name(model, obj, index)
    return name if name else f"{prefix}_{index}"


@dataclass(frozen=True)
class GeomShape:
    """One MuJoCo geom, expressed in its body's frame.

    ``pos`` (3,) m and ``quat_xyzw`` (4,) are the geom pose in the body frame; ``size``
    is MuJoCo's geom_size (3,) (meaning depends on ``kind``); ``rgba_u8`` (4,) uint8.
    For meshes, ``vertices`` (V, 3) are in the body frame and ``faces`` (F, 3) index them.
    """

    name: str
    body: str
    kind: str
    pos: np.ndarray
    quat_xyzw: np.ndarray
    size: np.ndarray
    rgba_u8: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    @property
    def half_length_m(self) -> float:
        """Half-length along the local z axis for capsules and cylinders (m)."""
        return float(self.size[1])

    def capsule_start(self) -> np.ndarray:
        """Body-frame centre (3,) of the capsule's -z end cap (rerun's capsule origin)."""
        rot = quat_to_mat(np.concatenate([self.quat_xyzw[3:], self.quat_xyzw[:3]]))
        return self.pos - rot[:, 2] * self.half_length_m


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """Display colour (4,) uint8 of a geom: its material's rgba if it has one, else its own."""
    mat_id = int(model.geom_matid[geom_id])
    rgba = model.mat_rgba[mat_id] if mat_id >= 0 else model.geom_rgba[geom_id]
    return np.clip(np.round(np.asarray(rgba) * 255.0), 0, 255).astype(np.uint8)


def geom_shapes(model: mujoco.MjModel) -> tuple[list[GeomShape], list[str]]:
    """All drawable geoms of ``model`` and the names of those that were skipped.

    Returns ``(shapes, skipped)`` where ``skipped`` names geoms whose type (height field,
    SDF) has no rerun counterpart here.
    """
    shapes: list[GeomShape] = []
    skipped: list[str] = []
    for g in range(model.ngeom):
        name = object_name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")
        kind = GEOM_KINDS.get(int(model.geom_type[g]))
        if kind is None:
            skipped.append(name)
            continue
        body = object_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g]), "body")
        size = np.array(model.geom_size[g], dtype=np.float64)
        if kind == "plane":
            size[:2] = np.where(size[:2] > 0, size[:2], INFINITE_PLANE_HALF_M)
        pos = np.array(model.geom_pos[g], dtype=np.float64)
        quat = np.array(model.geom_quat[g], dtype=np.float64)
        vertices = faces = None
        if kind == "mesh":
            mesh_id = int(model.geom_dataid[g])
            v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
            f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
            local = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float64)
            vertices = local @ quat_to_mat(quat).T + pos
            faces = np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.uint32)
        shapes.append(
            GeomShape(
                name=name,
                body=body,
                kind=kind,
                pos=pos,
                quat_xyzw=wxyz_to_xyzw(quat),
                size=size,
                rgba_u8=geom_rgba(model, g),
                vertices=vertices,
                faces=faces,
            )
        )
    return shapes, skipped


@dataclass(frozen=True)
class TendonPath:
    """A spatial tendon's drawable path: its name, colour (4,) uint8 and width (m)."""

    name: str
    tendon_id: int
    rgba_u8: np.ndarray
    width_m: float


def spatial_tendons(model: mujoco.MjModel) -> list[TendonPath]:
    """The model's spatial tendons (fixed tendons have no path in space)."""
    out: list[TendonPath] = []
    for t in range(model.ntendon):
        adr = int(model.tendon_adr[t])
        num = int(model.tendon_num[t])
        types = model.wrap_type[adr : adr + num]
        if num == 0 or np.all(types == int(mujoco.mjtWrap.mjWRAP_JOINT)):
            continue
        rgba = np.clip(np.round(np.asarray(model.tendon_rgba[t]) * 255.0), 0, 255)
        out.append(
            TendonPath(
                name=object_name(model, mujoco.mjtObj.mjOBJ_TENDON, t, "tendon"),
                tendon_id=t,
                rgba_u8=rgba.astype(np.uint8),
                width_m=float(model.tendon_width[t]),
            )
        )
    return out


@dataclass(frozen=True)
class KinematicsResult:
    """Poses of ``bodies`` and paths of ``tendons`` for a batch of n states.

    ``pos`` (n, B, 3) m and ``quat_xyzw`` (n, B, 4) are world poses of the bodies (in
    the order of the ``body_ids`` passed in). ``tendon_strips[k][i]`` is the list of
    polylines (each (P, 3) m, world frame) of tendon k at state i: a tendon through
    pulleys has one polyline per branch.
    """

    pos: np.ndarray
    quat_xyzw: np.ndarray
    tendon_strips: list[list[list[np.ndarray]]]


def body_poses_and_tendons(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    qpos: np.ndarray,
    body_ids: Sequence[int],
    tendons: Sequence[TendonPath],
) -> KinematicsResult:
    """Forward kinematics of each configuration qpos (n, nq): body world poses, tendon paths.

    ``data`` is scratch space (its qpos is overwritten). A non-finite qpos gives NaN
    poses and no tendon path at that step.
    """
    qpos_all = np.asarray(qpos, dtype=np.float64)
    n = qpos_all.shape[0]
    ids = np.asarray(body_ids, dtype=np.int64)
    pos = np.full((n, len(ids), 3), np.nan)
    quat = np.full((n, len(ids), 4), np.nan)
    strips: list[list[list[np.ndarray]]] = [[] for _ in tendons]
    points = data.wrap_xpos.reshape(-1, 3)
    objs = data.wrap_obj.reshape(-1)
    for i in range(n):
        if not np.all(np.isfinite(qpos_all[i])):
            for k in range(len(tendons)):
                strips[k].append([])
            continue
        data.qpos[:] = qpos_all[i]
        mujoco.mj_kinematics(model, data)
        if tendons:
            mujoco.mj_comPos(model, data)
            mujoco.mj_tendon(model, data)
        pos[i] = data.xpos[ids]
        quat[i] = wxyz_to_xyzw(data.xquat[ids])
        for k, tendon in enumerate(tendons):
            adr = int(data.ten_wrapadr[tendon.tendon_id])
            num = int(data.ten_wrapnum[tendon.tendon_id])
            branches: list[np.ndarray] = []
            current: list[np.ndarray] = []
            for p in range(adr, adr + num):
                if objs[p] == -2:  # pulley: ends one branch
                    if len(current) >= 2:
                        branches.append(np.array(current))
                    current = []
                else:
                    current.append(points[p].copy())
            if len(current) >= 2:
                branches.append(np.array(current))
            strips[k].append(branches)
    return KinematicsResult(pos=pos, quat_xyzw=quat, tendon_strips=strips)


@dataclass(frozen=True)
class PlantFrame:
    """Where a camera must look to see all a plant can reach (world frame, m).

    Attributes:
        center: (3,) the first hinge's anchor (the pivot the links swing about), else the
            first moving body's origin.
        radius_m: distance from ``center`` to the farthest geom extremity of the moving
            bodies at the target state: a pendulum upright, hanging or fallen stays inside.
        view_axis: (3,) unit vector along the first hinge's axis (the swing plane is seen
            face-on looking along it), else -y.
        slider: name of the body of the first slide joint (the plant travels with it: a
            camera follows that body), or None.
    """

    center: np.ndarray
    radius_m: float
    view_axis: np.ndarray
    slider: str | None


def plant_frame(model: mujoco.MjModel, qpos: np.ndarray) -> PlantFrame:
    """The :class:`PlantFrame` of ``model`` at joint positions ``qpos`` (nq,)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    slides = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE]
    moving = sorted({int(model.geom_bodyid[g]) for g in range(model.ngeom)} - {0})
    if hinges:
        center = np.array(data.xanchor[hinges[0]], float)
        axis = np.array(data.xaxis[hinges[0]], float)
    else:
        center = np.array(data.xpos[moving[0]] if moving else np.zeros(3), float)
        axis = np.array([0.0, -1.0, 0.0])
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    reach = 0.1
    for g in range(model.ngeom):
        if int(model.geom_bodyid[g]) in moving and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
            extent = float(model.geom_rbound[g]) if model.geom_rbound[g] > 0 else float(np.max(model.geom_size[g]))
            reach = max(reach, float(np.linalg.norm(data.geom_xpos[g] - center)) + extent)
    slider = (object_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[slides[0]]), "body")
              if slides else None)
    return PlantFrame(center=center, radius_m=reach, view_axis=axis, slider=slider)
