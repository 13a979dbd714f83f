"""ctypes mirrors of every teleopd message (ipc-schemas/src/lib.rs).

Field names (padding included), order, sizes and the iceoryx2 type names are
identical to the Rust `#[repr(C)]` types; tests/test_layout.py checks them
against the Rust crate. Bump `SCHEMA_VERSION` together with the Rust side.
"""

from __future__ import annotations

import ctypes

SCHEMA_VERSION = 2
MAX_JOINTS = 32
MAX_ACTUATORS = 8
LANDMARKS = 21
NAME_LEN = 32
STAGE_COUNTERS = 16

c_u8, c_u16, c_u32, c_u64 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64
c_i16, c_f32, c_f64 = ctypes.c_int16, ctypes.c_float, ctypes.c_double


class _Message(ctypes.Structure):
    """Base: `type_name()` is what iceoryx2 matches payload types by."""

    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        return cls._type_name

    def to_dict(self) -> dict:
        """A plain-Python deep copy (arrays become lists, names strings)."""
        out = {}
        for name, _ in self._fields_:
            out[name] = _plain(getattr(self, name))
        return out


def _plain(v):
    if isinstance(v, Name):
        return v.as_str()
    if isinstance(v, _Message):
        return v.to_dict()
    if isinstance(v, ctypes.Array):
        return [_plain(x) for x in v]
    return v


class Header(_Message):
    """Common to every message. Times are CLOCK_MONOTONIC ns (`time.monotonic_ns()`)."""

    _type_name = "teleopd_ipc_schemas::Header"
    _fields_ = [
        ("schema_version", c_u32),
        ("source_id", c_u32),
        ("sequence", c_u64),
        ("capture_time_ns", c_u64),
        ("publish_time_ns", c_u64),
    ]


class Name(_Message):
    """A NUL-padded UTF-8 name of up to 32 bytes."""

    _type_name = "teleopd_ipc_schemas::Name"
    _fields_ = [("bytes", c_u8 * NAME_LEN)]

    def as_str(self) -> str:
        raw = bytes(self.bytes)
        return raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")

    def __str__(self) -> str:
        return self.as_str()


class HandLandmarks(_Message):
    """One hand's 21 landmarks (MediaPipe order, metres, canonical wrist frame)."""

    _type_name = "teleopd.HandLandmarks"
    _fields_ = [
        ("header", Header),
        ("side", c_u8),
        ("format", c_u8),
        ("valid", c_u8),
        ("_pad", c_u8),
        ("tracker_status", c_u32),
        ("confidence", c_f32),
        ("_pad2", c_u32),
        ("points", (c_f64 * 3) * LANDMARKS),
        ("wrist_position", c_f64 * 3),
        ("wrist_orientation", c_f64 * 4),
    ]


class WristPose(_Message):
    """The operator's wrist pose in the robot frame (m; quaternion x, y, z, w)."""

    _type_name = "teleopd.WristPose"
    _fields_ = [
        ("header", Header),
        ("side", c_u8),
        ("updated", c_u8),
        ("clamped", c_u8),
        ("_pad", c_u8),
        ("status", c_u32),
        ("position", c_f64 * 3),
        ("orientation", c_f64 * 4),
    ]


class JointTargets(_Message):
    """Retargeted joint targets (radians, spec DoF order), after the filters."""

    _type_name = "teleopd.JointTargets"
    _fields_ = [
        ("header", Header),
        ("hand_spec", Name),
        ("count", c_u32),
        ("filter", c_u8),
        ("converged", c_u8),
        ("_pad", c_u16),
        ("positions", c_f64 * MAX_JOINTS),
        ("raw", c_f64 * MAX_JOINTS),
        ("residual_mm", c_f64),
        ("solve_ns", c_u64),
        ("iterations", c_u32),
        ("_pad2", c_u32),
    ]


class Registers(_Message):
    """Register block for register-driven hands (Inspire ANGLE/SPEED/FORCE_SET)."""

    _type_name = "teleopd_ipc_schemas::Registers"
    _fields_ = [
        ("angle", c_i16 * MAX_ACTUATORS),
        ("speed", c_u16 * MAX_ACTUATORS),
        ("force", c_u16 * MAX_ACTUATORS),
    ]


class HandCommand(_Message):
    """A command for one robot hand: positions (radians) or registers (`kind`)."""

    _type_name = "teleopd.HandCommand"
    _fields_ = [
        ("header", Header),
        ("hand_spec", Name),
        ("kind", c_u8),
        ("_pad", c_u8 * 3),
        ("count", c_u32),
        ("positions", c_f64 * MAX_JOINTS),
        ("registers", Registers),
    ]


class HandState(_Message):
    """Measured state of one robot hand: every moving joint of its spec (mimic included)."""

    _type_name = "teleopd.HandState"
    _fields_ = [
        ("header", Header),
        ("hand_spec", Name),
        ("count", c_u32),
        ("watchdog", c_u8),
        ("_pad", c_u8 * 3),
        ("position", c_f64 * MAX_JOINTS),
        ("velocity", c_f64 * MAX_JOINTS),
        ("effort", c_f64 * MAX_JOINTS),
        ("registers", c_u16 * MAX_ACTUATORS),
        ("last_command_sequence", c_u64),
        ("wake_lateness_ns", c_u64),
    ]


class LatencySummary(_Message):
    """Latency summary over a stage's recent window (ns)."""

    _type_name = "teleopd_ipc_schemas::LatencySummary"
    _fields_ = [
        ("samples", c_u64),
        ("p50_ns", c_u64),
        ("p99_ns", c_u64),
        ("max_ns", c_u64),
    ]


class StageStatus(_Message):
    """Periodic health and metrics of one stage process."""

    _type_name = "teleopd.StageStatus"
    _fields_ = [
        ("header", Header),
        ("stage", Name),
        ("pid", c_u32),
        ("state", c_u8),
        ("_pad", c_u8 * 3),
        ("received", c_u64),
        ("published", c_u64),
        ("dropped", c_u64),
        ("rejected", c_u64),
        ("rate_hz", c_f64),
        ("latency", LatencySummary),
        ("counters", c_u64 * STAGE_COUNTERS),
    ]


class HandImageLandmarks(_Message):
    """One hand in one camera frame: pixel landmarks and the crop (teleop/camera/<name>/hands)."""

    _type_name = "teleopd.HandImageLandmarks"
    _fields_ = [
        ("header", Header),
        ("camera", Name),
        ("frame_index", c_u64),
        ("frame_sequence", c_u64),
        ("width", c_u32),
        ("height", c_u32),
        ("side", c_u8),
        ("valid", c_u8),
        ("detected", c_u8),
        ("hand_index", c_u8),
        ("hand_count", c_u32),
        ("presence", c_f32),
        ("handedness", c_f32),
        ("points", (c_f64 * 3) * LANDMARKS),
        ("crop", c_f64 * 5),
    ]


class JointPrediction(_Message):
    """One frame's raw TransDexNet output for one hand spec (teleop/<side>/<robot>/predicted)."""

    _type_name = "teleopd.JointPrediction"
    _fields_ = [
        ("header", Header),
        ("camera", Name),
        ("hand_spec", Name),
        ("frame_index", c_u64),
        ("frame_sequence", c_u64),
        ("side", c_u8),
        ("valid", c_u8),
        ("flipped", c_u8),
        ("crop_source", c_u8),
        ("count", c_u32),
        ("joints", c_f64 * MAX_JOINTS),
        ("crop", c_f64 * 5),
        ("inference_ns", c_u64),
    ]


class FrameHeader(_Message):
    """The user header of a camera frame sample (teleop/camera/<name>/frames); the pixels are its payload."""

    _type_name = "teleopd.FrameHeader"
    _fields_ = [
        ("header", Header),
        ("width", c_u32),
        ("height", c_u32),
        ("stride", c_u32),
        ("pixel_format", c_u32),
        ("frame_index", c_u64),
        ("len", c_u64),
    ]


#: Every mirrored type, by its Rust name.
ALL = {
    cls.__name__: cls
    for cls in (
        Header,
        Name,
        HandLandmarks,
        WristPose,
        JointTargets,
        Registers,
        HandCommand,
        HandState,
        LatencySummary,
        StageStatus,
        HandImageLandmarks,
        JointPrediction,
        FrameHeader,
    )
}


class side:  # noqa: N801 - mirrors the Rust module
    RIGHT = 0
    LEFT = 1


class landmark_format:  # noqa: N801
    MEDIAPIPE_WORLD = 0
    OPENXR26 = 1
    WEBXR25 = 2
    CANONICAL21 = 3
    SYNTHETIC = 4


class tracker_status:  # noqa: N801
    ACTIVE = 1 << 0
    ORIENTATION_VALID = 1 << 1
    POSITION_VALID = 1 << 2
    HELD = 1 << 3


class filter_outcome:  # noqa: N801
    ACCEPTED = 0
    REJECTED_NON_FINITE = 1
    REJECTED_OUT_OF_RANGE = 2
    REJECTED_BAD_TIME_STEP = 3
    REJECTED_WRONG_LENGTH = 4
    UNFILTERED = 5
    HELD_NO_INPUT = 6
    RESUMED_AFTER_TIME_BREAK = 7


class command_kind:  # noqa: N801
    POSITIONS = 0
    REGISTERS = 1


class watchdog:  # noqa: N801
    ACTIVE = 0
    HOLD = 1
    SAFE_RAMP = 2


class stage_state:  # noqa: N801
    STARTING = 0
    RUNNING = 1
    STOPPING = 2


# Top bit of `Header.source_id`: the message derives from `teleopd replay`.
REPLAYED = 1 << 31


def source_id(name: str) -> int:
    """FNV-1a of `name` with the top bit cleared, as `teleopd_ipc_schemas::source_id`."""
    h = 0x811C9DC5
    for b in name.encode("utf-8"):
        h ^= b
        h = (h * 0x01000193) & 0xFFFFFFFF
    return h & ~REPLAYED & 0xFFFFFFFF
