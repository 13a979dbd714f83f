//! The landmark stage's core: the hands MediaPipe's pipeline found in one
//! camera frame → `teleop/<side>/landmarks` (canonical wrist frame, into the
//! retarget path) and `teleop/camera/<name>/hands` (where each hand is in
//! the image, for drawing and for the crop later stages cut).
//!
//! Handedness: MediaPipe names a hand as it would look in a mirror (its
//! "Left" is a right hand in an unmirrored frame). The camera's `mirrored`
//! setting says which the frames are; the true side follows, and for a
//! mirrored camera the points are un-mirrored before canonicalisation, so
//! the retargeter always gets the operator's real hand.

use teleopd_hand_landmarker::{FrameHands, Hand, LANDMARKS};
use teleopd_ipc_schemas::{
    FrameHeader, HandImageLandmarks, HandLandmarks, Header, Name, source_id, tracker_status,
};
use teleopd_landmarks::{CanonicalizeOptions, LandmarkFormat, Side, canonicalize};

use crate::Clock;
use crate::ingest::{landmarks_message, lost_message};
use crate::metrics::StageMetrics;

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    /// Frames the pipeline ran on.
    pub const FRAMES: usize = 0;
    /// Frames the palm detector ran on (the rest were tracked).
    pub const DETECTOR_RUNS: usize = 1;
    /// A side's hand that was there on the last frame and is not on this one.
    pub const HANDS_LOST: usize = 2;
    /// Frames whose header or pixels were unusable (skipped).
    pub const BAD_FRAMES: usize = 3;
    /// Frames not run because a newer one was already waiting (the stage
    /// keeps up with the camera by dropping, never by queueing).
    pub const SKIPPED_FRAMES: usize = 4;
    /// Model outputs with a non-finite value (dropped).
    pub const NON_FINITE: usize = 5;
    /// Two hands of one frame called the same side: the less sure one dropped.
    pub const SIDE_CONFLICTS: usize = 6;
    /// Hands whose landmarks could not be canonicalised (degenerate palm).
    pub const BAD_HANDS: usize = 7;
    /// Times tracking was dropped because the frames jumped (a gap in the
    /// camera's frames or a restarted camera).
    pub const TRACKING_RESETS: usize = 8;
}

/// Names of the [`counter`] slots, as `teleopd status` shows them.
pub const COUNTER_NAMES: [&str; 9] = [
    "frames",
    "detector_runs",
    "hands_lost",
    "bad_frames",
    "skipped_frames",
    "non_finite",
    "side_conflicts",
    "bad_hands",
    "tracking_resets",
];

/// One message for the bus.
#[derive(Debug, Clone, Copy)]
pub enum CameraHandsOutput<'a> {
    Landmarks(&'a HandLandmarks),
    Image(&'a HandImageLandmarks),
}

/// What a landmark stage does with each frame's hands, without the bus.
pub struct CameraHands {
    source: u32,
    camera: Name,
    opts: CanonicalizeOptions,
    mirrored: bool,
    landmarks_seq: [u64; 2],
    image_seq: u64,
    present: [bool; 2],
}

fn side_index(s: Side) -> usize {
    usize::from(s == Side::Left)
}

impl CameraHands {
    /// The core of stage `stage` for camera `camera`; `mirrored`: its frames
    /// are mirror images (a selfie view).
    pub fn new(stage: &str, camera: &str, mirrored: bool) -> Self {
        Self {
            source: source_id(stage),
            camera: Name::new(camera),
            opts: CanonicalizeOptions {
                mirror: mirrored,
                ..CanonicalizeOptions::default()
            },
            mirrored,
            landmarks_seq: [0; 2],
            image_seq: 0,
            present: [false; 2],
        }
    }

    /// The operator's true side of `hand` and the confidence in it.
    pub fn side_of(&self, hand: &Hand) -> (Side, f32) {
        // MediaPipe's "Left" (probability `hand.left`) is what the hand
        // would be called in a mirror image.
        let mediapipe_left = hand.left >= 0.5;
        let left = if self.mirrored {
            mediapipe_left
        } else {
            !mediapipe_left
        };
        let confidence = hand.left.max(1.0 - hand.left);
        (if left { Side::Left } else { Side::Right }, confidence)
    }

    /// Publishes one frame's hands: per hand its landmarks (if they
    /// canonicalise) and its image landmarks; one `valid = 0` image message
    /// when there is no hand; a "lost" landmark message for each side whose
    /// hand was there on the last frame and is gone.
    pub fn frame(
        &mut self,
        frame: &FrameHeader,
        hands: &FrameHands,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut dyn FnMut(CameraHandsOutput<'_>) -> bool,
    ) {
        metrics.received += 1;
        metrics.counters[counter::FRAMES] += 1;
        if hands.detector_ran {
            metrics.counters[counter::DETECTOR_RUNS] += 1;
        }
        metrics.counters[counter::NON_FINITE] += u64::from(hands.non_finite);
        let capture_ns = frame.header.capture_time_ns;
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));

        // One hand per side: the surer one when two claim the same side.
        let mut chosen: [Option<(usize, f32)>; 2] = [None; 2];
        for (i, hand) in hands.hands().iter().enumerate() {
            let (side, confidence) = self.side_of(hand);
            let slot = &mut chosen[side_index(side)];
            match slot {
                Some((_, c)) if *c >= confidence => {
                    metrics.counters[counter::SIDE_CONFLICTS] += 1;
                }
                Some(_) => {
                    metrics.counters[counter::SIDE_CONFLICTS] += 1;
                    *slot = Some((i, confidence));
                }
                None => *slot = Some((i, confidence)),
            }
        }

        let mut now_present = [false; 2];
        let count = chosen.iter().flatten().count() as u32;
        let mut index = 0u8;
        for (si, side) in [(0, Side::Right), (1, Side::Left)] {
            let Some((i, confidence)) = chosen[si] else {
                continue;
            };
            let hand = &hands.hands[i];
            match canonicalize(
                LandmarkFormat::MediapipeWorld,
                side,
                &hand.world,
                None,
                &self.opts,
            ) {
                Ok(canonical) => {
                    let seq = self.landmarks_seq[si];
                    self.landmarks_seq[si] += 1;
                    let now = clock();
                    let msg = landmarks_message(
                        &canonical,
                        side,
                        LandmarkFormat::MediapipeWorld,
                        Header::new(self.source, seq, capture_ns, now),
                        tracker_status::ACTIVE | tracker_status::POSITION_VALID,
                        hand.presence,
                    );
                    if emit(CameraHandsOutput::Landmarks(&msg)) {
                        metrics.published += 1;
                        metrics.latency(now.saturating_sub(capture_ns));
                    } else {
                        metrics.dropped += 1;
                    }
                    now_present[si] = true;
                }
                Err(e) => {
                    metrics.rejected += 1;
                    metrics.counters[counter::BAD_HANDS] += 1;
                    tracing::debug!("bad hand skipped: {e}");
                }
            }
            let mut points = [[0.0; 3]; LANDMARKS];
            for (o, p) in points.iter_mut().zip(&hand.image) {
                // MediaPipe's z is normalised like x: in pixels, × width.
                *o = [p[0] * w, p[1] * h, p[2] * w];
            }
            let c = hand.crop;
            let msg = HandImageLandmarks {
                side: side.to_byte(),
                valid: 1,
                detected: u8::from(hand.detected),
                hand_index: index,
                hand_count: count,
                presence: hand.presence,
                handedness: confidence,
                points,
                crop: [c.cx * w, c.cy * h, c.w * w, c.h * h, c.rotation],
                ..self.image_message(frame, clock)
            };
            index += 1;
            if !emit(CameraHandsOutput::Image(&msg)) {
                metrics.dropped += 1;
            }
        }
        if count == 0 {
            let msg = self.image_message(frame, clock);
            if !emit(CameraHandsOutput::Image(&msg)) {
                metrics.dropped += 1;
            }
        }

        for (si, side) in [(0, Side::Right), (1, Side::Left)] {
            if self.present[si] && !now_present[si] {
                metrics.counters[counter::HANDS_LOST] += 1;
                let seq = self.landmarks_seq[si];
                self.landmarks_seq[si] += 1;
                let msg = lost_message(side, Header::new(self.source, seq, capture_ns, clock()));
                if !emit(CameraHandsOutput::Landmarks(&msg)) {
                    metrics.dropped += 1;
                }
            }
        }
        self.present = now_present;
    }

    /// An image message for `frame` with no hand (`valid = 0`), numbered.
    fn image_message(&mut self, frame: &FrameHeader, clock: Clock<'_>) -> HandImageLandmarks {
        let seq = self.image_seq;
        self.image_seq += 1;
        HandImageLandmarks {
            header: Header::new(self.source, seq, frame.header.capture_time_ns, clock()),
            camera: self.camera,
            frame_index: frame.frame_index,
            frame_sequence: frame.header.sequence,
            width: frame.width,
            height: frame.height,
            ..HandImageLandmarks::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleopd_hand_landmarker::NormRect;
    use teleopd_ipc_schemas::{PixelFormat, side};

    fn world_of_a_right_hand() -> [[f64; 3]; LANDMARKS] {
        // MediaPipe's world landmarks of a real right hand (the first frame
        // of the reference video, unmirrored camera).
        let line = include_str!("../../../benches/data/human_hand_video.mediapipe.jsonl")
            .lines()
            .next()
            .unwrap();
        let frame = teleopd_landmarks::LandmarkFrame::from_json_line(line).unwrap();
        assert_eq!(frame.side, Side::Right);
        let mut out = [[0.0; 3]; LANDMARKS];
        for (o, p) in out.iter_mut().zip(&frame.points) {
            *o = *p;
        }
        out
    }

    fn frame_header(seq: u64) -> FrameHeader {
        let mut f = FrameHeader::packed(
            Header::new(1, seq, 1_000 + seq, 1_000 + seq),
            640,
            480,
            PixelFormat::Rgb8,
        );
        f.frame_index = seq;
        f
    }

    fn hands_with(left_scores: &[f32]) -> FrameHands {
        let mut out = FrameHands::default();
        for (i, &left) in left_scores.iter().enumerate() {
            out.hands[i] = Hand {
                world: world_of_a_right_hand(),
                presence: 0.9,
                left,
                crop: NormRect {
                    cx: 0.5,
                    cy: 0.5,
                    w: 0.25,
                    h: 0.5,
                    rotation: 0.1,
                },
                ..Hand::default()
            };
        }
        out.count = left_scores.len();
        out
    }

    struct Sink {
        landmarks: Vec<HandLandmarks>,
        images: Vec<HandImageLandmarks>,
    }

    fn run(
        core: &mut CameraHands,
        hands: &FrameHands,
        seq: u64,
        sink: &mut Sink,
        m: &mut StageMetrics,
    ) {
        let clock = || 5_000u64;
        core.frame(&frame_header(seq), hands, &clock, m, &mut |o| {
            match o {
                CameraHandsOutput::Landmarks(l) => sink.landmarks.push(*l),
                CameraHandsOutput::Image(i) => sink.images.push(*i),
            }
            true
        });
    }

    #[test]
    fn mediapipes_left_is_the_right_hand_of_an_unmirrored_camera() {
        let mut core = CameraHands::new("landmarks-front", "front", false);
        let mut m = StageMetrics::new("t", 0);
        let mut sink = Sink {
            landmarks: vec![],
            images: vec![],
        };
        run(&mut core, &hands_with(&[0.96]), 0, &mut sink, &mut m);
        assert_eq!(sink.landmarks.len(), 1);
        assert_eq!(sink.landmarks[0].side, side::RIGHT);
        assert_eq!(sink.landmarks[0].valid, 1);
        assert_eq!(sink.images[0].side, side::RIGHT);
        assert!((sink.images[0].handedness - 0.96).abs() < 1e-6);
        // Capture time is the frame's, the crop in pixels.
        assert_eq!(sink.landmarks[0].header.capture_time_ns, 1_000);
        assert_eq!(sink.images[0].crop[..4], [320.0, 240.0, 160.0, 240.0]);
        assert_eq!(sink.images[0].camera.as_str(), "front");

        let mut mirrored = CameraHands::new("landmarks-front", "front", true);
        let mut sink = Sink {
            landmarks: vec![],
            images: vec![],
        };
        run(&mut mirrored, &hands_with(&[0.96]), 0, &mut sink, &mut m);
        assert_eq!(sink.images[0].side, side::LEFT);
    }

    #[test]
    fn a_mirrored_camera_gives_the_same_canonical_hand_as_an_unmirrored_one() {
        let mut plain = CameraHands::new("landmarks-a", "a", false);
        let mut mirror = CameraHands::new("landmarks-b", "b", true);
        let mut m = StageMetrics::new("t", 0);
        let mut a = Sink {
            landmarks: vec![],
            images: vec![],
        };
        let mut b = Sink {
            landmarks: vec![],
            images: vec![],
        };
        run(&mut plain, &hands_with(&[0.9]), 0, &mut a, &mut m);
        // The same right hand seen in a mirror: x negated, MediaPipe says "Right".
        let mut mirrored_hands = hands_with(&[0.1]);
        for p in &mut mirrored_hands.hands[0].world {
            p[0] = -p[0];
        }
        run(&mut mirror, &mirrored_hands, 0, &mut b, &mut m);
        assert_eq!(a.landmarks[0].side, b.landmarks[0].side);
        for (p, q) in a.landmarks[0].points.iter().zip(&b.landmarks[0].points) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-9, "{p:?} vs {q:?}");
            }
        }
    }

    #[test]
    fn a_vanished_hand_is_reported_lost_once_and_empty_frames_still_give_a_message() {
        let mut core = CameraHands::new("landmarks-front", "front", false);
        let mut m = StageMetrics::new("t", 0);
        let mut sink = Sink {
            landmarks: vec![],
            images: vec![],
        };
        run(&mut core, &hands_with(&[0.9]), 0, &mut sink, &mut m);
        run(&mut core, &hands_with(&[]), 1, &mut sink, &mut m);
        run(&mut core, &hands_with(&[]), 2, &mut sink, &mut m);
        assert_eq!(sink.landmarks.len(), 2);
        assert_eq!(sink.landmarks[1].valid, 0);
        assert_eq!(sink.landmarks[1].header.sequence, 1);
        assert_eq!(m.counters[counter::HANDS_LOST], 1);
        // One image message per frame, numbered without gaps.
        assert_eq!(sink.images.len(), 3);
        assert_eq!(
            sink.images
                .iter()
                .map(|i| i.header.sequence)
                .collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert_eq!(sink.images[2].valid, 0);
        assert_eq!(sink.images[2].frame_index, 2);
    }

    #[test]
    fn two_hands_claiming_one_side_keep_the_surer() {
        let mut core = CameraHands::new("landmarks-front", "front", false);
        let mut m = StageMetrics::new("t", 0);
        let mut sink = Sink {
            landmarks: vec![],
            images: vec![],
        };
        run(&mut core, &hands_with(&[0.7, 0.95]), 0, &mut sink, &mut m);
        assert_eq!(sink.landmarks.len(), 1);
        assert_eq!(sink.images.len(), 1);
        assert!((sink.images[0].handedness - 0.95).abs() < 1e-6);
        assert_eq!(m.counters[counter::SIDE_CONFLICTS], 1);
    }

    #[test]
    fn a_degenerate_hand_is_counted_not_published() {
        let mut core = CameraHands::new("landmarks-front", "front", false);
        let mut m = StageMetrics::new("t", 0);
        let mut sink = Sink {
            landmarks: vec![],
            images: vec![],
        };
        let mut hands = hands_with(&[0.9]);
        hands.hands[0].world = [[0.0; 3]; LANDMARKS];
        run(&mut core, &hands, 0, &mut sink, &mut m);
        assert!(sink.landmarks.is_empty());
        assert_eq!(m.counters[counter::BAD_HANDS], 1);
        // Where it is in the image is still shown.
        assert_eq!(sink.images.len(), 1);
    }
}
