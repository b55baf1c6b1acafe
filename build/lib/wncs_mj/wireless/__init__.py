"""Wireless layer: Rician links, the links' packet rules and medium access (one loop, or
K loops sharing C channels: :mod:`wncs_mj.wireless.link`), Lyapunov SC scheduler,
packet delays, sensor battery/AoI/queue, actuator cache.

Pure numpy/scipy (cvxpy only for the scheduler's reference), vectorised over N
simulations, independent of the plants.
"""

from wncs_mj.wireless.actuator import ACTUATOR_POLICIES, ActuatorCache, ActuatorPolicy
from wncs_mj.wireless.channel import (
    RicianChannel,
    RicianChannelConfig,
    db_to_linear,
    dbm_per_hz_to_w_per_hz,
    linear_to_db,
)
from wncs_mj.wireless.delay import DELAY_FORMS, DELAY_KINDS, DelayKind, DelaySpec, parse_delay
from wncs_mj.wireless.joint_scheduler import (
    SCHEDULERS,
    GreedyAoIScheduler,
    JointDecision,
    JointScheduler,
    JointSchedulerConfig,
    LyapunovJointScheduler,
    RandomScheduler,
    RoundRobinScheduler,
    build_joint_scheduler,
)
from wncs_mj.wireless.link import (
    MEDIUM_ACCESS,
    CaLink,
    MediumAccess,
    MediumAccessConfig,
    ScLink,
    build_medium_access,
    fading_ok,
)
from wncs_mj.wireless.scheduler import (
    DecisionTerms,
    LyapunovScheduler,
    RelaxedDecision,
    ScheduleDecision,
    SchedulerConfig,
    decision_terms,
    error_constraint_coefficients,
)
from wncs_mj.wireless.sensor import Sensor, SensorConfig

__all__ = [
    "ACTUATOR_POLICIES",
    "ActuatorCache",
    "ActuatorPolicy",
    "CaLink",
    "DelayKind",
    "MEDIUM_ACCESS",
    "MediumAccess",
    "MediumAccessConfig",
    "ScLink",
    "build_medium_access",
    "fading_ok",
    "DELAY_FORMS",
    "DELAY_KINDS",
    "DecisionTerms",
    "DelaySpec",
    "GreedyAoIScheduler",
    "JointDecision",
    "JointScheduler",
    "JointSchedulerConfig",
    "LyapunovJointScheduler",
    "LyapunovScheduler",
    "RandomScheduler",
    "RelaxedDecision",
    "RicianChannel",
    "RicianChannelConfig",
    "RoundRobinScheduler",
    "SCHEDULERS",
    "ScheduleDecision",
    "SchedulerConfig",
    "Sensor",
    "SensorConfig",
    "build_joint_scheduler",
    "db_to_linear",
    "dbm_per_hz_to_w_per_hz",
    "decision_terms",
    "error_constraint_coefficients",
    "linear_to_db",
    "parse_delay",
]
