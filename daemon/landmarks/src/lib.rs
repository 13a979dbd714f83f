//! teleopd-landmarks: ingest hand landmarks (MediaPipe world landmarks,
//! OpenXR / WebXR hand joints), validate them, and express them in one
//! canonical wrist frame that the robot hand specs are written against.
//! Also hosts the synthetic hand used as the daemon's built-in source.
//!
//! Canonical frame (see `docs/FRAMES.md`): origin at the wrist, +z distal
//! (towards the middle MCP), +y dorsal (out of the back of the hand),
//! x = y × z — thumb-ward on a right hand, little-finger-ward on a left.
//!
//! The per-frame path ([`canonicalize`]) takes slices and returns fixed
//! arrays: no allocation.

mod canonical;
mod error;
mod format;
mod frame;
mod linalg;
pub mod synthetic;

pub use canonical::{
    CanonicalHand, CanonicalizeOptions, FrameSource, UNIT_QUATERNION_TOLERANCE, canonicalize,
    mirror_quat, mirror_x, palm_frame, validate_orientations, validate_points,
};
pub use error::{DegeneratePalm, LandmarkError};
pub use format::{
    HAND_CONNECTIONS, LANDMARK_COUNT, Landmark, LandmarkFormat, OPENXR26_TO_MEDIAPIPE, Side,
    UnknownName, UnknownSide, WEBXR25_TO_MEDIAPIPE,
};
pub use frame::LandmarkFrame;
pub use linalg::symmetric_eigen3;
