"""Replayable rerun recordings of closed-loop evaluations.

A :class:`RunRecorder` owns (or is given) an explicit ``rr.RecordingStream`` and logs:

static, once
    ``/meta/config`` (the evaluation config as JSON), ``/meta/plant`` (plant name, MJCF
    file and its sha256, dt, state and control names), ``/meta/checkpoints`` (method ->
    checkpoint hash), all as ``rr.TextDocument``; per method and recorded simulation the
    plant's geoms under ``/<method>/sim_<k>/plant/bodies/<body>/<geom>`` (boxes, capsules,
    cylinders, spheres/ellipsoids, planes, meshes, in the body's frame, colours from the
    model); series styles (names, colours); and a default blueprint.

per block (``on_block``), one ``send_columns`` per entity, whole arrays
    body poses ``/<m>/sim_<k>/plant/bodies/<body>`` (Transform3D, world frame, from
    ``mj_kinematics`` on ``x_true``), tendon paths ``/<m>/sim_<k>/plant/tendons/<name>``
    (LineStrips3D), and the scalar series of :data:`SERIES` (true vs controller state,
    planned vs applied action, scheduling and deliveries, AoI, battery, queue, Gamma, SC
    power, J_t, error estimate vs true error vs delta).

Two timelines: ``step`` (sequence, control step t) and ``sim_time`` (duration t * dt s).
Every block is flushed to the sink as soon as it is logged, so a run that is killed
leaves a file readable up to its last block. ``close()`` finishes the file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import urllib.parse
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wncs_mj.errors import ConfigError, WncsError
from wncs_mj.recording.geometry import (
    GeomShape,
    StateLayout,
    TendonPath,
    body_poses_and_tendons,
    geom_shapes,
    object_name,
    spatial_tendons,
)

APPLICATION_ID = "wncs_mj"
STEP_TIMELINE = "step"
SIM_TIME_TIMELINE = "sim_time"
FLUSH_TIMEOUT_S = 60.0


class RecordingError(WncsError, ValueError):
    """A recording file is missing, unreadable or not a rerun .rrd file."""


class PlantLike(Protocol):
    """What the recorder needs from a plant (see ``wncs_mj.plants.Plant``)."""

    name: str
    xml_path: Path
    file_sha256: str
    model: mujoco.MjModel
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    control_period_s: float


class RecordedSetup(Protocol):
    """What the recorder needs from an evaluation (:class:`wncs_mj.loop.EvaluationSetup`
    has it all; :class:`RecordingHeader` spells it out for recordings of other runs).

    Attributes:
        plant: the evaluated plant.
        settings: every setting (JSON-serialisable mapping), stored as ``/meta/config``.
        methods: the method names ``on_block`` will be called with.
        checkpoint_hashes: method -> checkpoint identity, stored as ``/meta/checkpoints``.
        delta: the scheduler's error threshold drawn beside the error series (None: none).
    """

    @property
    def plant(self) -> PlantLike: ...
    @property
    def settings(self) -> Mapping[str, Any]: ...
    @property
    def methods(self) -> Sequence[str]: ...
    @property
    def checkpoint_hashes(self) -> Mapping[str, str]: ...
    @property
    def delta(self) -> float | None: ...


@dataclasses.dataclass(frozen=True)
class RecordingHeader:
    """A :class:`RecordedSetup` given field by field (see there)."""

    plant: PlantLike
    settings: Mapping[str, Any]
    methods: Sequence[str]
    checkpoint_hashes: Mapping[str, str] = dataclasses.field(default_factory=dict)
    delta: float | None = None


@dataclasses.dataclass(frozen=True)
class SeriesSpec:
    """A per-step scalar trace array logged as one time series per column.

    ``key`` is the Trace array; ``entity`` the path below ``/<method>/sim_<k>/`` where
    ``{name}`` is replaced by the state/control name of the column (for (N, T, D) and
    (N, T, D') arrays); ``plus_one`` marks (N, T+1) arrays; ``points`` draws markers
    instead of a line (for 0/1 events).
    """

    key: str
    entity: str
    label: str
    color: tuple[int, int, int]
    per: str | None = None  # "state" | "control" | None
    plus_one: bool = False
    points: bool = False


#: The scalar series every block logs (when the array is in the block).
SERIES: tuple[SeriesSpec, ...] = (
    SeriesSpec("x_true", "state/{name}/true", "true {name}", (31, 119, 180), per="state", plus_one=True),
    SeriesSpec("x_tilde", "state/{name}/controller", "controller {name}", (255, 127, 14), per="state"),
    SeriesSpec("u_planned", "action/{name}/planned", "planned {name}", (44, 160, 44), per="control"),
    SeriesSpec("u_applied", "action/{name}/applied", "applied {name}", (214, 39, 40), per="control"),
    SeriesSpec("scheduled", "comms/scheduled", "scheduled", (148, 103, 189), points=True),
    SeriesSpec("sc_delivered", "comms/sc_delivered", "SC delivered", (23, 190, 207), points=True),
    SeriesSpec("ca_delivered", "comms/ca_delivered", "CA delivered", (188, 189, 34), points=True),
    SeriesSpec("sc_power_w", "comms/sc_power_w", "SC power (W)", (140, 86, 75)),
    SeriesSpec("aoi", "sensor/aoi", "AoI (steps)", (227, 119, 194)),
    SeriesSpec("battery_j", "sensor/battery_j", "battery (J)", (127, 127, 127), plus_one=True),
    SeriesSpec("queue", "scheduler/queue", "virtual queue Q", (31, 119, 180), plus_one=True),
    SeriesSpec("gamma", "scheduler/gamma", "Gamma", (255, 127, 14)),
    SeriesSpec("cost", "cost/J", "J_t", (214, 39, 40)),
    SeriesSpec("error_estimate", "error/estimate", "estimated error", (255, 127, 14)),
    SeriesSpec("error_true", "error/true", "true error", (31, 119, 180)),
)
DELTA_ENTITY = "error/delta"


def sim_root(method: str, sim_id: int) -> str:
    """Entity path of one recorded simulation: ``/<method>/sim_<k>``."""
    return f"/{rr.escape_entity_path_part(method)}/sim_{sim_id}"


def series_entity(spec: SeriesSpec, name: str | None = None) -> str:
    """Entity path (below the sim root) of a series column."""
    if spec.per is None:
        return spec.entity
    assert name is not None
    return spec.entity.format(name=rr.escape_entity_path_part(name))


DEFAULT_GRPC_URL = "rerun+http://127.0.0.1:9876/proxy"


def _grpc_url(connect: bool | str) -> str | None:
    """The viewer url for ``connect`` (None: no viewer), checked to be listening."""
    if connect is False:
        return None
    url = DEFAULT_GRPC_URL if connect is True else str(connect)
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname or not parsed.port:
        raise ConfigError(f"viewer url {url!r} is not a rerun gRPC url like {DEFAULT_GRPC_URL!r}")
    try:
        socket.create_connection((parsed.hostname, parsed.port), timeout=2.0).close()
    except OSError as exc:
        raise ConfigError(
            f"no rerun viewer listening at {url} ({exc.strerror or exc}); start one with `rerun` "
            "or record to the file only"
        ) from None
    return url


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def config_json(config: Mapping[str, Any] | Any) -> str:
    """The config (a mapping or a dataclass) as sorted, indented JSON."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    if not isinstance(config, Mapping):
        raise ConfigError(f"config must be a mapping or a dataclass, got {type(config).__name__}")
    return json.dumps(config, sort_keys=True, indent=2, default=_json_default)


def _time_columns(steps: np.ndarray, dt_s: float) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(STEP_TIMELINE, sequence=steps),
        rr.TimeColumn(SIM_TIME_TIMELINE, duration=steps.astype(np.float64) * dt_s),
    ]


# ---------------------------------------------------------------------------------------
# static logging, one function per kind of entity
# ---------------------------------------------------------------------------------------


def log_metadata(
    rec: rr.RecordingStream,
    plant: PlantLike,
    config: Mapping[str, Any],
    checkpoint_hashes: Mapping[str, str],
    methods: Sequence[str],
    sim_ids: Sequence[int],
    skipped_geoms: Sequence[str],
) -> None:
    """Static ``/meta/config`` (JSON), ``/meta/plant`` and ``/meta/checkpoints`` (markdown)."""
    rec.log("/meta/config", rr.TextDocument(config_json(config), media_type=rr.MediaType.TEXT), static=True)
    plant_md = "\n".join(
        [
            f"# Plant `{plant.name}`",
            "",
            f"- MJCF file: `{plant.xml_path}`",
            f"- sha256: `{plant.file_sha256}`",
            f"- control period dt: {plant.control_period_s} s",
            f"- state: {', '.join(plant.state_names)}",
            f"- controls: {', '.join(plant.control_names)}",
            f"- methods: {', '.join(methods)}",
            f"- recorded simulations: {', '.join(str(k) for k in sim_ids)}",
            f"- geoms not drawn: {', '.join(skipped_geoms) if skipped_geoms else 'none'}",
        ]
    )
    rec.log("/meta/plant", rr.TextDocument(plant_md, media_type=rr.MediaType.MARKDOWN), static=True)
    rows = ["| method | checkpoint sha256 |", "|---|---|"]
    rows += [f"| {m} | `{checkpoint_hashes.get(m, '-')}` |" for m in methods]
    extra = sorted(set(checkpoint_hashes) - set(methods))
    rows += [f"| {m} | `{checkpoint_hashes[m]}` |" for m in extra]
    rec.log("/meta/checkpoints", rr.TextDocument("\n".join(rows), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.send_property(
        "plant",
        rr.AnyValues(name=plant.name, file_sha256=plant.file_sha256, dt_s=float(plant.control_period_s)),
    )


def log_geom(rec: rr.RecordingStream, entity: str, geom: GeomShape) -> None:
    """One geom as a static rerun archetype in its body's frame."""
    color = [geom.rgba_u8]
    solid = rr.components.FillMode.Solid
    if geom.kind in ("box", "plane"):
        half = geom.size.copy()
        if geom.kind == "plane":
            half[2] = 0.0
        archetype: Any = rr.Boxes3D(
            half_sizes=[half], centers=[geom.pos], quaternions=[geom.quat_xyzw], colors=color, fill_mode=solid
        )
    elif geom.kind in ("sphere", "ellipsoid"):
        half = np.full(3, geom.size[0]) if geom.kind == "sphere" else geom.size
        archetype = rr.Ellipsoids3D(
            half_sizes=[half], centers=[geom.pos], quaternions=[geom.quat_xyzw], colors=color, fill_mode=solid
        )
    elif geom.kind == "capsule":
        archetype = rr.Capsules3D(
            lengths=[2.0 * geom.half_length_m],
            radii=[geom.size[0]],
            translations=[geom.capsule_start()],
            quaternions=[geom.quat_xyzw],
            colors=color,
            fill_mode=solid,
        )
    elif geom.kind == "cylinder":
        archetype = rr.Cylinders3D(
            lengths=[2.0 * geom.half_length_m],
            radii=[geom.size[0]],
            centers=[geom.pos],
            quaternions=[geom.quat_xyzw],
            colors=color,
            fill_mode=solid,
        )
    elif geom.kind == "mesh":
        archetype = rr.Mesh3D(
            vertex_positions=geom.vertices, triangle_indices=geom.faces, albedo_factor=geom.rgba_u8
        )
    else:  # pragma: no cover - geom_shapes only yields the kinds above
        raise ConfigError(f"geom kind {geom.kind!r} cannot be drawn")
    rec.log(entity, archetype, static=True)


def log_plant_geometry(
    rec: rr.RecordingStream, root: str, geoms: Sequence[GeomShape], tendons: Sequence[TendonPath]
) -> None:
    """Static geoms under ``<root>/plant/bodies/<body>/<geom>``, z-up view coordinates, tendon style."""
    rec.log(f"{root}/plant", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for geom in geoms:
        entity = (
            f"{root}/plant/bodies/{rr.escape_entity_path_part(geom.body)}/"
            f"{rr.escape_entity_path_part(geom.name)}"
        )
        log_geom(rec, entity, geom)
    for tendon in tendons:
        rec.log(
            f"{root}/plant/tendons/{rr.escape_entity_path_part(tendon.name)}",
            rr.LineStrips3D.from_fields(colors=[tendon.rgba_u8], radii=[max(tendon.width_m, 1e-3)]),
            static=True,
        )


def log_series_styles(
    rec: rr.RecordingStream,
    root: str,
    state_names: Sequence[str],
    control_names: Sequence[str],
    with_delta: bool,
) -> None:
    """Static SeriesLines/SeriesPoints (name, colour) for every series of a simulation."""
    for spec in SERIES:
        names: Sequence[str | None]
        if spec.per == "state":
            names = list(state_names)
        elif spec.per == "control":
            names = list(control_names)
        else:
            names = [None]
        for name in names:
            label = spec.label.format(name=name) if name is not None else spec.label
            style: Any = (
                rr.SeriesPoints(colors=[spec.color], names=[label], marker_sizes=[2.0])
                if spec.points
                else rr.SeriesLines(colors=[spec.color], names=[label])
            )
            rec.log(f"{root}/{series_entity(spec, name)}", style, static=True)
    if with_delta:
        rec.log(f"{root}/{DELTA_ENTITY}", rr.SeriesLines(colors=[(0, 0, 0)], names=["delta"]), static=True)


META_DOCUMENTS: tuple[tuple[str, str], ...] = (
    ("/meta/plant", "plant"), ("/meta/config", "config"), ("/meta/checkpoints", "checkpoints"))
"""(entity, tab name) of the static text documents :func:`log_metadata` writes."""


def metadata_views() -> rrb.Tabs:
    """One text view per metadata document, as tabs (a text view shows one document:
    rerun 0.41 refuses a view over ``/meta`` with "can only show one text document")."""
    return rrb.Tabs(*[rrb.TextDocumentView(origin=e, name=n) for e, n in META_DOCUMENTS])


def default_blueprint(methods: Sequence[str], sim_ids: Sequence[int]) -> rrb.Blueprint:
    """One tab comparing the methods' first recorded simulation, then a tab per method and sim."""
    tabs: list[rrb.Container] = []
    if len(methods) > 1 and sim_ids:
        k = sim_ids[0]
        tabs.append(
            rrb.Vertical(
                rrb.Grid(
                    *[
                        rrb.Spatial3DView(origin=f"{sim_root(m, k)}/plant", name=f"{m} sim {k}")
                        for m in methods
                    ]
                ),
                rrb.TimeSeriesView(
                    origin="/",
                    contents=[f"{sim_root(m, k)}/cost/**" for m in methods],
                    name=f"J_t, sim {k}",
                ),
                name=f"compare sim {k}",
            )
        )
    for m in methods:
        for k in sim_ids:
            root = sim_root(m, k)
            tabs.append(
                rrb.Horizontal(
                    rrb.Vertical(
                        rrb.Spatial3DView(origin=f"{root}/plant", name="plant"),
                        metadata_views(),
                        row_shares=[3, 1],
                    ),
                    rrb.Vertical(
                        rrb.TimeSeriesView(origin=f"{root}/state", name="state: true vs controller"),
                        rrb.TimeSeriesView(origin=f"{root}/action", name="action: planned vs applied"),
                        rrb.TimeSeriesView(origin=f"{root}/comms", name="scheduling, deliveries, SC power"),
                        rrb.TimeSeriesView(
                            origin=root,
                            contents=[f"{root}/sensor/**", f"{root}/scheduler/**"],
                            name="AoI, battery, queue, Gamma",
                        ),
                        rrb.TimeSeriesView(
                            origin=root,
                            contents=[f"{root}/error/**", f"{root}/cost/**"],
                            name="error vs delta, J_t",
                        ),
                    ),
                    column_shares=[1, 1],
                    name=f"{m} sim {k}",
                )
            )
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=STEP_TIMELINE), collapse_panels=False)


# ---------------------------------------------------------------------------------------
# per-block logging, one function per kind of entity
# ---------------------------------------------------------------------------------------


def send_body_poses(
    rec: rr.RecordingStream, root: str, body_names: Sequence[str], times: list[rr.TimeColumn],
    pos: np.ndarray, quat_xyzw: np.ndarray,
) -> None:
    """Per body one Transform3D column: world translation (n, 3) and rotation (n, 4) per step."""
    for b, body in enumerate(body_names):
        rec.send_columns(
            f"{root}/plant/bodies/{rr.escape_entity_path_part(body)}",
            indexes=times,
            columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=quat_xyzw[:, b]),
        )


def send_tendons(
    rec: rr.RecordingStream, root: str, tendons: Sequence[TendonPath], times: list[rr.TimeColumn],
    strips: list[list[list[np.ndarray]]],
) -> None:
    """Per tendon one LineStrips3D column: its path (one strip per pulley branch) per step."""
    for tendon, per_step in zip(tendons, strips, strict=True):
        flat = [branch for branches in per_step for branch in branches]
        counts = [len(branches) for branches in per_step]
        rec.send_columns(
            f"{root}/plant/tendons/{rr.escape_entity_path_part(tendon.name)}",
            indexes=times,
            columns=rr.LineStrips3D.columns(strips=flat).partition(counts),
        )


def send_scalar_series(rec: rr.RecordingStream, entity: str, times: list[rr.TimeColumn], values: np.ndarray) -> None:
    """One Scalars column (n,) float64 on ``entity``."""
    rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))


def send_divergence(rec: rr.RecordingStream, root: str, times: list[rr.TimeColumn]) -> None:
    """A text-log event at the step where the simulation diverged."""
    rec.send_columns(
        f"{root}/events", indexes=times, columns=rr.TextLog.columns(text=["diverged"], level=["WARN"])
    )


def _qpos_mapper(plant: PlantLike) -> Callable[[np.ndarray], np.ndarray]:
    """x (n, D) -> qpos (n, nq): the plant's own map when it has one, else by joint name."""
    own = getattr(plant, "qpos_qvel_from_state", None)
    if callable(own):
        return lambda x: np.asarray(own(x)[0], dtype=np.float64)
    return StateLayout.from_names(plant.model, plant.state_names).qpos


# ---------------------------------------------------------------------------------------
# the recorder
# ---------------------------------------------------------------------------------------


class RunRecorder:
    """Streams a closed-loop evaluation into a rerun recording.

    Parameters
    ----------
    target:
        path of a ``.rrd`` file to write (parent folder must exist), or an existing
        ``rr.RecordingStream`` (its sinks are left as they are; the recorder never uses
        rerun's global stream).
    setup:
        what was evaluated (:class:`RecordedSetup`: an
        :class:`wncs_mj.loop.EvaluationSetup` or a :class:`RecordingHeader`): plant,
        settings, methods, checkpoint hashes and the threshold delta.
    sim_ids:
        indices (into the N simulations) to record.
    connect:
        also stream to a running viewer over gRPC — only with a path target. ``True``
        uses rerun's default url (:data:`DEFAULT_GRPC_URL`, what ``rerun`` listens on),
        a string is the viewer's url. A viewer that is not listening is a ConfigError
        before anything is written; one that goes away mid-run is warned about once and
        the file keeps being written.
    """

    def __init__(
        self,
        target: str | Path | rr.RecordingStream,
        setup: RecordedSetup,
        sim_ids: Iterable[int],
        connect: bool | str = False,
    ) -> None:
        plant, methods = setup.plant, setup.methods
        self.methods: tuple[str, ...] = tuple(methods)
        self.sim_ids: tuple[int, ...] = tuple(int(k) for k in sim_ids)
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods must be distinct and non-empty, got {self.methods}")
        if not self.sim_ids or min(self.sim_ids) < 0 or len(set(self.sim_ids)) != len(self.sim_ids):
            raise ConfigError(f"sim_ids must be distinct non-negative integers, got {self.sim_ids}")
        if not (math.isfinite(plant.control_period_s) and plant.control_period_s > 0):
            raise ConfigError(f"plant control_period_s must be > 0, got {plant.control_period_s}")
        config_text = config_json(setup.settings)  # validates serialisability before any file exists
        config_map: Mapping[str, Any] = json.loads(config_text)
        checkpoint_hashes = dict(setup.checkpoint_hashes)

        self.plant = plant
        self.dt_s = float(plant.control_period_s)
        self.model: mujoco.MjModel = plant.model
        self._data = mujoco.MjData(self.model)
        self._qpos_of = _qpos_mapper(plant)
        self.geoms, self.skipped_geoms = geom_shapes(self.model)
        self.tendons = spatial_tendons(self.model)
        moving = sorted({int(self.model.geom_bodyid[g]) for g in range(self.model.ngeom)} - {0})
        self.body_ids: tuple[int, ...] = tuple(moving)
        self.body_names: tuple[str, ...] = tuple(
            object_name(self.model, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in moving
        )
        self.delta = None if setup.delta is None else float(setup.delta)
        self._next_start: dict[str, int] = {m: 0 for m in self.methods}
        self._closed = False
        self._connected = connect is not False
        self._viewer_lost = False

        blueprint = default_blueprint(self.methods, self.sim_ids)
        if isinstance(target, rr.RecordingStream):
            if connect is not False:
                raise ConfigError("connect needs a file path target; connect the given stream yourself")
            self.path: Path | None = None
            self.rec = target
            self._owns_stream = False
            self.rec.send_blueprint(blueprint, make_active=False, make_default=True)
        else:
            path = Path(target)
            if path.suffix != ".rrd":
                raise ConfigError(f"recording path must end in .rrd, got {str(path)!r}")
            if not path.parent.is_dir():
                raise ConfigError(f"recording folder {str(path.parent)!r} does not exist")
            url = _grpc_url(connect)
            self.path = path
            self.rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
            self._owns_stream = True
            if url is not None:
                self.rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(url), default_blueprint=blueprint)
            else:
                self.rec.save(path, default_blueprint=blueprint)
        self.rec.send_recording_name(f"{plant.name}: {', '.join(self.methods)}")
        log_metadata(
            self.rec, plant, config_map, checkpoint_hashes, self.methods, self.sim_ids, self.skipped_geoms
        )
        for m in self.methods:
            for k in self.sim_ids:
                root = sim_root(m, k)
                log_plant_geometry(self.rec, root, self.geoms, self.tendons)
                log_series_styles(
                    self.rec, root, plant.state_names, plant.control_names, self.delta is not None
                )
        self._flush()

    # -- per block ------------------------------------------------------------------------

    def _check_block(self, method: str, start: int, stop: int, arrays: Mapping[str, np.ndarray]) -> int:
        if self._closed:
            raise RuntimeError("RunRecorder is closed")
        if method not in self._next_start:
            raise ConfigError(f"unknown method {method!r}; this recorder records {self.methods}")
        if not (0 <= start < stop):
            raise ConfigError(f"block [{start}, {stop}) must have 0 <= start < stop")
        if start < self._next_start[method]:
            raise ConfigError(
                f"block [{start}, {stop}) of {method!r} overlaps steps already recorded "
                f"(next step is {self._next_start[method]})"
            )
        if "x_true" not in arrays:
            raise ConfigError("block arrays need 'x_true' (the true states) to draw the plant")
        n = stop - start
        n_sims: int | None = None
        dims = {"state": len(self.plant.state_names), "control": len(self.plant.control_names)}
        for spec in SERIES:
            if spec.key not in arrays:
                continue
            a = np.asarray(arrays[spec.key])
            rows = (n, n + 1) if spec.plus_one else (n,)
            want_ndim = 3 if spec.per else 2
            ok = a.ndim == want_ndim and a.shape[1] in rows
            if ok and spec.per:
                ok = a.shape[2] == dims[spec.per]
            if not ok:
                tail = f", {dims[spec.per]}" if spec.per else ""
                raise ConfigError(
                    f"block array {spec.key!r} has shape {a.shape}; expected (N, {n}{tail})"
                    + (f" or (N, {n + 1}{tail})" if spec.plus_one else "")
                )
            if n_sims is None:
                n_sims = a.shape[0]
            elif a.shape[0] != n_sims:
                raise ConfigError(f"block array {spec.key!r} has {a.shape[0]} simulations, others {n_sims}")
        assert n_sims is not None
        if max(self.sim_ids) >= n_sims:
            raise ConfigError(f"sim_ids {self.sim_ids} out of range for {n_sims} simulations")
        return n

    def on_block(self, method: str, start: int, stop: int, arrays: Mapping[str, np.ndarray]) -> None:
        """Log steps [start, stop) of ``method`` for the recorded simulations, then flush.

        ``arrays`` holds Trace arrays sliced to the block: (N, stop-start, ...) each, the
        (N, T+1) arrays (``x_true``, ``battery_j``, ``queue``) sliced [start, stop) too (an
        extra final row is accepted and ignored). ``diverged_at`` (N,) is optional.
        """
        n = self._check_block(method, start, stop, arrays)
        steps = np.arange(start, stop, dtype=np.int64)
        times = _time_columns(steps, self.dt_s)
        diverged_at = arrays.get("diverged_at")
        for k in self.sim_ids:
            root = sim_root(method, k)
            x_true = np.asarray(arrays["x_true"], dtype=np.float64)[k, :n]
            kin = body_poses_and_tendons(
                self.model, self._data, self._qpos_of(x_true), self.body_ids, self.tendons
            )
            send_body_poses(self.rec, root, self.body_names, times, kin.pos, kin.quat_xyzw)
            if self.tendons:
                send_tendons(self.rec, root, self.tendons, times, kin.tendon_strips)
            for spec in SERIES:
                if spec.key not in arrays:
                    continue
                values = np.asarray(arrays[spec.key])[k, :n].astype(np.float64)
                if spec.per is None:
                    send_scalar_series(self.rec, f"{root}/{spec.entity}", times, values)
                    continue
                names = self.plant.state_names if spec.per == "state" else self.plant.control_names
                for j, name in enumerate(names):
                    send_scalar_series(self.rec, f"{root}/{series_entity(spec, name)}", times, values[:, j])
            if self.delta is not None:
                send_scalar_series(self.rec, f"{root}/{DELTA_ENTITY}", times, np.full(n, self.delta))
            if diverged_at is not None:
                d = int(np.asarray(diverged_at)[k])
                if start <= d < stop:
                    send_divergence(self.rec, root, _time_columns(np.array([d], dtype=np.int64), self.dt_s))
        self._next_start[method] = stop
        self._flush()

    # -- lifetime -------------------------------------------------------------------------

    def _flush(self) -> None:
        """Push everything logged so far to the sinks (the file gets it even if a viewer is gone)."""
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            if not self._connected:
                raise
            if not self._viewer_lost:
                self._viewer_lost = True
                warnings.warn(f"rerun viewer unreachable ({exc}); still writing {self.path}", stacklevel=3)

    def close(self) -> None:
        """Flush and, for a recorder that opened its own file, finish it (footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._flush()
        if self._owns_stream:
            self.rec.disconnect()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------
# reading a recording back (for `wncs replay`)
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RecordingSummary:
    """What a .rrd file holds: ids, whether it was finished, methods, sims and steps.

    ``complete`` is False for a file whose writer stopped before ``close()`` (no footer);
    such a file is still readable up to its last block. ``steps`` is (first, last) step
    logged on the ``step`` timeline, or None when no per-step data is present.
    """

    path: Path
    application_id: str
    recording_id: str
    complete: bool
    has_blueprint: bool
    entities: int
    methods: dict[str, tuple[int, ...]]
    steps: tuple[int, int] | None
    plant: str | None
    plant_sha256: str | None

    def lines(self) -> list[str]:
        """Human-readable lines describing the recording."""
        out = [
            f"{self.path}: rerun recording {self.recording_id} (application {self.application_id})",
            "  complete" if self.complete else "  incomplete: the writer stopped early; readable up to its last block",
        ]
        if self.plant:
            out.append(f"  plant: {self.plant} (sha256 {self.plant_sha256})")
        for m, sims in self.methods.items():
            out.append(f"  method {m}: simulations {', '.join(str(k) for k in sims)}")
        if self.steps is not None:
            out.append(f"  steps {self.steps[0]}..{self.steps[1]}, {self.entities} entities")
        out.append("  default blueprint included" if self.has_blueprint else "  no blueprint")
        return out


def summarize_recording(path: str | Path) -> RecordingSummary:
    """Read a .rrd file's contents into a :class:`RecordingSummary`.

    Raises RecordingError when the path is missing, not a file, not named ``.rrd`` or
    not a readable rerun recording.
    """
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.exists():
        raise RecordingError(f"recording {str(p)!r} does not exist")
    if not p.is_file():
        raise RecordingError(f"recording {str(p)!r} is not a file")
    if p.suffix != ".rrd":
        raise RecordingError(f"recording {str(p)!r} is not a .rrd file (expected a name ending in .rrd)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a footer-less file warns; we report it instead
            reader = RrdReader(p)
            recordings = reader.recordings()
            if not recordings:
                raise RecordingError(f"{str(p)!r} holds no rerun recording")
            store = recordings[0]
            try:
                reader.store(store=store)
                complete = True
            except (RuntimeError, ValueError):
                complete = False
            entities: set[str] = set()
            methods: dict[str, set[int]] = {}
            first: int | None = None
            last: int | None = None
            plant_name = plant_sha = None
            for chunk in reader.stream(store=store):
                ent = chunk.entity_path
                entities.add(ent)
                parts = ent.strip("/").split("/")
                if len(parts) >= 2 and parts[1].startswith("sim_") and parts[1][4:].isdigit():
                    methods.setdefault(parts[0], set()).add(int(parts[1][4:]))
                if ent == "/__properties/plant":
                    rb = chunk.to_record_batch()
                    for name in rb.schema.names:
                        field = name.split(":")[-1]
                        if field == "name":
                            plant_name = str(rb.column(name).to_pylist()[-1][0])
                        elif field == "file_sha256":
                            plant_sha = str(rb.column(name).to_pylist()[-1][0])
                if not chunk.is_static and STEP_TIMELINE in chunk.timeline_names:
                    steps = chunk.to_record_batch().column(STEP_TIMELINE).to_numpy()
                    if len(steps):
                        lo, hi = int(steps.min()), int(steps.max())
                        first = lo if first is None else min(first, lo)
                        last = hi if last is None else max(last, hi)
            has_blueprint = bool(reader.blueprints())
    except RecordingError:
        raise
    except (RuntimeError, ValueError, OSError) as exc:
        raise RecordingError(f"{str(p)!r} is not a readable rerun recording: {exc}") from exc
    return RecordingSummary(
        path=p,
        application_id=store.application_id,
        recording_id=store.recording_id,
        complete=complete,
        has_blueprint=has_blueprint,
        entities=len(entities),
        methods={m: tuple(sorted(s)) for m, s in sorted(methods.items())},
        steps=None if first is None or last is None else (first, last),
        plant=plant_name,
        plant_sha256=plant_sha,
    )
