//! teleopd's recorder: bus streams into MCAP files, plus recovery and inspection.
//!
//! - [`codec`]: JSON encoding + JSON Schema of every bus message (and decoding
//!   back into the exact `#[repr(C)]` struct, for replay), from each
//!   message's field table;
//! - [`MessageKind`] and [`BusMessage`]: a message type known at run time and
//!   a message of any type, for the code that handles every type alike
//!   (generic over `T: Message`, so a message type needs no code here);
//! - [`foxglove`]: extra Foxglove-friendly channels (frame transforms, a scene of
//!   the hand landmarks, `sensor_msgs/msg/JointState` in CDR);
//! - [`image_annotations`]: a camera's hands drawn on its video
//!   (`foxglove.ImageAnnotations`);
//! - [`Recorder`]: the MCAP writer (chunked, flushed every second, rotated,
//!   with sequence-gap counting);
//! - [`run_recorder`]: the stage loop the binary calls;
//! - [`recover`] and [`inspect`]: for damaged and finished files;
//! - [`read_session`]: a finished file as typed bus messages (replay, plot);
//! - [`ReplayOutlet`]: publishing recorded messages again (replay);
//! - [`file_reader`]: the MCAP record reader behind all three, which checks
//!   every length in the file before using it;
//! - [`TimeBase`]: MCAP times are Unix-epoch ns, bus headers CLOCK_MONOTONIC.
//!
//! See `docs/RECORDING.md` for the file layout.

pub mod codec;
pub mod file_reader;
pub mod foxglove;
pub mod image;
pub mod image_annotations;
mod inspect;
mod json_text;
mod kind;
mod recorder;
mod replay;
mod run;
mod session;
pub mod time_base;

pub use codec::{DecodeError, decode, encode, encode_into, json_schema};
pub use image::{
    IMAGE_HEADROOM, ImageBuffer, ImageInfo, ImageReadError, RecordedImage, read_image,
};
pub use inspect::{ChannelInfo, InspectError, Inspection, RecoverReport, inspect, recover};
pub use kind::{BusMessage, MessageKind};
pub use recorder::{
    CONFIG_MEDIA_TYPE, ChannelGaps, Compression, Deleted, FrameEncoding, Recorder, RecorderError,
    RecorderOptions, RecordingSummary, RobotDescription, URDF_MEDIA_TYPE, UtcTime,
};
pub use replay::{ReplayOutlet, replayed};
pub use run::{Discovery, RecorderStatus, RunError, run_recorder};
pub use session::{
    ImageRecord, Session, SessionChannel, SessionError, SessionMessage, for_each_image,
    read_session, read_session_with,
};
pub use teleopd_ipc_schemas::Message;
pub use time_base::TimeBase;

/// Grams-force to newtons (the Inspire's FORCE registers are in grams).
pub const GRAM_FORCE_N: f64 = 9.806_65e-3;

/// One bus service to record.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceSpec {
    /// The iceoryx2 service name, also the MCAP topic (e.g. `teleop/right/landmarks`).
    pub service: String,
    pub kind: MessageKind,
    /// Joint names for the `sensor_msgs/msg/JointState` channel of a
    /// [`MessageKind::HandState`] service, in the spec's joint order
    /// (`joint_<i>` where missing): the robot's ROS names
    /// (`HandSpec::ros_joint_name`), the same as in its URDF.
    pub joint_names: Vec<String>,
    /// `HandState::effort` times this is the JointState effort in SI units
    /// (N·m, or N for a linear actuator): 1 for hands that report N·m,
    /// grams-force → N for register-driven hands (Inspire FORCE_ACT).
    pub effort_scale: f64,
}

impl ServiceSpec {
    pub fn new(service: impl Into<String>, kind: MessageKind) -> Self {
        Self {
            service: service.into(),
            kind,
            joint_names: Vec::new(),
            effort_scale: 1.0,
        }
    }

    pub fn with_effort_scale(mut self, scale: f64) -> Self {
        self.effort_scale = scale;
        self
    }

    pub fn with_joint_names(mut self, names: Vec<String>) -> Self {
        self.joint_names = names;
        self
    }
}
