//! `teleopd landmarks` end to end: real frames of the shipped hand video →
//! landmark JSON Lines → `teleopd retarget`; overlays; the errors an
//! operator meets (a wrong model, a file that is not a video, a corrupt
//! image in a folder). Needs the models of scripts/hand-models.sh (the test
//! set-up runs it) and FFmpeg (scripts/system-deps.sh).

use std::path::{Path, PathBuf};
use std::process::Command;

use teleopd_tests::{repo_root, teleopd_bin};

fn video() -> PathBuf {
    repo_root().join("data/video/human_hand.mp4")
}

fn models() -> PathBuf {
    let dir = repo_root().join("models/mediapipe");
    assert!(
        dir.join("hand_landmark_full.onnx").is_file(),
        "{}: no models; run scripts/hand-models.sh",
        dir.display()
    );
    dir
}

fn landmarks(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(teleopd_bin())
        .arg("landmarks")
        .arg("--models")
        .arg(models())
        .args(args)
        .current_dir(repo_root())
        .output()
        .unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "status {}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn lines(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn video_to_landmarks_to_joints_with_an_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lm.jsonl");
    let hands = dir.path().join("hands.jsonl");
    let overlay = dir.path().join("overlay");
    let o = landmarks(&[
        "--input".as_ref(),
        video().as_os_str(),
        "--output".as_ref(),
        out.as_os_str(),
        "--hands".as_ref(),
        hands.as_os_str(),
        "--overlay".as_ref(),
        overlay.as_os_str(),
        "--frames".as_ref(),
        "12".as_ref(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let frames = lines(&out);
    assert_eq!(frames.len(), 12, "one right hand per frame");
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(
            f["side"], "right",
            "the video shows a right hand, unmirrored"
        );
        assert_eq!(f["format"], "mediapipe_world");
        assert!((f["t"].as_f64().unwrap() - i as f64 / 30.0).abs() < 1e-6);
        assert_eq!(f["points"].as_array().unwrap().len(), 21);
    }
    let h = lines(&hands);
    assert_eq!(h.len(), 12);
    assert_eq!(h[0]["detected"], true);
    assert_eq!(h[1]["detected"], false, "tracked from the first frame");
    let px = h[0]["landmarks_px"].as_array().unwrap();
    let wrist = px[0].as_array().unwrap();
    assert!(wrist[0].as_f64().unwrap() > 0.0 && wrist[0].as_f64().unwrap() < 1280.0);
    let pngs = std::fs::read_dir(&overlay).unwrap().count();
    assert_eq!(pngs, 12);

    let joints = dir.path().join("joints.jsonl");
    let r = Command::new(teleopd_bin())
        .args(["retarget", "--hand", "shadow_right", "--input"])
        .arg(&out)
        .arg("--output")
        .arg(&joints)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", text(&r));
    assert_eq!(lines(&joints).len(), 12);
}

#[test]
fn an_overlay_video_is_encoded() {
    let dir = tempfile::tempdir().unwrap();
    let overlay = dir.path().join("overlay.mp4");
    let o = landmarks(&[
        "--input".as_ref(),
        video().as_os_str(),
        "--output".as_ref(),
        dir.path().join("lm.jsonl").as_os_str(),
        "--overlay".as_ref(),
        overlay.as_os_str(),
        "--frames".as_ref(),
        "5".as_ref(),
        "--model".as_ref(),
        "lite".as_ref(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=width,height,nb_read_frames",
            "-of",
            "csv=p=0",
        ])
        .arg(&overlay)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), "1280,720,5");
}

#[test]
fn a_palm_model_that_is_not_one_is_refused_naming_expected_and_found() {
    let dir = tempfile::tempdir().unwrap();
    let src = models();
    // The landmark model where the palm detector belongs.
    std::fs::copy(
        src.join("hand_landmark_full.onnx"),
        dir.path().join("palm_detection_full.onnx"),
    )
    .unwrap();
    std::fs::copy(
        src.join("hand_landmark_full.onnx"),
        dir.path().join("hand_landmark_full.onnx"),
    )
    .unwrap();
    let o = Command::new(teleopd_bin())
        .arg("landmarks")
        .arg("--models")
        .arg(dir.path())
        .arg("--input")
        .arg(video())
        .arg("--output")
        .arg(dir.path().join("lm.jsonl"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("palm detector model"), "{err}");
    assert!(
        err.contains("expected inputs `input_1` f32 [1, 3, 192, 192]"),
        "{err}"
    );
    assert!(
        err.contains("found inputs `input_1` f32 [1, 3, 224, 224]"),
        "{err}"
    );
    // Not ONNX at all.
    std::fs::write(dir.path().join("palm_detection_full.onnx"), b"not a model").unwrap();
    let o = Command::new(teleopd_bin())
        .arg("landmarks")
        .arg("--models")
        .arg(dir.path())
        .arg("--input")
        .arg(video())
        .arg("--output")
        .arg(dir.path().join("lm.jsonl"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("palm detector model") && err.contains("cannot be read"),
        "{err}"
    );
}

#[test]
fn a_file_that_is_not_a_video_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("clip.mp4");
    std::fs::write(&fake, vec![0x5a; 4096]).unwrap();
    let o = landmarks(&[
        "--input".as_ref(),
        fake.as_os_str(),
        "--output".as_ref(),
        dir.path().join("lm.jsonl").as_os_str(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("clip.mp4"), "{err}");
}

#[test]
fn a_folder_with_a_corrupt_image_skips_it_and_keeps_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let x = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(video())
        .args(["-frames:v", "3"])
        .arg(frames.join("f%02d.png"))
        .status()
        .unwrap();
    assert!(x.success());
    // Sorted between the good frames: a truncated JPEG.
    std::fs::write(frames.join("f01b.jpg"), [0xff, 0xd8, 0xff, 0xe0, 0, 16]).unwrap();
    let out = dir.path().join("lm.jsonl");
    let o = landmarks(&[
        "--input".as_ref(),
        frames.as_os_str(),
        "--output".as_ref(),
        out.as_os_str(),
        "--rate".as_ref(),
        "10".as_ref(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("f01b.jpg") && err.contains("skipped"), "{err}");
    let got = lines(&out);
    assert_eq!(got.len(), 3);
    // Times follow the folder's order at --rate (the corrupt file keeps its slot).
    let t: Vec<f64> = got.iter().map(|f| f["t"].as_f64().unwrap()).collect();
    assert_eq!(t, [0.0, 0.2, 0.3]);
}

/// Was a defect: a portrait phone video (landscape frames with a 90°
/// display rotation) was read with the stored size while FFmpeg decoded it
/// upright — the same byte count, every frame garbled. Now the hand is found
/// in every frame, in portrait coordinates.
#[test]
fn a_rotated_phone_video_is_read_upright() {
    let dir = tempfile::tempdir().unwrap();
    let rotated = dir.path().join("portrait.mp4");
    let made = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(video())
        .args([
            "-frames:v",
            "6",
            "-c",
            "copy",
            "-metadata:s:v:0",
            "rotate=90",
        ])
        .arg(&rotated)
        .status()
        .unwrap();
    assert!(made.success());
    let hands = dir.path().join("hands.jsonl");
    let o = landmarks(&[
        "--input".as_ref(),
        rotated.as_os_str(),
        "--output".as_ref(),
        dir.path().join("lm.jsonl").as_os_str(),
        "--hands".as_ref(),
        hands.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let h = lines(&hands);
    // (A stream copy ends on a packet boundary: 6 or a few more frames.)
    let frames: Vec<u64> = h.iter().map(|l| l["frame"].as_u64().unwrap()).collect();
    assert!(frames.len() >= 6, "{}", text(&o));
    assert_eq!(
        frames,
        (0..frames.len() as u64).collect::<Vec<_>>(),
        "a hand in every frame"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("{n} frames, {n} hands", n = frames.len())),
        "{err}"
    );
    for line in &h {
        for p in line["landmarks_px"].as_array().unwrap() {
            let (x, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            assert!(
                (0.0..720.0).contains(&x) && (0.0..1280.0).contains(&y),
                "({x}, {y})"
            );
        }
    }
}
