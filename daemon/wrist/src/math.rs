//! Quaternion helpers with explicit shortest-arc handling.
//!
//! glam's `slerp` switches to lerp near identity and measures angles with
//! `acos`, which loses precision for small angles; the clamp needs the
//! increment angle to 1e-12, so these use `atan2` on the relative rotation.

use glam::{DQuat, DVec3};

/// Relative rotation `a⁻¹ ⊗ b`, sign-flipped into the `w ≥ 0` hemisphere so
/// it is the shortest arc (q and −q are the same rotation).
#[inline]
fn relative_shortest(a: DQuat, b: DQuat) -> DQuat {
    let rel = a.conjugate() * b;
    if rel.w < 0.0 { -rel } else { rel }
}

/// Angle in `[0, π]` of the shortest rotation taking `a` to `b`.
#[inline]
pub fn rotation_angle(a: DQuat, b: DQuat) -> f64 {
    let rel = relative_shortest(a, b);
    2.0 * rel.xyz().length().atan2(rel.w)
}

/// `b` with its sign chosen so that `a · b ≥ 0` (same hemisphere as `a`).
#[inline]
pub(crate) fn align_to(a: DQuat, b: DQuat) -> DQuat {
    if a.dot(b) < 0.0 { -b } else { b }
}

/// Rotation from `a` toward `b` by at most `angle` radians along the
/// shortest arc; returns the (unit) result. `a` and `b` must be unit.
#[inline]
fn rotate_toward(a: DQuat, rel: DQuat, angle: f64) -> DQuat {
    let v = rel.xyz();
    let s = v.length();
    if s == 0.0 {
        return a;
    }
    (a * DQuat::from_axis_angle(v / s, angle)).normalize()
}

/// Shortest-arc spherical interpolation, `u ∈ [0, 1]`. The result lies in
/// `a`'s hemisphere, which keeps consecutive outputs sign-continuous.
#[inline]
pub fn slerp_shortest(a: DQuat, b: DQuat, u: f64) -> DQuat {
    let rel = relative_shortest(a, b);
    let theta = 2.0 * rel.xyz().length().atan2(rel.w);
    rotate_toward(a, rel, u * theta)
}

/// Moves from `a` toward `b` by at most `max_angle`. Returns the new
/// rotation and whether the bound was hit. When within the bound the result
/// is `b` itself (sign-aligned to `a`), so no rounding is introduced.
#[inline]
pub(crate) fn clamp_rotation(a: DQuat, b: DQuat, max_angle: f64) -> (DQuat, bool) {
    let rel = relative_shortest(a, b);
    let theta = 2.0 * rel.xyz().length().atan2(rel.w);
    if theta > max_angle {
        (rotate_toward(a, rel, max_angle), true)
    } else {
        (align_to(a, b), false)
    }
}

/// Moves from `a` toward `b` by at most `max_dist` (Euclidean).
#[inline]
pub(crate) fn clamp_position(a: DVec3, b: DVec3, max_dist: f64) -> (DVec3, bool) {
    let d = b - a;
    let len = d.length();
    if len > max_dist {
        (a + d * (max_dist / len), true)
    } else {
        (b, false)
    }
}

/// Quaternion from roll (x), pitch (y), yaw (z), composed as
/// `Rz(yaw) · Ry(pitch) · Rx(roll)` (fixed-axis X, then Y, then Z).
pub fn quat_from_rpy(roll: f64, pitch: f64, yaw: f64) -> DQuat {
    (DQuat::from_rotation_z(yaw) * DQuat::from_rotation_y(pitch) * DQuat::from_rotation_x(roll))
        .normalize()
}
