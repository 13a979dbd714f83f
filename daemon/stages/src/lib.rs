//! The stages of teleopd without the bus.
//!
//! Each core is what one stage process does between receiving and
//! publishing, as a step function over `teleopd-ipc-schemas` messages: the
//! stage processes (`daemon/teleopd/src/stage/*`) are thin loops around them,
//! and `teleopd replay --rerun`, the benchmarks and the tests drive the very
//! same code. Cores never touch the bus, never read the clock for their
//! logic (time comes in as an argument or a [`Clock`] to stamp messages
//! with; only measured durations such as the solve time read it), and do not
//! allocate per message.

pub mod hand;
pub mod infer;
pub mod ingest;
pub mod landmarks;
pub mod metrics;
pub mod retarget;

pub use hand::HandCore;
pub use infer::{Crop, CropFrom, Decision, InferCore, JointRegressor};
pub use ingest::{IngestCore, IngestOutput, Numbering, UdpCore, UdpSettings};
pub use landmarks::{CameraHands, CameraHandsOutput};
pub use metrics::StageMetrics;
pub use retarget::{HandKey, InputKind, RetargetCore, RetargetDrive, RetargetHand};

/// The monotonic clock (ns) a core stamps what it publishes with, read when
/// the message is made: the shells pass `teleopd_bus::monotonic_ns`, tests a
/// fixed or stepping time.
pub type Clock<'a> = &'a dyn Fn() -> u64;

/// A core could not be built from its configuration.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error("hand {hand}: {message}")]
    Hand { hand: String, message: String },
    #[error("{what}: {message}")]
    Config { what: String, message: String },
}
