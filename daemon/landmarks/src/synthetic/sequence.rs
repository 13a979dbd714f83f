//! Time-varying synthetic source: gestures blended over time, a drifting
//! wrist pose, sensor noise and dropped frames. Every frame is a pure
//! function of (seed, frame index), so any frame can be regenerated alone.

use std::f64::consts::TAU;

use glam::{DQuat, DVec3};

use super::convert::{
    CAMERA_IN_XR_STAGE, compose, to_canonical21, to_mediapipe_world, to_openxr26, to_webxr25,
};
use super::gesture::{Gesture, WAVE_FREQUENCY_HZ};
use super::rng::SplitMix64;
use super::skeleton::{HandPose, HandSkeleton, PosedHand, XR_JOINT_COUNT};
use crate::format::{LandmarkFormat, Side};
use crate::frame::LandmarkFrame;

/// One gesture held, then blended into the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GestureStep {
    /// Gesture to show.
    pub gesture: Gesture,
    /// Seconds held still (apart from waving / drift).
    pub hold_s: f64,
    /// Seconds of minimum-jerk blend into the following step.
    pub transition_s: f64,
}

impl GestureStep {
    /// Step with the given timing.
    pub const fn new(gesture: Gesture, hold_s: f64, transition_s: f64) -> Self {
        GestureStep {
            gesture,
            hold_s,
            transition_s,
        }
    }
}

/// Source settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequenceOptions {
    /// Seed for noise, drops and wrist drift.
    pub seed: u64,
    /// Anatomical side generated.
    pub side: Side,
    /// Frame rate for [`GestureSequence::observe`], Hz.
    pub rate_hz: f64,
    /// Position noise standard deviation, metres (0 = exact). MediaPipe
    /// depth (camera z) gets twice this: monocular depth is the weak axis.
    pub position_noise_m: f64,
    /// Joint orientation noise (XR formats), radians per axis.
    pub orientation_noise_rad: f64,
    /// Probability that a frame starts a dropout burst (1–3 frames).
    pub drop_probability: f64,
    /// Slow wandering of the wrist pose in the camera frame.
    pub wrist_drift: bool,
    /// Uniform hand size factor (1 = average adult).
    pub hand_scale: f64,
}

impl Default for SequenceOptions {
    fn default() -> Self {
        SequenceOptions {
            seed: 0,
            side: Side::Right,
            rate_hz: 30.0,
            position_noise_m: 0.0,
            orientation_noise_rad: 0.0,
            drop_probability: 0.0,
            wrist_drift: true,
            hand_scale: 1.0,
        }
    }
}

impl SequenceOptions {
    /// Noise typical of a webcam MediaPipe pipeline: ~2 mm, 1°, 2% drops.
    pub fn sensor_like(seed: u64, side: Side) -> Self {
        SequenceOptions {
            seed,
            side,
            position_noise_m: 0.002,
            orientation_noise_rad: 1f64.to_radians(),
            drop_probability: 0.02,
            ..SequenceOptions::default()
        }
    }
}

/// Noise-free state of the synthetic hand at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSample {
    /// Time, seconds.
    pub t: f64,
    /// Gesture being left.
    pub from: Gesture,
    /// Gesture being approached (equal to `from` while holding).
    pub to: Gesture,
    /// Blend weight of `to`, 0..=1 (minimum-jerk profile).
    pub blend: f64,
    /// Joint angles.
    pub pose: HandPose,
    /// Posed hand, canonical frame.
    pub hand: PosedHand,
    /// Pose of the canonical wrist frame in the camera frame
    /// (x right, y down, z forward).
    pub wrist_in_camera: (DQuat, DVec3),
}

/// One emitted (noisy) frame in a fixed-size buffer: no allocation per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticFrame {
    /// Time, seconds.
    pub t: f64,
    /// Layout.
    pub format: LandmarkFormat,
    /// Anatomical side.
    pub side: Side,
    len: usize,
    points: [[f64; 3]; XR_JOINT_COUNT],
    orientations: Option<[[f64; 4]; XR_JOINT_COUNT]>,
}

impl SyntheticFrame {
    /// Points in the format's order.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points[..self.len]
    }

    /// Orientations (XR formats only).
    pub fn orientations(&self) -> Option<&[[f64; 4]]> {
        self.orientations.as_ref().map(|o| &o[..self.len])
    }

    /// Owned wire frame (for JSON Lines).
    pub fn to_landmark_frame(&self) -> LandmarkFrame {
        LandmarkFrame {
            t: self.t,
            format: self.format,
            side: self.side,
            points: self.points().to_vec(),
            orientations: self.orientations().map(<[_]>::to_vec),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct ResolvedStep {
    gesture: Gesture,
    pose: HandPose,
    start_s: f64,
    hold_s: f64,
    transition_s: f64,
}

/// Slow sinusoidal drift: (amplitude, frequency Hz, phase) per component.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Drift {
    rotation: [(f64, f64, f64); 3],
    translation: [(f64, f64, f64); 3],
}

/// Base wrist pose in the camera frame: right hand raised ~45 cm in front,
/// palm towards the camera, fingers up (canonical y → camera +z, canonical
/// z → camera −y).
fn base_wrist_in_camera() -> (DQuat, DVec3) {
    let rotation = DQuat::from_mat3(&glam::DMat3::from_cols(DVec3::X, DVec3::Z, DVec3::NEG_Y));
    (rotation, DVec3::new(0.0, 0.10, 0.45))
}

/// Blends a cyclic list of gestures over time.
#[derive(Clone, Debug, PartialEq)]
pub struct GestureSequence {
    skeleton: HandSkeleton,
    steps: Vec<ResolvedStep>,
    period_s: f64,
    options: SequenceOptions,
    drift: Drift,
}

/// Minimum-jerk profile 10τ³ − 15τ⁴ + 6τ⁵: zero velocity and acceleration
/// at both ends, like a human reach (Flash & Hogan 1985).
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

impl GestureSequence {
    /// Sequence cycling through `steps` (an empty list holds `Open`).
    pub fn new(steps: &[GestureStep], options: SequenceOptions) -> GestureSequence {
        let skeleton = HandSkeleton::average_adult().scaled(options.hand_scale);
        let fallback = [GestureStep::new(Gesture::Open, 1.0, 0.0)];
        let steps = if steps.is_empty() { &fallback } else { steps };
        let mut start_s = 0.0;
        let resolved = steps
            .iter()
            .map(|s| {
                let hold_s = s.hold_s.max(0.0);
                let transition_s = s.transition_s.max(0.0);
                let step = ResolvedStep {
                    gesture: s.gesture,
                    pose: s.gesture.pose(&skeleton),
                    start_s,
                    hold_s,
                    transition_s,
                };
                start_s += hold_s + transition_s;
                step
            })
            .collect();
        let mut rng = SplitMix64::for_stream(options.seed, u64::MAX);
        let mut component = |amplitude: f64| {
            // Periods of ~5–20 s: slow compared with gestures.
            let frequency = 0.05 + 0.15 * rng.next_f64();
            (amplitude, frequency, TAU * rng.next_f64())
        };
        let drift = Drift {
            rotation: [component(0.15), component(0.20), component(0.10)],
            translation: [component(0.03), component(0.02), component(0.04)],
        };
        GestureSequence {
            skeleton,
            steps: resolved,
            period_s: start_s.max(f64::MIN_POSITIVE),
            options,
            drift,
        }
    }

    /// The demo cycle: open, pinch, fist, point, peace, thumbs-up, wave
    /// (~10 s at these timings).
    pub fn demo(options: SequenceOptions) -> GestureSequence {
        const STEPS: [GestureStep; 8] = [
            GestureStep::new(Gesture::Open, 0.8, 0.45),
            GestureStep::new(Gesture::Pinch, 0.7, 0.45),
            GestureStep::new(Gesture::Open, 0.3, 0.45),
            GestureStep::new(Gesture::Fist, 0.7, 0.45),
            GestureStep::new(Gesture::Point, 0.7, 0.45),
            GestureStep::new(Gesture::Peace, 0.7, 0.45),
            GestureStep::new(Gesture::ThumbsUp, 0.7, 0.45),
            GestureStep::new(Gesture::Wave, 1.6, 0.45),
        ];
        GestureSequence::new(&STEPS, options)
    }

    /// Length of one cycle, seconds.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Settings in use.
    pub fn options(&self) -> &SequenceOptions {
        &self.options
    }

    /// Skeleton in use.
    pub fn skeleton(&self) -> &HandSkeleton {
        &self.skeleton
    }

    /// Noise-free hand state at time `t` (seconds; the cycle repeats).
    pub fn sample(&self, t: f64) -> HandSample {
        let local = t.rem_euclid(self.period_s);
        let k = self
            .steps
            .iter()
            .rposition(|s| s.start_s <= local)
            .unwrap_or(0);
        let step = &self.steps[k];
        let next = &self.steps[(k + 1) % self.steps.len()];
        let in_transition = local - step.start_s - step.hold_s;
        let blend = if in_transition > 0.0 && step.transition_s > 0.0 {
            min_jerk(in_transition / step.transition_s)
        } else {
            0.0
        };
        let pose = step.pose.lerp(&next.pose, blend);
        let hand = self.skeleton.pose(self.options.side, &pose);

        let amplitude = step.gesture.wave_amplitude()
            + (next.gesture.wave_amplitude() - step.gesture.wave_amplitude()) * blend;
        // Wave = radial/ulnar deviation: rotation about the palm normal (y).
        let wave = DQuat::from_rotation_y(amplitude * (TAU * WAVE_FREQUENCY_HZ * t).sin());
        let base = self.drifted_base(t);
        let wrist_in_camera = compose(base, (wave, DVec3::ZERO));

        HandSample {
            t,
            from: step.gesture,
            to: if blend > 0.0 {
                next.gesture
            } else {
                step.gesture
            },
            blend,
            pose,
            hand,
            wrist_in_camera,
        }
    }

    fn drifted_base(&self, t: f64) -> (DQuat, DVec3) {
        let (mut rotation, mut translation) = base_wrist_in_camera();
        if self.options.side == Side::Left {
            // Left hand: mirror image of the right-hand setup across the
            // camera's x = 0 plane, so it stays palm-to-camera.
            rotation = DQuat::from_xyzw(rotation.x, -rotation.y, -rotation.z, rotation.w);
            translation.x = -translation.x;
        }
        if !self.options.wrist_drift {
            return (rotation, translation);
        }
        let wave = |(a, f, phase): (f64, f64, f64)| a * (TAU * f * t + phase).sin();
        let [rx, ry, rz] = self.drift.rotation.map(wave);
        let [tx, ty, tz] = self.drift.translation.map(wave);
        let wobble = DQuat::from_scaled_axis(DVec3::new(rx, ry, rz));
        (
            (wobble * rotation).normalize(),
            translation + DVec3::new(tx, ty, tz),
        )
    }

    /// Whether frame `index` is lost (dropout bursts of 1–3 frames).
    pub fn is_dropped(&self, index: u64) -> bool {
        if self.options.drop_probability <= 0.0 {
            return false;
        }
        (index.saturating_sub(2)..=index).any(|start| {
            let mut rng = SplitMix64::for_stream(self.options.seed ^ 0xD50F, start);
            let starts_burst = rng.next_f64() < self.options.drop_probability;
            let length = 1 + rng.next_u64() % 3;
            starts_burst && start + length > index
        })
    }

    /// Frame `index` (time `index / rate_hz`) as a sensor in `format` would
    /// report it, or `None` if dropped. MediaPipe output is in the camera
    /// frame; XR output in a stage frame (camera = headset at 1.6 m).
    pub fn observe(&self, index: u64, format: LandmarkFormat) -> Option<SyntheticFrame> {
        if self.is_dropped(index) {
            return None;
        }
        let t = index as f64 / self.options.rate_hz;
        let sample = self.sample(t);
        let mut frame = SyntheticFrame {
            t,
            format,
            side: self.options.side,
            len: format.point_count(),
            points: [[0.0; 3]; XR_JOINT_COUNT],
            orientations: None,
        };
        match format {
            LandmarkFormat::Canonical21 => {
                frame.points[..21].copy_from_slice(&to_canonical21(&sample.hand));
            }
            LandmarkFormat::MediapipeWorld => {
                let points = to_mediapipe_world(&sample.hand, sample.wrist_in_camera);
                frame.points[..21].copy_from_slice(&points);
            }
            LandmarkFormat::OpenXr26 => {
                let stage = compose(CAMERA_IN_XR_STAGE, sample.wrist_in_camera);
                let (points, orientations) = to_openxr26(&sample.hand, stage);
                frame.points = points;
                frame.orientations = Some(orientations);
            }
            LandmarkFormat::WebXr25 => {
                let stage = compose(CAMERA_IN_XR_STAGE, sample.wrist_in_camera);
                let (points, orientations) = to_webxr25(&sample.hand, stage);
                frame.points[..25].copy_from_slice(&points);
                let mut padded = [[0.0, 0.0, 0.0, 1.0]; XR_JOINT_COUNT];
                padded[..25].copy_from_slice(&orientations);
                frame.orientations = Some(padded);
            }
        }
        self.add_noise(index, &mut frame);
        Some(frame)
    }

    fn add_noise(&self, index: u64, frame: &mut SyntheticFrame) {
        let sigma = self.options.position_noise_m;
        let sigma_rot = self.options.orientation_noise_rad;
        if sigma <= 0.0 && sigma_rot <= 0.0 {
            return;
        }
        let mut rng = SplitMix64::for_stream(self.options.seed, index);
        let depth_factor = if frame.format == LandmarkFormat::MediapipeWorld {
            2.0
        } else {
            1.0
        };
        for p in &mut frame.points[..frame.len] {
            p[0] += sigma * rng.next_gaussian();
            p[1] += sigma * rng.next_gaussian();
            p[2] += sigma * depth_factor * rng.next_gaussian();
        }
        if let Some(orientations) = frame.orientations.as_mut() {
            for q in &mut orientations[..frame.len] {
                let axis = DVec3::new(
                    rng.next_gaussian(),
                    rng.next_gaussian(),
                    rng.next_gaussian(),
                );
                let noisy = DQuat::from_scaled_axis(axis * sigma_rot) * DQuat::from_array(*q);
                *q = noisy.normalize().to_array();
            }
        }
    }

    /// Frames `0..count` that were not dropped (test / file generation).
    pub fn frames(
        &self,
        count: u64,
        format: LandmarkFormat,
    ) -> impl Iterator<Item = SyntheticFrame> + '_ {
        (0..count).filter_map(move |i| self.observe(i, format))
    }
}
