"""teleopd plug-in client for Python: ctypes mirrors of the ipc-schemas
messages and blocking, zero-copy iceoryx2 subscriptions.

    from teleopd_client import subscribe_state, views
    with subscribe_state("right", "shadow") as sub:
        for r in sub:
            q = views.positions(r.msg)    # numpy view into shared memory
"""

from . import messages, service, specs, views
from .messages import (
    ALL,
    LANDMARKS,
    MAX_ACTUATORS,
    MAX_JOINTS,
    NAME_LEN,
    SCHEMA_VERSION,
    HandCommand,
    HandLandmarks,
    HandState,
    Header,
    JointPrediction,
    JointTargets,
    LatencySummary,
    Name,
    Registers,
    StageStatus,
    WristPose,
)
from .specs import command_joint_names, shipped_specs, state_joint_names
from .subscriber import (
    PREFIX_ENV,
    ROOT_ENV,
    BusError,
    Qos,
    Received,
    Subscriber,
    config,
    ipc_root,
    make_node,
    monotonic_ns,
    subscribe_command,
    subscribe_landmarks,
    subscribe_predicted,
    subscribe_stage_status,
    subscribe_state,
    subscribe_targets,
    subscribe_wrist_pose,
)

__all__ = [
    "ALL", "LANDMARKS", "MAX_ACTUATORS", "MAX_JOINTS", "NAME_LEN", "PREFIX_ENV", "ROOT_ENV",
    "SCHEMA_VERSION", "BusError", "HandCommand", "HandLandmarks", "HandState", "Header",
    "JointPrediction", "JointTargets", "LatencySummary", "Name", "Qos", "Received", "Registers",
    "StageStatus", "Subscriber", "WristPose", "command_joint_names", "config", "ipc_root",
    "make_node", "messages", "monotonic_ns", "service", "shipped_specs", "specs",
    "state_joint_names", "subscribe_command", "subscribe_landmarks", "subscribe_predicted",
    "subscribe_stage_status", "subscribe_state", "subscribe_targets", "subscribe_wrist_pose",
    "views",
]
__version__ = "0.1.0"
