//! teleopd-wrist: maps the VR tracker's wrist 6-DoF stream into the sim /
//! robot frame at the control-loop rate ("I Know Kung Fu", §4.1).
//!
//! Per step (see `docs/WRIST.md`): resample the buffered tracker samples at
//! the step time (nearest or lerp/slerp; no extrapolation) → map with
//! `p_sim = R·p + offset`, `q_sim = q_R ⊗ q ⊗ q_R⁻¹` → optional exponential
//! smoothing → clamp the increment to `ε_p = v_max·dt`, `ε_q = ω_max·dt`.
//! Stale or lost tracking skips the update and holds the applied pose.
//!
//! Pure, deterministic and allocation-free per call: samples live in a
//! fixed ring of [`BUFFER_CAPACITY`]. Every returned pose is finite with a
//! unit quaternion.
//!
//! ```
//! use glam::{DQuat, DVec3};
//! use teleopd_wrist::{FrameRotation, StepStatus, WristMapConfig, WristMapper, WristSample};
//!
//! let cfg = WristMapConfig {
//!     rotation: FrameRotation::Rpy { roll: 0.0, pitch: 0.0, yaw: std::f64::consts::FRAC_PI_2 },
//!     ..WristMapConfig::default()
//! };
//! let mut m = WristMapper::new(cfg).unwrap();
//! let s = |t_ns, x| WristSample {
//!     t_ns,
//!     position: DVec3::new(x, 0.0, 0.0),
//!     orientation: DQuat::IDENTITY,
//!     valid: true,
//! };
//! m.push(s(0, 0.0)).unwrap();
//! m.push(s(10_000_000, 0.01)).unwrap();
//! let out = m.step(5_000_000);
//! assert_eq!(out.status, StepStatus::Updated);
//! // Tracker +x is sim +y under a 90° yaw; halfway between the samples.
//! assert!((out.pose.unwrap().position - DVec3::new(0.0, 0.005, 0.0)).length() < 1e-12);
//! // 200 ms later with no new sample: stale, the pose is held.
//! assert_eq!(m.step(210_000_000).status, StepStatus::Stale);
//! ```

mod buffer;
mod config;
mod mapper;
mod math;

pub use config::{
    BUFFER_CAPACITY, FrameRotation, Interpolation, MAX_ABS_POSITION_M, ROTATION_NORM_TOLERANCE,
    Smoothing, WristConfigError, WristMapConfig,
};
pub use mapper::{
    Pose, SampleRejected, StepStatus, WristCounters, WristMapper, WristSample, WristStep,
};
pub use math::{quat_from_rpy, rotation_angle, slerp_shortest};
