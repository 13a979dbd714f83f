//! Canonical wrist frame: conversion of any input layout to 21 points in a
//! hand-fixed frame (see `docs/FRAMES.md`).
//!
//! Frame: origin at the wrist (landmark 0); +z distal (towards the middle
//! MCP, landmark 9); +y dorsal (out of the back of the hand); x = y × z.
//! So x points radially (thumb-ward) on a right hand and ulnarly
//! (little-finger-ward) on a left hand; mirroring a left canonical hand by
//! x → −x gives a right canonical hand.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::error::{DegeneratePalm, LandmarkError};
use crate::format::{LANDMARK_COUNT, Landmark, LandmarkFormat, Side};
use crate::linalg::symmetric_eigen3;

/// How far from 1 a quaternion norm may be before it is rejected rather
/// than renormalised (covers f32 runtimes and 6-decimal JSON rounding).
pub const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// Below this norm a quaternion is reported as zero, not merely non-unit.
const ZERO_QUATERNION_NORM: f64 = 1e-6;

/// Minimum wrist→middle-MCP distance, metres; a real palm is ~9 cm.
const MIN_PALM_LENGTH: f64 = 1e-3;

/// Minimum sine of the angle between wrist→index-MCP and
/// wrist→little-MCP (a real palm gives ~0.4).
const MIN_PALM_SPREAD_SINE: f64 = 0.02;

/// The plane fit is trusted only if the out-of-plane variance is well
/// below the smaller in-plane one (a flat palm gives < 0.05).
const MAX_PLANARITY_RATIO: f64 = 0.25;

/// |cos| between fitted normal and MCP-triangle normal below which the
/// dorsal side cannot be decided.
const MIN_NORMAL_AGREEMENT: f64 = 0.3;

/// Minimum in-plane fraction of wrist→middle-MCP.
const MIN_DISTAL_IN_PLANE: f64 = 0.1;

/// Rotation by π about Y: diag(−1, 1, −1). Maps XR joint axes
/// (+Y dorsal, +Z proximal) onto canonical axes (+y dorsal, +z distal).
const XR_TO_CANONICAL: DQuat = DQuat::from_xyzw(0.0, 1.0, 0.0, 0.0);

/// Palm indices used for the plane fit: wrist and the four finger MCPs.
const PALM_POINTS: [usize; 5] = [0, 5, 9, 13, 17];

/// Where the canonical frame's orientation came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameSource {
    /// Least-squares plane through wrist and MCPs.
    PalmFit,
    /// The XR runtime's wrist joint orientation.
    TrackerOrientation,
    /// Input was already canonical (`canonical21`).
    Given,
}

/// Options for [`canonicalize`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct CanonicalizeOptions {
    /// The input is a mirror image of the real hand (e.g. MediaPipe run on a
    /// selfie-mirrored camera image). The input x axis is negated before
    /// anything else — points, and for XR formats orientations via
    /// q → (x, −y, −z, w) — while `side` stays the TRUE anatomical side.
    /// `wrist_in_input` is then expressed in that x-negated input frame.
    pub mirror: bool,
    /// When the format carries joint orientations, take the wrist frame's
    /// rotation from the tracker's wrist joint instead of the palm fit.
    pub prefer_tracker_orientation: bool,
}

impl Default for CanonicalizeOptions {
    fn default() -> Self {
        CanonicalizeOptions {
            mirror: false,
            prefer_tracker_orientation: true,
        }
    }
}

/// A hand in the canonical wrist frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanonicalHand {
    /// True anatomical side.
    pub side: Side,
    /// MediaPipe order, metres, canonical wrist frame.
    pub points: [DVec3; LANDMARK_COUNT],
    /// Pose of the canonical frame in the input frame (x-negated input frame
    /// when `mirror` was set): `input = rotation * canonical + translation`.
    pub wrist_in_input: (DQuat, DVec3),
    /// Where the rotation came from.
    pub frame_source: FrameSource,
}

impl CanonicalHand {
    /// Canonical position of one landmark.
    pub fn point(&self, landmark: Landmark) -> DVec3 {
        self.points[landmark.index()]
    }

    /// The same hand mirrored through the canonical x = 0 plane: a valid
    /// canonical hand of the opposite side.
    pub fn mirrored(&self) -> CanonicalHand {
        let (q, t) = self.wrist_in_input;
        CanonicalHand {
            side: self.side.opposite(),
            points: self.points.map(mirror_x),
            wrist_in_input: (mirror_quat(q), mirror_x(t)),
            frame_source: self.frame_source,
        }
    }

    /// Points mapped back into the (possibly x-negated) input frame.
    pub fn points_in_input(&self) -> [DVec3; LANDMARK_COUNT] {
        let (q, t) = self.wrist_in_input;
        self.points.map(|p| q * p + t)
    }
}

/// Negate x (mirror through the x = 0 plane).
pub fn mirror_x(p: DVec3) -> DVec3 {
    DVec3::new(-p.x, p.y, p.z)
}

/// Conjugate a rotation by the x-mirror, keeping it proper:
/// M·R·M with M = diag(−1, 1, 1), i.e. (x, y, z, w) → (x, −y, −z, w).
pub fn mirror_quat(q: DQuat) -> DQuat {
    DQuat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

/// Check that every point is finite and the count matches `format`.
pub fn validate_points(format: LandmarkFormat, points: &[[f64; 3]]) -> Result<(), LandmarkError> {
    if points.len() != format.point_count() {
        return Err(LandmarkError::WrongPointCount {
            format,
            expected: format.point_count(),
            got: points.len(),
        });
    }
    for (index, p) in points.iter().enumerate() {
        for (axis, &value) in ["x", "y", "z"].into_iter().zip(p) {
            if !value.is_finite() {
                return Err(LandmarkError::NonFinitePoint { index, axis, value });
            }
        }
    }
    Ok(())
}

/// Check orientation presence, count, finiteness and unit norm.
pub fn validate_orientations(
    format: LandmarkFormat,
    orientations: Option<&[[f64; 4]]>,
) -> Result<(), LandmarkError> {
    let Some(orientations) = orientations else {
        return Ok(());
    };
    if !format.carries_orientations() {
        return Err(LandmarkError::OrientationsNotSupported {
            format,
            got: orientations.len(),
        });
    }
    if orientations.len() != format.point_count() {
        return Err(LandmarkError::OrientationCountMismatch {
            expected: format.point_count(),
            got: orientations.len(),
        });
    }
    for index in 0..orientations.len() {
        quaternion_at(orientations, index)?;
    }
    Ok(())
}

/// Validated, renormalised quaternion (x, y, z, w) at `index`.
fn quaternion_at(orientations: &[[f64; 4]], index: usize) -> Result<DQuat, LandmarkError> {
    let [x, y, z, w] = orientations[index];
    if ![x, y, z, w].iter().all(|c| c.is_finite()) {
        return Err(LandmarkError::NonFiniteOrientation { index });
    }
    let q = DQuat::from_xyzw(x, y, z, w);
    let norm = q.length();
    if norm < ZERO_QUATERNION_NORM {
        return Err(LandmarkError::ZeroQuaternion { index });
    }
    if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
        return Err(LandmarkError::NonUnitQuaternion { index, norm });
    }
    Ok(q / norm)
}

/// Convert one frame of landmarks to the canonical wrist frame.
///
/// `points` must have `format.point_count()` entries; `orientations`, if
/// given, one (x, y, z, w) quaternion per point (XR formats only).
/// Allocation-free.
pub fn canonicalize(
    format: LandmarkFormat,
    side: Side,
    points: &[[f64; 3]],
    orientations: Option<&[[f64; 4]]>,
    opts: &CanonicalizeOptions,
) -> Result<CanonicalHand, LandmarkError> {
    validate_points(format, points)?;
    validate_orientations(format, orientations)?;

    let map = format.mediapipe_index_map();
    let mirror = |p: DVec3| if opts.mirror { mirror_x(p) } else { p };
    let input: [DVec3; LANDMARK_COUNT] = map.map(|i| mirror(DVec3::from_array(points[i])));

    if format == LandmarkFormat::Canonical21 {
        return finish(
            side,
            input,
            (DQuat::IDENTITY, DVec3::ZERO),
            FrameSource::Given,
        );
    }

    let wrist = input[Landmark::Wrist.index()];
    let tracker = match orientations {
        Some(o) if opts.prefer_tracker_orientation => {
            let q = quaternion_at(o, format.wrist_index())?;
            let q = if opts.mirror { mirror_quat(q) } else { q };
            Some((q * XR_TO_CANONICAL).normalize())
        }
        _ => None,
    };
    let (rotation, source) = match tracker {
        Some(q) => (q, FrameSource::TrackerOrientation),
        None => (palm_frame(side, &input)?, FrameSource::PalmFit),
    };
    let inverse = rotation.inverse();
    let canonical = input.map(|p| inverse * (p - wrist));
    finish(side, canonical, (rotation, wrist), source)
}

/// Reject overflowed results so callers only ever see finite hands.
fn finish(
    side: Side,
    points: [DVec3; LANDMARK_COUNT],
    wrist_in_input: (DQuat, DVec3),
    frame_source: FrameSource,
) -> Result<CanonicalHand, LandmarkError> {
    let finite = points.iter().all(|p| p.is_finite())
        && wrist_in_input.0.is_finite()
        && wrist_in_input.1.is_finite();
    if !finite {
        return Err(LandmarkError::NonFiniteResult);
    }
    Ok(CanonicalHand {
        side,
        points,
        wrist_in_input,
        frame_source,
    })
}

/// Rotation of the canonical frame from a palm-plane fit, in the frame of
/// `points` (MediaPipe order).
pub fn palm_frame(side: Side, points: &[DVec3; LANDMARK_COUNT]) -> Result<DQuat, LandmarkError> {
    let wrist = points[Landmark::Wrist.index()];
    // Work relative to the wrist: keeps magnitudes small for world input.
    let rel = PALM_POINTS.map(|i| points[i] - wrist);

    let distal = rel[2];
    if below(distal.length(), MIN_PALM_LENGTH) {
        return Err(DegeneratePalm::ZeroPalmLength.into());
    }
    let (index_ray, little_ray) = (rel[1], rel[4]);
    let triangle_normal = index_ray.cross(little_ray);
    let spread = index_ray.length() * little_ray.length();
    if below(triangle_normal.length(), MIN_PALM_SPREAD_SINE * spread) {
        return Err(DegeneratePalm::CollinearPalm.into());
    }

    let centroid = rel.iter().copied().sum::<DVec3>() / rel.len() as f64;
    let covariance = rel.iter().fold(DMat3::ZERO, |acc, &p| {
        let d = p - centroid;
        acc + DMat3::from_cols(d * d.x, d * d.y, d * d.z)
    });
    if !covariance.is_finite() {
        return Err(LandmarkError::NonFiniteResult);
    }
    let (values, vectors) = symmetric_eigen3(covariance);
    if below(MAX_PLANARITY_RATIO * values[1], values[0]) || values[1] <= 0.0 {
        return Err(DegeneratePalm::NotPlanar.into());
    }
    let normal = vectors[0].normalize();

    // (p5−p0)×(p17−p0) points palmar on a right hand, dorsal on a left.
    let agreement = normal.dot(triangle_normal.normalize());
    if agreement.abs() < MIN_NORMAL_AGREEMENT {
        return Err(DegeneratePalm::AmbiguousNormal.into());
    }
    let towards_triangle_normal = normal * agreement.signum();
    let dorsal = match side {
        Side::Right => -towards_triangle_normal,
        Side::Left => towards_triangle_normal,
    };

    let in_plane = distal - dorsal * distal.dot(dorsal);
    if below(in_plane.length(), MIN_DISTAL_IN_PLANE * distal.length()) {
        return Err(DegeneratePalm::DistalAlongNormal.into());
    }
    let z = in_plane.normalize();
    let y = (dorsal - z * dorsal.dot(z)).normalize();
    let x = y.cross(z);
    let rotation = DQuat::from_mat3(&DMat3::from_cols(x, y, z)).normalize();
    if !rotation.is_finite() {
        return Err(LandmarkError::NonFiniteResult);
    }
    Ok(rotation)
}

/// `value < limit`, treating NaN (overflowed input) as failing the check.
fn below(value: f64, limit: f64) -> bool {
    value.is_nan() || limit.is_nan() || value < limit
}
