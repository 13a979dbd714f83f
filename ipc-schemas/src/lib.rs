//! Every message teleopd's stages exchange over iceoryx2.
//!
//! All types are `#[repr(C)]`, fixed-size, pointer-free and `ZeroCopySend`, so a
//! subscriber in another process (Rust or Python via ctypes) reads them in place
//! from shared memory. Every message starts with a [`Header`]. The layout is part
//! of the contract: [`SCHEMA_VERSION`] changes whenever any type's layout does,
//! and `clients/python` is checked against [`layouts`] in CI.
//!
//! Every message is listed once, in the registry ([`for_each_message!`]), and
//! describes its fields once, in its field table ([`Fields`]) next to its
//! struct; the recorder's encoding, the layout table and the Python check
//! follow from those two.
//!
//! Service names follow one scheme ([`service`]); each publish-subscribe
//! service is paired with an event service of the same name so subscribers can
//! block in a WaitSet instead of spinning.

use iceoryx2::prelude::ZeroCopySend;

/// The one percentile definition (nearest rank), as [`LatencySummary`] uses it.
pub mod percentile;

mod fields;
mod frame;
mod image_landmarks;
mod prediction;
mod registry;

pub use fields::{Fields, Scalar, ScalarType, Visitor, joint_count};
pub use frame::{FrameHeader, FrameProblem, PixelFormat, pixel_format};
pub use image_landmarks::HandImageLandmarks;
pub use prediction::{JointPrediction, crop_source};
pub use registry::{Message, MessageVisitor, visit_messages};

/// Bumped on any change to any message layout.
pub const SCHEMA_VERSION: u32 = 2;

/// Most joints a joint-space message carries.
pub const MAX_JOINTS: usize = 32;
/// Most register-driven actuators a command carries.
pub const MAX_ACTUATORS: usize = 8;
/// Canonical human landmarks (MediaPipe order).
pub const LANDMARKS: usize = 21;
/// Stage-specific counter slots in [`StageStatus::counters`].
pub const STAGE_COUNTERS: usize = 16;
/// Bytes for short identifiers (hand-spec names, stage names).
pub const NAME_LEN: usize = 32;

/// Common to every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct Header {
    /// [`SCHEMA_VERSION`] of the publisher.
    pub schema_version: u32,
    /// Which source produced the data this message derives from (see [`source_id`]).
    pub source_id: u32,
    /// The source's sequence number, carried unchanged through every stage.
    pub sequence: u64,
    /// When the source captured the data (CLOCK_MONOTONIC, ns).
    pub capture_time_ns: u64,
    /// When this message was published (CLOCK_MONOTONIC, ns).
    pub publish_time_ns: u64,
}

impl Header {
    pub const fn new(
        source_id: u32,
        sequence: u64,
        capture_time_ns: u64,
        publish_time_ns: u64,
    ) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            source_id,
            sequence,
            capture_time_ns,
            publish_time_ns,
        }
    }

    /// Whether this message derives from replayed data ([`REPLAYED`]).
    pub const fn is_replayed(&self) -> bool {
        self.source_id & REPLAYED != 0
    }

    /// The same source data, republished now by a later stage.
    pub const fn forwarded(&self, publish_time_ns: u64) -> Self {
        Self {
            publish_time_ns,
            ..*self
        }
    }
}

impl Fields for Header {
    const NAME: &'static str = "Header";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.scalar(
            "schema_version",
            &mut self.schema_version,
            "SCHEMA_VERSION of the publisher",
        );
        v.scalar(
            "source_id",
            &mut self.source_id,
            "source id (FNV-1a of the source name)",
        );
        v.scalar(
            "sequence",
            &mut self.sequence,
            "the source's sequence number",
        );
        v.scalar(
            "capture_time_ns",
            &mut self.capture_time_ns,
            "capture time, CLOCK_MONOTONIC ns",
        );
        v.scalar(
            "publish_time_ns",
            &mut self.publish_time_ns,
            "publish time, CLOCK_MONOTONIC ns",
        );
    }
}

/// A short fixed-capacity UTF-8 name (NUL-padded).
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Name {
    pub bytes: [u8; NAME_LEN],
}

impl Name {
    /// Truncates at a character boundary to fit.
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; NAME_LEN];
        let mut end = s.len().min(NAME_LEN);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        Self { bytes }
    }

    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("")
    }
}

impl Default for Name {
    /// The empty name (all bytes zero).
    fn default() -> Self {
        Self {
            bytes: [0; NAME_LEN],
        }
    }
}

impl std::fmt::Debug for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// Hand side, as a byte.
pub mod side {
    pub const RIGHT: u8 = 0;
    pub const LEFT: u8 = 1;
}

/// The input format landmarks were converted from (`HandLandmarks::format`).
pub mod landmark_format {
    pub const MEDIAPIPE_WORLD: u8 = 0;
    pub const OPENXR26: u8 = 1;
    pub const WEBXR25: u8 = 2;
    pub const CANONICAL21: u8 = 3;
    pub const SYNTHETIC: u8 = 4;
}

/// Tracker status bits (`HandLandmarks::tracker_status`, `WristPose::status`).
pub mod tracker_status {
    /// The tracker reports the hand as tracked.
    pub const ACTIVE: u32 = 1 << 0;
    /// Orientation data is valid (XR formats).
    pub const ORIENTATION_VALID: u32 = 1 << 1;
    /// Position data is valid.
    pub const POSITION_VALID: u32 = 1 << 2;
    /// The source interpolated or held this sample (no fresh measurement).
    pub const HELD: u32 = 1 << 3;
}

/// One hand's landmarks in the canonical wrist frame (see `docs/FRAMES.md`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.HandLandmarks")]
pub struct HandLandmarks {
    pub header: Header,
    /// [`side`].
    pub side: u8,
    /// [`landmark_format`] of the original input.
    pub format: u8,
    /// 1 when the points are a usable hand; 0 for "hand lost" notifications.
    pub valid: u8,
    pub _pad: u8,
    /// [`tracker_status`] bits.
    pub tracker_status: u32,
    /// Detector or tracker confidence in 0..1 (1 when the source gives none).
    pub confidence: f32,
    pub _pad2: u32,
    /// MediaPipe order, metres, canonical wrist frame.
    pub points: [[f64; 3]; LANDMARKS],
    /// Pose of the canonical wrist frame in the source frame: position (m) and
    /// orientation quaternion (x, y, z, w).
    pub wrist_position: [f64; 3],
    pub wrist_orientation: [f64; 4],
}

impl Fields for HandLandmarks {
    const NAME: &'static str = "HandLandmarks";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.scalar("side", &mut self.side, "0 right, 1 left");
        v.scalar("format", &mut self.format, "landmark_format of the input");
        v.scalar("valid", &mut self.valid, "1 = usable hand, 0 = hand lost");
        v.scalar(
            "tracker_status",
            &mut self.tracker_status,
            "tracker_status bits",
        );
        v.scalar("confidence", &mut self.confidence, "0..1");
        v.vec3s(
            "points",
            &mut self.points,
            "21 MediaPipe landmarks, m, canonical wrist frame",
        );
        v.array(
            "wrist_position",
            &mut self.wrist_position,
            None,
            "m, source frame",
        );
        v.array(
            "wrist_orientation",
            &mut self.wrist_orientation,
            None,
            "quaternion x,y,z,w",
        );
    }
}

/// The operator's wrist pose mapped into the robot/simulator frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.WristPose")]
pub struct WristPose {
    pub header: Header,
    pub side: u8,
    /// 1 when this step updated the pose, 0 when it was held (stale input).
    pub updated: u8,
    /// 1 when the increment was clamped to ε_p / ε_q.
    pub clamped: u8,
    pub _pad: u8,
    pub status: u32,
    pub position: [f64; 3],
    /// Quaternion x, y, z, w.
    pub orientation: [f64; 4],
}

impl Fields for WristPose {
    const NAME: &'static str = "WristPose";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.scalar("side", &mut self.side, "0 right, 1 left");
        v.scalar("updated", &mut self.updated, "1 = updated, 0 = held");
        v.scalar("clamped", &mut self.clamped, "1 = increment clamped");
        v.scalar("status", &mut self.status, "tracker_status bits");
        v.array("position", &mut self.position, None, "m, robot frame");
        v.array(
            "orientation",
            &mut self.orientation,
            None,
            "quaternion x,y,z,w",
        );
    }
}

/// Filter outcome of a joint-targets message (`JointTargets::filter`).
pub mod filter_outcome {
    pub const ACCEPTED: u8 = 0;
    pub const REJECTED_NON_FINITE: u8 = 1;
    pub const REJECTED_OUT_OF_RANGE: u8 = 2;
    pub const REJECTED_BAD_TIME_STEP: u8 = 3;
    pub const REJECTED_WRONG_LENGTH: u8 = 4;
    pub const UNFILTERED: u8 = 5;
    /// The source reported no hand for this frame (a dropped tracker frame):
    /// the previous command is republished unchanged.
    pub const HELD_NO_INPUT: u8 = 6;
    /// The input's time broke (a gap longer than the filter's longest step,
    /// or time running backwards): the filter restarted from the last command
    /// with zero velocity and took one rate-limited step toward the input.
    pub const RESUMED_AFTER_TIME_BREAK: u8 = 7;
}

/// Retargeted joint targets for one hand spec, after the filter stages.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.JointTargets")]
pub struct JointTargets {
    pub header: Header,
    /// Hand-spec name (e.g. `shadow_right`).
    pub hand_spec: Name,
    /// Valid entries of `positions` / `raw`, in the spec's DoF order.
    pub count: u32,
    /// [`filter_outcome`].
    pub filter: u8,
    pub converged: u8,
    pub _pad: u16,
    /// Filtered command (radians).
    pub positions: [f64; MAX_JOINTS],
    /// Solver output before the filter stages (radians).
    pub raw: [f64; MAX_JOINTS],
    pub residual_mm: f64,
    pub solve_ns: u64,
    pub iterations: u32,
    pub _pad2: u32,
}

impl Fields for JointTargets {
    const NAME: &'static str = "JointTargets";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("hand_spec", &mut self.hand_spec, "hand-spec name");
        v.scalar("count", &mut self.count, "valid joint entries");
        v.scalar("filter", &mut self.filter, "filter_outcome");
        v.scalar("converged", &mut self.converged, "");
        let n = joint_count(self.count);
        v.array("positions", &mut self.positions, n, "filtered command, rad");
        v.array("raw", &mut self.raw, n, "solver output, rad");
        v.scalar("residual_mm", &mut self.residual_mm, "");
        v.scalar("solve_ns", &mut self.solve_ns, "");
        v.scalar("iterations", &mut self.iterations, "");
    }
}

/// How a [`HandCommand`] is to be read.
pub mod command_kind {
    /// `positions[..count]` are joint targets in radians (Shadow-style).
    pub const POSITIONS: u8 = 0;
    /// `registers` drive actuators (Inspire ANGLE/SPEED/FORCE convention).
    pub const REGISTERS: u8 = 1;
}

/// Register block for register-driven hands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct Registers {
    /// ANGLE_SET 0..1000 (1000 = open), −1 = keep the current target.
    pub angle: [i16; MAX_ACTUATORS],
    /// SPEED_SET 0..1000 (1000 = full stroke in 600 ms).
    pub speed: [u16; MAX_ACTUATORS],
    /// FORCE_SET 0..3000 (grams).
    pub force: [u16; MAX_ACTUATORS],
}

impl Fields for Registers {
    const NAME: &'static str = "Registers";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.array(
            "angle",
            &mut self.angle,
            None,
            "ANGLE_SET 0..1000, -1 = keep",
        );
        v.array("speed", &mut self.speed, None, "SPEED_SET 0..1000");
        v.array("force", &mut self.force, None, "FORCE_SET 0..3000 g");
    }
}

/// A command for one robot hand.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.HandCommand")]
pub struct HandCommand {
    pub header: Header,
    pub hand_spec: Name,
    /// [`command_kind`].
    pub kind: u8,
    pub _pad: [u8; 3],
    /// Joints in `positions`, or actuators in `registers`.
    pub count: u32,
    pub positions: [f64; MAX_JOINTS],
    pub registers: Registers,
}

impl Fields for HandCommand {
    const NAME: &'static str = "HandCommand";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("hand_spec", &mut self.hand_spec, "hand-spec name");
        v.scalar(
            "kind",
            &mut self.kind,
            "command_kind: 0 positions, 1 registers",
        );
        v.scalar(
            "count",
            &mut self.count,
            "joints in positions or actuators in registers",
        );
        let n = joint_count(self.count);
        v.array("positions", &mut self.positions, n, "joint targets, rad");
        v.object("registers", &mut self.registers, "register block");
    }
}

/// Watchdog state of a hand (`HandState::watchdog`).
pub mod watchdog {
    pub const ACTIVE: u8 = 0;
    pub const HOLD: u8 = 1;
    pub const SAFE_RAMP: u8 = 2;
}

/// Measured state of one robot hand: every joint of its spec (mimic joints included).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.HandState")]
pub struct HandState {
    pub header: Header,
    pub hand_spec: Name,
    pub count: u32,
    /// [`watchdog`].
    pub watchdog: u8,
    pub _pad: [u8; 3],
    pub position: [f64; MAX_JOINTS],
    pub velocity: [f64; MAX_JOINTS],
    pub effort: [f64; MAX_JOINTS],
    /// ANGLE_ACT-style registers for register-driven hands (0..1000).
    pub registers: [u16; MAX_ACTUATORS],
    /// Sequence of the last command applied (its header's `sequence`).
    pub last_command_sequence: u64,
    /// How late the control loop woke for this cycle (ns).
    pub wake_lateness_ns: u64,
}

impl Fields for HandState {
    const NAME: &'static str = "HandState";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("hand_spec", &mut self.hand_spec, "hand-spec name");
        v.scalar("count", &mut self.count, "valid joint entries");
        v.scalar(
            "watchdog",
            &mut self.watchdog,
            "0 active, 1 hold, 2 safe ramp",
        );
        let n = joint_count(self.count);
        v.array("position", &mut self.position, n, "rad");
        v.array("velocity", &mut self.velocity, n, "rad/s");
        v.array("effort", &mut self.effort, n, "");
        v.array("registers", &mut self.registers, None, "ANGLE_ACT 0..1000");
        v.scalar(
            "last_command_sequence",
            &mut self.last_command_sequence,
            "sequence of the last applied command",
        );
        v.scalar("wake_lateness_ns", &mut self.wake_lateness_ns, "");
    }
}

/// Stage run state (`StageStatus::state`).
pub mod stage_state {
    pub const STARTING: u8 = 0;
    pub const RUNNING: u8 = 1;
    pub const STOPPING: u8 = 2;
}

/// Latency summary over a stage's recent window (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct LatencySummary {
    pub samples: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

impl Fields for LatencySummary {
    const NAME: &'static str = "LatencySummary";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.scalar("samples", &mut self.samples, "");
        v.scalar("p50_ns", &mut self.p50_ns, "");
        v.scalar("p99_ns", &mut self.p99_ns, "");
        v.scalar("max_ns", &mut self.max_ns, "");
    }
}

/// Periodic health and metrics of one stage process.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.StageStatus")]
pub struct StageStatus {
    pub header: Header,
    pub stage: Name,
    pub pid: u32,
    pub state: u8,
    pub _pad: [u8; 3],
    /// Messages in, out, and dropped or rejected (bad input, gaps, stale).
    pub received: u64,
    pub published: u64,
    pub dropped: u64,
    pub rejected: u64,
    /// Publish rate over the last window (Hz).
    pub rate_hz: f64,
    /// Capture → this stage's publish.
    pub latency: LatencySummary,
    /// Stage-specific counters (see the stage's docs); unused entries are 0.
    pub counters: [u64; STAGE_COUNTERS],
}

impl Fields for StageStatus {
    const NAME: &'static str = "StageStatus";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("stage", &mut self.stage, "stage name");
        v.scalar("pid", &mut self.pid, "");
        v.scalar(
            "state",
            &mut self.state,
            "0 starting, 1 running, 2 stopping",
        );
        v.scalar("received", &mut self.received, "");
        v.scalar("published", &mut self.published, "");
        v.scalar("dropped", &mut self.dropped, "");
        v.scalar("rejected", &mut self.rejected, "");
        v.scalar("rate_hz", &mut self.rate_hz, "");
        v.object("latency", &mut self.latency, "capture -> publish latency");
        v.array(
            "counters",
            &mut self.counters,
            None,
            "stage-specific counters",
        );
    }
}

/// The service naming scheme: `teleop/<side>/...`. Every pub-sub service has an
/// event service of the same name for wake-ups.
pub mod service {
    /// `teleop/<side>/landmarks` — [`super::HandLandmarks`].
    pub fn landmarks(side: &str) -> String {
        format!("teleop/{side}/landmarks")
    }
    /// `teleop/<side>/wrist_pose` — [`super::WristPose`].
    pub fn wrist_pose(side: &str) -> String {
        format!("teleop/{side}/wrist_pose")
    }
    /// `teleop/<side>/<robot>/targets` — [`super::JointTargets`].
    pub fn targets(side: &str, robot: &str) -> String {
        format!("teleop/{side}/{robot}/targets")
    }
    /// `teleop/<side>/<robot>/command` — [`super::HandCommand`].
    pub fn command(side: &str, robot: &str) -> String {
        format!("teleop/{side}/{robot}/command")
    }
    /// `teleop/<side>/<robot>/state` — [`super::HandState`].
    pub fn state(side: &str, robot: &str) -> String {
        format!("teleop/{side}/{robot}/state")
    }
    /// `teleop/<side>/<robot>/predicted` — [`super::JointPrediction`].
    pub fn predicted(side: &str, robot: &str) -> String {
        format!("teleop/{side}/{robot}/predicted")
    }
    /// `teleop/stage/<stage>/status` — [`super::StageStatus`].
    pub fn stage_status(stage: &str) -> String {
        format!("teleop/stage/{stage}/status")
    }
    /// `teleop/camera/<name>/frames` — [`super::FrameHeader`] + pixels (a `[u8]` slice).
    pub fn camera_frames(camera: &str) -> String {
        format!("teleop/camera/{camera}/frames")
    }
    /// `teleop/camera/<name>/hands` — [`super::HandImageLandmarks`].
    pub fn camera_hands(camera: &str) -> String {
        format!("teleop/camera/{camera}/hands")
    }
}

/// A stable 31-bit id for a source name (FNV-1a, top bit cleared), for
/// [`Header::source_id`]. The top bit is [`REPLAYED`].
pub const fn source_id(name: &str) -> u32 {
    let b = name.as_bytes();
    let mut h: u32 = 0x811c_9dc5;
    let mut i = 0;
    while i < b.len() {
        h ^= b[i] as u32;
        h = h.wrapping_mul(0x0100_0193);
        i += 1;
    }
    h & !REPLAYED
}

/// Largest forward jump of [`Header::sequence`] counted as lost messages:
/// 2^24 is over nine hours of a 500 Hz stream, so a larger jump cannot be loss
/// within a session. It is a new numbering (a restarted or foreign sender, a
/// crafted sequence near `u64::MAX`) and counts as a reset, never as a gap of
/// that size.
pub const MAX_SEQUENCE_GAP: u64 = 1 << 24;

/// How a sequence number follows the previous one of the same source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceStep {
    /// The first message seen from this source.
    First,
    /// `previous + 1`.
    Next,
    /// This many messages are missing in between.
    Gap(u64),
    /// The numbering restarted: backwards, repeated, or a jump beyond
    /// [`MAX_SEQUENCE_GAP`].
    Reset,
}

/// The one definition of gaps and resets every counter on the bus uses.
pub const fn sequence_step(previous: Option<u64>, sequence: u64) -> SequenceStep {
    match previous {
        None => SequenceStep::First,
        Some(p) if sequence <= p => SequenceStep::Reset,
        Some(p) => {
            let missing = sequence - p - 1;
            if missing == 0 {
                SequenceStep::Next
            } else if missing > MAX_SEQUENCE_GAP {
                SequenceStep::Reset
            } else {
                SequenceStep::Gap(missing)
            }
        }
    }
}

impl SequenceStep {
    /// Messages lost by this step (0 unless [`SequenceStep::Gap`]).
    pub const fn missing(self) -> u64 {
        match self {
            SequenceStep::Gap(n) => n,
            _ => 0,
        }
    }
}

/// Set in [`Header::source_id`] of every message `teleopd replay` publishes
/// (and so of everything derived from it): replayed data carries its recorded
/// capture times, so live latency figures must leave it out.
pub const REPLAYED: u32 = 1 << 31;

/// Layout facts of every registered message and of the structs inside them
/// (name, size, alignment, field offsets), for checking other-language
/// mirrors (the Python client) against this crate. Read off the field
/// tables, so the table and the check cannot disagree on what a field is.
pub mod layouts;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_truncate() {
        assert_eq!(Name::new("shadow_right").as_str(), "shadow_right");
        let long = "x".repeat(40);
        assert_eq!(Name::new(&long).as_str().len(), NAME_LEN);
        assert_eq!(Name::new("ééééééééééééééééé").as_str().chars().count(), 16);
    }

    #[test]
    fn no_implicit_padding() {
        // Explicit padding fields keep the layout identical across languages.
        for l in layouts::all() {
            assert_eq!(l.size % l.align, 0, "{}", l.type_name);
        }
        assert_eq!(std::mem::size_of::<Header>(), 32);
        assert_eq!(std::mem::offset_of!(HandLandmarks, points), 48);
    }

    #[test]
    fn sequence_steps() {
        assert_eq!(sequence_step(None, 5), SequenceStep::First);
        assert_eq!(sequence_step(Some(5), 6), SequenceStep::Next);
        assert_eq!(sequence_step(Some(5), 9), SequenceStep::Gap(3));
        assert_eq!(sequence_step(Some(5), 5), SequenceStep::Reset);
        assert_eq!(sequence_step(Some(5), 0), SequenceStep::Reset);
        assert_eq!(sequence_step(Some(5), u64::MAX - 3), SequenceStep::Reset);
        assert_eq!(
            sequence_step(Some(u64::MAX - 1), u64::MAX),
            SequenceStep::Next
        );
        assert_eq!(
            sequence_step(Some(0), MAX_SEQUENCE_GAP + 1),
            SequenceStep::Gap(MAX_SEQUENCE_GAP)
        );
        assert_eq!(
            sequence_step(Some(0), MAX_SEQUENCE_GAP + 2),
            SequenceStep::Reset
        );
        assert_eq!(SequenceStep::Gap(3).missing(), 3);
        assert_eq!(SequenceStep::Reset.missing(), 0);
    }

    #[test]
    fn source_ids_are_stable() {
        assert_eq!(source_id(""), 0x011c_9dc5);
        assert_eq!(source_id("a"), 0x640c_292c);
        assert!(!Header::new(source_id("a"), 0, 0, 0).is_replayed());
        assert!(Header::new(source_id("a") | REPLAYED, 0, 0, 0).is_replayed());
    }
}
