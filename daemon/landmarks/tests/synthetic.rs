//! Synthetic hand model, gestures and the seeded sequence.

mod common;

use common::*;
use teleopd_landmarks::synthetic::{
    Gesture, GestureSequence, GestureStep, HandSkeleton, SequenceOptions, min_jerk,
};
use teleopd_landmarks::{CanonicalizeOptions, Landmark, LandmarkFormat, LandmarkFrame, Side};

#[test]
fn pinch_tips_touch_on_any_hand_size_and_side() {
    for scale in [0.85, 1.0, 1.15] {
        let skeleton = HandSkeleton::average_adult().scaled(scale);
        let pose = Gesture::Pinch.pose(&skeleton);
        for side in [Side::Right, Side::Left] {
            let p = skeleton.pose(side, &pose).canonical_points();
            let gap = (p[Landmark::ThumbTip.index()] - p[Landmark::IndexTip.index()]).length();
            assert!(gap < 0.005, "scale {scale} {side}: gap {gap}");
        }
    }
    // Nothing else pinches.
    for gesture in [Gesture::Open, Gesture::Point, Gesture::ThumbsUp] {
        let p = posed(Side::Right, gesture).canonical_points();
        assert!((p[4] - p[8]).length() > 0.04, "{gesture:?}");
    }
}

#[test]
fn bone_lengths_are_rigid_across_gestures() {
    let bones: Vec<(usize, usize)> = (0..5)
        .flat_map(|f| {
            let base = 1 + 4 * f;
            [(base, base + 1), (base + 1, base + 2), (base + 2, base + 3)]
        })
        .chain([(0, 5), (0, 9), (0, 13), (0, 17), (0, 1)])
        .collect();
    let reference = posed(Side::Right, Gesture::Open).canonical_points();
    for gesture in Gesture::ALL {
        for side in [Side::Right, Side::Left] {
            let p = posed(side, gesture).canonical_points();
            for &(a, b) in &bones {
                let expected = (reference[a] - reference[b]).length();
                assert!(((p[a] - p[b]).length() - expected).abs() < 1e-12);
            }
        }
    }
    // Average adult: wrist to middle fingertip ~ 18-19 cm when open.
    let length = reference[Landmark::MiddleTip.index()].length();
    assert!((0.17..0.20).contains(&length), "hand length {length}");
}

#[test]
fn gestures_have_their_shape() {
    let curl = |p: &[glam::DVec3; 21], tip: usize| p[tip].z;
    let open = posed(Side::Right, Gesture::Open).canonical_points();
    let fist = posed(Side::Right, Gesture::Fist).canonical_points();
    let point = posed(Side::Right, Gesture::Point).canonical_points();
    let peace = posed(Side::Right, Gesture::Peace).canonical_points();
    let thumbs = posed(Side::Right, Gesture::ThumbsUp).canonical_points();
    for tip in [8, 12, 16, 20] {
        assert!(curl(&open, tip) > 0.13, "open tip {tip}");
        assert!(curl(&fist, tip) < 0.07, "fist tip {tip}");
        assert!(curl(&thumbs, tip) < 0.07);
    }
    assert!(curl(&point, 8) > 0.15 && curl(&point, 12) < 0.07);
    assert!(curl(&peace, 8) > 0.15 && curl(&peace, 12) > 0.15 && curl(&peace, 16) < 0.07);
    // V: index and middle tips further apart than when open.
    assert!((peace[8] - peace[12]).length() > (open[8] - open[12]).length());
    // Thumbs-up: thumb extended radially (+x on a right hand), away from fist.
    assert!(thumbs[4].x > 0.07);
    assert!(
        Gesture::ALL
            .iter()
            .all(|g| g.name().chars().all(|c| c.is_ascii_lowercase() || c == '_'))
    );
}

#[test]
fn min_jerk_is_smooth_and_bounded() {
    assert_eq!(min_jerk(0.0), 0.0);
    assert_eq!(min_jerk(1.0), 1.0);
    assert_eq!(min_jerk(-1.0), 0.0);
    assert_eq!(min_jerk(2.0), 1.0);
    assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
    let mut last = 0.0;
    for i in 1..=100 {
        let s = min_jerk(i as f64 / 100.0);
        assert!(s >= last);
        last = s;
    }
    // Zero slope at the ends.
    assert!(min_jerk(1e-3) < 1e-8 && 1.0 - min_jerk(1.0 - 1e-3) < 1e-8);
}

#[test]
fn sequence_moves_continuously() {
    let sequence = GestureSequence::demo(SequenceOptions::default());
    let dt = 1e-3;
    let mut previous = sequence.sample(0.0);
    let mut seen = std::collections::HashSet::new();
    let mut t = dt;
    while t < 2.0 * sequence.period_s() {
        let sample = sequence.sample(t);
        seen.insert(sample.from);
        for (a, b) in sample.hand.joints.iter().zip(&previous.hand.joints) {
            // < 1 mm per ms = 1 m/s: no jumps, even across the cycle wrap.
            assert!((*a - *b).length() < 1e-3, "jump at t = {t}");
        }
        assert!(rotation_angle(sample.wrist_in_camera.0, previous.wrist_in_camera.0) < 0.01);
        previous = sample;
        t += dt;
    }
    assert_eq!(seen.len(), Gesture::ALL.len(), "demo covers every gesture");
    assert!((9.0..11.0).contains(&sequence.period_s()));
}

#[test]
fn wave_rotates_the_wrist_about_the_palm_normal() {
    let steps = [GestureStep::new(Gesture::Wave, 4.0, 0.0)];
    let options = SequenceOptions {
        wrist_drift: false,
        ..SequenceOptions::default()
    };
    let sequence = GestureSequence::new(&steps, options);
    let angles: Vec<f64> = (0..200)
        .map(|i| {
            let s = sequence.sample(i as f64 * 0.01);
            let r = glam::DMat3::from_quat(s.wrist_in_camera.0);
            // Palm normal (y) stays fixed while x swings.
            assert!((r.y_axis - glam::DVec3::Z).length() < 1e-12);
            r.x_axis.y.atan2(r.x_axis.x)
        })
        .collect();
    let max = angles.iter().copied().fold(f64::MIN, f64::max);
    let min = angles.iter().copied().fold(f64::MAX, f64::min);
    assert!(max > 0.3 && min < -0.3, "wave range {min}..{max}");
    // Hand shape itself does not change while waving.
    let a = sequence.sample(0.1).hand;
    let b = sequence.sample(0.4).hand;
    assert_eq!(a, b);
}

#[test]
fn sequences_are_deterministic_per_seed() {
    for format in LandmarkFormat::ALL {
        let a = GestureSequence::demo(SequenceOptions::sensor_like(99, Side::Left));
        let b = GestureSequence::demo(SequenceOptions::sensor_like(99, Side::Left));
        let c = GestureSequence::demo(SequenceOptions::sensor_like(100, Side::Left));
        let fa: Vec<_> = a.frames(400, format).collect();
        let fb: Vec<_> = b.frames(400, format).collect();
        let fc: Vec<_> = c.frames(400, format).collect();
        assert_eq!(fa, fb, "{format}");
        assert_ne!(fa, fc, "{format}");
        // Random access gives the same frame as sequential generation.
        for frame in fa.iter().step_by(37) {
            let index = (frame.t * 30.0).round() as u64;
            assert_eq!(a.observe(index, format).as_ref(), Some(frame));
        }
    }
}

#[test]
fn noise_and_drops_have_the_requested_statistics() {
    let clean = GestureSequence::demo(SequenceOptions::default());
    let noisy = GestureSequence::demo(SequenceOptions {
        position_noise_m: 0.002,
        ..SequenceOptions::default()
    });
    let (mut sum_sq, mut n) = ([0.0f64; 3], 0.0);
    for i in 0..300 {
        let a = clean.observe(i, LandmarkFormat::Canonical21).unwrap();
        let b = noisy.observe(i, LandmarkFormat::Canonical21).unwrap();
        for (p, q) in a.points().iter().zip(b.points()) {
            for k in 0..3 {
                sum_sq[k] += (p[k] - q[k]).powi(2);
            }
            n += 1.0;
        }
    }
    for s in sum_sq {
        let sigma = (s / n).sqrt();
        assert!((sigma - 0.002).abs() < 0.0002, "sigma {sigma}");
    }

    let dropping = GestureSequence::demo(SequenceOptions {
        drop_probability: 0.02,
        ..SequenceOptions::default()
    });
    let dropped: Vec<bool> = (0..30_000).map(|i| dropping.is_dropped(i)).collect();
    let rate = dropped.iter().filter(|&&d| d).count() as f64 / dropped.len() as f64;
    // Bursts of mean length 2 at 2% starts: ~4% of frames lost.
    assert!((0.025..0.055).contains(&rate), "drop rate {rate}");
    let longest = dropped.split(|d| !d).map(<[bool]>::len).max().unwrap();
    assert!((2..=6).contains(&longest), "longest burst {longest}");
    assert!((0..1000).all(|i| !clean.is_dropped(i)));
    assert!(
        dropping
            .observe(
                dropped.iter().position(|&d| d).unwrap() as u64,
                LandmarkFormat::OpenXr26
            )
            .is_none()
    );
}

#[test]
fn noisy_frames_always_canonicalize() {
    for side in [Side::Right, Side::Left] {
        let sequence = GestureSequence::demo(SequenceOptions::sensor_like(1, side));
        for format in LandmarkFormat::ALL {
            for frame in sequence.frames(600, format) {
                let wire = frame.to_landmark_frame();
                let hand = wire.canonicalize(&CanonicalizeOptions::default()).unwrap();
                assert_eq!(hand.side, side);
            }
        }
    }
}

#[test]
fn demo_file_is_reproducible_and_valid() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/demo_landmarks.jsonl"
    );
    let text = std::fs::read_to_string(path).expect("tests/data/demo_landmarks.jsonl exists");
    assert!(text.len() < 400_000);
    // Same recipe as examples/make_demo_sequence.rs.
    let sequence = GestureSequence::demo(SequenceOptions::sensor_like(7, Side::Right));
    let expected: Vec<String> = sequence
        .frames(300, LandmarkFormat::MediapipeWorld)
        .map(|f| f.to_landmark_frame().rounded(6).to_json_line())
        .collect();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines.len() > 270 && lines.len() < 300,
        "{} frames",
        lines.len()
    );
    assert_eq!(lines, expected);
    let mut last_t = -1.0;
    for line in lines {
        let frame = LandmarkFrame::from_json_line(line).unwrap();
        assert_eq!(frame.format, LandmarkFormat::MediapipeWorld);
        assert!(frame.t > last_t);
        last_t = frame.t;
        frame.canonicalize(&CanonicalizeOptions::default()).unwrap();
    }
}
