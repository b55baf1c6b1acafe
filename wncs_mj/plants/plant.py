"""The :class:`Plant`: one MJCF file plus what the controller needs that MJCF cannot say.

A plant is read from an MJCF file. The file may declare, in ``<custom>``:

========================  ==============  =====================================================
name                      kind / length   meaning (default when undeclared)
========================  ==============  =====================================================
``transmission``          text            h(u): ``identity``, ``tanh`` or ``cubic``
                                          (default ``identity``)
``control_period_s``      numeric, 1      one control step, a whole multiple of the MJCF
                                          ``timestep`` (default 0.02 s)
``target_state``          numeric, D      x0 (default: qpos0 at rest if the actuators can hold
                                          it, else the nearest holdable rest pose, found by
                                          :func:`~wncs_mj.plants.equilibrium.find_equilibrium`)
``state_weights``         numeric, D/D*D  Q, diagonal or full row-major (default
                                          diag(1 / divergence_bound^2): every entry's bound
                                          costs 1)
``control_weights``       numeric, D'/D'^2  R (default diag(1 / half-width of [control_low,
                                          control_high])^2: a full-range command costs 1)
``control_low/high``      numeric, D'     admissible u before h (default: the actuator's
                                          ctrlrange if limited, else [-1, 1])
``initial_state_low/high`` numeric, D     evaluation's initial-state box, absolute (default
                                          x0 -+ the per-joint-type half-width)
``divergence_bound``      numeric, D      |x - x0| > bound in any entry => diverged
                                          (default: per joint type)
``settle_tolerance``      numeric, D      used by :meth:`Plant.is_stabilised` (default 0.4 x
                                          the half-widths of the initial-state box, raised
                                          to the plant noise's floor:
                                          :meth:`Plant.settle_tolerance_at`)
========================  ==============  =====================================================

Per-joint-type defaults (hinge in rad, slide in m, kept inside the joint ranges; free and
ball joints must declare them): :mod:`wncs_mj.plants.equilibrium`. Every key may also come
from a side-car spec (:mod:`wncs_mj.plants.spec`); ``<custom>`` wins where both declare it.

State x (length D = nq + nv) is, per joint in MJCF order, its qpos entries then its qvel
entries: the pendulum is [theta1, dtheta1, theta2, dtheta2], the cartpole
[x, dx, theta, dtheta]. Names are the joint name for qpos and ``d`` + joint name for qvel
(``name[i]`` for joints with several entries). Actuator activations (if any) are not
part of x and start at zero in every rollout.

Plant noise is not part of the plant: the closed loop adds it.
"""

from __future__ import annotations

import hashlib
import os
import threading
import weakref
from pathlib import Path
from typing import Any

import mujoco
import mujoco.rollout
import numpy as np

from wncs_mj.errors import ConfigError, NotStabilisableError, PlantError
from wncs_mj.plants.equilibrium import default_scales, find_equilibrium, force_balance
from wncs_mj.plants.spec import (SPEC_KEYS, custom_numeric, custom_text, identity_sha256, load_side_car,
                                side_car_path)
from wncs_mj.plants.transmissions import TRANSMISSIONS, Transmission

__all__ = ["Plant", "force_command", "DEFAULT_CONTROL_PERIOD_S", "SETTLE_TOLERANCE_OF_HALF_WIDTH",
           "SETTLE_FRACTION", "SETTLE_NOISE_SIGMAS"]

DEFAULT_CONTROL_PERIOD_S = 0.02
SETTLE_TOLERANCE_OF_HALF_WIDTH = 0.4
"""Default settle tolerance as a fraction of the initial-state box half-widths."""
SETTLE_FRACTION = 0.1
"""Fraction of the final steps over which :meth:`Plant.is_stabilised` checks settling."""
SETTLE_MAX_PERIOD = 10_000
"""The longest delivery period (steps) :meth:`Plant.settle_noise_floor` models; a link
that delivers less often is taken at this period."""

SETTLE_NOISE_SIGMAS = 5.0
"""An undeclared settle tolerance is at least this many stationary standard deviations of
the oracle's linearised closed loop under the plant noise (:meth:`Plant.settle_tolerance_at`):
the settle window's maximum over ~100 steps x D entries of a stationary Gaussian stays
inside 5 sigma with probability > 0.999 (per-sample exceedance 5.7e-7)."""

# Cap on (batch x physics steps x state size) floats held by one mujoco.rollout call.
_MAX_ROLLOUT_FLOATS = 20_000_000

_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
# Plant.step batches with fewer physics steps (N x n_substeps) than this run in the calling
# thread: in the closed loop the pool's other core has been idle since the last step and
# comes back slow, and the pool's one chunk a thread waits for it (measured on 2 cores,
# 100 x 1 RK4 steps on the cubic pendulum: 0.83 ms inline against 0.98 ms on the pool
# after 1 ms idle, 0.73 ms back to back; bench/evaluate.py --idle-core, README Benchmarks,
# "Seventh pass", which also says why smaller chunks were not taken).
_INLINE_STEP_MAX = 1000


def force_command(plant: "Plant", u: np.ndarray) -> np.ndarray:
    """The motor command MuJoCo receives for controller output ``u``: h(clip(u)).

    This is the one place the transmission is applied: :meth:`Plant.rollout`,
    :meth:`Plant.step` and the dm-control task's ``before_step`` all call it.
    ``u`` is first clipped to ``[plant.control_low, plant.control_high]`` (the actuator
    cannot exceed its admissible range; for the cubic this also keeps h bounded).

    Args:
        plant: the plant.
        u: (..., D') controller output, before h.

    Returns:
        (..., D') float64 force command (ctrl), in the actuator's units.
    """
    u = np.asarray(u, dtype=np.float64)
    return plant.transmission.apply(np.clip(u, plant.control_low, plant.control_high))


_COLUMN_COST_MIN_ROWS = 200
"""Batches of at least this many states take :meth:`Plant.stage_cost`'s column-wise path."""


def _diagonal_quadratic(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(...,) sum over i = 0 .. n-1, in that order, of (v_i w_i) v_i for v (..., n) and
    weights w (n,): ``np.einsum("...i,ij,...j->...", v, np.diag(w), v)`` for w >= 0 (the
    order it adds the products in; :meth:`Plant.stage_cost`)."""
    out = v[..., 0] * w[0]
    out *= v[..., 0]
    for i in range(1, w.shape[0]):
        term = v[..., i] * w[i]
        term *= v[..., i]
        out += term
    return out


def _usable_cores() -> int:
    """CPU cores this process may run on (affinity-aware), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class _StepBuffers:
    """Preallocated arrays of :meth:`Plant.step` for one batch size N."""

    def __init__(self, plant: "Plant", n: int) -> None:
        m, k = plant.model, plant.n_substeps
        self.init = np.tile(plant._template, (n, 1))
        self.control = np.zeros((n, k, m.nu))
        self.state = np.empty((n, k, plant._template.size))
        self.sensordata = np.empty((n, k, m.nsensordata))
        self.models = [m] * n

def _same_numeric(a: np.ndarray, b: np.ndarray) -> bool:
    """Two declarations of one numeric key mean the same: equal, or a weight's diagonal
    (n,) and the full (n * n,) matrix it stands for."""
    if a.shape == b.shape:
        return bool(np.all(a == b))
    small, big = (a, b) if a.size < b.size else (b, a)
    return small.size ** 2 == big.size and bool(np.all(np.diag(small) == big.reshape(small.size, small.size)))


_NAME_ATTRIBUTES: frozenset[str] = frozenset((
    "name", "class", "childclass", "model", "file", "prefix", "type", "joint", "joint1", "joint2", "body",
    "body1", "body2", "site", "geom", "geom1", "geom2", "tendon", "actuator", "mesh", "material", "texture",
    "hfield", "target", "objname", "objtype", "content_type"))
"""MJCF attributes that hold names or words, not numbers (left out of the NaN check)."""


def refuse_nan_attributes(path: Path) -> None:
    """Refuse an MJCF attribute holding NaN (``mass="nan"``): MuJoCo reads it as unset and
    compiles its default with only a warning, so the model is not the one written. A file
    the XML parser cannot read is left to MuJoCo's own message."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return
    for el in root.iter():
        for attr, value in el.attrib.items():
            if attr in _NAME_ATTRIBUTES:  # a body may be named "nan"
                continue
            if any(tok.lower().lstrip("+-") == "nan" for tok in value.split()):
                name = el.attrib.get("name")
                where = f"<{el.tag}{f' name={name!r}' if name else ''}>"
                raise PlantError(f"MJCF {str(path)!r}: {where} has {attr}={value!r}: declare finite numbers "
                                 "(MuJoCo reads NaN as unset and would use its default)")


def _load_model(path: Path) -> mujoco.MjModel:
    """The MjModel of the MJCF at ``path``, with auto-reset off (a diverging simulation runs to
    inf/nan, so :meth:`Plant.is_diverged` sees it instead of a silent reset to qpos0).

    Raises:
        PlantError: no such file, MuJoCo cannot load it, or it has no actuators.
    """
    if path.is_dir():
        raise PlantError(f"plant file {str(path)!r} is a folder: give a registered name or the path "
                         f"of an MJCF file")
    if not path.is_file():
        raise PlantError(f"plant file {str(path)!r} does not exist: give a registered "
                         f"name or the path of an MJCF file")
    refuse_nan_attributes(path)
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line message
        first = " ".join(str(exc).split())
        raise PlantError(f"cannot load MJCF {str(path)!r}: {first}: give a valid MJCF "
                         f"file") from None
    if model.nu == 0:
        raise PlantError(f"MJCF {str(path)!r} has no actuators: give a model with at "
                         f"least one <actuator>")
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    return model


class Plant:
    """A MuJoCo plant with its transmission, target, weights, ranges and batched rollouts.

    Construct with :func:`wncs_mj.plants.load_plant`. All array attributes are float64
    numpy arrays; see ``docs/interfaces.md`` for the contract.

    Identity: ``file_sha256`` is the sha256 of the MJCF bytes when no side-car spec sets
    a key training reads (so the shipped plants keep their hash), else
    :func:`~wncs_mj.plants.spec.identity_sha256` of the MJCF and those keys: datasets,
    checkpoints and recordings that carry it refuse a plant whose file or training keys
    changed (evaluation-only keys such as ``settle_tolerance`` keep it). ``provenance`` maps every key of
    :data:`~wncs_mj.plants.spec.SPEC_KEYS` to ``declared`` (``<custom>``), ``side-car``,
    ``default`` or ``found`` (the equilibrium search).
    """

    def __init__(self, xml_path: str | os.PathLike[str], name: str | None = None,
                 nthread: int | None = None,
                 spec: str | os.PathLike[str] | None = None) -> None:
        path = Path(xml_path)
        model = _load_model(path)
        self.xml_path: Path = path.resolve()
        self.mjcf_sha256: str = hashlib.sha256(path.read_bytes()).hexdigest()
        self.model: mujoco.MjModel = model
        self.name: str = name if name is not None else path.stem
        self._where = f"plant {self.name!r} ({path.name})"
        self._check_model_numbers()
        self._read_side_car(path, spec)
        self.provenance: dict[str, str] = {}
        self.equilibrium_distance: float = 0.0

        self._build_state_maps()
        self.control_names: tuple[str, ...] = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator{i}"
            for i in range(model.nu))
        self.state_dim: int = len(self.state_names)
        self.control_dim: int = int(model.nu)

        # Spec resolution: each key declared (<custom>, side-car) or its default, in this
        # order (a later default reads an earlier key: weights read the bounds and limits).
        self._resolve_transmission()
        self._resolve_control_period()
        self._resolve_control_limits()
        self._resolve_target()
        self._resolve_state_boxes()
        self._resolve_weights()
        # Runtime: the batched rollout machinery, then the control that holds the target.
        self._init_rollout(nthread)
        self.holding_control: np.ndarray = self._solve_holding_control()

    # ------------------------------------------------------------------ construction steps
    _FINITE_FIELDS: tuple[tuple[str, "mujoco.mjtObj", str], ...] = (
        ("body_mass", mujoco.mjtObj.mjOBJ_BODY, "mass"),
        ("body_inertia", mujoco.mjtObj.mjOBJ_BODY, "inertia"),
        ("body_pos", mujoco.mjtObj.mjOBJ_BODY, "pos"),
        ("body_ipos", mujoco.mjtObj.mjOBJ_BODY, "inertial pos"),
        ("jnt_stiffness", mujoco.mjtObj.mjOBJ_JOINT, "stiffness"),
        ("jnt_range", mujoco.mjtObj.mjOBJ_JOINT, "range"),
        ("qpos0", mujoco.mjtObj.mjOBJ_JOINT, "qpos0"),
        ("dof_damping", mujoco.mjtObj.mjOBJ_DOF, "damping"),
        ("dof_armature", mujoco.mjtObj.mjOBJ_DOF, "armature"),
        ("dof_frictionloss", mujoco.mjtObj.mjOBJ_DOF, "frictionloss"),
        ("geom_size", mujoco.mjtObj.mjOBJ_GEOM, "size"),
        ("geom_pos", mujoco.mjtObj.mjOBJ_GEOM, "pos"),
        ("actuator_gear", mujoco.mjtObj.mjOBJ_ACTUATOR, "gear"),
        ("actuator_ctrlrange", mujoco.mjtObj.mjOBJ_ACTUATOR, "ctrlrange"),
        ("actuator_gainprm", mujoco.mjtObj.mjOBJ_ACTUATOR, "gainprm"),
        ("actuator_biasprm", mujoco.mjtObj.mjOBJ_ACTUATOR, "biasprm"),
    )
    """MjModel arrays whose every entry must be finite: MuJoCo compiles ``mass="nan"`` (or an
    infinite gear) with at most a warning, and the simulation is NaN from its first step."""

    def _check_model_numbers(self) -> None:
        """Refuse a model with a non-finite or non-positive timestep, or a non-finite entry in
        :attr:`_FINITE_FIELDS`, naming the element, the attribute and the value."""
        model = self.model
        ts = float(model.opt.timestep)
        if not (np.isfinite(ts) and ts > 0):
            raise PlantError(f"{self._where}: <option timestep=\"{ts:g}\">: declare a finite timestep > 0 s "
                             "(MuJoCo's default is 0.002)")
        if not np.all(np.isfinite(model.opt.gravity)):
            raise PlantError(f"{self._where}: <option gravity> {model.opt.gravity.tolist()}: declare finite values")
        for field, obj, attr in self._FINITE_FIELDS:
            values = np.asarray(getattr(model, field), dtype=np.float64)
            bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1) if values.size else np.zeros(0, bool)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                if obj == mujoco.mjtObj.mjOBJ_DOF:  # a dof is named by its joint
                    obj, idx = mujoco.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[i])
                else:
                    idx = i
                kind = str(obj).split("mjOBJ_")[-1].lower()
                if field == "qpos0":  # qpos entries: name the joint that owns the coordinate
                    idx = int(np.searchsorted(model.jnt_qposadr, i, side="right") - 1)
                name = mujoco.mj_id2name(model, obj, idx) or f"#{idx}"
                raise PlantError(f"{self._where}: {kind} {name!r} has {attr} {values[i].tolist()}: declare "
                                 "finite numbers (MuJoCo compiles NaN and Inf with at most a warning)")

    def _read_side_car(self, path: Path, spec: str | os.PathLike[str] | None) -> None:
        """Load the side-car spec of ``path`` (or ``spec``), refuse a key ``<custom>`` declares
        with another value, and set the spec attributes and the identity ``file_sha256``."""
        model = self.model
        side_car = load_side_car(path, spec)
        both: list[str] = []
        if side_car is not None:
            differ = []
            for k, v in side_car.values.items():
                mine = custom_text(model, k) if k == "transmission" else custom_numeric(model, k)
                if mine is None:
                    continue
                both.append(k)
                same = mine.strip() == v if k == "transmission" else _same_numeric(mine, v)
                if not same:
                    differ.append(k)
            if differ:
                raise PlantError(f"{self._where}: side-car {side_car.path.name} sets {', '.join(differ)}, which "
                                 f"<custom> in {path.name} declares with another value (the <custom> one would "
                                 f"be used): accepted is each key in one place: remove it from the side-car")
        self._side_car = side_car
        self.spec_path: Path | None = side_car.path if side_car else None
        self.spec: dict[str, Any] | None = dict(side_car.spec) if side_car else None
        self.spec_sha256: str | None = side_car.sha256 if side_car else None
        # keys <custom> declares with the same value change nothing, so not the identity either
        self.applied_spec: dict[str, Any] = {k: v for k, v in (self.spec or {}).items() if k not in both}
        self.file_sha256: str = identity_sha256(self.mjcf_sha256, self.applied_spec)

    def _resolve_transmission(self) -> None:
        """``transmission``: declared, side-car, else identity."""
        tname, source = custom_text(self.model, "transmission"), "declared"
        side_car = self._side_car
        if tname is None and side_car is not None and "transmission" in side_car.values:
            tname, source = side_car.values["transmission"], "side-car"
        if tname is None:
            tname, source = "identity", "default"
        tname = tname.strip()
        if tname not in TRANSMISSIONS:
            raise PlantError(f"{self._where}: unknown transmission {tname!r}: use one of "
                             f"{', '.join(sorted(TRANSMISSIONS))}")
        self.transmission: Transmission = TRANSMISSIONS[tname]
        self.provenance["transmission"] = source

    def _resolve_control_period(self) -> None:
        """``control_period_s`` (a whole multiple of the timestep) and ``n_substeps``."""
        model = self.model
        period = self._declared("control_period_s", 1)
        self.control_period_s: float = float(period[0]) if period is not None \
            else DEFAULT_CONTROL_PERIOD_S
        ratio = self.control_period_s / model.opt.timestep
        if not np.isfinite(ratio) or ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise PlantError(f"{self._where}: control_period_s {self.control_period_s} is not a "
                             f"whole multiple of the timestep {model.opt.timestep}: declare "
                             f"k * timestep, k >= 1")
        self.n_substeps: int = int(round(ratio))

    def _resolve_control_limits(self) -> None:
        """``control_low/high`` (within ctrlrange) and the monotone limits inside them."""
        model, Du = self.model, self.control_dim
        lo, hi = self._declared("control_low", Du), self._declared("control_high", Du)
        limited = np.asarray(model.actuator_ctrllimited, dtype=bool)
        rng_lo = np.where(limited, model.actuator_ctrlrange[:, 0], -1.0)
        rng_hi = np.where(limited, model.actuator_ctrlrange[:, 1], 1.0)
        self.control_low: np.ndarray = lo if lo is not None else rng_lo.astype(np.float64)
        self.control_high: np.ndarray = hi if hi is not None else rng_hi.astype(np.float64)
        beyond = [f"{self.control_names[i]} [{self.control_low[i]:g}, {self.control_high[i]:g}] "
                  f"beyond ctrlrange [{rng_lo[i]:g}, {rng_hi[i]:g}]"
                  for i in range(Du) if limited[i] and (self.control_low[i] < rng_lo[i] - 1e-12
                                                        or self.control_high[i] > rng_hi[i] + 1e-12)]
        if beyond:
            raise PlantError(f"{self._where}: declared control range {'; '.join(beyond)} (MuJoCo clamps "
                             f"to ctrlrange, so u beyond it acts as the limit): accepted is a range within "
                             f"ctrlrange, or widen ctrlrange in the MJCF")
        if np.any(self.control_low >= self.control_high):
            raise PlantError(f"{self._where}: control_low {self.control_low.tolist()} is not "
                             f"below control_high {self.control_high.tolist()} in every entry: "
                             f"declare limits with low < high")
        self.monotone_control_low: np.ndarray = np.maximum(self.control_low,
                                                           self.transmission.monotone_low)
        self.monotone_control_high: np.ndarray = np.minimum(self.control_high,
                                                            self.transmission.monotone_high)

    def _resolve_target(self) -> None:
        """``target_state``: declared, else qpos0 at rest if holdable, else the nearest holdable pose."""
        model = self.model
        tgt = self._declared("target_state", self.state_dim)
        if tgt is None:
            qpos, found = find_equilibrium(model, self._where, side_car_path(self.xml_path).name)
            tgt = self.state_from_qpos_qvel(qpos, np.zeros(model.nv))
            self.provenance["target_state"] = "found" if found else "default"
            self.equilibrium_distance = float(np.linalg.norm(qpos - model.qpos0))
        self.target_state: np.ndarray = tgt

    def _resolve_state_boxes(self) -> None:
        """Initial-state box, divergence bound, settle tolerance: declared, or per joint type."""
        D = self.state_dim
        lo, hi = self._declared("initial_state_low", D), self._declared("initial_state_high", D)
        bound = self._declared("divergence_bound", D)
        undeclared = tuple(k for k in ("initial_state_low", "initial_state_high", "divergence_bound")
                           if self.provenance.get(k) == "default")
        scales = default_scales(self.model, self.target_state, self.state_names, self._src, undeclared,
                                self._where, side_car_path(self.xml_path).name)
        self.initial_state_low: np.ndarray = lo if lo is not None \
            else self.target_state - scales.initial_half_width
        self.initial_state_high: np.ndarray = hi if hi is not None \
            else self.target_state + scales.initial_half_width
        if np.any(self.initial_state_low > self.initial_state_high):
            raise PlantError(f"{self._where}: initial_state_low {self.initial_state_low.tolist()} "
                             f"exceeds initial_state_high {self.initial_state_high.tolist()}: "
                             f"declare low <= high in every entry")
        self.divergence_bound: np.ndarray = bound if bound is not None \
            else scales.divergence_bound
        if np.any(self.divergence_bound <= 0):
            raise PlantError(f"{self._where}: divergence_bound {self.divergence_bound.tolist()} "
                             f"is not positive in every entry: declare bounds > 0")
        reach = np.maximum(np.abs(self.initial_state_low - self.target_state),
                           np.abs(self.initial_state_high - self.target_state))
        inside = np.flatnonzero(reach >= self.divergence_bound)
        if inside.size:
            names = ", ".join(f"{self.state_names[i]} (box reaches {reach[i]:g}, bound {self.divergence_bound[i]:g})"
                              for i in inside)
            raise PlantError(f"{self._where}: divergence_bound lies inside the initial-state box at {names}: a "
                             "simulation could start diverged: widen divergence_bound beyond the box's reach "
                             "from target_state in every entry, or narrow initial_state_low/high")
        tol = self._declared("settle_tolerance", D)
        self.settle_tolerance: np.ndarray = tol if tol is not None else \
            SETTLE_TOLERANCE_OF_HALF_WIDTH * 0.5 * (self.initial_state_high
                                                    - self.initial_state_low)
        if np.any(self.settle_tolerance < 0):
            raise PlantError(f"{self._where}: settle_tolerance {self.settle_tolerance.tolist()} "
                             f"is negative: declare tolerances >= 0")
        self._settle_at: dict[tuple[float, float], np.ndarray] = {}
        self._rows_cache: tuple[int, np.ndarray, np.ndarray] | None = None  # _per_row's last n
        self._diagonals_cache: tuple[tuple[bytes, bytes], tuple[np.ndarray, np.ndarray] | None] | None = None

    def _resolve_weights(self) -> None:
        """Weights: declared, else each entry's bound (state) or half ctrlrange (control) costs 1."""
        self.state_weights: np.ndarray = self._weights(
            "state_weights", self.state_dim, np.diag(1.0 / self.divergence_bound ** 2))
        half_range = 0.5 * (self.control_high - self.control_low)
        self.control_weights: np.ndarray = self._weights(
            "control_weights", self.control_dim, np.diag(1.0 / half_range ** 2))

    def _init_rollout(self, nthread: int | None) -> None:
        """Batched rollout machinery (one MjData per thread, persistent thread pool)."""
        model = self.model
        self.nthread: int = int(nthread) if nthread is not None else _usable_cores()
        if self.nthread < 1:
            raise ConfigError(f"nthread {nthread} is not accepted: accepted an integer >= 1")
        self._lock = threading.Lock()
        self._rollout: mujoco.rollout.Rollout | None = None
        self._datas: list[mujoco.MjData] = []
        self._template = np.zeros(mujoco.mj_stateSize(model, _FULLPHYSICS))
        d = mujoco.MjData(model)
        mujoco.mj_getState(model, d, self._template, _FULLPHYSICS)
        self._template[0] = 0.0
        self._qpos_off = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        self._qvel_off = self._qpos_off + model.nq
        # x[i] = full_physics_state[_state_cols[i]] (qvel follows qpos in the state vector).
        self._state_cols = self._qpos_off + self._src
        self._step_buffers: dict[int, _StepBuffers] = {}
        self._inline: mujoco.rollout.Rollout | None = None  # nthread=0: the calling thread
        self._inline_datas: list[mujoco.MjData] = []

    # ------------------------------------------------------------------ parsing helpers
    def _raw(self, name: str) -> np.ndarray | None:
        """The value of ``name``: ``<custom>`` first, then the side-car; records provenance."""
        value = custom_numeric(self.model, name)
        if value is not None:
            self.provenance[name] = "declared"
            return value
        if self._side_car is not None and name in self._side_car.values:
            self.provenance[name] = "side-car"
            return np.array(self._side_car.values[name], dtype=np.float64)
        self.provenance[name] = "default"
        return None

    def _source_text(self, name: str) -> str:
        where = {"declared": f"<numeric name={name!r}>",
                 "side-car": f"side-car {name!r} ({self.spec_path})"}
        return where.get(self.provenance.get(name, ""), name)

    def _declared(self, name: str, length: int) -> np.ndarray | None:
        value = self._raw(name)
        if value is None:
            return None
        if value.shape != (length,):
            raise PlantError(f"{self._where}: {self._source_text(name)} has {value.size} values: "
                             f"declare {length}")
        if not np.all(np.isfinite(value)):
            raise PlantError(f"{self._where}: {self._source_text(name)} has non-finite values "
                             f"{value.tolist()}: declare finite numbers")
        return value

    def _weights(self, name: str, n: int, default: np.ndarray) -> np.ndarray:
        value = self._raw(name)
        if value is None:
            return default
        if value.size == n:
            w = np.diag(value)
        elif value.size == n * n:
            w = value.reshape(n, n)
        else:
            raise PlantError(f"{self._where}: {self._source_text(name)} has {value.size} values: "
                             f"declare {n} (diagonal) or {n * n} (full matrix)")
        if not np.all(np.isfinite(w)) or not np.allclose(w, w.T):
            raise PlantError(f"{self._where}: {name} {value.tolist()} is not a finite symmetric "
                             f"matrix: declare a symmetric one")
        eig = np.linalg.eigvalsh(w)
        if name == "control_weights" and eig.min() <= 0:
            raise PlantError(f"{self._where}: control_weights have eigenvalues "
                             f"{eig.tolist()}: declare a positive definite matrix")
        if eig.min() < -1e-12:
            raise PlantError(f"{self._where}: {name} have eigenvalues {eig.tolist()}: declare a "
                             f"positive semi-definite matrix")
        return w

    def describe(self) -> dict[str, Any]:
        """Every derived quantity and where it came from, JSON-ready.

        ``spec`` holds the keys of ``<custom>`` (a valid side-car as it stands);
        ``provenance`` maps each to ``declared``, ``side-car``, ``default`` or ``found``.
        Weights are full row-major matrices.
        """
        m = self.model
        integrator = mujoco.mjtIntegrator(int(m.opt.integrator)).name.removeprefix("mjINT_")
        return {
            "plant": self.name,
            "file": str(self.xml_path),
            "file_sha256": self.file_sha256,
            "mjcf_sha256": self.mjcf_sha256,
            "spec_file": str(self.spec_path) if self.spec_path else None,
            "spec_sha256": self.spec_sha256,
            "spec": {
                "transmission": self.transmission.name,
                "control_period_s": self.control_period_s,
                "target_state": self.target_state.tolist(),
                "state_weights": self.state_weights.ravel().tolist(),
                "control_weights": self.control_weights.ravel().tolist(),
                "control_low": self.control_low.tolist(),
                "control_high": self.control_high.tolist(),
                "initial_state_low": self.initial_state_low.tolist(),
                "initial_state_high": self.initial_state_high.tolist(),
                "divergence_bound": self.divergence_bound.tolist(),
                "settle_tolerance": self.settle_tolerance.tolist(),
            },
            "provenance": {k: self.provenance[k] for k in SPEC_KEYS},
            "holding_control": self.holding_control.tolist(),
            "equilibrium_distance": self.equilibrium_distance,
            "monotone_control_low": self.monotone_control_low.tolist(),
            "monotone_control_high": self.monotone_control_high.tolist(),
            "timestep_s": float(m.opt.timestep),
            "integrator": integrator,
            "n_substeps": self.n_substeps,
            "state_names": list(self.state_names),
            "control_names": list(self.control_names),
        }

    def _build_state_maps(self) -> None:
        m = self.model
        names: list[str] = []
        src: list[int] = []  # index into concat(qpos, qvel)
        for j in range(m.njnt):
            jname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
            qadr, vadr = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
            nq_j = int(m.jnt_qposadr[j + 1]) - qadr if j + 1 < m.njnt else m.nq - qadr
            nv_j = int(m.jnt_dofadr[j + 1]) - vadr if j + 1 < m.njnt else m.nv - vadr
            for i in range(nq_j):
                names.append(jname if nq_j == 1 else f"{jname}[{i}]")
                src.append(qadr + i)
            for i in range(nv_j):
                names.append(f"d{jname}" if nv_j == 1 else f"d{jname}[{i}]")
                src.append(m.nq + vadr + i)
        self.state_names: tuple[str, ...] = tuple(names)
        self.state_index: dict[str, int] = {n: i for i, n in enumerate(names)}
        self._src = np.array(src, dtype=np.intp)
        self._qpos_slots = np.array([i for i, s in enumerate(src) if s < m.nq], dtype=np.intp)
        self._qvel_slots = np.array([i for i, s in enumerate(src) if s >= m.nq], dtype=np.intp)
        # x[qpos_slots] = qpos[qpos_of_slot] etc.
        self._qpos_of_slot = self._src[self._qpos_slots]
        self._qvel_of_slot = self._src[self._qvel_slots] - m.nq

    # ------------------------------------------------------------------ state <-> MuJoCo
    def state_from_qpos_qvel(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """x from MuJoCo's qpos (..., nq) and qvel (..., nv) -> (..., D)."""
        return np.concatenate([np.asarray(qpos, float), np.asarray(qvel, float)], axis=-1)[
            ..., self._src]

    def qpos_qvel_from_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos (..., nq), qvel (..., nv)) from x (..., D)."""
        x = np.asarray(x, dtype=np.float64)
        qpos = np.empty(x.shape[:-1] + (self.model.nq,))
        qvel = np.empty(x.shape[:-1] + (self.model.nv,))
        qpos[..., self._qpos_of_slot] = x[..., self._qpos_slots]
        qvel[..., self._qvel_of_slot] = x[..., self._qvel_slots]
        return qpos, qvel

    def tangent_indices(self) -> np.ndarray:
        """(D,) index of each state entry in MuJoCo's tangent vector (dq (nv), dqvel (nv)),
        the order of ``mjd_transitionFD``'s matrices.

        Raises:
            PlantError: a joint's qpos is not its dofs (ball or free joints: nq != nv).
        """
        if self.model.nq != self.model.nv:
            raise PlantError(f"{self._where}: nq = {self.model.nq} != nv = {self.model.nv} (ball or free "
                             f"joints); accepted only hinge and slide joints here")
        return self._src.astype(np.int64)  # nq == nv: qpos index i is dof i

    def read_state(self, data: mujoco.MjData) -> np.ndarray:
        """x (D,) of an MjData of this plant's model."""
        return self.state_from_qpos_qvel(data.qpos, data.qvel)

    def write_state(self, data: mujoco.MjData, x: np.ndarray) -> None:
        """Set ``data.qpos``/``data.qvel`` from x (D,) (activations and time untouched)."""
        qpos, qvel = self.qpos_qvel_from_state(np.asarray(x).reshape(self.state_dim))
        data.qpos[:] = qpos
        data.qvel[:] = qvel

    def state_units(self) -> tuple[str, ...]:
        """Unit of each state entry (D,): hinge rad and rad/s, slide m and m/s, a free
        joint's position m, its linear velocity m/s, its angular velocity rad/s, and
        quaternion entries "1" (ball and free joints)."""
        m = self.model
        hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
        free = int(mujoco.mjtJoint.mjJNT_FREE)
        units: list[str] = []
        for s in self._src:
            if s < m.nq:
                j = int(np.searchsorted(m.jnt_qposadr, s, side="right")) - 1
                t, k = int(m.jnt_type[j]), int(s - m.jnt_qposadr[j])
                units.append("rad" if t == hinge else "m" if t == slide or (t == free and k < 3) else "1")
            else:
                j = int(m.dof_jntid[s - m.nq])
                t, k = int(m.jnt_type[j]), int(s - m.nq - m.jnt_dofadr[j])
                units.append("m/s" if t == slide or (t == free and k < 3) else "rad/s")
        return tuple(units)

    # ------------------------------------------------------------------ holding control
    def _solve_holding_control(self) -> np.ndarray:
        """u with h(u) holding x0 (qacc = 0 at the target state), from mj_inverse."""
        m = self.model
        d = mujoco.MjData(m)
        needed, base, gain = force_balance(m, d, *self.qpos_qvel_from_state(self.target_state))
        ctrl, *_ = np.linalg.lstsq(gain, needed - base, rcond=None)
        residual = gain @ ctrl + base - needed
        scale = max(1.0, float(np.abs(needed).max(initial=0.0)))
        if np.abs(residual).max(initial=0.0) > 1e-8 * scale:
            raise PlantError(
                f"{self._where}: the actuators cannot hold the target state "
                f"{self.target_state.tolist()} at rest (generalised force needed "
                f"{needed.tolist()}, best achievable leaves {residual.tolist()}): declare a "
                f"target_state that some actuator command holds, or leave it out to have "
                f"the nearest holdable rest pose found")
        lo, hi = self.transmission.output_low, self.transmission.output_high
        try:
            u = self.transmission.inverse(ctrl)
        except ValueError:
            raise PlantError(
                f"{self._where}: holding the target needs force command {ctrl.tolist()}, outside "
                f"what {self.transmission.name} can produce, ({lo}, {hi}): declare a target_state "
                f"held by commands inside that range, or another transmission"
            ) from None
        if np.any(u < self.control_low - 1e-12) or np.any(u > self.control_high + 1e-12):
            raise PlantError(
                f"{self._where}: holding control {u.tolist()} is outside the control limits "
                f"[{self.control_low.tolist()}, {self.control_high.tolist()}]: widen "
                f"control_low/high, or declare a target_state held within them")
        return u

    # ------------------------------------------------------------------ sampling, criteria
    def sample_initial_states(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n states (n, D) uniform in the initial-state box."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng {rng!r} is not accepted: accepted a numpy.random.Generator")
        if int(n) != n or n < 0:
            raise ConfigError(f"n {n} is not accepted: accepted an integer >= 0")
        return rng.uniform(self.initial_state_low, self.initial_state_high,
                           size=(int(n), self.state_dim))

    def is_diverged(self, states: np.ndarray) -> np.ndarray:
        """(...,) bool: any entry non-finite or |x - x0| > divergence_bound, for x (..., D)."""
        states = np.asarray(states, dtype=np.float64)
        # "within" is False for a NaN entry and for an infinite one (|inf - x0| = inf > any
        # finite bound), so ~all(within) is any(beyond | non-finite) without the isfinite
        # pass (the closed loop calls this every step). The all() over the D entries is
        # D - 1 ands of whole columns: a reduction along a short last axis pays per row.
        x0, bound = self._per_row(states.shape[0]) if states.ndim == 2 else (self.target_state,
                                                                           self.divergence_bound)
        with np.errstate(invalid="ignore", over="ignore"):
            dev = states - x0
            within = np.abs(dev, out=dev) <= bound
        ok = within[..., 0].copy()
        for k in range(1, within.shape[-1]):
            ok &= within[..., k]
        return ~ok

    def _per_row(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, D) rows of the target state and of the divergence bound, kept for the last n
        asked (a loop asks for one n every step; one entry keeps the memory bounded when a
        plant serves batches of many sizes): an (n, D) operand where a (D,) one would make
        numpy's elementwise loop run row by row (the same values either way)."""
        cached = self._rows_cache
        if cached is None or cached[0] != n:
            cached = self._rows_cache = (n, np.tile(self.target_state, (n, 1)),
                                         np.tile(self.divergence_bound, (n, 1)))
        return cached[1], cached[2]

    def settle_noise_floor(self, noise_std: float, delivery_share: float = 1.0) -> np.ndarray:
        """(D,) stationary std of each state entry of the oracle's linearised closed loop
        under plant noise n ~ N(0, noise_std^2 I), K the LQR gain on the plant's Q, R
        (:func:`wncs_mj.plants.linearise.linearise`, ``lqr_gain``); state units. It is the
        spread the plant's own noise keeps up even under the best linear controller.

        ``delivery_share`` p in [0, 1]: the share of steps on which a state reaches the
        controller (the run's own link). With p = 1 the loop is x' = (A - B K) x + n (a
        discrete Lyapunov equation). With p < 1 the controller acts on its prediction
        x_hat = x - e between deliveries, so x' = (A - B K) x + B K e_used + n, and the
        prediction error grows as e' = A e_used + n, with e_used = 0 on a delivered step
        and e otherwise. The deliveries are taken as periodic, one every L = round(1 / p)
        steps (the scheduler sends about once its age reaches V; independent deliveries
        would have geometric gaps, whose tail an unstable plant cannot survive in mean
        square although the scheduler's near-periodic ones are survived): the period map
        is a discrete Lyapunov equation, and the floor is the largest std over the L
        phases (just before a delivery). Zeros for ``noise_std`` 0, or where the
        linearisation admits no stabilising gain (nothing holds the plant, no floor to
        clear); ``inf`` where the period map is unstable (the link cannot keep the spread
        bounded: the settle test is then the bounded test).
        """
        d = self.state_dim
        p = float(delivery_share)
        if not (np.isfinite(p) and 0.0 <= p <= 1.0):
            raise ConfigError(f"delivery_share {delivery_share!r} is not accepted: accepted a number in [0, 1]")
        if noise_std == 0.0:
            return np.zeros(d)
        import scipy.linalg

        from wncs_mj.plants.linearise import linearise, lqr_gain  # lazy: python-control, scipy
        try:
            lin = linearise(self)
            k = lqr_gain(lin, self.state_weights, self.control_weights)
        except (NotStabilisableError, PlantError, ConfigError):
            return np.zeros(d)
        a_cl = lin.A - lin.B @ k
        var = float(noise_std) ** 2
        period = SETTLE_MAX_PERIOD if p * SETTLE_MAX_PERIOD < 1.0 else max(1, int(round(1.0 / p)))
        if period == 1:
            cov = scipy.linalg.solve_discrete_lyapunov(a_cl, var * np.eye(d))
            return np.sqrt(np.clip(np.diag(cov), 0.0, None))
        zero = np.zeros((d, d))
        f_sent = np.block([[a_cl, zero], [zero, zero]])          # delivered: e_used = 0, e' = n
        f_held = np.block([[a_cl, lin.B @ k], [zero, lin.A]])     # held: e_used = e, e' = A e + n
        noise = var * np.kron(np.ones((2, 2)), np.eye(d))         # the same n drives x and e
        phi, q, f_j = f_sent, noise.copy(), np.eye(2 * d)
        for _ in range(period - 1):                               # one period from a delivered step
            phi = f_held @ phi
            f_j = f_held @ f_j
            q = q + f_j @ noise @ f_j.T
        if max(abs(np.linalg.eigvals(phi))) >= 1.0:
            return np.full(d, np.inf)
        m = scipy.linalg.solve_discrete_lyapunov(phi, q)          # at the delivered phase
        worst = np.diag(m)[:d].copy()
        m = f_sent @ m @ f_sent.T + noise
        for _ in range(period - 1):
            worst = np.maximum(worst, np.diag(m)[:d])
            m = f_held @ m @ f_held.T + noise
        return np.sqrt(np.clip(worst, 0.0, None))

    def settle_tolerance_at(self, noise_std: float, delivery_share: float = 1.0) -> np.ndarray:
        """(D,) the settle tolerance :meth:`is_stabilised` uses under plant noise ``noise_std``
        over a link that delivers a state on the share ``delivery_share`` of steps.

        A declared ``settle_tolerance`` (MJCF or side-car) is used as declared. The default
        is ``max(0.4 x initial-box half-width, SETTLE_NOISE_SIGMAS x`` :meth:`settle_noise_floor`
        ``)`` per entry: a settle test below the noise's own floor would call a plant the
        oracle holds "not settled" (measured on dm_control's two-pole cart-pole: default
        tolerance 0.02, the oracle's last-10% deviation reaches 0.038 on the slider
        velocity, LQR stationary std 0.009 there); the floor is the run's own link's, since
        between deliveries the states spread further than with every state delivered.
        Cached per (noise level, delivery share).
        """
        noise_std = float(noise_std)
        if not np.isfinite(noise_std) or noise_std < 0:
            raise ConfigError(f"noise_std {noise_std} is not accepted: accepted a finite number >= 0")
        if self.provenance.get("settle_tolerance") != "default" or noise_std == 0.0:
            return self.settle_tolerance
        key = (noise_std, float(delivery_share))
        if key not in self._settle_at:
            self._settle_at[key] = np.maximum(
                self.settle_tolerance, SETTLE_NOISE_SIGMAS * self.settle_noise_floor(noise_std, delivery_share))
        return self._settle_at[key]

    def is_stabilised(self, states: np.ndarray, noise_std: float = 0.0,
                      delivery_share: float = 1.0) -> np.ndarray:
        """The project's one "stabilised" criterion, for trajectories (N, T+1, D) -> (N,) bool.

        A trajectory is stabilised iff it never diverged (:meth:`is_diverged` false at every
        step, so all values finite and within ``divergence_bound`` of x0) and, over its last
        ``ceil(0.1 * (T+1))`` states (at least one), every entry satisfies
        ``|x - x0| <= settle_tolerance_at(noise_std, delivery_share)`` (the declared
        tolerance, or the default raised to the floor of the plant noise of std
        ``noise_std`` over a link delivering on that share of steps; the loop passes its
        run's share, :func:`wncs_mj.loop.metrics.delivery_share`).
        """
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 3 or states.shape[-1] != self.state_dim:
            raise ConfigError(f"states shape {states.shape} is not accepted: accepted "
                              f"(N, T+1, {self.state_dim})")
        n_last = max(1, int(np.ceil(SETTLE_FRACTION * states.shape[1])))
        never = ~np.any(self.is_diverged(states), axis=1)
        with np.errstate(invalid="ignore"):
            settled = np.all(np.abs(states[:, -n_last:] - self.target_state)
                             <= self.settle_tolerance_at(noise_std, delivery_share), axis=(1, 2))
        return never & settled

    def stage_cost(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(x - x0)' Q (x - x0) + u' R u for x (..., D), u (..., D') -> (...).

        The value is ``np.einsum("...i,ij,...j->...", e, Q, e)`` plus the same for u, bit
        for bit. For batches of at least :data:`_COLUMN_COST_MIN_ROWS` states (x 2-D or
        more, x and u of the same leading shape) with diagonal, non-negative Q and R
        (every shipped plant's), it is computed as that einsum adds it up, sum over i in
        order of (e_i Q_ii) e_i (the off-diagonal products are zeros, and adding a zero
        leaves a sum as it is), in whole-column operations: the three-operand einsum
        loops per element (measured at N = 1000: 117 us -> 33; the two are even at about
        150 states, and below that the einsum's one call wins). Where any entry comes out
        non-finite the einsum computes the whole batch again (an inf times a zero weight
        is NaN there, and NaN's sign bit follows its operations; a test compares the two
        over shapes, layouts, magnitudes and non-finite inputs).
        """
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        batch = x.ndim >= 2 and x.shape[:-1] == u.shape[:-1] and x.size >= _COLUMN_COST_MIN_ROWS * x.shape[-1]
        diagonals = self._cost_diagonals() if batch else None
        if diagonals is not None:
            e = x - (self._per_row(x.shape[0])[0] if x.ndim == 2 else self.target_state)
            with np.errstate(over="ignore", invalid="ignore"):
                cost = _diagonal_quadratic(e, diagonals[0])
                cost += _diagonal_quadratic(u, diagonals[1])
            if np.isfinite(cost).all():
                return cost
        e = x - self.target_state
        return (np.einsum("...i,ij,...j->...", e, self.state_weights, e)
                + np.einsum("...i,ij,...j->...", u, self.control_weights, u))

    def _cost_diagonals(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(diag Q, diag R) where both weight matrices are diagonal with entries >= 0, else
        None; worked out again whenever either matrix's values change."""
        key = (self.state_weights.tobytes(), self.control_weights.tobytes())
        cached = self._diagonals_cache
        if cached is None or cached[0] != key:
            diagonals = []
            for w in (self.state_weights, self.control_weights):
                d = np.diag(w).copy()
                diagonals.append(d if np.array_equal(w, np.diag(d)) and bool(np.all(d >= 0)) else None)
            pair = None if any(d is None for d in diagonals) else (diagonals[0], diagonals[1])
            cached = self._diagonals_cache = (key, pair)
        return cached[1]

    # ------------------------------------------------------------------ simulation
    def force_command(self, u: np.ndarray) -> np.ndarray:
        """h(clip(u)) (..., D'); see :func:`force_command` (the single transmission site)."""
        return force_command(self, u)

    def _ensure_pool(self) -> mujoco.rollout.Rollout:
        if self._rollout is None:
            self._rollout = mujoco.rollout.Rollout(nthread=self.nthread)
            self._datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
            weakref.finalize(self, self._rollout.close)
        return self._rollout

    def _ensure_inline(self) -> mujoco.rollout.Rollout:
        if self._inline is None:
            self._inline = mujoco.rollout.Rollout(nthread=0)
            self._inline_datas = [mujoco.MjData(self.model)]
            weakref.finalize(self, self._inline.close)
        return self._inline

    def physics_initial_state(self, states: np.ndarray) -> np.ndarray:
        """MuJoCo full-physics state vectors (N, nstate) for x (N, D): time 0, zero act."""
        states = np.asarray(states, dtype=np.float64)
        init = np.tile(self._template, (states.shape[0], 1))
        qpos, qvel = self.qpos_qvel_from_state(states)
        init[:, self._qpos_off : self._qpos_off + self.model.nq] = qpos
        init[:, self._qvel_off : self._qvel_off + self.model.nv] = qvel
        return init

    def rollout(self, initial_states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Batched open-loop rollouts with mujoco.rollout on ``nthread`` threads.

        Args:
            initial_states: (N, D) x at t = 0.
            controls: (N, T, D') controller outputs u (before h), held for one control
                period each (``n_substeps`` physics steps).

        Returns:
            states (N, T+1, D) float64; ``states[:, 0]`` is ``initial_states``.

        Raises:
            ConfigError: wrong shapes or non-finite inputs.
        """
        x0 = np.asarray(initial_states, dtype=np.float64)
        u = np.asarray(controls, dtype=np.float64)
        self._check_batch(x0, u)
        D = self.state_dim
        N, T = x0.shape[0], u.shape[1]
        out = np.empty((N, T + 1, D))
        out[:, 0] = x0
        if N == 0 or T == 0:
            return out
        ctrl = force_command(self, u)
        k = self.n_substeps
        nstate = self._template.size
        per_traj = T * k * nstate
        chunk = max(1, min(N, _MAX_ROLLOUT_FLOATS // max(1, per_traj)))
        with self._lock:
            pool = self._ensure_pool()
            for a in range(0, N, chunk):
                b = min(N, a + chunk)
                c = ctrl[a:b] if k == 1 else np.repeat(ctrl[a:b], k, axis=1)
                init = self.physics_initial_state(x0[a:b])
                state, _ = pool.rollout(self.model, self._datas, init,
                                        np.ascontiguousarray(c), nstep=T * k)
                st = state[:, k - 1 :: k]
                qpos = st[..., self._qpos_off : self._qpos_off + self.model.nq]
                qvel = st[..., self._qvel_off : self._qvel_off + self.model.nv]
                out[a:b, 1:] = self.state_from_qpos_qvel(qpos, qvel)
        return out

    def _check_batch(self, x0: np.ndarray, u: np.ndarray) -> None:
        """Shapes and finiteness of a batch: x0 (N, D), u (N, T, D'); ConfigError otherwise."""
        D, Du = self.state_dim, self.control_dim
        if x0.ndim != 2 or x0.shape[1] != D:
            raise ConfigError(f"initial_states shape {x0.shape} is not accepted: accepted (N, {D})")
        if u.ndim != 3 or u.shape[0] != x0.shape[0] or u.shape[2] != Du:
            raise ConfigError(f"controls shape {u.shape} is not accepted: accepted "
                              f"({x0.shape[0]}, T, {Du})")
        if not np.all(np.isfinite(x0)):
            raise ConfigError("initial_states contain non-finite values: accepted finite numbers")
        if not np.all(np.isfinite(u)):
            raise ConfigError("controls contain non-finite values: accepted finite numbers")

    def step(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """One control period for a batch: x (N, D), u (N, D') -> x' (N, D).

        The same physics as ``rollout(states, controls[:, None])[:, 1]``, bit for bit, on a
        fast path for the closed loop's one-period calls: the persistent thread pool is
        called with ``skip_checks`` on per-batch-size preallocated buffers (the full-physics
        initial states keep the template's time/act entries and only get qpos/qvel
        written), and the state is read back by one precomputed index. Measured here for
        (100, 4) on the cubic pendulum: 1.0 ms -> about the physics alone (the checked
        ``mujoco.rollout`` wrapper, ``np.tile``/``concatenate`` and output allocation
        were the overhead). Batches under ``_INLINE_STEP_MAX`` physics steps run in the
        calling thread (``mujoco.rollout`` with nthread=0), larger ones on the pool.
        """
        x = np.asarray(states, dtype=np.float64)
        u = np.asarray(controls, dtype=np.float64)
        D, Du = self.state_dim, self.control_dim
        if u.ndim != 2:
            raise ConfigError(f"controls shape {u.shape} is not accepted: accepted "
                              f"(N, {Du})")
        self._check_batch(x, u[:, None, :])
        N = x.shape[0]
        if N == 0:
            return np.empty((0, D))
        ctrl = force_command(self, u)
        k = self.n_substeps
        with self._lock:
            if N * k < _INLINE_STEP_MAX or self.nthread == 1:
                pool, datas, chunk = self._ensure_inline(), self._inline_datas, N
            else:
                pool, datas = self._ensure_pool(), self._datas
                chunk = max(1, -(-N // self.nthread))  # one chunk per thread
            buf = self._step_buffers.get(N)
            if buf is None:
                buf = _StepBuffers(self, N)
                self._step_buffers = {N: buf}  # keep one size (the loop's batch)
            buf.init[:, self._state_cols] = x
            buf.control[:] = ctrl[:, None, :]
            pool.rollout(buf.models, datas, buf.init, buf.control,
                         control_spec=_CTRL_SPEC, skip_checks=True, nstep=k,
                         state=buf.state, sensordata=buf.sensordata, chunk_size=chunk)
            return buf.state[:, k - 1, self._state_cols]

    def __getstate__(self) -> dict:
        """Pickle without the thread pool, lock and per-thread data (rebuilt lazily)."""
        state = self.__dict__.copy()
        state.update(_rollout=None, _datas=[], _lock=None, _step_buffers={}, _inline=None,
                     _inline_datas=[])
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return (f"Plant({self.name!r}, D={self.state_dim}, D'={self.control_dim}, "
                f"transmission={self.transmission.name!r}, dt={self.control_period_s})")
