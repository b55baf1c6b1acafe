"""Replayable rerun recordings of closed-loop runs (see ``rerun_log`` for the entity layout)."""

from wncs_mj.recording.rerun_log import (
    APPLICATION_ID,
    SERIES,
    SIM_TIME_TIMELINE,
    STEP_TIMELINE,
    RecordedSetup,
    RecordingError,
    RecordingHeader,
    RecordingSummary,
    RunRecorder,
    default_blueprint,
    sim_root,
    summarize_recording,
)

__all__ = [
    "APPLICATION_ID",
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
