"""Reading a recording back (for ``wncs replay``): what it holds and whether it is complete.

A recording is complete only when it holds the completion marker (the recording property
:data:`~wncs_mj.recording.schema.COMPLETED_PROPERTY`) that
:meth:`wncs_mj.recording.RunRecorder.finish` writes last. Methods are listed only where the
file holds per-step data for them (the static geometry and styles of every planned method
are written up front, so they prove nothing).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from pathlib import Path
from typing import Any

from rerun.chunk import RrdReader

from wncs_mj.recording.schema import COMPLETED_PROPERTY, STEP_TIMELINE, RecordingError


@dataclasses.dataclass(frozen=True)
class RecordingSummary:
    """What a .rrd file holds: ids, whether the run finished, methods, sims and steps.

    ``complete`` is True only when the completion marker is present. ``footer`` is False
    for a file whose writer was killed before it closed the file (it is still readable up
    to its last sent chunk). ``methods`` maps each method with per-step data to its
    simulations, ``method_steps`` to its (first, last) step; ``planned`` lists every
    method the recording was set up for. ``steps`` is (first, last) over all methods, or
    None when no per-step data is present.
    """

    path: Path
    application_id: str
    recording_id: str
    complete: bool
    footer: bool
    has_blueprint: bool
    entities: int
    methods: dict[str, tuple[int, ...]]
    method_steps: dict[str, tuple[int, int]]
    planned: tuple[str, ...]
    steps: tuple[int, int] | None
    plant: str | None
    plant_sha256: str | None
    loop_plants: dict[str, str] = dataclasses.field(default_factory=dict)
    """Multi-loop recordings: ``loop<k>`` -> its ``plant:method`` (from ``/meta/plant``)."""

    def lines(self) -> list[str]:
        """Human-readable lines describing the recording."""
        out = [f"{self.path}: rerun recording {self.recording_id} (application {self.application_id})"]
        if self.complete:
            out.append("  complete")
        elif self.footer:
            out.append("  incomplete: the run was interrupted before it finished (no completion marker)")
        else:
            out.append("  incomplete: the writer was stopped before it closed the file; "
                       "readable up to its last block")
        if self.plant:
            out.append(f"  plant: {self.plant} (sha256 {self.plant_sha256})")
        for m, sims in self.methods.items():
            first, last = self.method_steps[m]
            what = (f"loop {m[4:]} ({self.loop_plants[m]})" if m in self.loop_plants
                    else m if self.loop_plants else f"method {m}")
            out.append(f"  {what}: simulations {', '.join(str(k) for k in sims)}, steps {first}..{last}")
        if not self.methods:
            out.append("  no per-step data")
        missing = [m for m in self.planned if m not in self.methods]
        if missing:
            out.append(f"  no data for: {', '.join(missing)}")
        out.append(f"  {self.entities} entities")
        out.append("  default blueprint included" if self.has_blueprint else "  no blueprint")
        return out


def _check_path(p: Path) -> None:
    if not p.exists():
        raise RecordingError(f"recording {str(p)!r} does not exist")
    if not p.is_file():
        raise RecordingError(f"recording {str(p)!r} is not a file")
    if p.suffix != ".rrd":
        raise RecordingError(f"recording {str(p)!r} is not a .rrd file (expected a name ending in .rrd)")


def _sim_of(entity: str) -> tuple[str, int] | None:
    """(method, sim id) of an entity under ``/<method>/sim_<k>``, else None."""
    parts = entity.strip("/").split("/")
    if len(parts) >= 2 and parts[1].startswith("sim_") and parts[1][4:].isdigit():
        return parts[0], int(parts[1][4:])
    return None


def _natural(name: str) -> tuple[Any, ...]:
    """Sort key putting ``loop2`` before ``loop10``."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name))


_LOOP_ROW = re.compile(r"^\|\s*(\d+) (\S+)\s*\|")


def _loop_plants(markdown: str) -> dict[str, str]:
    """``loop<k>`` -> ``plant:method`` from a multi-loop recording's ``/meta/plant`` table
    (rows ``| k plant:method | file | sha |``); empty for a single-plant recording."""
    out = {}
    for line in markdown.splitlines():
        m = _LOOP_ROW.match(line)
        if m:
            out[f"loop{m.group(1)}"] = m.group(2)
    return out


def summarize_recording(path: str | Path) -> RecordingSummary:
    """Read a .rrd file's contents into a :class:`RecordingSummary`.

    Raises RecordingError when the path is missing, not a file, not named ``.rrd`` or
    not a readable rerun recording.
    """
    p = Path(path)
    _check_path(p)
    planned: set[str] = set()
    sims: dict[str, set[int]] = {}
    spans: dict[str, tuple[int, int]] = {}
    entities: set[str] = set()
    plant_name = plant_sha = None
    loop_plants: dict[str, str] = {}
    complete = False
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
                footer = True
            except (RuntimeError, ValueError):
                footer = False
            for chunk in reader.stream(store=store):
                ent = chunk.entity_path
                entities.add(ent)
                owner = _sim_of(ent)
                if owner is not None:
                    planned.add(owner[0])
                if ent == "/__properties/plant":
                    rb = chunk.to_record_batch()
                    for name in rb.schema.names:
                        field = name.split(":")[-1]
                        if field == "name":
                            plant_name = str(rb.column(name).to_pylist()[-1][0])
                        elif field == "file_sha256":
                            plant_sha = str(rb.column(name).to_pylist()[-1][0])
                elif ent == f"/__properties/{COMPLETED_PROPERTY}":
                    complete = True
                elif ent == "/meta/plant" and chunk.is_static:
                    rb = chunk.to_record_batch()
                    for name in rb.schema.names:
                        if name.split(":")[-1] == "text":
                            loop_plants.update(_loop_plants(str(rb.column(name).to_pylist()[-1][0])))
                if owner is None or chunk.is_static or STEP_TIMELINE not in chunk.timeline_names:
                    continue
                steps = chunk.to_record_batch().column(STEP_TIMELINE).to_numpy()
                if not len(steps):
                    continue
                m, k = owner
                sims.setdefault(m, set()).add(k)
                lo, hi = int(steps.min()), int(steps.max())
                old = spans.get(m, (lo, hi))
                spans[m] = (min(old[0], lo), max(old[1], hi))
            has_blueprint = bool(reader.blueprints())
    except RecordingError:
        raise
    except (RuntimeError, ValueError, OSError) as exc:
        raise RecordingError(f"{str(p)!r} is not a readable rerun recording: {exc}") from exc
    order = sorted(sims, key=_natural)
    return RecordingSummary(
        path=p,
        application_id=store.application_id,
        recording_id=store.recording_id,
        complete=complete and footer,
        footer=footer,
        has_blueprint=has_blueprint,
        entities=len(entities),
        methods={m: tuple(sorted(sims[m])) for m in order},
        method_steps={m: spans[m] for m in order},
        planned=tuple(sorted(planned, key=_natural)),
        steps=(min(s[0] for s in spans.values()), max(s[1] for s in spans.values())) if spans else None,
        plant=plant_name,
        plant_sha256=plant_sha,
        loop_plants=loop_plants,
    )


SERIES_COLUMNS: tuple[str, ...] = ("entity", "method", "sim", "series", "step", "sim_time", "value")
"""The columns of :func:`series_table` (``wncs replay FILE --to-csv OUT.csv``)."""


def _duration_scale(arrow_type: Any) -> float:
    """Seconds per tick of an arrow duration (or timestamp) type; 1 for a plain number."""
    unit = getattr(arrow_type, "unit", None)
    return {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}.get(unit, 1.0)


def series_table(path: str | Path) -> list[dict[str, Any]]:
    """Every scalar time series of a recording as one tidy table (rerun's own reader,
    :class:`rerun.chunk.RrdReader`): one row per entity and step, columns
    :data:`SERIES_COLUMNS`: ``entity`` its path, ``method`` and ``sim`` where it lies under
    ``/<method>/sim_<k>`` (else empty and -1), ``series`` the rest of the path (e.g.
    ``state/theta/true``), ``step``, ``sim_time`` (s) and ``value`` (the ``Scalars``
    component). Rows sorted by entity, then step.

    Raises:
        RecordingError: the path is not a readable rerun recording.
    """
    p = Path(path)
    _check_path(p)
    rows: list[dict[str, Any]] = []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = RrdReader(p)
            recordings = reader.recordings()
            if not recordings:
                raise RecordingError(f"{str(p)!r} holds no rerun recording")
            for chunk in reader.stream(store=recordings[0]):
                if chunk.is_static or STEP_TIMELINE not in chunk.timeline_names:
                    continue
                rb = chunk.to_record_batch()
                names = rb.schema.names
                if "Scalars:scalars" not in names:
                    continue
                ent = chunk.entity_path
                owner = _sim_of(ent)
                series = "/".join(ent.strip("/").split("/")[2:]) if owner else ent.strip("/")
                # sim_time is a duration timeline (arrow duration): its seconds as a float
                times = (rb.column("sim_time").cast("int64").to_pylist() if "sim_time" in names
                         else [None] * rb.num_rows)
                scale = _duration_scale(rb.schema.field("sim_time").type) if "sim_time" in names else 1.0
                for step, t, vals in zip(rb.column(STEP_TIMELINE).to_pylist(), times,
                                         rb.column("Scalars:scalars").to_pylist()):
                    for v in vals or [None]:
                        rows.append({"entity": ent, "method": owner[0] if owner else "",
                                     "sim": owner[1] if owner else -1, "series": series, "step": int(step),
                                     "sim_time": float(t) * scale if t is not None else float("nan"),
                                     "value": float(v) if v is not None else float("nan")})
    except RecordingError:
        raise
    except (RuntimeError, ValueError, OSError) as exc:
        raise RecordingError(f"{str(p)!r} is not a readable rerun recording: {exc}") from exc
    rows.sort(key=lambda r: (r["entity"], r["step"]))
    return rows

