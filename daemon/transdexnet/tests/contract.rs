//! The shipped tiny model (model/shipped/, made by the project's own
//! pipeline) against the contract JointModel checks, and what it refuses.

use std::path::{Path, PathBuf};

use teleopd_hand_landmarker::{ModelError, PixelRect, RgbView, RuntimeSettings, find_onnxruntime};
use teleopd_transdexnet::{INPUT, JointModel, crop_into};

const SHADOW: [&str; 22] = [
    "FFJ4", "FFJ3", "FFJ2", "FFJ1", "MFJ4", "MFJ3", "MFJ2", "MFJ1", "RFJ4", "RFJ3", "RFJ2", "RFJ1",
    "LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "THJ5", "THJ4", "THJ3", "THJ2", "THJ1",
];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn runtime() -> PathBuf {
    find_onnxruntime(None).expect("run scripts/python-env.sh: it installs ONNX Runtime")
}

fn shipped() -> PathBuf {
    repo().join("model/shipped/transdexnet-tiny.onnx")
}

#[test]
fn the_shipped_model_loads_and_maps_a_crop_to_finite_joints_deterministically() {
    let mut m =
        JointModel::load(&runtime(), &shipped(), &SHADOW, RuntimeSettings::default()).unwrap();
    assert_eq!(m.joints(), 22);
    // A synthetic image, cropped the way the stage crops.
    let (w, h) = (320usize, 240usize);
    let px: Vec<u8> = (0..w * h * 3).map(|i| (i * 31 % 251) as u8).collect();
    let view = RgbView::new(&px, w, h, 3 * w).unwrap();
    let mut crop = vec![0.0f32; 3 * INPUT * INPUT];
    let rect = PixelRect {
        cx: 160.0,
        cy: 120.0,
        w: 200.0,
        h: 200.0,
        rotation: 0.4,
    };
    crop_into(&view, rect, &mut crop);
    let mut a = [0.0f64; 22];
    let mut b = [0.0f64; 22];
    m.run(&crop, &mut a).unwrap();
    m.run(&crop, &mut b).unwrap();
    assert!(a.iter().all(|v| v.is_finite()));
    assert_eq!(a, b, "one thread, same input: the same output");
}

#[test]
fn a_model_for_other_joints_is_refused_naming_both_lists() {
    let mut names = SHADOW;
    names.swap(0, 1);
    let err =
        JointModel::load(&runtime(), &shipped(), &names, RuntimeSettings::default()).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ModelError::Mismatch { .. }), "{text}");
    assert!(
        text.contains("expected transdexnet.joint_names = FFJ3,FFJ4"),
        "{text}"
    );
    assert!(
        text.contains("found transdexnet.joint_names = FFJ4,FFJ3"),
        "{text}"
    );
    // Fewer joints: the output shape says so first.
    let err = JointModel::load(
        &runtime(),
        &shipped(),
        &SHADOW[..12],
        RuntimeSettings::default(),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("outputs `joints` f32 [1, 12]"),
        "{err}"
    );
}

#[test]
fn a_model_that_is_not_transdexnet_is_refused() {
    let other = repo().join("models/mediapipe/hand_landmark_lite.onnx");
    let err =
        JointModel::load(&runtime(), &other, &SHADOW, RuntimeSettings::default()).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("expected inputs `image` f32 [1, 3, 224, 224]")
            && text.contains("found inputs `input_1`"),
        "{text}"
    );
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let err = JointModel::load(&runtime(), &junk, &SHADOW, RuntimeSettings::default()).unwrap_err();
    assert!(matches!(err, ModelError::Load { .. }), "{err}");
    let err =
        JointModel::load(&runtime(), dir.path(), &SHADOW, RuntimeSettings::default()).unwrap_err();
    assert!(err.to_string().contains("not a regular file"), "{err}");
}
