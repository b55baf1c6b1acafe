"""A rerun recording of a shared-channel scenario (:mod:`wncs_mj.loop.multi_loop`).

Per recorded simulation i, one tab: every loop's plant in one 3D view, side by side
in a grid (loop k under ``/loop<k>/sim_<i>``, the single-loop recording's layout with the
loop in place of the method, moved by a static translation so that the drawings do not
overlap, :func:`grid_offsets_m`), and beside it the channel's per-step grants as one timeline (each loop's
``channel/granted``: loop k's lane at height k, k + 0.8 where it was granted the
channel), the number of packets sent against the capacity C (``/channel/sim_<i>``),
each loop's AoI, battery and true-state cost, one colour per loop everywhere. Static metadata as in the
single-loop recording (``/meta/config``, ``/meta/plant``, ``/meta/checkpoints``), the
completion marker last (:func:`wncs_mj.recording.writer.log_completed`, one entry per
loop: ``loop<k>``).

Written after the run from the result's traces (a scenario's loops are coupled, so the
recording is of a finished run; ``wncs replay`` tells a file without the marker as
incomplete).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wncs_mj.errors import ConfigError
from wncs_mj.recording.geometry import body_poses_and_tendons, geom_shapes, object_name, spatial_tendons
from wncs_mj.recording.schema import (APPLICATION_ID, STEP_TIMELINE, component_color, config_json,
                                      metadata_views, plant_eye, sim_root)
from wncs_mj.recording.writer import (_time_columns, log_completed, log_plant_geometry, send_body_poses,
                                      send_scalar_series, send_tendons)

if TYPE_CHECKING:
    from wncs_mj.loop.multi_loop import MultiLoopResult, MultiLoopSetup
    from wncs_mj.plants import Plant

GAP_M = 0.6
"""Free space between two loops' drawings (m)."""

LANE_HEIGHT = 0.8
"""A granted step's height above its loop's lane in the grants timeline."""


def loop_label(k: int, plant_name: str, method: str) -> str:
    """``"k plant:method"``: how a loop is named in views and legends."""
    return f"{k} {plant_name}:{method}"


def _moving_bodies(model: mujoco.MjModel) -> tuple[tuple[int, ...], tuple[str, ...]]:
    ids = tuple(sorted({int(model.geom_bodyid[g]) for g in range(model.ngeom)} - {0}))
    return ids, tuple(object_name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in ids)


def plant_width_m(plant: "Plant") -> float:
    """The x-extent (m) of the plant's drawing at its target state: body origins plus the
    largest geom size, at least 0.5 m."""
    model = plant.model
    data = mujoco.MjData(model)
    ids, _ = _moving_bodies(model)
    qpos = plant.qpos_qvel_from_state(np.asarray(plant.target_state, float)[None])[0]
    kin = body_poses_and_tendons(model, data, qpos, ids, [])
    xs = kin.pos[0, :, 0] if len(ids) else np.zeros(1)
    drawn = [g for g in range(model.ngeom) if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    size = float(np.max(model.geom_size[drawn, :2])) if drawn else 0.1
    static = [float(abs(model.geom_pos[g, 0]) + model.geom_size[g, 0]) for g in range(model.ngeom)
              if int(model.geom_bodyid[g]) == 0 and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    half = max([float(np.max(np.abs(xs))) + size] + static)
    return max(2.0 * half, 0.5)


ROW_DEPTH_M = 2.5
"""Distance between two rows of loops along y (m)."""


def grid_offsets_m(widths_m: Sequence[float]) -> np.ndarray:
    """(K, 3) translations placing K drawings of x-extents ``widths_m`` (m) in a grid of
    ceil(sqrt(K)) columns (cells as wide as the widest drawing plus :data:`GAP_M`, rows
    :data:`ROW_DEPTH_M` apart along y), centred on the origin; loop k in row k // columns."""
    k = len(widths_m)
    cols = int(np.ceil(np.sqrt(k)))
    rows = -(-k // cols)
    cell = max(widths_m) + GAP_M
    out = np.zeros((k, 3))
    for i in range(k):
        out[i, 0] = (i % cols - (cols - 1) / 2) * cell
        out[i, 1] = ((rows - 1) / 2 - i // cols) * ROW_DEPTH_M
    return out


def record_multi_loop(path: str | Path, setup: "MultiLoopSetup", result: "MultiLoopResult",
                      sim_ids: Sequence[int] = (0,)) -> Path:
    """Write the scenario's recording (module docstring) to ``path`` (``.rrd``).

    Args:
        path: the file; its folder must exist.
        setup, result: the scenario and its finished run.
        sim_ids: simulations to record (distinct, < N).

    Returns:
        the path written.

    Raises:
        ConfigError: a bad path or simulation index.
    """
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError(f"recording path must end in .rrd, got {str(path)!r}")
    if not path.parent.is_dir():
        raise ConfigError(f"recording folder {str(path.parent)!r} does not exist")
    n, T, K = result.grants.shape
    ids = tuple(int(i) for i in sim_ids)
    if not ids or len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) >= n:
        raise ConfigError(f"sim_ids={sim_ids!r}: expected distinct indices in 0..{n - 1}")
    config = setup.config
    plants: list["Plant"] = [None] * K  # type: ignore[list-item]
    for g in setup.groups:
        for k in g.loop_indices:
            plants[k] = g.plant
    labels = [loop_label(k, plants[k].name, config.loops[k].method) for k in range(K)]
    colors = [component_color(k) for k in range(K)]
    offsets = grid_offsets_m([plant_width_m(p) for p in plants])

    rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
    rec.save(path, default_blueprint=_blueprint(ids, labels, config.channels, plants))
    access = config.scheduler if config.mac == "scheduled" else config.mac
    rec.send_recording_name(f"{K} loops, C = {config.channels}, {access}")
    _log_metadata(rec, setup, labels, plants, ids)
    dt = float(setup.settings["dt"])
    times = _time_columns(np.arange(T, dtype=np.int64), dt)
    models = {}
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for i in ids:
        root = sim_root("channel", i)
        for k in range(K):
            plant, lroot = plants[k], sim_root(f"loop{k}", i)
            if plant.name not in models:
                body_ids, body_names = _moving_bodies(plant.model)
                models[plant.name] = (geom_shapes(plant.model)[0], spatial_tendons(plant.model), body_ids,
                                      body_names, mujoco.MjData(plant.model))
            geoms, tendons, body_ids, body_names, data = models[plant.name]
            rec.log(lroot, rr.Transform3D(translation=[float(v) for v in offsets[k]]), static=True)
            log_plant_geometry(rec, lroot, geoms, tendons)
            tr = result.traces[k]
            qpos = plant.qpos_qvel_from_state(tr.x_true[i, :T])[0]
            kin = body_poses_and_tendons(plant.model, data, qpos, body_ids, tendons)
            send_body_poses(rec, lroot, body_names, times, kin.pos, kin.quat_xyzw)
            if tendons:
                send_tendons(rec, lroot, tendons, times, kin.tendon_strips)
            series = {
                f"{lroot}/channel/granted": k + LANE_HEIGHT * result.grants[i, :, k].astype(float),
                f"{lroot}/sensor/aoi": tr.aoi[i],
                f"{lroot}/sensor/battery_j": tr.battery_j[i, :T],
                f"{lroot}/cost/true": result.true_cost[k][i],
            }
            for entity, values in series.items():
                rec.log(entity, rr.SeriesLines(colors=[colors[k]], names=[labels[k]], widths=[1.5]), static=True)
                send_scalar_series(rec, entity, times, values)
            hit = np.flatnonzero(result.collided[i, :, k]) if result.collided is not None else np.array([], int)
            if hit.size:  # collisions: red crosses on the loop's raised lane, at the steps they happened
                entity = f"{lroot}/channel/collided"
                rec.log(entity, rr.SeriesPoints(colors=[[220, 30, 30]], markers=["cross"], marker_sizes=[4.0],
                                                names=[f"collision ({labels[k]})"]), static=True)
                send_scalar_series(rec, entity, _time_columns(hit.astype(np.int64), dt),
                                   np.full(hit.size, k + LANE_HEIGHT))
        used = result.grants[i].sum(axis=1).astype(float)
        rec.log(f"{root}/used", rr.SeriesLines(colors=[[40, 40, 40]], names=["packets sent"], widths=[1.5]),
                static=True)
        send_scalar_series(rec, f"{root}/used", times, used)
        rec.log(f"{root}/capacity", rr.SeriesLines(colors=[[200, 30, 30]], names=[f"capacity C = "
                                                                                           f"{config.channels}"],
                                                           widths=[1.0]), static=True)
        send_scalar_series(rec, f"{root}/capacity", times, np.full(T, float(config.channels)))
    log_completed(rec, {**{f"loop{k}": T - 1 for k in range(K)}, "channel": T - 1})
    rec.flush(timeout_sec=60.0)
    rec.disconnect()
    return path


def _log_metadata(rec: rr.RecordingStream, setup: "MultiLoopSetup", labels: Sequence[str],
                  plants: Sequence["Plant"], sim_ids: Sequence[int]) -> None:
    """Static ``/meta/config`` (JSON), ``/meta/plant`` (the loops) and ``/meta/checkpoints``."""
    rec.log("/meta/config", rr.TextDocument(json.dumps(json.loads(config_json(setup.settings)), sort_keys=True,
                                                       indent=2), media_type=rr.MediaType.TEXT), static=True)
    lines = [f"# {len(labels)} loops sharing C = {setup.config.channels} SC packets per step",
             "", f"- medium access: {setup.config.mac}"
             + (f" ({setup.config.scheduler})" if setup.config.mac == "scheduled" else ""),
             f"- recorded simulations: {', '.join(map(str, sim_ids))}", "", "| loop | plant file | sha256 |",
             "|---|---|---|"]
    lines += [f"| {lab} | `{p.xml_path}` | `{p.file_sha256[:16]}…` |" for lab, p in zip(labels, plants)]
    rec.log("/meta/plant", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    rows = ["| plant:method | checkpoint sha256 |", "|---|---|"]
    rows += [f"| {key} | `{sha}` |" for key, sha in setup.settings.get("checkpoint_sha256", {}).items()]
    rec.log("/meta/checkpoints", rr.TextDocument("\n".join(rows), media_type=rr.MediaType.MARKDOWN), static=True)


def _series(name: str, contents: list[str], axis: rrb.ScalarAxis | None = None,
            legend: bool = False) -> rrb.TimeSeriesView:
    """A time-series view; only the grants and capacity views show a legend (the loops'
    colours are the same in every view, so one legend names them without covering data)."""
    return rrb.TimeSeriesView(origin="/", contents=contents, name=name, axis_y=axis,
                              plot_legend=rrb.PlotLegend(corner=rrb.components.Corner2D.LeftTop, visible=legend))


def _blueprint(sim_ids: Sequence[int], labels: Sequence[str], channels: int,
               plants: Sequence["Plant"]) -> rrb.Blueprint:
    """Per simulation a tab: every loop's plant in its own view of a grid (each camera
    framing that plant's reach, named by the loop, so which fell is seen at a glance)
    beside the channel's and the loops' time series."""
    K = len(labels)
    tabs = []
    for i in sim_ids:
        loops = [sim_root(f"loop{k}", i) for k in range(K)]
        channel = sim_root("channel", i)
        views = [rrb.Spatial3DView(origin=f"{r}/plant", name=labels[k],
                                   eye_controls=plant_eye(plants[k], f"{r}/plant"))
                 for k, r in enumerate(loops)]
        tabs.append(rrb.Horizontal(
            rrb.Vertical(rrb.Grid(*views, grid_columns=int(np.ceil(np.sqrt(K)))),
                         metadata_views(), row_shares=[5, 1]),
            rrb.Vertical(
                _series("channel grants: loop k's lane at k, raised where sent; x: collided",
                        [f"{r}/channel/granted" for r in loops] + [f"{r}/channel/collided" for r in loops],
                        rrb.ScalarAxis(range=(-0.3, K + 1.6), zoom_lock=False), legend=True),
                _series("packets sent per step vs capacity C", [f"{channel}/used", f"{channel}/capacity"],
                        rrb.ScalarAxis(range=(-0.1, channels + 0.8), zoom_lock=False), legend=True),
                _series("AoI (steps) per loop (colours as in the grants)", [f"{r}/sensor/aoi" for r in loops]),
                _series("battery (J) per loop", [f"{r}/sensor/battery_j" for r in loops]),
                _series("true-state cost per loop", [f"{r}/cost/true" for r in loops]),
            ),
            column_shares=[3, 2], name=f"sim {i}"))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=STEP_TIMELINE), collapse_panels=False)
