//! teleopd's recorder: bus streams into MCAP files, plus recovery and inspection.
//!
//! - [`codec`]: JSON encoding + JSON Schema of every bus message (and decoding
//!   back into the exact `#[repr(C)]` struct, for replay);
//! - [`foxglove`]: extra Foxglove-friendly channels (frame transforms, a scene of
//!   the hand landmarks, `sensor_msgs/msg/JointState` in CDR);
//! - [`Recorder`]: the MCAP writer (chunked, flushed every second, rotated,
//!   with sequence-gap counting);
//! - [`run_recorder`]: the stage loop the binary calls;
//! - [`recover`] and [`inspect`]: for damaged and finished files;
//! - [`read_session`]: a finished file as typed bus messages (replay, plot).
//!
//! See `docs/RECORDING.md` for the file layout.

pub mod codec;
pub mod foxglove;
pub mod image;
mod inspect;
mod json_text;
mod recorder;
mod run;
mod session;

pub use codec::{
    DecodeError, Message, decode, decode_hand_command, decode_hand_landmarks, decode_hand_state,
    decode_joint_targets, decode_stage_status, decode_wrist_pose, encode, encode_into, json_schema,
};
pub use image::{IMAGE_HEADROOM, ImageBuffer, ImageInfo};
pub use inspect::{ChannelInfo, InspectError, Inspection, RecoverReport, inspect, recover};
pub use recorder::{
    ChannelGaps, Compression, Recorder, RecorderError, RecorderOptions, RecordingSummary, UtcTime,
};
pub use run::{Discovery, RunError, run_recorder};
pub use session::{
    BusMessage, Session, SessionChannel, SessionError, SessionMessage, read_session,
};

/// The message types the recorder knows.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub enum MessageKind {
    HandLandmarks,
    WristPose,
    JointTargets,
    HandCommand,
    HandState,
    StageStatus,
}

impl MessageKind {
    pub const ALL: [MessageKind; 6] = [
        MessageKind::HandLandmarks,
        MessageKind::WristPose,
        MessageKind::JointTargets,
        MessageKind::HandCommand,
        MessageKind::HandState,
        MessageKind::StageStatus,
    ];

    /// The Rust type name (`HandLandmarks`, ...).
    pub fn type_name(self) -> &'static str {
        match self {
            MessageKind::HandLandmarks => "HandLandmarks",
            MessageKind::WristPose => "WristPose",
            MessageKind::JointTargets => "JointTargets",
            MessageKind::HandCommand => "HandCommand",
            MessageKind::HandState => "HandState",
            MessageKind::StageStatus => "StageStatus",
        }
    }

    /// The MCAP schema name, `teleopd.<Type>`.
    pub fn schema_name(self) -> &'static str {
        match self {
            MessageKind::HandLandmarks => "teleopd.HandLandmarks",
            MessageKind::WristPose => "teleopd.WristPose",
            MessageKind::JointTargets => "teleopd.JointTargets",
            MessageKind::HandCommand => "teleopd.HandCommand",
            MessageKind::HandState => "teleopd.HandState",
            MessageKind::StageStatus => "teleopd.StageStatus",
        }
    }

    /// The kind whose bus payload type name (`#[type_name]`, the same as the
    /// schema name) is `name`.
    pub fn from_bus_type_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.schema_name() == name)
    }

    /// The JSON Schema of this kind's encoding.
    pub fn json_schema(self) -> serde_json::Value {
        use teleopd_ipc_schemas as s;
        match self {
            MessageKind::HandLandmarks => json_schema::<s::HandLandmarks>(),
            MessageKind::WristPose => json_schema::<s::WristPose>(),
            MessageKind::JointTargets => json_schema::<s::JointTargets>(),
            MessageKind::HandCommand => json_schema::<s::HandCommand>(),
            MessageKind::HandState => json_schema::<s::HandState>(),
            MessageKind::StageStatus => json_schema::<s::StageStatus>(),
        }
    }
}

/// One bus service to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceSpec {
    /// The iceoryx2 service name, also the MCAP topic (e.g. `teleop/right/landmarks`).
    pub service: String,
    pub kind: MessageKind,
    /// Joint names for the `sensor_msgs/msg/JointState` channel of a
    /// [`MessageKind::HandState`] service, in the spec's joint order
    /// (`joint_<i>` where missing).
    pub joint_names: Vec<String>,
}

impl ServiceSpec {
    pub fn new(service: impl Into<String>, kind: MessageKind) -> Self {
        Self {
            service: service.into(),
            kind,
            joint_names: Vec::new(),
        }
    }

    pub fn with_joint_names(mut self, names: Vec<String>) -> Self {
        self.joint_names = names;
        self
    }
}
