"""Wireless layer: Rician links, Lyapunov SC scheduler, sensor battery/AoI/queue, actuator cache.

Pure numpy/scipy (cvxpy only for the scheduler's reference), vectorised over N
simulations, independent of the plants.
"""

from wncs_mj.wireless.actuator import ACTUATOR_POLICIES, ActuatorCache
from wncs_mj.wireless.channel import (
    RicianChannel,
    RicianChannelConfig,
    db_to_linear,
    dbm_per_hz_to_w_per_hz,
    linear_to_db,
)
from wncs_mj.wireless.scheduler import (
    LyapunovScheduler,
    RelaxedDecision,
    ScheduleDecision,
    SchedulerConfig,
    error_constraint_coefficients,
)
from wncs_mj.wireless.sensor import Sensor, SensorConfig

__all__ = [
    "ACTUATOR_POLICIES",
    "ActuatorCache",
    "LyapunovScheduler",
    "RelaxedDecision",
    "RicianChannel",
    "RicianChannelConfig",
    "ScheduleDecision",
    "SchedulerConfig",
    "Sensor",
    "SensorConfig",
    "db_to_linear",
    "dbm_per_hz_to_w_per_hz",
    "error_constraint_coefficients",
    "linear_to_db",
]
