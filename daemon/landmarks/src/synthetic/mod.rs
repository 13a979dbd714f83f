//! Synthetic human hand: a parametric skeleton, a gesture library and a
//! deterministic, seeded gesture sequence with sensor-like noise. This is
//! the daemon's built-in landmark source (no camera needed).

mod convert;
mod gesture;
mod rng;
mod sequence;
mod skeleton;

pub use convert::{
    CAMERA_IN_XR_STAGE, compose, to_canonical21, to_mediapipe_world, to_openxr26, to_webxr25,
};
pub use gesture::{Gesture, WAVE_AMPLITUDE_RAD, WAVE_FREQUENCY_HZ};
pub use rng::{SplitMix64, mix64};
pub use sequence::{
    GestureSequence, GestureStep, HandSample, SequenceOptions, SyntheticFrame, min_jerk,
};
pub use skeleton::{FingerPose, HandPose, HandSkeleton, PosedHand, ThumbPose, XR_JOINT_COUNT};
