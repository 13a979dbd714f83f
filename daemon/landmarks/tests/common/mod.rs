//! Shared test helpers.
#![allow(dead_code)]

use glam::{DQuat, DVec3};
use teleopd_landmarks::synthetic::{Gesture, HandSkeleton, PosedHand, SplitMix64};
use teleopd_landmarks::{LANDMARK_COUNT, Side};

/// Uniformly random rotation (normalised 4-D Gaussian).
pub fn random_rotation(rng: &mut SplitMix64) -> DQuat {
    DQuat::from_xyzw(
        rng.next_gaussian(),
        rng.next_gaussian(),
        rng.next_gaussian(),
        rng.next_gaussian(),
    )
    .normalize()
}

/// Random translation within a couple of metres.
pub fn random_translation(rng: &mut SplitMix64) -> DVec3 {
    DVec3::new(
        rng.next_gaussian(),
        rng.next_gaussian(),
        rng.next_gaussian(),
    )
}

pub fn posed(side: Side, gesture: Gesture) -> PosedHand {
    let skeleton = HandSkeleton::average_adult();
    skeleton.pose(side, &gesture.pose(&skeleton))
}

pub fn transform(points: &[DVec3; LANDMARK_COUNT], q: DQuat, t: DVec3) -> Vec<[f64; 3]> {
    points.iter().map(|&p| (q * p + t).to_array()).collect()
}

pub fn max_point_error(a: &[DVec3; LANDMARK_COUNT], b: &[DVec3; LANDMARK_COUNT]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f64::max)
}

/// Angle between two rotations, radians.
pub fn rotation_angle(a: DQuat, b: DQuat) -> f64 {
    // atan2 form: acos loses half the digits near identity.
    let d = a.inverse() * b;
    2.0 * DVec3::new(d.x, d.y, d.z).length().atan2(d.w.abs())
}
