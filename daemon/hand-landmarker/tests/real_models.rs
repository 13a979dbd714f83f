//! The pipeline on MediaPipe's real models (made by scripts/hand-models.sh)
//! and real frames (data/video/human_hand.mp4), against landmarks MediaPipe
//! 0.10.21 itself gave on the same frames
//! (data/landmark-reference/, made by scripts/landmark-reference/).

use std::path::{Path, PathBuf};

use teleopd_hand_landmarker::{
    FrameHands, HandLandmarker, ModelError, OnnxHandModels, RgbView, RuntimeSettings, Settings,
    find_onnxruntime,
};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn models(complexity: &str) -> OnnxHandModels {
    let dir = repo().join("models/mediapipe");
    let runtime = find_onnxruntime(None)
        .expect("run scripts/python-env.sh: it installs ONNX Runtime and makes the models");
    OnnxHandModels::load(
        &runtime,
        &dir.join(format!("palm_detection_{complexity}.onnx")),
        &dir.join(format!("hand_landmark_{complexity}.onnx")),
        RuntimeSettings::default(),
    )
    .expect("models/mediapipe: run scripts/hand-models.sh")
}

/// Streams the reference video's frames (RGB8, decoded by FFmpeg exactly
/// as the reference was made) to `each(index, pixels)`.
fn for_each_frame(mut each: impl FnMut(usize, &[u8])) {
    use std::io::Read;
    let video = repo().join("data/video/human_hand.mp4");
    let mut child = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&video)
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("ffmpeg (scripts/system-deps.sh installs it)");
    let mut out = child.stdout.take().unwrap();
    let mut frame = vec![0u8; W * H * 3];
    let mut index = 0;
    while out.read_exact(&mut frame).is_ok() {
        each(index, &frame);
        index += 1;
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(index, 621, "frames in the reference video");
}

const W: usize = 1280;
const H: usize = 720;

/// MediaPipe's hand in one frame: label, 21 image points (px), 21 world points (m).
type ReferenceHand = (String, Vec<[f64; 3]>, Vec<[f64; 3]>);

/// One run of the reference: its frames and MediaPipe's hands on them.
struct Run {
    frames: Vec<usize>,
    hands: std::collections::HashMap<usize, ReferenceHand>,
}

fn reference(run: &str) -> Run {
    let text =
        std::fs::read_to_string(repo().join("data/landmark-reference/mediapipe-0.10.21.json"))
            .unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let r = &v["runs"][run];
    let points = |p: &serde_json::Value| -> Vec<[f64; 3]> {
        p.as_array()
            .unwrap()
            .iter()
            .map(|q| {
                let q = q.as_array().unwrap();
                [
                    q[0].as_f64().unwrap(),
                    q[1].as_f64().unwrap(),
                    q[2].as_f64().unwrap(),
                ]
            })
            .collect()
    };
    Run {
        frames: r["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_u64().unwrap() as usize)
            .collect(),
        hands: r["hands"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| {
                (
                    h["frame"].as_u64().unwrap() as usize,
                    (
                        h["handedness"]["label"].as_str().unwrap().to_string(),
                        points(&h["landmarks"]),
                        points(&h["world"]),
                    ),
                )
            })
            .collect(),
    }
}

/// Mean image error (px) and world error (mm) of one pipeline over a run,
/// and the worst single frame's mean image error.
#[derive(Debug, Default)]
struct Errors {
    image_px: f64,
    world_mm: f64,
    worst_frame_px: f64,
    frames: usize,
}

struct Case {
    run: Run,
    landmarker: HandLandmarker,
    models: OnnxHandModels,
    image_sum: f64,
    world_sum: f64,
    worst: f64,
    compared: usize,
    mismatched_labels: usize,
    missing: usize,
}

impl Case {
    fn new(run: &str, complexity: &str, tracking: bool) -> Self {
        Self {
            run: reference(run),
            landmarker: HandLandmarker::new(Settings {
                tracking,
                ..Settings::default()
            }),
            models: models(complexity),
            image_sum: 0.0,
            world_sum: 0.0,
            worst: 0.0,
            compared: 0,
            mismatched_labels: 0,
            missing: 0,
        }
    }

    fn frame(&mut self, index: usize, pixels: &[u8]) {
        if !self.run.frames.contains(&index) {
            return;
        }
        let mut out = FrameHands::default();
        self.landmarker
            .process(
                &mut self.models,
                &RgbView::new(pixels, W, H, 3 * W).unwrap(),
                &mut out,
            )
            .unwrap();
        let Some((label, image, world)) = self.run.hands.get(&index) else {
            assert_eq!(out.count, 0, "frame {index}: MediaPipe found no hand");
            return;
        };
        if out.count == 0 {
            self.missing += 1;
            return;
        }
        let hand = out.hands[0];
        if (hand.left >= 0.5) != (label == "Left") {
            self.mismatched_labels += 1;
        }
        let mut frame_sum = 0.0;
        for i in 0..21 {
            let (x, y) = (hand.image[i][0] * W as f64, hand.image[i][1] * H as f64);
            let e = ((x - image[i][0]).powi(2) + (y - image[i][1]).powi(2)).sqrt();
            frame_sum += e;
            let d: f64 = (0..3)
                .map(|k| (hand.world[i][k] - world[i][k]).powi(2))
                .sum();
            self.world_sum += d.sqrt() * 1000.0;
        }
        self.image_sum += frame_sum;
        self.worst = self.worst.max(frame_sum / 21.0);
        self.compared += 1;
    }

    fn errors(&self) -> Errors {
        let n = (self.compared * 21) as f64;
        Errors {
            image_px: self.image_sum / n,
            world_mm: self.world_sum / n,
            worst_frame_px: self.worst,
            frames: self.compared,
        }
    }
}

/// The bar: each frame alone ≤ 0.5 px and ≤ 0.5 mm mean; tracking
/// (errors feed back into the next crop) ≤ 1 px and ≤ 1.5 mm mean.
#[test]
fn landmarks_match_mediapipe_0_10_21_on_real_frames() {
    let mut cases = [
        (
            "static_lite",
            Case::new("static_lite", "lite", false),
            0.5,
            0.5,
        ),
        (
            "static_full",
            Case::new("static_full", "full", false),
            0.5,
            0.5,
        ),
        (
            "tracking_lite",
            Case::new("tracking_lite", "lite", true),
            1.0,
            1.5,
        ),
        (
            "tracking_full",
            Case::new("tracking_full", "full", true),
            1.0,
            1.5,
        ),
    ];
    for_each_frame(|i, px| {
        for (_, case, _, _) in &mut cases {
            case.frame(i, px);
        }
    });
    let mut failures = Vec::new();
    for (name, case, max_px, max_mm) in &cases {
        let e = case.errors();
        eprintln!(
            "{name}: {} frames, image {:.4} px mean (worst frame {:.3}), world {:.4} mm mean; {} missing, {} handedness disagreements",
            e.frames,
            e.image_px,
            e.worst_frame_px,
            e.world_mm,
            case.missing,
            case.mismatched_labels
        );
        if case.missing > 0 || case.mismatched_labels > 0 || e.frames != case.run.hands.len() {
            failures.push(format!("{name}: hands missing or labelled differently"));
        }
        if !(e.image_px <= *max_px && e.world_mm <= *max_mm) {
            failures.push(format!(
                "{name}: {:.4} px / {:.4} mm over {max_px} px / {max_mm} mm",
                e.image_px, e.world_mm
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn a_model_of_the_wrong_kind_is_refused_naming_both() {
    let dir = repo().join("models/mediapipe");
    let runtime = find_onnxruntime(None).unwrap();
    // The landmark model where the palm detector belongs.
    let err = OnnxHandModels::load(
        &runtime,
        &dir.join("hand_landmark_lite.onnx"),
        &dir.join("hand_landmark_lite.onnx"),
        RuntimeSettings::default(),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ModelError::Mismatch { .. }), "{text}");
    assert!(
        text.contains("palm detector")
            && text.contains("[1, 3, 192, 192]")
            && text.contains("[1, 3, 224, 224]"),
        "{text}"
    );
}

/// Two hands: a frame next to its own mirror image shows the right hand on
/// the left and a left hand (its mirror) on the right. With `max_hands = 2`
/// both are found, of opposite handedness, each in its own half, and once
/// both are tracked the palm detector stops running.
#[test]
fn two_hands_side_by_side_are_found_and_tracked_apart() {
    let mut m = models("full");
    let mut lm = HandLandmarker::new(Settings {
        max_hands: 2,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    let mut wide = vec![0u8; 2 * W * H * 3];
    let mut detector_runs = Vec::new();
    for_each_frame(|i, px| {
        if i >= 8 {
            return;
        }
        for y in 0..H {
            let row = &px[y * W * 3..(y + 1) * W * 3];
            let dst = &mut wide[y * 2 * W * 3..(y + 1) * 2 * W * 3];
            dst[..W * 3].copy_from_slice(row);
            for x in 0..W {
                let m = 2 * W - 1 - x;
                dst[m * 3..m * 3 + 3].copy_from_slice(&row[x * 3..x * 3 + 3]);
            }
        }
        lm.process(
            &mut m,
            &RgbView::new(&wide, 2 * W, H, 6 * W).unwrap(),
            &mut out,
        )
        .unwrap();
        assert_eq!(out.count, 2, "frame {i}: both hands");
        let (a, b) = (out.hands[0], out.hands[1]);
        assert_ne!(
            a.geometric_left(),
            b.geometric_left(),
            "frame {i}: one right, one left hand"
        );
        for h in [a, b] {
            // The unmirrored right hand sits in the left half, its mirror in the right half.
            let in_left_half = h.image[0][0] < 0.5;
            assert_eq!(
                in_left_half,
                !h.geometric_left(),
                "frame {i}: wrist x {}",
                h.image[0][0]
            );
        }
        // The mirror's landmarks are the original's, reflected about the
        // seam — to within what a learned model's lack of mirror symmetry
        // gives (a few pixels on a hand about 400 px across).
        let (r, l) = if a.geometric_left() { (b, a) } else { (a, b) };
        for k in 0..21 {
            let dx = (1.0 - l.image[k][0]) - r.image[k][0];
            assert!(
                dx.abs() * 2.0 * W as f64 <= 12.0,
                "frame {i} landmark {k}: {dx}"
            );
        }
        detector_runs.push(out.detector_ran);
    });
    assert!(detector_runs[0]);
    assert!(
        detector_runs[1..].iter().all(|r| !r),
        "{detector_runs:?}: both tracked after the first frame"
    );
}
