use std::f64::consts::PI;

use super::*;
use crate::rect::{iou, landmarks_to_rect, normalize_radians, palm_to_rect};

fn gradient(width: usize, height: usize) -> Vec<u8> {
    let mut px = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            px.extend([
                (x * 7 % 256) as u8,
                (y * 11 % 256) as u8,
                ((x + y) % 256) as u8,
            ]);
        }
    }
    px
}

#[test]
fn anchors_follow_the_palm_models_rows() {
    let a = anchors::palm_anchors(PALM_INPUT);
    assert_eq!(a.len(), anchors::ANCHORS);
    // Stride 8: 24×24 cells, 2 anchors each, row-major.
    assert_eq!(a[0], [0.5 / 24.0, 0.5 / 24.0]);
    assert_eq!(a[1], a[0]);
    assert_eq!(a[2], [1.5 / 24.0, 0.5 / 24.0]);
    // Stride 16 starts after 1152 rows: 12×12 cells, 6 anchors each.
    assert_eq!(a[1152], [0.5 / 12.0, 0.5 / 12.0]);
    assert_eq!(a[1157], a[1152]);
    assert_eq!(a[1158], [1.5 / 12.0, 0.5 / 12.0]);
    assert_eq!(a[2015], [11.5 / 12.0, 11.5 / 12.0]);
}

#[test]
fn angles_wrap_into_minus_pi_to_pi() {
    assert!((normalize_radians(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    assert!((normalize_radians(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
    assert_eq!(normalize_radians(0.25), 0.25);
    assert!((normalize_radians(PI) + PI).abs() < 1e-12);
}

#[test]
fn iou_of_boxes() {
    let a = [0.0, 0.0, 2.0, 2.0];
    assert_eq!(iou(&a, &a), 1.0);
    assert_eq!(iou(&a, &[2.0, 2.0, 1.0, 1.0]), 0.0);
    assert!((iou(&a, &[1.0, 0.0, 2.0, 2.0]) - 2.0 / 6.0).abs() < 1e-12);
    assert_eq!(iou(&[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 0.0]), 0.0);
}

#[test]
fn an_unrotated_crop_of_the_whole_square_image_is_the_image() {
    let (w, h) = (16, 16);
    let px = gradient(w, h);
    let img = RgbView::new(&px, w, h, 3 * w).unwrap();
    let mut out = vec![0.0; 3 * w * h];
    let rect = PixelRect {
        cx: 8.0,
        cy: 8.0,
        w: 16.0,
        h: 16.0,
        rotation: 0.0,
    };
    crop::warp_into(&img, rect, 16, Border::Replicate, &mut out);
    // dst (u, v) samples the source at (u, v): OpenCV's pixel-centre convention.
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let want = f32::from(px[(y * w + x) * 3 + c]) / 255.0;
                assert_eq!(out[c * w * h + y * w + x], want, "({x},{y}) channel {c}");
            }
        }
    }
}

#[test]
fn a_crop_turned_a_quarter_reads_the_columns_as_rows() {
    let (w, h) = (9, 9);
    let px = gradient(w, h);
    let img = RgbView::new(&px, w, h, 3 * w).unwrap();
    let mut out = vec![0.0; 3 * 81];
    // Centre (4, 4) with side 9: dst (u, v) → source centre + R(90°)(u − 4.5, v − 4.5)
    // = (4 − (v − 4.5), 4 + (u − 4.5)) — integer for half-pixel offsets? no: exact at
    // u, v where the offsets are whole, i.e. it reads (8.5 − v, u − 0.5): bilinear halves.
    let rect = PixelRect {
        cx: 4.5,
        cy: 4.5,
        w: 9.0,
        h: 9.0,
        rotation: PI / 2.0,
    };
    crop::warp_into(&img, rect, 9, Border::Replicate, &mut out);
    // dst (u, v) samples (9 − v, u): out of range at v = 0 is replicated.
    for v in 1..9 {
        for u in 0..9 {
            let (sx, sy) = (9 - v, u);
            let want = f32::from(px[(sy * w + sx) * 3 + 1]) / 255.0;
            assert_eq!(out[81 + v * 9 + u], want, "dst ({u},{v})");
        }
    }
}

#[test]
fn letterbox_pads_with_zeros_and_reports_the_padding() {
    let (w, h) = (8, 4);
    let px = vec![200u8; w * h * 3];
    let img = RgbView::new(&px, w, h, 3 * w).unwrap();
    let mut out = vec![1.0; 3 * 8 * 8];
    let pad = crop::letterbox_into(&img, 8, &mut out);
    assert_eq!(pad, [0.0, 0.25]);
    // Rows 0, 1 and 6, 7 lie outside the frame: zero. Rows 3, 4 inside: the image.
    assert_eq!(out[0], 0.0);
    assert_eq!(out[7 * 8 + 3], 0.0);
    assert_eq!(out[3 * 8 + 3], 200.0 / 255.0);
    assert_eq!(out[4 * 8 + 5], 200.0 / 255.0);
}

#[test]
fn views_refuse_short_buffers_and_bad_strides() {
    assert!(matches!(
        RgbView::new(&[0; 10], 2, 2, 6),
        Err(ViewError::TooShort { needed: 12, .. })
    ));
    assert!(matches!(
        RgbView::new(&[0; 100], 4, 2, 8),
        Err(ViewError::Stride { .. })
    ));
    assert!(matches!(
        RgbView::new(&[], 0, 2, 0),
        Err(ViewError::Empty { .. })
    ));
    // Padding after the last row is not needed.
    assert!(RgbView::new(&[0; 14], 2, 2, 8).is_ok());
}

/// Detector outputs with one palm per (anchor, offset, size, logit).
fn detector_outputs(palms: &[(usize, [f32; 2], f32, f32)]) -> (Vec<f32>, Vec<f32>) {
    let mut boxes = vec![0.0; anchors::ANCHORS * palm::PALM_COORDS];
    let mut logits = vec![-20.0; anchors::ANCHORS];
    for &(i, off, size, logit) in palms {
        let row = &mut boxes[i * 18..(i + 1) * 18];
        row[0] = off[0];
        row[1] = off[1];
        row[2] = size;
        row[3] = size;
        // Keypoint 2 above keypoint 0: an upright palm.
        row[4] = off[0];
        row[5] = off[1] + 10.0;
        row[8] = off[0];
        row[9] = off[1] - 10.0;
        logits[i] = logit;
    }
    (boxes, logits)
}

#[test]
fn detections_are_decoded_relative_to_their_anchor() {
    let (boxes, logits) = detector_outputs(&[(1152 + 6 * 13, [9.6, -9.6], 48.0, 3.0)]);
    let mut d = PalmDecoder::new();
    let mut out = [PalmDetection::default(); 2];
    let n = d.decode(&boxes, &logits, 0.5, [0.0, 0.0], &mut out);
    assert_eq!(n, 1);
    // Anchor 13 of the stride-16 grid: cell (1, 1), centre (1.5/12, 1.5/12).
    let c = [1.5 / 12.0 + 0.05, 1.5 / 12.0 - 0.05];
    let p = out[0];
    assert!((p.score - 1.0 / (1.0 + (-3.0f32).exp())).abs() < 1e-6);
    assert!((p.bbox[0] - (c[0] - 0.125)).abs() < 1e-6);
    assert!((p.bbox[1] - (c[1] - 0.125)).abs() < 1e-6);
    assert!((p.bbox[2] - 0.25).abs() < 1e-6);
    assert!((p.keypoints[2][1] - (c[1] - 10.0 / 192.0)).abs() < 1e-6);
}

#[test]
fn overlapping_detections_merge_by_score_and_others_stay_apart() {
    // Two boxes on neighbouring anchors (overlapping) and one far away.
    let (boxes, logits) = detector_outputs(&[
        (100, [0.0, 0.0], 40.0, 4.0),
        (101, [4.0, 0.0], 40.0, 2.0),
        (2000, [0.0, 0.0], 40.0, 1.0),
    ]);
    let mut d = PalmDecoder::new();
    let mut out = [PalmDetection::default(); 2];
    let n = d.decode(&boxes, &logits, 0.5, [0.0, 0.0], &mut out);
    assert_eq!(n, 2);
    let s = |l: f64| 1.0 / (1.0 + (-l).exp());
    let (w0, w1) = (s(4.0), s(2.0));
    let a = anchors::palm_anchors(PALM_INPUT);
    let x0 = a[100][0] - 20.0 / 192.0;
    let x1 = a[101][0] + 4.0 / 192.0 - 20.0 / 192.0;
    let want = (w0 * x0 + w1 * x1) / (w0 + w1);
    assert!(
        (out[0].bbox[0] - want).abs() < 1e-6,
        "{} vs {want}",
        out[0].bbox[0]
    );
    assert_eq!(out[0].score, s(4.0) as f32);
    assert_eq!(out[1].score, s(1.0) as f32);
}

#[test]
fn non_finite_and_weak_rows_give_no_detection() {
    let (mut boxes, logits) =
        detector_outputs(&[(5, [0.0, 0.0], 40.0, 4.0), (900, [0.0, 0.0], 40.0, -1.0)]);
    boxes[5 * 18 + 7] = f32::NAN;
    let mut d = PalmDecoder::new();
    let mut out = [PalmDetection::default(); 2];
    assert_eq!(d.decode(&boxes, &logits, 0.5, [0.0, 0.0], &mut out), 0);
    let mut logits = logits;
    logits[900] = f32::NAN;
    assert_eq!(d.decode(&boxes, &logits, 0.5, [0.0, 0.0], &mut out), 0);
    logits[900] = f32::INFINITY; // clipped to 100: a sure palm, not NaN
    assert_eq!(d.decode(&boxes, &logits, 0.5, [0.0, 0.0], &mut out), 1);
    assert!(out[0].score.is_finite());
}

#[test]
fn letterbox_removal_maps_back_to_the_frame() {
    let (boxes, logits) = detector_outputs(&[(1152 + 6 * (12 * 6 + 6), [0.0, 0.0], 19.2, 5.0)]);
    let mut d = PalmDecoder::new();
    let mut out = [PalmDetection::default(); 1];
    // A 16:9 frame: pad_y = 0.21875.
    assert_eq!(d.decode(&boxes, &logits, 0.5, [0.0, 0.21875], &mut out), 1);
    let cy = out[0].bbox[1] + out[0].bbox[3] / 2.0;
    // Anchor centre y = 6.5/12 in the square → (6.5/12 − 0.21875) / 0.5625 in the frame.
    assert!((cy - (6.5 / 12.0 - 0.21875) / 0.5625).abs() < 1e-9);
    assert!((out[0].bbox[3] - 0.1 / 0.5625).abs() < 1e-6);
}

#[test]
fn an_upright_palm_gives_an_unrotated_crop_grown_towards_the_fingers() {
    let palm = PalmDetection {
        score: 0.9,
        bbox: [0.4, 0.4, 0.2, 0.2],
        keypoints: {
            let mut k = [[0.5, 0.5]; 7];
            k[0] = [0.5, 0.6];
            k[2] = [0.5, 0.4];
            k
        },
    };
    let r = palm_to_rect(&palm, 100.0, 100.0);
    assert!(r.rotation.abs() < 1e-12);
    assert!((r.w - 0.52).abs() < 1e-12 && (r.h - 0.52).abs() < 1e-12);
    assert!((r.cx - 0.5).abs() < 1e-12);
    assert!(
        (r.cy - 0.4).abs() < 1e-12,
        "shifted up half the box height: {}",
        r.cy
    );
    // Fingers pointing right: rotation −90° (the crop turns them up).
    let mut right = palm;
    right.keypoints[0] = [0.4, 0.5];
    right.keypoints[2] = [0.6, 0.5];
    let r = palm_to_rect(&right, 100.0, 100.0);
    assert!((r.rotation - PI / 2.0).abs() < 1e-12, "{}", r.rotation);
    assert!((r.cx - 0.6).abs() < 1e-12 && (r.cy - 0.5).abs() < 1e-12);
}

#[test]
fn tracking_crop_follows_a_rotated_hand() {
    // An upright hand in a 200×100 frame (normalised coordinates differ in x and y).
    let mut pts = [[0.0; 3]; LANDMARKS];
    for (i, p) in pts.iter_mut().enumerate() {
        let finger = i.saturating_sub(1) / 4;
        let joint = i.saturating_sub(1) % 4;
        let (x, y) = if i == 0 {
            (100.0, 80.0)
        } else {
            (80.0 + 10.0 * finger as f64, 60.0 - 8.0 * joint as f64)
        };
        *p = [x / 200.0, y / 100.0, 0.0];
    }
    let r = landmarks_to_rect(&pts, 200.0, 100.0);
    assert!(r.rotation.abs() < 0.2, "{}", r.rotation);
    assert!((r.w * 200.0 - r.h * 100.0).abs() < 1e-9, "square in pixels");
    // Turn the hand 90° about the wrist: the crop turns with it.
    let mut turned = pts;
    for p in &mut turned {
        let (dx, dy) = (p[0] * 200.0 - 100.0, p[1] * 100.0 - 80.0);
        *p = [(100.0 - dy) / 200.0, (80.0 + dx) / 100.0, 0.0];
    }
    let t = landmarks_to_rect(&turned, 200.0, 100.0);
    assert!(
        (normalize_radians(t.rotation - r.rotation) - PI / 2.0).abs() < 1e-9,
        "{} vs {}",
        t.rotation,
        r.rotation
    );
    assert!((t.w * 200.0 - r.w * 200.0).abs() < 1e-9);
}

#[test]
fn projection_undoes_the_crop() {
    let rect = NormRect {
        cx: 0.5,
        cy: 0.25,
        w: 0.5,
        h: 1.0,
        rotation: PI / 2.0,
    };
    let mut t = LandmarkTensors::default();
    // Crop point (168, 112) = (0.25, 0) from the crop centre, z 22.4 px.
    t.landmarks[0] = 168.0;
    t.landmarks[1] = 112.0;
    t.landmarks[2] = 22.4;
    t.world[0] = 0.01;
    t.world[1] = 0.02;
    t.world[2] = 0.03;
    let (image, world) = landmark::project(&t, &rect);
    // Rotated 90°: crop +x is frame +y.
    assert!((image[0][0] - 0.5).abs() < 1e-12);
    assert!((image[0][1] - 0.5).abs() < 1e-12);
    assert!((image[0][2] - 22.4 / 224.0 / 0.4 * 0.5).abs() < 1e-7);
    assert!((world[0][0] + 0.02).abs() < 1e-7 && (world[0][1] - 0.01).abs() < 1e-7);
    assert!((world[0][2] - 0.03).abs() < 1e-7);
}

/// Scripted models: a palm at a fixed anchor while `palm` is set, and
/// landmark outputs with the given presence.
struct Scripted {
    palm: bool,
    presence: f32,
    poison: bool,
    detector_runs: usize,
    landmark_runs: usize,
}

impl HandModels for Scripted {
    type Error = std::convert::Infallible;
    fn detect_palms(
        &mut self,
        _: &[f32],
        boxes: &mut [f32],
        logits: &mut [f32],
    ) -> Result<(), Self::Error> {
        self.detector_runs += 1;
        let (b, l) = detector_outputs(if self.palm {
            &[(1152 + 6 * (12 * 6 + 6), [0.0, 0.0], 30.0, 5.0)]
        } else {
            &[]
        });
        boxes.copy_from_slice(&b);
        logits.copy_from_slice(&l);
        Ok(())
    }
    fn landmarks(&mut self, _: &[f32], out: &mut LandmarkTensors) -> Result<(), Self::Error> {
        self.landmark_runs += 1;
        // A hand filling the crop's middle: wrist low, fingers up.
        for i in 0..LANDMARKS {
            let finger = i.saturating_sub(1) / 4;
            let joint = i.saturating_sub(1) % 4;
            // The tracking subset spans half the crop, so its ROI (twice the
            // subset) stays the crop: a hand held still.
            let (x, y) = if i == 0 {
                (112.0, 168.0)
            } else {
                (56.0 + 28.0 * finger as f32, 112.0 - 14.0 * joint as f32)
            };
            out.landmarks[3 * i] = x;
            out.landmarks[3 * i + 1] = y;
            out.landmarks[3 * i + 2] = 0.0;
            out.world[3 * i] = (x - 112.0) / 2000.0;
            out.world[3 * i + 1] = (y - 112.0) / 2000.0;
        }
        if self.poison {
            out.world[7] = f32::NAN;
        }
        out.presence = self.presence;
        out.left = 0.9;
        Ok(())
    }
}

#[test]
fn the_detector_runs_only_until_a_hand_is_tracked() {
    let px = gradient(64, 48);
    let img = RgbView::new(&px, 64, 48, 192).unwrap();
    let mut models = Scripted {
        palm: true,
        presence: 0.9,
        poison: false,
        detector_runs: 0,
        landmark_runs: 0,
    };
    let mut lm = HandLandmarker::new(Settings::default());
    let mut out = FrameHands::default();
    lm.process(&mut models, &img, &mut out).unwrap();
    assert!(out.detector_ran && out.count == 1 && out.hands[0].detected);
    for _ in 0..5 {
        lm.process(&mut models, &img, &mut out).unwrap();
        assert!(!out.detector_ran && out.count == 1 && !out.hands[0].detected);
    }
    assert_eq!(models.detector_runs, 1);
    assert_eq!(models.landmark_runs, 6);
    // Presence falls: the hand is dropped, and the next frame looks for a palm.
    models.presence = 0.2;
    lm.process(&mut models, &img, &mut out).unwrap();
    assert_eq!(out.count, 0);
    assert!(lm.tracked().is_empty());
    models.palm = false;
    lm.process(&mut models, &img, &mut out).unwrap();
    assert!(out.detector_ran && out.count == 0);
    assert_eq!(models.detector_runs, 2);
}

#[test]
fn without_tracking_every_frame_is_detected() {
    let px = gradient(64, 48);
    let img = RgbView::new(&px, 64, 48, 192).unwrap();
    let mut models = Scripted {
        palm: true,
        presence: 0.9,
        poison: false,
        detector_runs: 0,
        landmark_runs: 0,
    };
    let mut lm = HandLandmarker::new(Settings {
        tracking: false,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    for _ in 0..3 {
        lm.process(&mut models, &img, &mut out).unwrap();
        assert!(out.detector_ran && out.count == 1);
    }
    assert_eq!(models.detector_runs, 3);
}

#[test]
fn a_second_hand_slot_keeps_the_detector_running_but_not_a_duplicate() {
    let px = gradient(64, 48);
    let img = RgbView::new(&px, 64, 48, 192).unwrap();
    let mut models = Scripted {
        palm: true,
        presence: 0.9,
        poison: false,
        detector_runs: 0,
        landmark_runs: 0,
    };
    let mut lm = HandLandmarker::new(Settings {
        max_hands: 2,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    for _ in 0..4 {
        lm.process(&mut models, &img, &mut out).unwrap();
        assert!(out.detector_ran);
        assert_eq!(out.count, 1, "the palm of the tracked hand is that hand");
    }
}

#[test]
fn non_finite_model_output_is_counted_and_never_published() {
    let px = gradient(64, 48);
    let img = RgbView::new(&px, 64, 48, 192).unwrap();
    let mut models = Scripted {
        palm: true,
        presence: 0.9,
        poison: true,
        detector_runs: 0,
        landmark_runs: 0,
    };
    let mut lm = HandLandmarker::new(Settings::default());
    let mut out = FrameHands::default();
    lm.process(&mut models, &img, &mut out).unwrap();
    assert_eq!((out.count, out.non_finite), (0, 1));
    assert!(lm.tracked().is_empty());
    models.presence = f32::NAN;
    models.poison = false;
    lm.process(&mut models, &img, &mut out).unwrap();
    assert_eq!((out.count, out.non_finite), (0, 1));
}

#[test]
fn rounding_is_half_to_even_like_opencv() {
    // Through the crop: a source position exactly between two 1/32 steps
    // rounds to the even step. Checked directly on the helper's contract.
    for (x, want) in [
        (0.5, 0.0),
        (1.5, 2.0),
        (2.5, 2.0),
        (-0.5, -0.0),
        (-1.5, -2.0),
        (3.2, 3.0),
        (-3.7, -4.0),
        (1e17, 1e17),
        (123456.5, 123456.0),
        (-123456.5, -123456.0),
        (-2_000_000_000.5, -2_000_000_000.0),
        (3e9 + 0.5, 3e9),
    ] {
        assert_eq!(crop::round_half_even_for_tests(x), want, "{x}");
        assert_eq!(
            crop::round_half_even_for_tests(x),
            x.round_ties_even(),
            "{x}"
        );
        if x.abs() < 1e10 {
            assert_eq!(
                crop::round_to_int_for_tests(x),
                x.round_ties_even() as i64,
                "{x}"
            );
        }
    }
}
