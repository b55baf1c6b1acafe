"""What a recording holds and how the viewer lays it out: entity paths, series, styles, blueprint.

Entity layout (``<root>`` = ``/<method>/sim_<k>``, see :func:`sim_root`):

static, once
    ``/meta/config`` (the evaluation config as JSON), ``/meta/plant`` (plant name, MJCF
    file and its sha256, dt, state and control names with units), ``/meta/checkpoints``
    (method -> checkpoint hash), each an ``rr.TextDocument`` with its own text view; the
    recording property ``plant``; per simulation the geoms under
    ``<root>/plant/bodies/<body>/<geom>`` and the series styles (names, colours).

per step (``step`` sequence timeline and ``sim_time`` duration timeline, t * dt s)
    body poses ``<root>/plant/bodies/<body>``, tendon paths ``<root>/plant/tendons/<name>``
    and the scalar series of :data:`SERIES`.

last
    the recording property :data:`COMPLETED_PROPERTY` (methods and their last step),
    written only by :meth:`wncs_mj.recording.RunRecorder.finish`: a file without it is
    an interrupted run.

Views never mix units: each time-series view holds one quantity (or quantities of one
unit: the state entries of one unit, the 0/1 events, Q and Gamma, the errors and delta).
Series that are compared across methods (J_t, AoI, battery) take the method's colour;
state and control components each have their own colour (the controller's belief and
the planned action in a lighter tint of it).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wncs_mj.control.registry import METHODS
from wncs_mj.errors import ConfigError, WncsError

if TYPE_CHECKING:
    from wncs_mj.plants import Plant

APPLICATION_ID = "wncs_mj"
STEP_TIMELINE = "step"
SIM_TIME_TIMELINE = "sim_time"
COMPLETED_PROPERTY = "completed"
"""Recording property written last by a finished run: ``methods`` and ``last_step``."""

RGB = tuple[int, int, int]


class RecordingError(WncsError, ValueError):
    """A recording file is missing, unreadable or not a rerun .rrd file."""


class RecordedSetup(Protocol):
    """What the recorder needs from an evaluation (:class:`wncs_mj.loop.EvaluationSetup`
    has it all; :class:`RecordingHeader` spells it out for recordings of other runs).

    Attributes:
        plant: the evaluated plant (its state map places the bodies).
        settings: every setting (JSON-serialisable mapping), stored as ``/meta/config``.
        methods: the method names ``on_block`` will be called with.
        checkpoint_hashes: method -> checkpoint identity, stored as ``/meta/checkpoints``.
        delta: the scheduler's error threshold drawn beside the error series (None: none).
    """

    @property
    def plant(self) -> Plant: ...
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

    plant: Plant
    settings: Mapping[str, Any]
    methods: Sequence[str]
    checkpoint_hashes: Mapping[str, str] = dataclasses.field(default_factory=dict)
    delta: float | None = None


# ---------------------------------------------------------------------------------------
# colours
# ---------------------------------------------------------------------------------------

#: Tableau-10, the palette components and unknown methods cycle through.
PALETTE: tuple[RGB, ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
#: The names of the palette's colours, as titles name them (no legend over the data).
PALETTE_NAMES: tuple[str, ...] = ("blue", "orange", "green", "red", "purple", "brown", "pink", "grey",
                                  "olive", "cyan")
#: One colour per known method, the same in every recording and comparison view.
METHOD_COLORS: dict[str, RGB] = dict(zip(METHODS, ((214, 39, 40), (31, 119, 180), (44, 160, 44),
                                                   (40, 40, 40)), strict=True))


def method_color(method: str, index: int) -> RGB:
    """The colour of ``method`` (a known method's own, else the palette's ``index``-th)."""
    return METHOD_COLORS.get(method, PALETTE[(index + 4) % len(PALETTE)])


def component_color(index: int) -> RGB:
    """The colour of the ``index``-th state (or control) component."""
    return PALETTE[index % len(PALETTE)]


def colour_name(color: RGB) -> str:
    """The name of a palette colour (``(31, 119, 180)`` -> ``blue``), else its RGB."""
    return PALETTE_NAMES[PALETTE.index(color)] if color in PALETTE else "rgb" + str(tuple(color))


def tint(color: RGB, amount: float = 0.55) -> RGB:
    """``color`` mixed with white (amount 0: unchanged, 1: white)."""
    c = np.asarray(color, dtype=np.float64)
    return tuple(int(round(v)) for v in c + (255.0 - c) * amount)  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------
# series
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SeriesSpec:
    """A per-step scalar trace array logged as one time series per column.

    ``key`` is the Trace array; ``entity`` the path below the sim root where ``{name}``
    is replaced by the state/control name of the column (for (N, T, D) and (N, T, D')
    arrays); ``plus_one`` marks (N, T+1) arrays. ``style`` picks the colour: ``method``
    (the method's colour), ``component`` / ``component_tint`` (the column's component
    colour, full or tinted) or ``fixed`` (``color``). ``marker`` draws points with that
    marker instead of a line (0/1 events); ``view`` names the time-series view (one unit
    per view); ``unit`` is the quantity's unit (for per-state series: the state entry's).
    """

    key: str
    entity: str
    label: str
    view: str
    unit: str
    style: str = "fixed"
    color: RGB = (0, 0, 0)
    per: str | None = None  # "state" | "control" | None
    plus_one: bool = False
    marker: str | None = None
    width: float = 1.5
    scale: float = 1.0
    log10: bool = False

    def values(self, raw: np.ndarray) -> np.ndarray:
        """The logged values of the trace column ``raw``: times ``scale`` (engineering
        units: W -> nW), and with ``log10`` their log10 with 0 as the floor
        :data:`LOG10_FLOOR` (rerun's plots have no log axis; NaN stays NaN)."""
        v = np.asarray(raw, dtype=np.float64) * self.scale
        if self.log10:
            with np.errstate(invalid="ignore"):
                v = np.where(np.isnan(v), np.nan, np.log10(np.maximum(v, LOG10_FLOOR)))
        return v


LOG10_FLOOR = 1e-12
"""The smallest value a log10 series shows (a zero cost is drawn at log10 1e-12 = -12)."""


#: The scalar series every block logs (when the array is in the block).
SERIES: tuple[SeriesSpec, ...] = (
    SeriesSpec("x_true", "state/{name}/true", "{name} true", "state", "", "component", per="state",
               plus_one=True, width=2.5),
    SeriesSpec("x_tilde", "state/{name}/controller", "{name} controller", "state", "", "component_tint",
               per="state", width=1.5),
    SeriesSpec("u_planned", "action/{name}/planned", "{name} planned", "action", "plant input",
               "component_tint", per="control", width=1.5),
    SeriesSpec("u_applied", "action/{name}/applied", "{name} applied", "action", "plant input",
               "component", per="control", width=2.5),
    SeriesSpec("scheduled", "comms/scheduled", "scheduled a_t", "events", "0/1", color=(148, 103, 189),
               marker="circle"),
    SeriesSpec("sc_delivered", "comms/sc_delivered", "SC delivered", "events", "0/1", color=(23, 190, 207),
               marker="diamond"),
    SeriesSpec("ca_delivered", "comms/ca_delivered", "CA delivered", "events", "0/1", color=(188, 189, 34),
               marker="cross"),
    SeriesSpec("sc_power_w", "comms/sc_power_nw", "SC power", "sc_power", "nW", color=(140, 86, 75),
               scale=1e9),
    SeriesSpec("aoi", "sensor/aoi", "AoI", "aoi", "steps", "method"),
    SeriesSpec("battery_j", "sensor/battery_j", "battery", "battery", "J", "method", plus_one=True),
    SeriesSpec("queue", "scheduler/queue", "virtual queue Q", "queue", "transmissions", color=(31, 119, 180),
               plus_one=True),
    SeriesSpec("gamma", "scheduler/gamma", "Gamma", "queue", "transmissions", color=(255, 127, 14)),
    SeriesSpec("cost", "cost/J", "J_t", "cost", "belief cost", "method"),
    SeriesSpec("cost", "cost_log10/J", "log10 J_t", "cost_log10", "log10 belief cost", "method",
               log10=True),
    SeriesSpec("error_estimate", "error/estimate", "estimated error", "error", "state norm",
               color=(255, 127, 14)),
    SeriesSpec("error_true", "error/true", "true error", "error", "state norm", color=(31, 119, 180)),
)
DELTA_ENTITY = "error/delta"
DELTA_COLOR: RGB = (0, 0, 0)
SERIES_BY_KEY: dict[str, SeriesSpec] = {s.key: s for s in SERIES if not s.log10}


@dataclasses.dataclass(frozen=True)
class SeriesStyle:
    """The static style of one series entity: its path below the sim root, name, colour."""

    entity: str
    name: str
    color: RGB
    width: float
    marker: str | None


def sim_root(method: str, sim_id: int) -> str:
    """Entity path of one recorded simulation: ``/<method>/sim_<k>``."""
    return f"/{rr.escape_entity_path_part(method)}/sim_{sim_id}"


def series_entity(spec: SeriesSpec, name: str | None = None) -> str:
    """Entity path (below the sim root) of a series column."""
    if spec.per is None:
        return spec.entity
    if name is None:
        raise ConfigError(f"series {spec.key!r} needs a {spec.per} name")
    return spec.entity.format(name=rr.escape_entity_path_part(name))


def series_styles(plant: Plant, method: str, method_index: int, with_delta: bool) -> list[SeriesStyle]:
    """Every series entity of one simulation of ``method`` with its name and colour."""
    styles: list[SeriesStyle] = []
    for spec in SERIES:
        names = plant.state_names if spec.per == "state" else plant.control_names if spec.per else (None,)
        for j, name in enumerate(names):
            if spec.style == "method":
                color = method_color(method, method_index)
            elif spec.style in ("component", "component_tint"):
                color = component_color(j)
                color = tint(color) if spec.style == "component_tint" else color
            else:
                color = spec.color
            label = spec.label.format(name=name) if name is not None else spec.label
            if spec.style == "method":
                label = f"{method} {label}"
            styles.append(SeriesStyle(series_entity(spec, name), label, color, spec.width, spec.marker))
    if with_delta:
        styles.append(SeriesStyle(DELTA_ENTITY, "delta", DELTA_COLOR, 1.0, None))
    return styles


def config_json(config: Mapping[str, Any] | Any) -> str:
    """The config (a mapping or a dataclass) as sorted, indented JSON."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    if not isinstance(config, Mapping):
        raise ConfigError(f"config must be a mapping or a dataclass, got {type(config).__name__}")
    return json.dumps(config, sort_keys=True, indent=2, default=_json_default)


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


# ---------------------------------------------------------------------------------------
# the default blueprint
# ---------------------------------------------------------------------------------------

META_DOCUMENTS: tuple[tuple[str, str], ...] = (
    ("/meta/plant", "plant"), ("/meta/config", "config"), ("/meta/checkpoints", "checkpoints"))
"""(entity, tab name) of the static text documents the recorder writes."""

#: legend placement: hidden where a view holds one series (its title names it), else in a
#: corner, with the 0/1 event axis given headroom above 1 for it.
_NO_LEGEND = rrb.PlotLegend(visible=False)
_EVENT_AXIS = rrb.ScalarAxis(range=(-0.15, 2.1), zoom_lock=False)


def metadata_views() -> rrb.Tabs:
    """One text view per metadata document, as tabs (a text view shows one document:
    rerun 0.41 refuses a view over ``/meta`` with "can only show one text document")."""
    return rrb.Tabs(*[rrb.TextDocumentView(origin=e, name=n) for e, n in META_DOCUMENTS])


def _series_view(name: str, contents: Sequence[str], several: bool,
                 corner: rrb.components.Corner2D = rrb.components.Corner2D.RightTop,
                 axis: rrb.ScalarAxis | None = None) -> rrb.TimeSeriesView:
    legend = rrb.PlotLegend(corner=corner, visible=True) if several else _NO_LEGEND
    return rrb.TimeSeriesView(origin="/", contents=list(contents), name=name, plot_legend=legend,
                              axis_y=axis)


def state_unit_groups(plant: Plant) -> list[tuple[str, list[str]]]:
    """The state names grouped by unit, in state order: [(unit, [names])]."""
    groups: dict[str, list[str]] = {}
    for name, unit in zip(plant.state_names, plant.state_units(), strict=True):
        groups.setdefault(unit, []).append(name)
    return list(groups.items())


def sim_views(plant: Plant, root: str, with_delta: bool) -> tuple[list[rrb.View], list[rrb.View]]:
    """The time-series views of one simulation: (dynamics column, communication column)."""
    esc = rr.escape_entity_path_part
    index = {n: j for j, n in enumerate(plant.state_names)}
    dynamics: list[rrb.View] = [
        # no legend over the curves: the title names each entry's colour
        _series_view(f"state ({unit}): " + ", ".join(f"{n} {colour_name(component_color(index[n]))}"
                                                      for n in names) + "; thick true, thin controller",
                     [f"{root}/state/{esc(n)}/**" for n in names], False)
        for unit, names in state_unit_groups(plant)
    ]
    dynamics.append(_series_view(f"action {', '.join(plant.control_names)} (plant input): applied vs planned",
                                 [f"{root}/action/**"], True))
    dynamics.append(_series_view("prediction error vs delta (state norm)", [f"{root}/error/**"], True))
    dynamics.append(_series_view("belief cost log10 J_t (log10 of 0 drawn at -12)", [f"{root}/cost_log10/**"], False))
    comms: list[rrb.View] = [
        _series_view("events (0/1): scheduled, SC and CA delivered",
                     [f"{root}/comms/scheduled", f"{root}/comms/sc_delivered", f"{root}/comms/ca_delivered"],
                     True, rrb.components.Corner2D.LeftTop, _EVENT_AXIS),
        _series_view("SC transmit power (nW)", [f"{root}/comms/sc_power_nw"], False),
        _series_view("AoI (steps)", [f"{root}/sensor/aoi"], False),
        _series_view("battery (J)", [f"{root}/sensor/battery_j"], False),
        _series_view("virtual queue Q and Gamma (transmissions)", [f"{root}/scheduler/**"], True),
    ]
    return dynamics, comms


def compare_views(methods: Sequence[str], k: int) -> list[rrb.View]:
    """Views drawing one series per method (each in its method's colour, named by it)."""
    roots = [sim_root(m, k) for m in methods]
    return [
        _series_view(f"belief cost log10 J_t, sim {k}", [f"{r}/cost_log10/**" for r in roots], True),
        _series_view(f"AoI (steps), sim {k}", [f"{r}/sensor/aoi" for r in roots], True),
        _series_view(f"battery (J), sim {k}", [f"{r}/sensor/battery_j" for r in roots], True),
    ]


CAMERA_MARGIN = 2.6
"""Camera distance over the plant's reach: the whole reach sphere fits the view."""


def plant_eye(plant: Plant, origin: str) -> rrb.EyeControls3D:
    """A camera that frames all the plant can reach (:func:`~wncs_mj.recording.geometry.plant_frame`)
    seen along its first hinge's axis, following the slider's body (a cart) when it has
    one, so a fallen or travelling plant stays in view. ``origin`` is the view's origin
    (``<sim root>/plant``)."""
    from wncs_mj.recording.geometry import plant_frame

    qpos = plant.qpos_qvel_from_state(np.asarray(plant.target_state, float)[None])[0][0]
    f = plant_frame(plant.model, qpos)
    side = f.view_axis if abs(float(f.view_axis[2])) < 0.9 else np.array([0.0, -1.0, 0.0])
    eye = f.center - side * CAMERA_MARGIN * f.radius_m + np.array([0.0, 0.0, 0.25 * f.radius_m])
    tracking = (f"{origin}/bodies/{rr.escape_entity_path_part(f.slider)}" if f.slider else None)
    return rrb.EyeControls3D(position=[float(v) for v in eye], look_target=[float(v) for v in f.center],
                             eye_up=[0.0, 0.0, 1.0], tracking_entity=tracking)


def default_blueprint(plant: Plant, methods: Sequence[str], sim_ids: Sequence[int],
                      with_delta: bool = True) -> rrb.Blueprint:
    """One tab comparing the methods' first recorded simulation, then a tab per method and sim."""
    tabs: list[rrb.Container] = []
    if len(methods) > 1 and sim_ids:
        k = sim_ids[0]
        tabs.append(
            rrb.Horizontal(
                rrb.Grid(*[rrb.Spatial3DView(origin=f"{sim_root(m, k)}/plant", name=f"{m} sim {k}",
                                             eye_controls=plant_eye(plant, f"{sim_root(m, k)}/plant"))
                           for m in methods]),
                rrb.Vertical(*compare_views(methods, k)),
                column_shares=[1, 1],
                name=f"compare sim {k}",
            )
        )
    for m in methods:
        for k in sim_ids:
            root = sim_root(m, k)
            dynamics, comms = sim_views(plant, root, with_delta)
            tabs.append(
                rrb.Horizontal(
                    rrb.Vertical(rrb.Spatial3DView(origin=f"{root}/plant", name="plant",
                                                   eye_controls=plant_eye(plant, f"{root}/plant")),
                                 metadata_views(),
                                 row_shares=[3, 2]),
                    rrb.Vertical(*dynamics),
                    rrb.Vertical(*comms),
                    column_shares=[2, 3, 3],
                    name=f"{m} sim {k}",
                )
            )
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=STEP_TIMELINE), collapse_panels=False)
