//! Posed canonical hand + wrist pose → each input format.

use glam::{DQuat, DVec3};

use super::skeleton::{PosedHand, XR_JOINT_COUNT};
use crate::format::LANDMARK_COUNT;

/// XR joint axes from canonical bone axes: diag(−1, 1, −1), i.e. a half
/// turn about y (+Y dorsal stays, +Z flips from distal to proximal).
const CANONICAL_TO_XR: DQuat = DQuat::from_xyzw(0.0, 1.0, 0.0, 0.0);

/// Pose of a head-mounted camera (x right, y down, z forward) in an XR stage
/// frame (x right, y up, −z forward), eyes at 1.6 m. Lets one synthetic
/// camera-frame motion feed both MediaPipe and XR outputs.
pub const CAMERA_IN_XR_STAGE: (DQuat, DVec3) = (
    DQuat::from_xyzw(1.0, 0.0, 0.0, 0.0),
    DVec3::new(0.0, 1.6, 0.0),
);

/// Canonical frame pose composed with a parent pose: `parent ∘ child`.
pub fn compose(parent: (DQuat, DVec3), child: (DQuat, DVec3)) -> (DQuat, DVec3) {
    (
        (parent.0 * child.0).normalize(),
        parent.0 * child.1 + parent.1,
    )
}

/// 21 points already in the canonical frame.
pub fn to_canonical21(hand: &PosedHand) -> [[f64; 3]; LANDMARK_COUNT] {
    hand.canonical_points().map(|p| p.to_array())
}

/// MediaPipe world landmarks: camera axes, metres, origin at the palm
/// centroid (MediaPipe centres world landmarks on the hand's approximate
/// geometric centre).
pub fn to_mediapipe_world(
    hand: &PosedHand,
    wrist_in_camera: (DQuat, DVec3),
) -> [[f64; 3]; LANDMARK_COUNT] {
    let (q, _) = wrist_in_camera;
    let rotated = hand.canonical_points().map(|p| q * p);
    let centre = [0, 5, 9, 13, 17].iter().map(|&i| rotated[i]).sum::<DVec3>() / 5.0;
    rotated.map(|p| (p - centre).to_array())
}

/// OpenXR 26 joints (positions and XR-convention orientations) in the
/// frame where the wrist has pose `wrist_in_stage`.
pub fn to_openxr26(
    hand: &PosedHand,
    wrist_in_stage: (DQuat, DVec3),
) -> ([[f64; 3]; XR_JOINT_COUNT], [[f64; 4]; XR_JOINT_COUNT]) {
    let (q, t) = wrist_in_stage;
    let points = hand.joints.map(|p| (q * p + t).to_array());
    let orientations = hand
        .bone_frames
        .map(|b| (q * b * CANONICAL_TO_XR).normalize().to_array());
    (points, orientations)
}

/// WebXR 25 joints: the OpenXR set without the palm.
pub fn to_webxr25(
    hand: &PosedHand,
    wrist_in_stage: (DQuat, DVec3),
) -> ([[f64; 3]; 25], [[f64; 4]; 25]) {
    let (points, orientations) = to_openxr26(hand, wrist_in_stage);
    (
        std::array::from_fn(|i| points[i + 1]),
        std::array::from_fn(|i| orientations[i + 1]),
    )
}
