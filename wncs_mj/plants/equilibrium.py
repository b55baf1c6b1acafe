"""The target a plant file does not declare: a holdable rest pose, found rather than assumed,
and the default boxes from the plant's own joint scales.

Equilibrium: a rest pose q (qvel = qacc = 0) is *holdable* when the generalised force
``mj_inverse`` needs there lies in the span of the actuators' generalised forces, i.e. the
unactuated part ``r(q) = f - G lstsq(G, f)`` vanishes (f = qfrc_inverse - qfrc_actuator at
zero control, G (nv, nu) = d qfrc_actuator / d ctrl, measured without ctrl clamping).
qpos0 is tried first; if it is not holdable (many published balance models put the pole a
millimetre off the joint axis), ``scipy.optimize.least_squares`` solves r(q) = 0 from qpos0
within ``qpos0 -+ EQUILIBRIUM_SEARCH_RADIUS`` (rad for hinges, m for slides) intersected
with the joint ranges.

Default scales per state entry (units of the joint: rad / rad/s for hinges, m / m/s for
slides; free and ball joints have no default and must be declared):

=============  ==================  ================  ==========================
entry          initial half-width  divergence bound  stays inside the joint range
=============  ==================  ================  ==========================
hinge angle    0.05 rad            0.5 rad           bound <= room to the range,
slide position 0.05 m              1.0 m             half-width <= room / 4
velocities     0.05                5.0               (no range)
=============  ==================  ================  ==========================

("room" is the distance from the target to the nearer end of a limited joint's range, so
the collection's 3x widened box stays inside it too.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import mujoco
import numpy as np

from wncs_mj.errors import PlantError

__all__ = ["EQUILIBRIUM_SEARCH_RADIUS", "JOINT_DEFAULTS", "DefaultScales", "force_balance",
           "unactuated_residual", "find_equilibrium", "default_scales"]

EQUILIBRIUM_SEARCH_RADIUS = 0.5
"""How far from qpos0 (rad for hinges, m for slides, per joint) the search may go."""

JOINT_DEFAULTS: dict[tuple[str, str], tuple[float, float]] = {
    ("hinge", "pos"): (0.05, 0.5),
    ("slide", "pos"): (0.05, 1.0),
    ("hinge", "vel"): (0.05, 5.0),
    ("slide", "vel"): (0.05, 5.0),
}
"""(joint type, qpos or qvel entry) -> (initial half-width, divergence bound)."""

_ROOM_FRACTION_OF_HALF_WIDTH = 0.25
_HOLD_RTOL = 1e-8
_FD_STEP = 1e-6


def force_balance(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray,
                  qvel: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At ``qpos`` (nq,), ``qvel`` (nv,) (default rest): (needed (nv,), base (nv,), gain (nv, nu)).

    ``needed`` is ``qfrc_inverse`` at qacc = 0 (N or N m per dof); the actuators
    give ``base + gain @ ctrl`` (affine in ctrl, measured with ctrl clamping disabled).
    """
    data.qpos[:] = qpos
    data.qvel[:] = 0.0 if qvel is None else qvel
    data.qacc[:] = 0.0
    data.ctrl[:] = 0.0
    mujoco.mj_inverse(model, data)
    needed = np.array(data.qfrc_inverse)
    saved = int(model.opt.disableflags)
    model.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
    try:
        mujoco.mj_forward(model, data)
        base = np.array(data.qfrc_actuator)
        gain = np.empty((model.nv, model.nu))
        for i in range(model.nu):
            data.ctrl[:] = 0.0
            data.ctrl[i] = 1.0
            mujoco.mj_forward(model, data)
            gain[:, i] = data.qfrc_actuator - base
    finally:
        model.opt.disableflags = saved
        data.ctrl[:] = 0.0
    return needed, base, gain


def unactuated_residual(model: mujoco.MjModel, data: mujoco.MjData,
                        qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r (nv,), ctrl (nu,)): the force no command can give at rest at ``qpos``, and the
    least-squares force command for the rest."""
    needed, base, gain = force_balance(model, data, qpos)
    ctrl, *_ = np.linalg.lstsq(gain, needed - base, rcond=None)
    return needed - base - gain @ ctrl, ctrl


def _holdable(r: np.ndarray, needed_scale: float) -> bool:
    return float(np.abs(r).max(initial=0.0)) <= _HOLD_RTOL * max(1.0, needed_scale)


def _joint_types(model: mujoco.MjModel) -> list[str]:
    names = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
             int(mujoco.mjtJoint.mjJNT_BALL): "ball", int(mujoco.mjtJoint.mjJNT_FREE): "free"}
    return [names[int(t)] for t in model.jnt_type]


def find_equilibrium(m: mujoco.MjModel, where: str, side_car_name: str) -> tuple[np.ndarray, bool]:
    """(qpos (nq,), found): qpos0 if holdable at rest (found False), else the solution of
    r(q) = 0 nearest qpos0 that least squares reaches within the search box (found True).

    Args:
        m: the plant's model.
        where: the plant as error messages name it (``plant 'NAME' (FILE)``).
        side_car_name: the file name of the plant's side-car spec (the messages' way out).

    Raises:
        PlantError: nothing holdable within the radius (or the model has free/ball joints
            and qpos0 is not holdable), naming the radius and the two ways out.
    """
    d = mujoco.MjData(m)
    q0 = np.array(m.qpos0, dtype=np.float64)
    needed0 = force_balance(m, d, q0)[0]
    r0, _ = unactuated_residual(m, d, q0)
    scale = float(np.abs(needed0).max(initial=0.0))
    if _holdable(r0, scale):
        return q0, False
    ways_out = (f"declare target_state in <custom>, or in a side-car "
                f"{side_car_name} (or --plant-spec PATH)")
    types = _joint_types(m)
    if any(t in ("free", "ball") for t in types) or m.nq != m.nv:
        raise PlantError(f"{where}: the rest pose qpos0 cannot be held (unactuated "
                         f"force {np.round(r0, 6).tolist()}) and free/ball joints are not "
                         f"searched: {ways_out}")
    lo = q0 - EQUILIBRIUM_SEARCH_RADIUS
    hi = q0 + EQUILIBRIUM_SEARCH_RADIUS
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            a = int(m.jnt_qposadr[j])
            lo[a] = max(lo[a], float(m.jnt_range[j, 0]))
            hi[a] = min(hi[a], float(m.jnt_range[j, 1]))
    start = np.clip(q0, lo, hi)

    def residual(q: np.ndarray) -> np.ndarray:
        return unactuated_residual(m, d, q)[0]

    def jacobian(q: np.ndarray) -> np.ndarray:
        # Centred differences; columns at rounding level are zeroed so that coordinates
        # the residual does not depend on (an actuated cart's position) stay at qpos0.
        jac = np.empty((m.nv, m.nq))
        for k in range(m.nq):
            e = np.zeros(m.nq)
            e[k] = _FD_STEP
            jac[:, k] = (residual(q + e) - residual(q - e)) / (2 * _FD_STEP)
        tiny = np.abs(jac).max(axis=0) <= 1e-9 * max(1.0, float(np.abs(jac).max(initial=0.0)))
        jac[:, tiny] = 0.0
        return jac

    from scipy.optimize import least_squares  # here: importing it costs ~1 s (wncs plants)

    sol = least_squares(residual, start, bounds=(lo, hi), method="trf", jac=jacobian,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    q = np.asarray(sol.x, dtype=np.float64)
    r, _ = unactuated_residual(m, d, q)
    if not _holdable(r, max(scale, float(np.abs(force_balance(m, d, q)[0]).max(initial=0.0)))):
        raise PlantError(
            f"{where}: the rest pose qpos0 cannot be held (unactuated force "
            f"{np.round(r0, 6).tolist()}) and no holdable rest pose lies within "
            f"{EQUILIBRIUM_SEARCH_RADIUS} (rad or m per joint) of it inside the joint ranges "
            f"(the closest tried leaves {np.round(r, 6).tolist()}): {ways_out}")
    return q, True


@dataclass(frozen=True)
class DefaultScales:
    """Per state entry (D,): the default initial half-width and divergence bound."""

    initial_half_width: np.ndarray
    divergence_bound: np.ndarray


def default_scales(m: mujoco.MjModel, target_state: np.ndarray, state_names: Sequence[str],
                   state_src: np.ndarray, undeclared: Sequence[str], where: str,
                   side_car_name: str) -> DefaultScales:
    """The per-joint-type defaults (module docstring) for a plant's target.

    Args:
        m: the plant's model.
        target_state: x0 (D,).
        state_names: the D state names.
        state_src: (D,) int, each state entry's index into concat(qpos, qvel).
        undeclared: the keys of the boxes and bound the plant leaves to these defaults.
        where: the plant as error messages name it; side_car_name: its side-car's file name.

    Raises:
        PlantError: a free or ball joint while a box, bound or tolerance is undeclared; a
            target on or beyond the end of a limited joint's range.
    """
    types = _joint_types(m)
    needs = list(undeclared)
    odd = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
           for j, t in enumerate(types) if t in ("free", "ball")]
    D = len(state_names)
    hw = np.zeros(D)
    bound = np.zeros(D)
    if odd:
        if needs:
            raise PlantError(f"{where}: free/ball joints {odd} have no default scale "
                             f"for {', '.join(needs)}: declare them in <custom> or in a "
                             f"side-car {side_car_name}")
        return DefaultScales(hw, np.ones(D))
    for j, t in enumerate(types):
        qadr, vadr = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        i_pos = int(np.flatnonzero(state_src == qadr)[0])
        i_vel = int(np.flatnonzero(state_src == m.nq + vadr)[0])
        hw[i_pos], bound[i_pos] = JOINT_DEFAULTS[(t, "pos")]
        hw[i_vel], bound[i_vel] = JOINT_DEFAULTS[(t, "vel")]
        if m.jnt_limited[j]:
            target = float(target_state[i_pos])
            room = min(target - float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1]) - target)
            if room <= 0:
                name = state_names[i_pos]
                raise PlantError(f"{where}: target {name} = {target} is not inside the "
                                 f"joint range {m.jnt_range[j].tolist()}: declare a target "
                                 f"inside it")
            bound[i_pos] = min(bound[i_pos], room)
            hw[i_pos] = min(hw[i_pos], _ROOM_FRACTION_OF_HALF_WIDTH * room)
    return DefaultScales(hw, bound)
