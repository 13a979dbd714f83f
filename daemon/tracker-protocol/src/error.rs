//! Parse errors.

use std::fmt;

use crate::Side;
use crate::packet::JOINT_NAMES;

/// Which pose of a hand an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum JointRef {
    /// Joint `i` in OpenXR `XR_EXT_hand_tracking` order (0..26).
    Joint(usize),
    /// The hand's explicit wrist pose.
    Wrist,
}

impl fmt::Display for JointRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            JointRef::Joint(i) => match JOINT_NAMES.get(i) {
                Some(name) => write!(f, "joint {i} ({name})"),
                None => write!(f, "joint {i}"),
            },
            JointRef::Wrist => f.write_str("wrist pose"),
        }
    }
}

/// Why a datagram was rejected. Receivers count and log these; none is fatal.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PacketError {
    /// Zero-length datagram.
    #[error("empty datagram")]
    Empty,
    /// Longer than [`crate::MAX_DATAGRAM`]; not parsed.
    #[error("datagram of {len} bytes exceeds the {max}-byte limit")]
    TooLarge {
        /// Datagram length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// Binary datagram shorter than its header or hand count require.
    #[error("binary datagram truncated: {got} bytes, need {needed}")]
    Truncated {
        /// Bytes required.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// Binary datagram longer than its hand count implies.
    #[error("binary datagram has {extra} trailing bytes after its last hand")]
    TrailingBytes {
        /// Unexpected extra bytes.
        extra: usize,
    },
    /// Neither a JSON object nor the binary magic `TLOP`.
    #[error("unrecognised datagram: starts with {found:02x?}, expected `{{` (JSON) or \"TLOP\"")]
    BadMagic {
        /// First (up to) four bytes, zero padded.
        found: [u8; 4],
    },
    /// Protocol version other than [`crate::PROTOCOL_VERSION`].
    #[error(
        "unsupported protocol version {version} (this build speaks {})",
        crate::PROTOCOL_VERSION
    )]
    UnsupportedVersion {
        /// Version found in the datagram.
        version: u64,
    },
    /// Reserved flag bits set in a binary header or hand block.
    #[error("reserved flag bits set ({what}: {flags:#04x})")]
    BadFlags {
        /// "header" or "hand".
        what: &'static str,
        /// The flag byte.
        flags: u8,
    },
    /// Malformed JSON, a missing required field or a field of the wrong type.
    #[error("invalid JSON: {msg}")]
    Json {
        /// serde_json's message (with line and column).
        msg: String,
    },
    /// Source name longer than [`crate::MAX_SOURCE_NAME_LEN`] bytes.
    #[error(
        "source name of {len} bytes exceeds {} bytes",
        crate::MAX_SOURCE_NAME_LEN
    )]
    SourceTooLong {
        /// Name length in bytes.
        len: usize,
    },
    /// Empty source name, non-UTF-8 name, numeric id out of `u32` range...
    #[error("invalid source id: {reason}")]
    BadSource {
        /// What is wrong.
        reason: String,
    },
    /// More than two hands.
    #[error("{got} hands in one packet (at most 2)")]
    TooManyHands {
        /// Hands given.
        got: usize,
    },
    /// Two hands with the same side.
    #[error("two {side} hands in one packet")]
    DuplicateHand {
        /// The repeated side.
        side: Side,
    },
    /// Side neither `left` nor `right` (JSON) / neither 0 nor 1 (binary).
    #[error("invalid hand side `{found}` (expected left or right)")]
    BadSide {
        /// The rejected value, as text.
        found: String,
    },
    /// An active hand without joints (JSON).
    #[error("{hand} hand is active but has no joints")]
    MissingJoints {
        /// Hand side.
        hand: Side,
    },
    /// Joint list of a length other than 26.
    #[error("{hand} hand has {got} joints, expected 26 (OpenXR XR_EXT_hand_tracking)")]
    WrongJointCount {
        /// Hand side.
        hand: Side,
        /// Joints given.
        got: usize,
    },
    /// A pose with a value count other than 7 (`x,y,z,qx,qy,qz,qw`).
    #[error("{hand} hand {joint}: {got} values, expected 7 (x,y,z,qx,qy,qz,qw)")]
    WrongValueCount {
        /// Hand side.
        hand: Side,
        /// Which pose.
        joint: JointRef,
        /// Values given.
        got: usize,
    },
    /// A `"x,y,z,qx,qy,qz,qw"` string with a field that is not a number.
    #[error("{hand} hand {joint}: pose string has a field that is not a number")]
    BadNumber {
        /// Hand side.
        hand: Side,
        /// Which pose.
        joint: JointRef,
    },
    /// NaN or infinite position or orientation component (including `"nan"`
    /// / `"inf"` in pose strings and numbers overflowing `f32`).
    #[error("{hand} hand {joint}: non-finite value")]
    NonFinite {
        /// Hand side.
        hand: Side,
        /// Which pose.
        joint: JointRef,
    },
    /// Orientation of an active hand not a unit quaternion.
    #[error("{hand} hand {joint}: quaternion norm {norm} is not 1 (x,y,z,w order)")]
    BadQuaternion {
        /// Hand side.
        hand: Side,
        /// Which pose.
        joint: JointRef,
        /// Its norm.
        norm: f32,
    },
    /// Negative or non-finite joint radius.
    #[error("{hand} hand joint {joint}: invalid radius {radius}")]
    BadRadius {
        /// Hand side.
        hand: Side,
        /// Joint index.
        joint: usize,
        /// The radius.
        radius: f32,
    },
    /// Radii given for some joints but not for this one (JSON joint objects).
    #[error("{hand} hand joint {joint} has no radius while other joints do")]
    MissingRadius {
        /// Hand side.
        hand: Side,
        /// First joint without radius.
        joint: usize,
    },
}
