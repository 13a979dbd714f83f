//! MediaPipe's hand pipeline, ported from its v0.10.21 graphs: palm
//! detection when no hand is tracked, a rotated crop around each hand, the
//! 21-point landmark model (image and world landmarks, presence,
//! handedness), and the next frame's crop from this frame's landmarks.
//!
//! The core is pure and allocation-free per frame once built: [`crop`]
//! resamples the frame into model inputs exactly as MediaPipe's OpenCV path
//! does, [`palm`] decodes detections, [`rect`] makes the crops, [`landmark`]
//! projects the model's outputs back into the frame, and [`HandLandmarker`]
//! runs them in MediaPipe's order against any [`HandModels`]. [`onnx`] is the
//! shell that runs the two models on ONNX Runtime. `docs/LANDMARKS.md` has
//! the sources of every number.

pub mod anchors;
pub mod crop;
pub mod landmark;
pub mod onnx;
pub mod overlay;
pub mod palm;
pub mod rect;

pub use crop::{Border, PixelRect, RgbView, ViewError};
pub use landmark::{LANDMARK_INPUT, LandmarkTensors};
pub use onnx::{
    Execution, ModelError, OnnxHandModels, RuntimeSettings, Sessions, describe_ports,
    find_onnxruntime,
};
pub use palm::{PALM_INPUT, PalmDecoder};
pub use rect::NormRect;

use anchors::ANCHORS;
use palm::PALM_COORDS;

/// Landmarks per hand (MediaPipe's order).
pub const LANDMARKS: usize = 21;
/// Most hands tracked at once.
pub const MAX_HANDS: usize = 2;

/// One palm from the detector, in frame-normalised coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PalmDetection {
    pub score: f32,
    /// (xmin, ymin, w, h).
    pub bbox: [f64; 4],
    pub keypoints: [[f64; 2]; palm::PALM_KEYPOINTS],
}

/// The two models the pipeline runs. [`OnnxHandModels`] is the real one;
/// tests drive the tracker's bookkeeping with scripted outputs.
pub trait HandModels {
    type Error: std::error::Error + Send + Sync + 'static;
    /// `input`: 3 × 192 × 192 (NCHW, RGB, [0, 1]) → `boxes` (2016 × 18) and
    /// score `logits` (2016).
    fn detect_palms(
        &mut self,
        input: &[f32],
        boxes: &mut [f32],
        logits: &mut [f32],
    ) -> Result<(), Self::Error>;
    /// `input`: 3 × 224 × 224 (NCHW, RGB, [0, 1]) → the four outputs.
    fn landmarks(&mut self, input: &[f32], out: &mut LandmarkTensors) -> Result<(), Self::Error>;
}

/// Pipeline options (MediaPipe's names in brackets).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// [max_num_hands] 1 or 2. With 2 and one hand in view the palm detector
    /// runs on every frame (it looks for the second), which costs as much as
    /// not tracking at all.
    pub max_hands: usize,
    /// [min_detection_confidence] palm score to accept a detection.
    pub min_detection: f32,
    /// [min_tracking_confidence] presence to keep a hand.
    pub min_presence: f32,
    /// Carry each hand's crop to the next frame ([!static_image_mode]).
    pub tracking: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_hands: 1,
            min_detection: 0.5,
            min_presence: 0.5,
            tracking: true,
        }
    }
}

/// One hand found in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hand {
    /// x, y normalised to the frame's width and height; z normalised like x
    /// (MediaPipe's image landmarks).
    pub image: [[f64; 3]; LANDMARKS],
    /// Metres, image axes (x right, y down, z away), origin near the hand's
    /// centre (MediaPipe's world landmarks).
    pub world: [[f64; 3]; LANDMARKS],
    pub presence: f32,
    /// Probability of MediaPipe's "Left" label (mirrored-image convention;
    /// [`Hand::geometric_left`] is the hand's chirality as seen in the frame).
    pub left: f32,
    /// The crop the landmarks were found in.
    pub crop: NormRect,
    /// The crop came from a palm detection this frame (not from tracking).
    pub detected: bool,
}

impl Hand {
    /// True when the hand, as it appears in this (unmirrored) frame, is a
    /// left hand. MediaPipe labels hands as they would be in a mirror, so
    /// its "Left" is a right hand in the frame.
    pub fn geometric_left(&self) -> bool {
        self.left < 0.5
    }
}

/// What one frame gave.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameHands {
    pub hands: [Hand; MAX_HANDS],
    pub count: usize,
    /// The palm detector ran on this frame.
    pub detector_ran: bool,
    /// Model outputs with a non-finite value, dropped (a broken model or input).
    pub non_finite: u32,
}

impl FrameHands {
    pub fn hands(&self) -> &[Hand] {
        &self.hands[..self.count]
    }
}

/// The hand pipeline's state: settings, decoder, model input buffers and
/// the crops carried to the next frame.
pub struct HandLandmarker {
    settings: Settings,
    decoder: PalmDecoder,
    palm_input: Vec<f32>,
    landmark_input: Vec<f32>,
    boxes: Vec<f32>,
    logits: Vec<f32>,
    tracked: [NormRect; MAX_HANDS],
    tracked_count: usize,
}

impl HandLandmarker {
    /// `settings.max_hands` is clamped to 1..=[`MAX_HANDS`].
    pub fn new(mut settings: Settings) -> Self {
        settings.max_hands = settings.max_hands.clamp(1, MAX_HANDS);
        Self {
            settings,
            decoder: PalmDecoder::new(),
            palm_input: vec![0.0; 3 * PALM_INPUT * PALM_INPUT],
            landmark_input: vec![0.0; 3 * LANDMARK_INPUT * LANDMARK_INPUT],
            boxes: vec![0.0; ANCHORS * PALM_COORDS],
            logits: vec![0.0; ANCHORS],
            tracked: [NormRect::default(); MAX_HANDS],
            tracked_count: 0,
        }
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Forget the tracked hands: the next frame runs the palm detector (after
    /// a gap in the frames, when the last crops no longer fit).
    pub fn reset(&mut self) {
        self.tracked_count = 0;
    }

    /// Hands currently carried to the next frame.
    pub fn tracked(&self) -> &[NormRect] {
        &self.tracked[..self.tracked_count]
    }

    /// Runs the pipeline on one frame.
    pub fn process<M: HandModels>(
        &mut self,
        models: &mut M,
        image: &RgbView<'_>,
        out: &mut FrameHands,
    ) -> Result<(), M::Error> {
        let (width, height) = (image.width as f64, image.height as f64);
        let max = self.settings.max_hands;
        out.count = 0;
        out.detector_ran = false;
        out.non_finite = 0;

        // Crops to run the landmark model on: tracked hands first (the
        // landmark model confirmed them last frame), then new palms.
        let mut crops = [(NormRect::default(), false); MAX_HANDS];
        let mut n = 0;
        if self.settings.tracking {
            for r in &self.tracked[..self.tracked_count] {
                crops[n] = (*r, false);
                n += 1;
            }
        }
        if n < max {
            out.detector_ran = true;
            let pad = crop::letterbox_into(image, PALM_INPUT, &mut self.palm_input);
            models.detect_palms(&self.palm_input, &mut self.boxes, &mut self.logits)?;
            let mut palms = [PalmDetection::default(); MAX_HANDS];
            let found = self.decoder.decode(
                &self.boxes,
                &self.logits,
                self.settings.min_detection,
                pad,
                &mut palms[..max],
            );
            for palm in &palms[..found] {
                let r = rect::palm_to_rect(palm, width, height);
                // MediaPipe's AssociationNormRect: a palm overlapping a
                // tracked hand is that hand, already in the list.
                let overlaps = crops[..n]
                    .iter()
                    .any(|(q, _)| rect::iou(&r.aligned_box(), &q.aligned_box()) > 0.5);
                if n < max && r.is_finite() && r.w > 0.0 && r.h > 0.0 && !overlaps {
                    crops[n] = (r, true);
                    n += 1;
                }
            }
        }

        for &(r, detected) in &crops[..n] {
            let px = PixelRect {
                cx: r.cx * width,
                cy: r.cy * height,
                w: r.w * width,
                h: r.h * height,
                rotation: r.rotation,
            };
            crop::warp_into(
                image,
                px,
                LANDMARK_INPUT,
                Border::Replicate,
                &mut self.landmark_input,
            );
            let mut t = LandmarkTensors::default();
            models.landmarks(&self.landmark_input, &mut t)?;
            let finite = t.presence.is_finite()
                && t.left.is_finite()
                && t.landmarks.iter().chain(&t.world).all(|v| v.is_finite());
            if !finite {
                out.non_finite += 1;
                continue;
            }
            if t.presence < self.settings.min_presence {
                continue;
            }
            let (image_points, world) = landmark::project(&t, &r);
            out.hands[out.count] = Hand {
                image: image_points,
                world,
                presence: t.presence,
                left: t.left,
                crop: r,
                detected,
            };
            out.count += 1;
        }

        // Two crops that converged on one hand: keep the surer one.
        if out.count == 2 {
            let [a, b] = [out.hands[0], out.hands[1]];
            let ra = rect::landmarks_to_rect(&a.image, width, height);
            let rb = rect::landmarks_to_rect(&b.image, width, height);
            if rect::iou(&ra.aligned_box(), &rb.aligned_box()) > 0.5 {
                out.hands[0] = if b.presence > a.presence { b } else { a };
                out.count = 1;
            }
        }

        self.tracked_count = 0;
        if self.settings.tracking {
            for h in &out.hands[..out.count] {
                let r = rect::landmarks_to_rect(&h.image, width, height);
                if r.is_finite() && r.w > 0.0 && r.h > 0.0 {
                    self.tracked[self.tracked_count] = r;
                    self.tracked_count += 1;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
