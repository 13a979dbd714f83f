//! Configuration (serde, for the daemon's TOML) and its validation.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::math::quat_from_rpy;

/// Samples kept for resampling. At 90 Hz this is ~0.7 s of history, far
/// more than `stale_after` needs; it is fixed so `push` never allocates.
pub const BUFFER_CAPACITY: usize = 64;

/// Largest magnitude (m) accepted for `max_position_m` and the offset, so
/// every intermediate sum stays far from overflow.
pub const MAX_ABS_POSITION_M: f64 = 1e9;

/// Tolerance on `‖rotation.quaternion‖ − 1`; calibration files print a
/// handful of digits, so this is loose, and the value is then normalised.
pub const ROTATION_NORM_TOLERANCE: f64 = 1e-4;

/// `R_pico→sim`, as written in the config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum FrameRotation {
    /// Unit quaternion, scalar part `w`.
    Quaternion { w: f64, x: f64, y: f64, z: f64 },
    /// Radians; `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
    Rpy { roll: f64, pitch: f64, yaw: f64 },
}

impl Default for FrameRotation {
    fn default() -> Self {
        FrameRotation::Quaternion {
            w: 1.0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }
    }
}

impl FrameRotation {
    /// The validated, normalised `q_R`.
    pub fn to_quat(&self) -> Result<DQuat, WristConfigError> {
        match *self {
            FrameRotation::Quaternion { w, x, y, z } => {
                let q = DQuat::from_xyzw(x, y, z, w);
                if !q.is_finite() {
                    return Err(invalid("rotation.quaternion", f64::NAN, "finite"));
                }
                let n = q.length();
                if (n - 1.0).abs() > ROTATION_NORM_TOLERANCE {
                    return Err(invalid(
                        "rotation.quaternion",
                        n,
                        "unit-norm (|‖q‖ − 1| ≤ 1e-4); the value shown is ‖q‖",
                    ));
                }
                Ok(q / n)
            }
            FrameRotation::Rpy { roll, pitch, yaw } => {
                for (field, v) in [
                    ("rotation.rpy.roll", roll),
                    ("rotation.rpy.pitch", pitch),
                    ("rotation.rpy.yaw", yaw),
                ] {
                    if !v.is_finite() {
                        return Err(invalid(field, v, "finite"));
                    }
                }
                Ok(quat_from_rpy(roll, pitch, yaw))
            }
        }
    }
}

/// How the tracker stream is resampled at the control step time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// The sample closest in time (ties go to the newer sample).
    Nearest,
    /// Lerp (position) / shortest-arc slerp (rotation) between the two
    /// samples bracketing the query time.
    #[default]
    Linear,
}

/// Exponential smoothing of the mapped pose, applied before the clamp.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Smoothing {
    /// Target passes through unchanged.
    #[default]
    Off,
    /// Fixed fraction per step, `α ∈ (0, 1]` (rate-dependent).
    Alpha { alpha: f64 },
    /// `α = 1 − exp(−dt/τ)`, so the response is step-rate independent.
    TimeConstant { tau_ns: u64 },
}

/// Wrist mapping parameters. Every field has a default, so a TOML table may
/// name only what it changes. Times are integer nanoseconds (TOML allows
/// `100_000_000`), speeds are per second and multiplied by the step `dt`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WristMapConfig {
    /// `R_pico→sim` (and hence `q_R`).
    pub rotation: FrameRotation,
    /// Added after rotation: `p_sim = R·p + offset` (sim frame, metres).
    pub translation_offset: DVec3,
    pub interpolation: Interpolation,
    /// Query time is `t_k − delay`: a small delay (≈ one tracker period)
    /// lets `Linear` bracket real samples instead of holding the newest.
    pub interpolation_delay_ns: u64,
    /// No sample within this distance of the query time ⇒ the step is stale.
    pub stale_after_ns: u64,
    /// A timestamp jump (either direction) larger than this from the newest
    /// accepted sample is a tracker clock reset: the buffer is cleared.
    pub clock_jump_ns: u64,
    /// `ε_p = max_linear_speed_m_s · dt` (may be `inf` to disable).
    pub max_linear_speed_m_s: f64,
    /// `ε_q = max_angular_speed_rad_s · dt` (may be `inf` to disable).
    pub max_angular_speed_rad_s: f64,
    /// Caps the `dt` used for ε and smoothing, so a late step cannot earn a
    /// large jump.
    pub max_step_dt_ns: u64,
    pub smoothing: Smoothing,
    /// Samples with `|‖q‖ − 1|` above this are rejected (then normalised).
    pub unit_norm_tolerance: f64,
    /// Samples with `‖p‖` above this (tracker frame, m) are rejected.
    pub max_position_m: f64,
}

impl Default for WristMapConfig {
    fn default() -> Self {
        WristMapConfig {
            rotation: FrameRotation::default(),
            translation_offset: DVec3::ZERO,
            interpolation: Interpolation::Linear,
            interpolation_delay_ns: 0,
            stale_after_ns: 100_000_000,
            clock_jump_ns: 1_000_000_000,
            max_linear_speed_m_s: 2.0,
            max_angular_speed_rad_s: std::f64::consts::TAU,
            max_step_dt_ns: 50_000_000,
            smoothing: Smoothing::Off,
            unit_norm_tolerance: 1e-3,
            max_position_m: 100.0,
        }
    }
}

/// A config field that fails validation.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("wrist config `{field}` = {value}: must be {requirement}")]
pub struct WristConfigError {
    pub field: &'static str,
    pub value: f64,
    pub requirement: &'static str,
}

fn invalid(field: &'static str, value: f64, requirement: &'static str) -> WristConfigError {
    WristConfigError {
        field,
        value,
        requirement,
    }
}

impl WristMapConfig {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), WristConfigError> {
        self.rotation.to_quat()?;
        let o = self.translation_offset;
        for (field, v) in [
            ("translation_offset[0]", o.x),
            ("translation_offset[1]", o.y),
            ("translation_offset[2]", o.z),
        ] {
            if v.is_nan() || v.abs() > MAX_ABS_POSITION_M {
                return Err(invalid(field, v, "finite and within ±1e9 m"));
            }
        }
        for (field, v) in [
            ("stale_after_ns", self.stale_after_ns),
            ("clock_jump_ns", self.clock_jump_ns),
            ("max_step_dt_ns", self.max_step_dt_ns),
        ] {
            if v == 0 {
                return Err(invalid(field, 0.0, "> 0"));
            }
        }
        // +inf is allowed and disables the bound.
        for (field, v) in [
            ("max_linear_speed_m_s", self.max_linear_speed_m_s),
            ("max_angular_speed_rad_s", self.max_angular_speed_rad_s),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(invalid(field, v, "> 0 (inf disables the clamp)"));
            }
        }
        match self.smoothing {
            Smoothing::Off => {}
            Smoothing::Alpha { alpha } => {
                if !(alpha > 0.0 && alpha <= 1.0) {
                    return Err(invalid("smoothing.alpha", alpha, "in (0, 1]"));
                }
            }
            Smoothing::TimeConstant { tau_ns } => {
                if tau_ns == 0 {
                    return Err(invalid("smoothing.tau_ns", 0.0, "> 0"));
                }
            }
        }
        let tol = self.unit_norm_tolerance;
        if !(tol > 0.0 && tol <= 0.5) {
            return Err(invalid("unit_norm_tolerance", tol, "in (0, 0.5]"));
        }
        let m = self.max_position_m;
        if !(m > 0.0 && m <= MAX_ABS_POSITION_M) {
            return Err(invalid("max_position_m", m, "in (0, 1e9]"));
        }
        Ok(())
    }
}
