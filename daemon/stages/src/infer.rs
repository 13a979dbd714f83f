//! The TransDexNet inference stage's core: which frame to run the model on
//! (the newest one whose hand crop is known — latest wins, older frames are
//! skipped and counted), the crop (the landmark stage's, or a fixed region
//! of the config), the model run through [`JointRegressor`], and the
//! `teleop/<side>/<robot>/predicted` message: the model's raw joints in the
//! hand spec's DoF order, for the retarget stage to filter like any source.
//!
//! Handedness: the model is trained on right hands seen unmirrored (the
//! dataset builder's convention). A hand that looks like a left hand in the
//! image — a left hand on a plain camera, a right hand on a mirrored one —
//! is shown to the model flipped left-right, so one model drives both sides.

use std::time::Instant;

use teleopd_hand_landmarker::{PixelRect, RgbView};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{
    FrameHeader, HandImageLandmarks, Header, JointPrediction, MAX_JOINTS, Name, crop_source,
    source_id,
};
use teleopd_transdexnet::{INPUT, JointModel, crop_into};

use crate::metrics::StageMetrics;
use crate::{Clock, StageError};

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    /// Frames the model ran on.
    pub const INFERRED: usize = 0;
    /// Frames not run because a newer one was ready (latest wins), or whose
    /// pixels were gone (overwritten) before their crop arrived.
    pub const SKIPPED_FRAMES: usize = 1;
    /// Frames with no hand of this stage's side (a `valid = 0` prediction).
    pub const NO_HAND: usize = 2;
    /// Model outputs with a non-finite value (published as they are: the
    /// retarget filter holds the hand and counts them too).
    pub const NON_FINITE: usize = 3;
    /// Frames whose header or pixels were unusable.
    pub const BAD_FRAMES: usize = 4;
    /// Model runs that failed (the runtime's error is logged).
    pub const MODEL_ERRORS: usize = 5;
    /// Crops from the landmark stage that were not finite or empty.
    pub const BAD_CROPS: usize = 6;
    /// Crop messages stamped in the future (a crafted or foreign sender):
    /// ignored, so one cannot stall the stage.
    pub const FUTURE_MESSAGES: usize = 7;
}

/// Names of the [`counter`] slots, as `teleopd status` shows them.
pub const COUNTER_NAMES: [&str; 8] = [
    "inferred",
    "skipped_frames",
    "no_hand",
    "non_finite",
    "bad_frames",
    "model_errors",
    "bad_crops",
    "future_messages",
];

/// How far ahead of the stage's clock a frame's capture time may be (clock
/// steps between processes are nanoseconds; a second is a crafted stamp).
pub const MAX_AHEAD_NS: u64 = 1_000_000_000;

/// Something that maps a 3 × 224 × 224 crop (RGB in [0, 1], NCHW) to joint
/// angles: the ONNX model in the daemon, a stand-in in tests of this core.
pub trait JointRegressor {
    /// Outputs per run.
    fn outputs(&self) -> usize;
    /// One crop → `out[..outputs()]`.
    fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), String>;
}

impl JointRegressor for JointModel {
    fn outputs(&self) -> usize {
        self.joints()
    }
    fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), String> {
        JointModel::run(self, input, out).map_err(|e| e.to_string())
    }
}

/// Where the crop comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CropFrom {
    /// The landmark stage's crop of the hand of the spec's side.
    Landmarks,
    /// A fixed axis-aligned region: left, top, width, height in pixels.
    Region([f64; 4]),
}

/// A crop and where it came from ([`crop_source`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    pub rect: PixelRect,
    pub source: u8,
}

/// What to do with one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Run the model on the frame of this sequence and capture time, with this crop.
    Run {
        frame_sequence: u64,
        capture_ns: u64,
        crop: Crop,
    },
    /// That frame has no hand of this side.
    NoHand {
        frame_sequence: u64,
        frame_index: u64,
        capture_ns: u64,
    },
}

impl Decision {
    pub fn frame_sequence(&self) -> u64 {
        match self {
            Decision::Run { frame_sequence, .. } | Decision::NoHand { frame_sequence, .. } => {
                *frame_sequence
            }
        }
    }

    pub fn capture_ns(&self) -> u64 {
        match self {
            Decision::Run { capture_ns, .. } | Decision::NoHand { capture_ns, .. } => *capture_ns,
        }
    }
}

/// The infer stage without the bus and without the model's runtime.
pub struct InferCore {
    camera: Name,
    spec: Name,
    side: u8,
    crop: CropFrom,
    /// The crop is flipped left-right before the model.
    flip: bool,
    /// DoF index of each model output, in output order.
    driven: Vec<usize>,
    /// Every DoF's value where the model says nothing (locked DoFs).
    base: [f64; MAX_JOINTS],
    dofs: usize,
    input: Vec<f32>,
    out: [f64; MAX_JOINTS],
    /// The newest decided frame not yet acted on.
    pending: Option<Decision>,
    /// The frame decided last: its capture time and sequence. A message
    /// for a frame captured no later is late (or that frame's); capture
    /// times, not sequences, order frames, so a restarted camera whose
    /// numbering starts again is followed at once.
    decided: Option<(u64, u64)>,
    /// `source_id` of the frames (the camera stage's; learnt from each frame
    /// run, so replayed frames keep their mark), for `valid = 0` messages.
    frame_source: u32,
    /// The next prediction's `Header::sequence`.
    sequence: u64,
}

impl InferCore {
    /// The core for hand `spec` on camera `camera`; `mirrored`: the camera's
    /// frames are mirror images; `outputs`: what the model produces (must be
    /// the spec's unlocked DoFs, in order — the model's loader checks names).
    pub fn new(
        spec: &HandSpec,
        camera: &str,
        crop: CropFrom,
        mirrored: bool,
        outputs: usize,
    ) -> Result<Self, StageError> {
        let err = |message: String| StageError::Hand {
            hand: spec.name.clone(),
            message,
        };
        let dofs = spec.dofs.len();
        if dofs > MAX_JOINTS {
            return Err(err(format!("{dofs} DoFs, more than {MAX_JOINTS}")));
        }
        let driven: Vec<usize> = (0..dofs)
            .filter(|&i| spec.dofs[i].locked.is_none())
            .collect();
        if driven.len() != outputs {
            return Err(err(format!(
                "the model outputs {outputs} joints, the spec drives {}",
                driven.len()
            )));
        }
        if let CropFrom::Region(r) = crop
            && !(r.iter().all(|v| v.is_finite()) && r[2] >= 1.0 && r[3] >= 1.0)
        {
            return Err(err(format!(
                "region {r:?} is not left, top, width ≥ 1, height ≥ 1 (pixels)"
            )));
        }
        let mut base = [0.0; MAX_JOINTS];
        let rest = spec.rest_pose();
        for (i, d) in spec.dofs.iter().enumerate() {
            base[i] = d.locked.unwrap_or(rest[i]);
        }
        let left = spec.side.as_str() == "left";
        Ok(Self {
            camera: Name::new(camera),
            spec: Name::new(&spec.name),
            side: u8::from(left),
            crop,
            flip: left != mirrored,
            driven,
            base,
            dofs,
            input: vec![0.0; 3 * INPUT * INPUT],
            out: [0.0; MAX_JOINTS],
            pending: None,
            decided: None,
            frame_source: source_id(&format!("camera-{camera}")),
            sequence: 0,
        })
    }

    /// Whether the crop comes from the landmark stage (the stage then
    /// subscribes to its hands).
    pub fn needs_hands(&self) -> bool {
        self.crop == CropFrom::Landmarks
    }

    fn set_pending(&mut self, d: Decision, metrics: &mut StageMetrics) {
        if self.pending.is_some() {
            // A newer frame is ready before the last was run: latest wins.
            metrics.counters[counter::SKIPPED_FRAMES] += 1;
        }
        self.decided = Some((d.capture_ns(), d.frame_sequence()));
        self.pending = Some(d);
    }

    /// One message of the landmark stage's `teleop/camera/<camera>/hands`.
    /// A frame is decided by its hand of this side, by `valid = 0`, or by
    /// its last hand when none was of this side.
    /// `now_ns`: the stage's monotonic clock (messages stamped beyond it
    /// by more than [`MAX_AHEAD_NS`] are ignored and counted).
    pub fn on_hands(&mut self, msg: &HandImageLandmarks, now_ns: u64, metrics: &mut StageMetrics) {
        metrics.received += 1;
        let capture = msg.header.capture_time_ns;
        if capture > now_ns.saturating_add(MAX_AHEAD_NS) {
            metrics.counters[counter::FUTURE_MESSAGES] += 1;
            metrics.rejected += 1;
            return;
        }
        if self
            .decided
            .is_some_and(|(t, seq)| capture < t || (capture == t && msg.frame_sequence == seq))
        {
            return; // this frame is decided (or older than one that is)
        }
        let no_hand = Decision::NoHand {
            frame_sequence: msg.frame_sequence,
            frame_index: msg.frame_index,
            capture_ns: msg.header.capture_time_ns,
        };
        if msg.valid == 0 {
            self.set_pending(no_hand, metrics);
            return;
        }
        if msg.side == self.side {
            let [cx, cy, w, h, rotation] = msg.crop;
            if !(msg.crop.iter().all(|v| v.is_finite()) && w > 0.0 && h > 0.0) {
                metrics.counters[counter::BAD_CROPS] += 1;
                self.set_pending(no_hand, metrics);
                return;
            }
            let rect = PixelRect {
                cx,
                cy,
                w,
                h,
                rotation,
            };
            self.set_pending(
                Decision::Run {
                    frame_sequence: msg.frame_sequence,
                    capture_ns: capture,
                    crop: Crop {
                        rect,
                        source: crop_source::LANDMARKS,
                    },
                },
                metrics,
            );
        } else if u32::from(msg.hand_index) + 1 >= msg.hand_count {
            self.set_pending(no_hand, metrics);
        }
    }

    /// A new frame, for a core cropping a fixed region (no landmark stage):
    /// every frame is decided at once.
    pub fn on_frame(&mut self, frame: &FrameHeader, metrics: &mut StageMetrics) {
        if let CropFrom::Region([left, top, w, h]) = self.crop {
            metrics.received += 1;
            let rect = PixelRect {
                cx: left + w / 2.0,
                cy: top + h / 2.0,
                w,
                h,
                rotation: 0.0,
            };
            self.set_pending(
                Decision::Run {
                    frame_sequence: frame.header.sequence,
                    capture_ns: frame.header.capture_time_ns,
                    crop: Crop {
                        rect,
                        source: crop_source::REGION,
                    },
                },
                metrics,
            );
        }
    }

    /// Predictions are numbered in the order they are made (a gap downstream
    /// is a lost message; frames skipped here are counted here).
    fn next_sequence(&mut self) -> u64 {
        let s = self.sequence;
        self.sequence += 1;
        s
    }

    /// The decision to act on now, if any.
    pub fn take(&mut self) -> Option<Decision> {
        self.pending.take()
    }

    /// The `valid = 0` message of a [`Decision::NoHand`] (or of a `Run`
    /// whose frame is gone: counted as skipped by the caller).
    pub fn no_hand(
        &mut self,
        frame_sequence: u64,
        frame_index: u64,
        capture_ns: u64,
        clock: Clock<'_>,
    ) -> JointPrediction {
        JointPrediction {
            header: Header::new(self.frame_source, self.next_sequence(), capture_ns, clock()),
            camera: self.camera,
            hand_spec: self.spec,
            frame_index,
            frame_sequence,
            side: self.side,
            valid: 0,
            flipped: u8::from(self.flip),
            count: self.dofs as u32,
            joints: self.base,
            ..JointPrediction::default()
        }
    }

    /// Runs the model on `crop` of `frame` (its pixels `image`): the
    /// prediction to publish, or `None` when the model failed (counted).
    pub fn run(
        &mut self,
        frame: &FrameHeader,
        image: &RgbView<'_>,
        crop: Crop,
        model: &mut dyn JointRegressor,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
    ) -> Option<JointPrediction> {
        let start = Instant::now();
        self.frame_source = frame.header.source_id;
        crop_into(image, crop.rect, &mut self.input);
        if self.flip {
            // The exact mirror image of the crop the model would see unflipped.
            for row in self.input.chunks_exact_mut(INPUT) {
                row.reverse();
            }
        }
        let n = self.driven.len();
        if let Err(e) = model.run(&self.input, &mut self.out[..n]) {
            metrics.counters[counter::MODEL_ERRORS] += 1;
            metrics.rejected += 1;
            tracing::warn!(frame = frame.frame_index, "model run failed: {e}");
            return None;
        }
        let inference_ns = start.elapsed().as_nanos() as u64;
        metrics.counters[counter::INFERRED] += 1;
        let mut joints = self.base;
        for (k, &dof) in self.driven.iter().enumerate() {
            joints[dof] = self.out[k];
        }
        if !self.out[..n].iter().all(|v| v.is_finite()) {
            metrics.counters[counter::NON_FINITE] += 1;
        }
        Some(JointPrediction {
            header: Header::new(
                frame.header.source_id,
                self.next_sequence(),
                frame.header.capture_time_ns,
                clock(),
            ),
            camera: self.camera,
            hand_spec: self.spec,
            frame_index: frame.frame_index,
            frame_sequence: frame.header.sequence,
            side: self.side,
            valid: 1,
            flipped: u8::from(self.flip),
            crop_source: crop.source,
            count: self.dofs as u32,
            joints,
            crop: [
                crop.rect.cx,
                crop.rect.cy,
                crop.rect.w,
                crop.rect.h,
                crop.rect.rotation,
            ],
            inference_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleopd_ipc_schemas::{PixelFormat, pixel_format};

    fn shadow() -> HandSpec {
        HandSpec::lookup_in("shadow_right", None).unwrap()
    }

    /// Mean brightness of each channel, scaled: a stand-in that reads what
    /// the crop holds, so a test can tell which pixels it was given.
    struct Probe {
        n: usize,
        nan: bool,
    }
    impl JointRegressor for Probe {
        fn outputs(&self) -> usize {
            self.n
        }
        fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), String> {
            let plane = INPUT * INPUT;
            for (k, o) in out.iter_mut().enumerate() {
                let c = k % 3;
                // Left half minus right half of one channel: flips change its sign.
                let mut s = 0.0f64;
                for y in 0..INPUT {
                    for x in 0..INPUT {
                        let v = f64::from(input[c * plane + y * INPUT + x]);
                        s += if x < INPUT / 2 { v } else { -v };
                    }
                }
                *o = if self.nan { f64::NAN } else { s / plane as f64 };
            }
            Ok(())
        }
    }

    fn frame(seq: u64) -> FrameHeader {
        FrameHeader {
            header: Header::new(7, seq, 1_000 + seq, 1_000 + seq),
            width: 64,
            height: 48,
            stride: 64 * 3,
            pixel_format: pixel_format::RGB8,
            frame_index: seq + 100,
            len: 64 * 48 * 3,
        }
    }

    fn hands(seq: u64, side: u8, index: u8, count: u32) -> HandImageLandmarks {
        HandImageLandmarks {
            header: Header::new(1, seq, 1_000_000 + seq * 33_000_000, 0),
            frame_sequence: seq,
            frame_index: seq + 100,
            side,
            valid: u8::from(count > 0),
            hand_index: index,
            hand_count: count,
            crop: [32.0, 24.0, 40.0, 40.0, 0.0],
            ..HandImageLandmarks::default()
        }
    }

    impl InferCore {
        fn on_hands_at(&mut self, msg: &HandImageLandmarks, m: &mut StageMetrics) {
            self.on_hands(msg, 10_000_000_000, m)
        }
    }

    fn landmarks(rect: PixelRect) -> Crop {
        Crop {
            rect,
            source: crop_source::LANDMARKS,
        }
    }

    fn core(spec: &HandSpec, mirrored: bool) -> InferCore {
        let n = spec.dofs.iter().filter(|d| d.locked.is_none()).count();
        InferCore::new(spec, "cam", CropFrom::Landmarks, mirrored, n).unwrap()
    }

    #[test]
    fn a_model_that_does_not_drive_the_spec_is_refused() {
        let spec = shadow();
        let e = InferCore::new(&spec, "cam", CropFrom::Landmarks, false, 20)
            .err()
            .unwrap();
        assert!(
            e.to_string()
                .contains("outputs 20 joints, the spec drives 22"),
            "{e}"
        );
        let e = InferCore::new(
            &spec,
            "cam",
            CropFrom::Region([0.0, 0.0, 0.0, 9.0]),
            false,
            22,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("region"), "{e}");
    }

    #[test]
    fn the_newest_decided_frame_wins_and_older_ones_count_as_skipped() {
        let spec = shadow();
        let mut c = core(&spec, false);
        let mut m = StageMetrics::new("infer-cam", 0);
        c.on_hands_at(&hands(1, 0, 0, 1), &mut m);
        c.on_hands_at(&hands(2, 0, 0, 1), &mut m);
        // A late message for a frame older than a decided one changes nothing.
        c.on_hands_at(&hands(1, 0, 0, 1), &mut m);
        assert_eq!(m.counters[counter::SKIPPED_FRAMES], 1);
        let d = c.take().unwrap();
        assert_eq!(d.frame_sequence(), 2);
        assert!(matches!(
            d,
            Decision::Run {
                crop: Crop {
                    source: crop_source::LANDMARKS,
                    ..
                },
                ..
            }
        ));
        assert!(c.take().is_none());
    }

    #[test]
    fn a_restarted_camera_is_followed_and_a_crafted_future_stamp_cannot_stall_the_stage() {
        let spec = shadow();
        let mut c = core(&spec, false);
        let mut m = StageMetrics::new("infer-cam", 0);
        c.on_hands_at(&hands(50, 0, 0, 1), &mut m);
        assert_eq!(c.take().unwrap().frame_sequence(), 50);
        // The camera restarts: its numbering starts again, its clock goes on.
        let mut restarted = hands(0, 0, 0, 1);
        restarted.header.capture_time_ns = hands(51, 0, 0, 1).header.capture_time_ns;
        c.on_hands_at(&restarted, &mut m);
        let d = c.take().unwrap();
        assert_eq!(
            (d.frame_sequence(), d.capture_ns()),
            (0, restarted.header.capture_time_ns)
        );
        // A message stamped far in the future is ignored and counted ...
        let mut crafted = hands(7, 0, 0, 1);
        crafted.frame_sequence = u64::MAX;
        crafted.header.capture_time_ns = u64::MAX;
        c.on_hands_at(&crafted, &mut m);
        assert!(c.take().is_none());
        assert_eq!(m.counters[counter::FUTURE_MESSAGES], 1);
        // ... and the real stream goes on.
        let mut next = hands(1, 0, 0, 1);
        next.header.capture_time_ns = restarted.header.capture_time_ns + 33_000_000;
        c.on_hands_at(&next, &mut m);
        assert_eq!(c.take().unwrap().frame_sequence(), 1);
    }

    #[test]
    fn a_frame_without_a_hand_of_this_side_is_a_no_hand_decision() {
        let spec = shadow(); // right
        let mut c = core(&spec, false);
        let mut m = StageMetrics::new("infer-cam", 0);
        // Two hands, the left one last: undecided after the first (left), ...
        c.on_hands_at(&hands(5, 1, 0, 2), &mut m);
        assert!(c.take().is_none());
        // ... decided by the right one.
        c.on_hands_at(&hands(5, 0, 1, 2), &mut m);
        assert!(matches!(
            c.take(),
            Some(Decision::Run {
                frame_sequence: 5,
                ..
            })
        ));
        // One left hand only: no right hand in that frame.
        c.on_hands_at(&hands(6, 1, 0, 1), &mut m);
        assert!(matches!(
            c.take(),
            Some(Decision::NoHand {
                frame_sequence: 6,
                ..
            })
        ));
        // No hand at all.
        c.on_hands_at(&hands(7, 0, 0, 0), &mut m);
        assert!(matches!(
            c.take(),
            Some(Decision::NoHand {
                frame_sequence: 7,
                ..
            })
        ));
        // A crafted crop (NaN) is no hand, counted.
        let mut bad = hands(8, 0, 0, 1);
        bad.crop[2] = f64::NAN;
        c.on_hands_at(&bad, &mut m);
        assert!(matches!(
            c.take(),
            Some(Decision::NoHand {
                frame_sequence: 8,
                ..
            })
        ));
        assert_eq!(m.counters[counter::BAD_CROPS], 1);
    }

    /// An image whose left half is bright and right half dark.
    fn half_bright(mirror: bool) -> Vec<u8> {
        let mut px = vec![0u8; 64 * 48 * 3];
        for y in 0..48 {
            for x in 0..64 {
                let bright = (x < 32) != mirror;
                let v = if bright { 200 } else { 20 };
                px[(y * 64 + x) * 3..][..3].copy_from_slice(&[v, v, v]);
            }
        }
        px
    }

    #[test]
    fn predictions_carry_every_dof_in_spec_order_with_locked_ones_at_their_lock() {
        let spec = shadow();
        let mut c = core(&spec, false);
        let mut m = StageMetrics::new("infer-cam", 0);
        let px = half_bright(false);
        let view = RgbView::new(&px, 64, 48, 64 * 3).unwrap();
        let f = frame(3);
        let crop = PixelRect {
            cx: 32.0,
            cy: 24.0,
            w: 40.0,
            h: 40.0,
            rotation: 0.0,
        };
        let mut model = Probe { n: 22, nan: false };
        let p = c
            .run(&f, &view, landmarks(crop), &mut model, &|| 9, &mut m)
            .unwrap();
        assert_eq!(p.count as usize, spec.dofs.len());
        assert_eq!(
            (p.valid, p.flipped, p.frame_sequence, p.frame_index),
            (1, 0, 3, 103)
        );
        assert_eq!(p.header.capture_time_ns, f.header.capture_time_ns);
        assert_eq!(p.header.sequence, 0, "the stream's own numbering");
        let q = c.no_hand(9, 109, 5, &|| 9);
        assert_eq!((q.header.sequence, q.valid, q.frame_sequence), (1, 0, 9));
        assert_eq!(p.header.publish_time_ns, 9);
        let mut k = 0;
        for (i, d) in spec.dofs.iter().enumerate() {
            match d.locked {
                Some(v) => assert_eq!(p.joints[i], v, "{}", d.name),
                None => {
                    assert!(p.joints[i] > 0.1, "{}: bright left half", d.name);
                    k += 1;
                }
            }
        }
        assert_eq!(k, 22);
        assert_eq!(m.counters[counter::INFERRED], 1);
        assert_eq!(f.format(), Some(PixelFormat::Rgb8));
    }

    #[test]
    fn a_left_hand_or_a_mirrored_camera_shows_the_model_a_flipped_crop() {
        let right = shadow();
        let left = HandSpec::lookup_in("shadow_left", None).unwrap();
        let crop = PixelRect {
            cx: 32.0,
            cy: 24.0,
            w: 40.0,
            h: 40.0,
            rotation: 0.0,
        };
        let px = half_bright(false);
        let view = RgbView::new(&px, 64, 48, 64 * 3).unwrap();
        let mut m = StageMetrics::new("infer-cam", 0);
        let mut model = Probe { n: 22, nan: false };
        let mut first = |spec: &HandSpec, mirrored: bool| {
            let mut c = core(spec, mirrored);
            let p = c
                .run(&frame(1), &view, landmarks(crop), &mut model, &|| 0, &mut m)
                .unwrap();
            let i = spec.dofs.iter().position(|d| d.locked.is_none()).unwrap();
            (p.flipped, p.joints[i])
        };
        let (f, plain) = first(&right, false);
        assert_eq!(f, 0);
        let (f, flipped) = first(&left, false);
        assert_eq!(f, 1);
        assert!(
            (plain + flipped).abs() < 1e-6 && plain > 0.1,
            "{plain} {flipped}"
        );
        assert_eq!(first(&right, true).0, 1);
        assert_eq!(first(&left, true).0, 0);
    }

    #[test]
    fn a_non_finite_output_is_published_and_counted() {
        let spec = shadow();
        let mut c = core(&spec, false);
        let mut m = StageMetrics::new("infer-cam", 0);
        let px = half_bright(false);
        let view = RgbView::new(&px, 64, 48, 64 * 3).unwrap();
        let crop = PixelRect {
            cx: 32.0,
            cy: 24.0,
            w: 40.0,
            h: 40.0,
            rotation: 0.0,
        };
        let mut model = Probe { n: 22, nan: true };
        let p = c
            .run(&frame(1), &view, landmarks(crop), &mut model, &|| 0, &mut m)
            .unwrap();
        assert!(p.joints[..p.count as usize].iter().any(|v| v.is_nan()));
        assert_eq!(m.counters[counter::NON_FINITE], 1);
    }

    #[test]
    fn a_fixed_region_decides_every_frame() {
        let spec = shadow();
        let mut c = InferCore::new(
            &spec,
            "cam",
            CropFrom::Region([8.0, 4.0, 40.0, 40.0]),
            false,
            22,
        )
        .unwrap();
        assert!(!c.needs_hands());
        let mut m = StageMetrics::new("infer-cam", 0);
        c.on_frame(&frame(4), &mut m);
        match c.take() {
            Some(Decision::Run {
                frame_sequence: 4,
                capture_ns: _,
                crop:
                    Crop {
                        rect,
                        source: crop_source::REGION,
                    },
            }) => assert_eq!((rect.cx, rect.cy, rect.w), (28.0, 24.0, 40.0)),
            other => panic!("{other:?}"),
        }
    }
}
