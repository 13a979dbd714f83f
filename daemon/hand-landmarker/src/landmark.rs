//! Landmark model outputs → landmarks in the frame (MediaPipe's
//! TensorsToLandmarks, LandmarkProjection and WorldLandmarkProjection with
//! the hand model's options).

use crate::LANDMARKS;
use crate::rect::NormRect;

/// Landmark model input side (pixels).
pub const LANDMARK_INPUT: usize = 224;
/// MediaPipe's `normalize_z`: the model's z is in crop pixels scaled by
/// 0.4 relative to x and y.
const NORMALIZE_Z: f64 = 0.4;

/// The landmark model's four outputs for one crop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkTensors {
    /// 21 × (x, y, z) in crop pixels.
    pub landmarks: [f32; 3 * LANDMARKS],
    /// Hand presence, already a probability.
    pub presence: f32,
    /// Handedness: probability of MediaPipe's label "Left", which names the
    /// hand as it would be in a mirrored (selfie) image.
    pub left: f32,
    /// 21 × (x, y, z) in metres, crop-aligned axes, origin near the hand's centre.
    pub world: [f32; 3 * LANDMARKS],
}

impl Default for LandmarkTensors {
    fn default() -> Self {
        Self {
            landmarks: [0.0; 3 * LANDMARKS],
            presence: 0.0,
            left: 0.0,
            world: [0.0; 3 * LANDMARKS],
        }
    }
}

/// Projects crop landmarks into the frame: x, y normalised to the frame's
/// width and height, z normalised like x (MediaPipe's convention; scale by
/// the width in pixels for a depth in pixels). World landmarks are only
/// turned by the crop's rotation, so their axes are the image's (x right,
/// y down, z away from the camera).
pub fn project(
    t: &LandmarkTensors,
    rect: &NormRect,
) -> ([[f64; 3]; LANDMARKS], [[f64; 3]; LANDMARKS]) {
    let (s, c) = rect.rotation.sin_cos();
    let side = LANDMARK_INPUT as f64;
    let mut image = [[0.0; 3]; LANDMARKS];
    let mut world = [[0.0; 3]; LANDMARKS];
    for i in 0..LANDMARKS {
        let x = f64::from(t.landmarks[3 * i]) / side - 0.5;
        let y = f64::from(t.landmarks[3 * i + 1]) / side - 0.5;
        let z = f64::from(t.landmarks[3 * i + 2]) / side / NORMALIZE_Z;
        image[i] = [
            rect.cx + rect.w * (c * x - s * y),
            rect.cy + rect.h * (s * x + c * y),
            z * rect.w,
        ];
        let (wx, wy, wz) = (
            f64::from(t.world[3 * i]),
            f64::from(t.world[3 * i + 1]),
            f64::from(t.world[3 * i + 2]),
        );
        world[i] = [c * wx - s * wy, s * wx + c * wy, wz];
    }
    (image, world)
}
