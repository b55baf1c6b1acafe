"""Replayable rerun recordings of closed-loop runs.

``schema`` (entity layout, series, styles, blueprint), ``writer`` (:class:`RunRecorder`),
``reader`` (:func:`summarize_recording`), ``geometry`` (MuJoCo geoms, poses, tendons).
"""

from wncs_mj.recording.reader import RecordingSummary, summarize_recording
from wncs_mj.recording.schema import (
    APPLICATION_ID,
    COMPLETED_PROPERTY,
    SERIES,
    SIM_TIME_TIMELINE,
    STEP_TIMELINE,
    RecordedSetup,
    RecordingError,
    RecordingHeader,
    default_blueprint,
    sim_root,
)
from wncs_mj.recording.writer import RunRecorder

__all__ = [
    "APPLICATION_ID",
    "COMPLETED_PROPERTY",
    "SERIES",
    "SIM_TIME_TIMELINE",
    "STEP_TIMELINE",
    "RecordedSetup",
    "RecordingError",
    "RecordingHeader",
    "RecordingSummary",
    "RunRecorder",
    "default_blueprint",
    "sim_root",
    "summarize_recording",
]
