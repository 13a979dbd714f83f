"""The service naming scheme (mirrors `teleopd_ipc_schemas::service`).

Every publish-subscribe service has an event service of the same name that
the publisher notifies after each send; subscribers block on it.
"""

from __future__ import annotations


def landmarks(side: str) -> str:
    """`teleop/<side>/landmarks` — HandLandmarks."""
    return f"teleop/{side}/landmarks"


def wrist_pose(side: str) -> str:
    """`teleop/<side>/wrist_pose` — WristPose."""
    return f"teleop/{side}/wrist_pose"


def targets(side: str, robot: str) -> str:
    """`teleop/<side>/<robot>/targets` — JointTargets."""
    return f"teleop/{side}/{robot}/targets"


def command(side: str, robot: str) -> str:
    """`teleop/<side>/<robot>/command` — HandCommand."""
    return f"teleop/{side}/{robot}/command"


def state(side: str, robot: str) -> str:
    """`teleop/<side>/<robot>/state` — HandState."""
    return f"teleop/{side}/{robot}/state"


def predicted(side: str, robot: str) -> str:
    """`teleop/<side>/<robot>/predicted` — JointPrediction."""
    return f"teleop/{side}/{robot}/predicted"


def stage_status(stage: str) -> str:
    """`teleop/stage/<stage>/status` — StageStatus."""
    return f"teleop/stage/{stage}/status"


def camera_frames(camera: str) -> str:
    """Reserved for camera frames: `teleop/camera/<name>/frames`."""
    return f"teleop/camera/{camera}/frames"


def camera_hands(camera: str) -> str:
    """`teleop/camera/<name>/hands` — HandImageLandmarks."""
    return f"teleop/camera/{camera}/hands"
