"""Sampling missions: the state machine (`state`) and the durable task / sample store (`store`)."""

from usvd.mission.state import IllegalTransition, Mission, MissionState, Transition
from usvd.mission.store import (
    MissionStore,
    PutResult,
    Rack,
    SampleRecord,
    SampleTask,
    StoreError,
    TaskConflict,
    TaskStatus,
    UnknownTask,
)

__all__ = [
    "IllegalTransition",
    "Mission",
    "MissionState",
    "MissionStore",
    "PutResult",
    "Rack",
    "SampleRecord",
    "SampleTask",
    "StoreError",
    "TaskConflict",
    "TaskStatus",
    "Transition",
    "UnknownTask",
]
