"""Writing a closed-loop evaluation into a rerun recording (layout: :mod:`.schema`).

:class:`RunRecorder` owns (or is given) an explicit ``rr.RecordingStream``. It logs the
static things once when it is made (metadata, plant geometry, series styles, the default
blueprint), buffers the blocks ``on_block`` receives and sends each entity's buffered
steps with one ``send_columns`` call: per method when the next method starts, when
``chunk_steps`` steps are buffered, or at ``finish``/``close`` (so a recording holds about
one chunk per entity and simulation, rerun's lower bound for it). Streaming to a live
viewer (``connect``) sends every block as it comes. :meth:`RunRecorder.finish` writes the
completion marker last; ``close`` alone (an interrupted run) leaves it out, and a killed
process leaves neither the marker nor the file footer (data up to the last send stays
readable).
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import urllib.parse
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import rerun as rr

from wncs_mj.errors import ConfigError
from wncs_mj.recording.geometry import (
    GeomShape,
    TendonPath,
    body_poses_and_tendons,
    geom_shapes,
    object_name,
    spatial_tendons,
)
from wncs_mj.recording.schema import (
    APPLICATION_ID,
    COMPLETED_PROPERTY,
    DELTA_ENTITY,
    SERIES,
    SIM_TIME_TIMELINE,
    STEP_TIMELINE,
    RecordedSetup,
    config_json,
    default_blueprint,
    series_entity,
    series_styles,
    sim_root,
)

if TYPE_CHECKING:
    from wncs_mj.plants import Plant

FLUSH_TIMEOUT_S = 60.0
CHUNK_STEPS = 1000
"""Default most steps of one method buffered before they are sent."""

#: the arrays a block may carry that the recorder keeps
_KEPT = tuple(dict.fromkeys(s.key for s in SERIES))  # a key may feed two series (cost: J, log10 J)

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
    plant: Plant,
    config: Mapping[str, Any],
    checkpoint_hashes: Mapping[str, str],
    methods: Sequence[str],
    sim_ids: Sequence[int],
    skipped_geoms: Sequence[str],
) -> None:
    """Static ``/meta/config`` (JSON), ``/meta/plant`` and ``/meta/checkpoints`` (markdown)."""
    rec.log("/meta/config", rr.TextDocument(json.dumps(config, sort_keys=True, indent=2),
                                            media_type=rr.MediaType.TEXT), static=True)
    state = ", ".join(f"{n} ({u})" for n, u in zip(plant.state_names, plant.state_units(), strict=True))
    plant_md = "\n".join(
        [
            f"# Plant `{plant.name}`",
            "",
            f"- MJCF file: `{plant.xml_path}`",
            f"- sha256: `{plant.file_sha256}`",
            f"- control period dt: {plant.control_period_s} s",
            f"- state: {state}",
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


def log_series_styles(rec: rr.RecordingStream, root: str, plant: Plant, method: str, method_index: int,
                      with_delta: bool) -> None:
    """Static SeriesLines/SeriesPoints (name, colour, width or marker) for every series of a sim."""
    for s in series_styles(plant, method, method_index, with_delta):
        style: Any = (
            rr.SeriesPoints(colors=[s.color], names=[s.name], markers=[s.marker], marker_sizes=[3.0])
            if s.marker
            else rr.SeriesLines(colors=[s.color], names=[s.name], widths=[s.width])
        )
        rec.log(f"{root}/{s.entity}", style, static=True)


def log_completed(rec: rr.RecordingStream, last_step: Mapping[str, int]) -> None:
    """The completion marker: recording property ``completed`` (methods, last step of each)."""
    rec.send_property(COMPLETED_PROPERTY, rr.AnyValues(methods=list(last_step),
                                                       last_step=[int(v) for v in last_step.values()]))


# ---------------------------------------------------------------------------------------
# per-step logging, one function per kind of entity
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


# ---------------------------------------------------------------------------------------
# the recorder
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Pending:
    """Blocks of one method not sent yet: steps [start, stop), per array a list of
    (S, n, ...) slices of the recorded simulations, and the latest ``diverged_at`` (S,)."""

    start: int
    stop: int
    arrays: dict[str, list[np.ndarray]]
    diverged_at: np.ndarray | None = None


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
        the file keeps being written. A connected recorder sends every block at once.
    chunk_steps:
        most steps of one method buffered before they are sent (>= 1).

    Call :meth:`finish` when the run is complete (writes the completion marker, then
    closes); :meth:`close` alone records an interrupted run. As a context manager the
    recorder finishes on a normal exit and only closes on an exception.
    """

    def __init__(
        self,
        target: str | Path | rr.RecordingStream,
        setup: RecordedSetup,
        sim_ids: Iterable[int],
        connect: bool | str = False,
        chunk_steps: int = CHUNK_STEPS,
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
        if isinstance(chunk_steps, bool) or not isinstance(chunk_steps, int) or chunk_steps < 1:
            raise ConfigError(f"chunk_steps={chunk_steps!r}: expected an integer >= 1")
        config_map: Mapping[str, Any] = json.loads(config_json(setup.settings))  # validates first
        checkpoint_hashes = dict(setup.checkpoint_hashes)

        self.plant = plant
        self.dt_s = float(plant.control_period_s)
        self.model: mujoco.MjModel = plant.model
        self._data = mujoco.MjData(self.model)
        self.geoms, self.skipped_geoms = geom_shapes(self.model)
        self.tendons = spatial_tendons(self.model)
        moving = sorted({int(self.model.geom_bodyid[g]) for g in range(self.model.ngeom)} - {0})
        self.body_ids: tuple[int, ...] = tuple(moving)
        self.body_names: tuple[str, ...] = tuple(
            object_name(self.model, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in moving
        )
        self.delta = None if setup.delta is None else float(setup.delta)
        self.chunk_steps = chunk_steps if connect is False else 1
        self._next_start: dict[str, int] = {m: 0 for m in self.methods}
        self._pending: dict[str, _Pending] = {}
        self._closed = False
        self._connected = connect is not False
        self._viewer_lost = False

        blueprint = default_blueprint(plant, self.methods, self.sim_ids, self.delta is not None)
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
        for i, m in enumerate(self.methods):
            for k in self.sim_ids:
                root = sim_root(m, k)
                log_plant_geometry(self.rec, root, self.geoms, self.tendons)
                log_series_styles(self.rec, root, plant, m, i, self.delta is not None)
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
        """Take steps [start, stop) of ``method`` for the recorded simulations.

        ``arrays`` holds Trace arrays sliced to the block: (N, stop-start, ...) each, the
        (N, T+1) arrays (``x_true``, ``battery_j``, ``queue``) sliced [start, stop) too (an
        extra final row is accepted and ignored). ``diverged_at`` (N,) is optional. The
        steps are buffered and sent with the method's other buffered steps (see the class).
        """
        n = self._check_block(method, start, stop, arrays)
        for other in [m for m in self._pending if m != method]:
            self._send_pending(other)
        keys = tuple(k for k in _KEPT if k in arrays)
        pending = self._pending.get(method)
        if pending is not None and (pending.stop != start or tuple(pending.arrays) != keys):
            self._send_pending(method)  # a gap or other arrays: not one column
            pending = None
        if pending is None:
            pending = self._pending[method] = _Pending(start, start, {k: [] for k in keys})
        sims = list(self.sim_ids)
        for key in keys:
            pending.arrays[key].append(np.asarray(arrays[key])[sims, :n].astype(np.float64))
        if arrays.get("diverged_at") is not None:
            pending.diverged_at = np.asarray(arrays["diverged_at"])[sims]
        pending.stop = stop
        self._next_start[method] = stop
        if pending.stop - pending.start >= self.chunk_steps:
            self._send_pending(method)

    def _send_pending(self, method: str) -> None:
        """Send the buffered steps of ``method``: per sim and entity one ``send_columns``."""
        pending = self._pending.pop(method, None)
        if pending is None:
            return
        start, stop = pending.start, pending.stop
        times = _time_columns(np.arange(start, stop, dtype=np.int64), self.dt_s)
        arrays = {k: np.concatenate(v, axis=1) for k, v in pending.arrays.items()}
        for i, k in enumerate(self.sim_ids):
            root = sim_root(method, k)
            qpos = self.plant.qpos_qvel_from_state(arrays["x_true"][i])[0]
            kin = body_poses_and_tendons(self.model, self._data, qpos, self.body_ids, self.tendons)
            send_body_poses(self.rec, root, self.body_names, times, kin.pos, kin.quat_xyzw)
            if self.tendons:
                send_tendons(self.rec, root, self.tendons, times, kin.tendon_strips)
            for spec in SERIES:
                if spec.key not in arrays:
                    continue
                values = spec.values(arrays[spec.key][i])
                if spec.per is None:
                    send_scalar_series(self.rec, f"{root}/{spec.entity}", times, values)
                    continue
                names = self.plant.state_names if spec.per == "state" else self.plant.control_names
                for j, name in enumerate(names):
                    send_scalar_series(self.rec, f"{root}/{series_entity(spec, name)}", times, values[:, j])
            if self.delta is not None:
                send_scalar_series(self.rec, f"{root}/{DELTA_ENTITY}", times, np.full(stop - start, self.delta))
            if pending.diverged_at is not None:
                d = int(pending.diverged_at[i])
                if start <= d < stop:
                    send_divergence(self.rec, root, _time_columns(np.array([d], dtype=np.int64), self.dt_s))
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

    def finish(self) -> None:
        """The run is complete: send what is buffered, write the completion marker last, close."""
        if self._closed:
            raise RuntimeError("RunRecorder is closed")
        for m in list(self._pending):
            self._send_pending(m)
        log_completed(self.rec, {m: s - 1 for m, s in self._next_start.items() if s > 0})
        self.close()

    def close(self) -> None:
        """Send what is buffered, flush and, for a recorder that opened its own file, finish
        the file (footer). Writes no completion marker (see :meth:`finish`). Idempotent."""
        if self._closed:
            return
        for m in list(self._pending):
            self._send_pending(m)
        self._closed = True
        self._flush()
        if self._owns_stream:
            self.rec.disconnect()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None and not self._closed:
            self.finish()
        else:
            self.close()
