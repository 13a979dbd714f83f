//! `teleopd infer` end to end: the shipped tiny TransDexNet model on real
//! frames of the shipped video (the landmark pipeline gives the crop), and
//! the models it refuses.

use std::process::Command;

use teleopd_tests::{repo_root, teleopd_bin};

fn infer(model: &std::path::Path, hand: &str, out: &std::path::Path) -> std::process::Output {
    Command::new(teleopd_bin())
        .args(["infer", "--frames", "6", "--hand", hand, "--model"])
        .arg(model)
        .arg("--input")
        .arg(repo_root().join("data/video/human_hand.mp4"))
        .arg("--output")
        .arg(out)
        .arg("--models")
        .arg(repo_root().join("models/mediapipe"))
        .output()
        .unwrap()
}

#[test]
fn the_shipped_model_gives_named_finite_joints_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("joints.jsonl");
    let o = infer(
        &repo_root().join("model/shipped/transdexnet-tiny.onnx"),
        "shadow_right",
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6, "a right hand in every frame");
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["frame"], i as u64);
        assert_eq!(l["source"], "human_hand");
        let names = l["joint_names"].as_array().unwrap();
        assert_eq!(names.len(), 22);
        assert_eq!(names[0], "FFJ4");
        let joints = l["joints"].as_array().unwrap();
        assert_eq!(joints.len(), 22);
        assert!(joints.iter().all(|j| j.as_f64().unwrap().is_finite()));
    }
}

#[test]
fn a_model_for_another_hand_or_no_model_at_all_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("joints.jsonl");
    // The shipped model drives the Shadow hand's 22 joints, not the Inspire's.
    let o = infer(
        &repo_root().join("model/shipped/transdexnet-tiny.onnx"),
        "inspire_right",
        &out,
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("TransDexNet model") && err.contains("expected") && err.contains("found"),
        "{err}"
    );
    let o = infer(
        &repo_root().join("models/mediapipe/palm_detection_lite.onnx"),
        "shadow_right",
        &out,
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("expected inputs `image`")
            && err.contains("found inputs `input_1` f32 [1, 3, 192, 192]"),
        "{err}"
    );
}
