//! Frame convention, mirroring, per-format index maps and tracker frames.

mod common;

use common::*;
use glam::{DMat3, DQuat, DVec3};
use teleopd_landmarks::synthetic::{
    CAMERA_IN_XR_STAGE, Gesture, GestureSequence, SequenceOptions, SplitMix64, to_openxr26,
    to_webxr25,
};
use teleopd_landmarks::{
    CanonicalizeOptions, FrameSource, LANDMARK_COUNT, Landmark, LandmarkFormat,
    OPENXR26_TO_MEDIAPIPE, Side, WEBXR25_TO_MEDIAPIPE, canonicalize, mirror_quat, mirror_x,
};

const PALM_FIT: CanonicalizeOptions = CanonicalizeOptions {
    mirror: false,
    prefer_tracker_orientation: false,
};

/// A right hand lying palm-down on a table, written out by hand (no
/// synthetic model): world z up, fingers along +y, so the thumb is at −x.
fn table_right_hand() -> [[f64; 3]; LANDMARK_COUNT] {
    [
        [0.0, 0.0, 0.0],       // wrist
        [-0.025, 0.03, -0.01], // thumb cmc
        [-0.05, 0.06, -0.012],
        [-0.065, 0.08, -0.012],
        [-0.075, 0.10, -0.012],
        [-0.022, 0.086, -0.002], // index mcp
        [-0.025, 0.126, -0.002],
        [-0.027, 0.149, -0.002],
        [-0.029, 0.17, -0.002],
        [0.0, 0.09, 0.0], // middle mcp
        [0.0, 0.135, 0.0],
        [0.0, 0.162, 0.0],
        [0.0, 0.184, 0.0],
        [0.02, 0.084, -0.0015], // ring mcp
        [0.024, 0.126, -0.0015],
        [0.026, 0.152, -0.0015],
        [0.028, 0.174, -0.0015],
        [0.038, 0.075, -0.004], // little mcp
        [0.046, 0.108, -0.004],
        [0.05, 0.126, -0.004],
        [0.054, 0.146, -0.004],
    ]
}

fn mirror_points(points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|&[x, y, z]| [-x, y, z]).collect()
}

fn axes(q: DQuat) -> (DVec3, DVec3, DVec3) {
    let m = DMat3::from_quat(q);
    (m.x_axis, m.y_axis, m.z_axis)
}

#[test]
fn right_hand_on_table_has_documented_axes() {
    let points = table_right_hand();
    let hand = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Right,
        &points,
        None,
        &PALM_FIT,
    )
    .unwrap();
    let (x, y, z) = axes(hand.wrist_in_input.0);
    // Palm-down right hand: dorsal is world up, thumb is world −x.
    assert!(y.dot(DVec3::Z) > 0.99, "y = {y}");
    assert!(z.dot(DVec3::Y) > 0.99, "z = {z}");
    assert!(x.dot(DVec3::NEG_X) > 0.99, "x = {x}");
    // And the documented sign rule: (p5−p0)×(p17−p0) is palmar on a right hand.
    let p = points.map(DVec3::from_array);
    assert!((p[5] - p[0]).cross(p[17] - p[0]).dot(DVec3::Z) < 0.0);
    assert!(hand.point(Landmark::ThumbCmc).x > 0.0);
    assert!(hand.point(Landmark::LittleMcp).x < 0.0);
}

#[test]
fn left_hand_on_table_has_documented_axes() {
    let points = mirror_points(&table_right_hand());
    let hand = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Left,
        &points,
        None,
        &PALM_FIT,
    )
    .unwrap();
    let (x, y, z) = axes(hand.wrist_in_input.0);
    assert!(y.dot(DVec3::Z) > 0.99, "y = {y}");
    assert!(z.dot(DVec3::Y) > 0.99, "z = {z}");
    // Left hand: x points to the little finger (world −x after the mirror).
    let p: Vec<DVec3> = points.iter().copied().map(DVec3::from_array).collect();
    assert!(x.dot(p[17] - p[5]) > 0.0);
    assert!((p[5] - p[0]).cross(p[17] - p[0]).dot(DVec3::Z) > 0.0);
    assert!(hand.point(Landmark::ThumbCmc).x < 0.0);
    assert!(hand.point(Landmark::LittleMcp).x > 0.0);
}

#[test]
fn left_canonical_is_mirror_of_right_canonical() {
    let right = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Right,
        &table_right_hand(),
        None,
        &PALM_FIT,
    )
    .unwrap();
    let left = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Left,
        &mirror_points(&table_right_hand()),
        None,
        &PALM_FIT,
    )
    .unwrap();
    assert!(max_point_error(&left.points, &right.points.map(mirror_x)) < 1e-12);
    assert!(max_point_error(&left.mirrored().points, &right.points) < 1e-12);
}

#[test]
fn recovers_canonical_points_under_random_rigid_motion() {
    let mut rng = SplitMix64::new(11);
    for side in [Side::Right, Side::Left] {
        for gesture in Gesture::ALL {
            let truth = posed(side, gesture).canonical_points();
            for _ in 0..20 {
                let (q, t) = (random_rotation(&mut rng), random_translation(&mut rng));
                let input = transform(&truth, q, t);
                let hand = canonicalize(
                    LandmarkFormat::MediapipeWorld,
                    side,
                    &input,
                    None,
                    &CanonicalizeOptions::default(),
                )
                .unwrap();
                assert_eq!(hand.frame_source, FrameSource::PalmFit);
                assert_eq!(hand.side, side);
                let err = max_point_error(&hand.points, &truth);
                assert!(err < 1e-9, "{side} {gesture:?}: error {err}");
                assert!(rotation_angle(hand.wrist_in_input.0, q) < 1e-9);
                assert!((hand.wrist_in_input.1 - t).length() < 1e-12);
            }
        }
    }
}

#[test]
fn synthetic_axes_point_thumbward_on_right_and_pinkyward_on_left() {
    for gesture in Gesture::ALL {
        let right = posed(Side::Right, gesture).canonical_points();
        let left = posed(Side::Left, gesture).canonical_points();
        for hand in [&right, &left] {
            // Origin at the wrist, middle MCP on +z.
            assert!(hand[0].length() < 1e-12);
            let m = hand[Landmark::MiddleMcp.index()];
            // z is wrist→middle MCP projected into the fitted palm plane, so
            // only its x vanishes; y is the MCP's height above that plane.
            assert!(m.x.abs() < 1e-12 && m.y.abs() < 0.005 && m.z > 0.08);
        }
        assert!(right[Landmark::IndexMcp.index()].x > right[Landmark::LittleMcp.index()].x);
        assert!(right[Landmark::ThumbCmc.index()].x > 0.0);
        assert!(left[Landmark::IndexMcp.index()].x < left[Landmark::LittleMcp.index()].x);
        assert!(left[Landmark::ThumbCmc.index()].x < 0.0);
        assert!(max_point_error(&left, &right.map(mirror_x)) < 1e-15);
    }
    // Fingers curl palmar (−y) in a fist.
    let fist = posed(Side::Right, Gesture::Fist).canonical_points();
    assert!(fist[Landmark::MiddlePip.index()].y < -0.03);
}

#[test]
fn mirror_option_recovers_true_side_from_mirrored_image() {
    let mut rng = SplitMix64::new(5);
    let truth = posed(Side::Right, Gesture::Peace).canonical_points();
    let (q, t) = (random_rotation(&mut rng), random_translation(&mut rng));
    let world = transform(&truth, q, t);
    // A selfie camera shows the right hand as a left-hand-shaped image.
    let mirrored = mirror_points(&world);
    let opts = CanonicalizeOptions {
        mirror: true,
        ..CanonicalizeOptions::default()
    };
    let hand = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Right,
        &mirrored,
        None,
        &opts,
    )
    .unwrap();
    assert_eq!(hand.side, Side::Right);
    assert!(max_point_error(&hand.points, &truth) < 1e-9);
    // wrist_in_input is the pose in the x-negated (un-mirrored) input frame.
    assert!(rotation_angle(hand.wrist_in_input.0, q) < 1e-9);
    assert!((hand.wrist_in_input.1 - t).length() < 1e-12);
    let back = hand.points_in_input();
    for (b, m) in back.iter().zip(&mirrored) {
        assert!((mirror_x(*b) - DVec3::from_array(*m)).length() < 1e-9);
    }
    // Without the flag the same image reads as an anatomical left hand.
    let as_left = canonicalize(
        LandmarkFormat::MediapipeWorld,
        Side::Left,
        &mirrored,
        None,
        &PALM_FIT,
    )
    .unwrap();
    assert!(max_point_error(&as_left.points, &truth.map(mirror_x)) < 1e-9);
}

#[test]
fn mirror_option_applies_to_xr_orientations() {
    let mut rng = SplitMix64::new(8);
    let hand = posed(Side::Left, Gesture::Point);
    let pose = (random_rotation(&mut rng), random_translation(&mut rng));
    let (points, orientations) = to_openxr26(&hand, pose);
    let points: Vec<_> = mirror_points(&points);
    let orientations: Vec<[f64; 4]> = orientations
        .iter()
        .map(|&q| mirror_quat(DQuat::from_array(q)).to_array())
        .collect();
    let opts = CanonicalizeOptions {
        mirror: true,
        prefer_tracker_orientation: true,
    };
    let out = canonicalize(
        LandmarkFormat::OpenXr26,
        Side::Left,
        &points,
        Some(&orientations),
        &opts,
    )
    .unwrap();
    assert_eq!(out.frame_source, FrameSource::TrackerOrientation);
    assert!(max_point_error(&out.points, &hand.canonical_points()) < 1e-9);
}

#[test]
fn openxr26_index_map_round_trips() {
    let mut rng = SplitMix64::new(21);
    for side in [Side::Right, Side::Left] {
        let hand = posed(side, Gesture::Open);
        let (q, t) = (random_rotation(&mut rng), random_translation(&mut rng));
        let (points, orientations) = to_openxr26(&hand, (q, t));
        assert_eq!(points.len(), 26);
        let truth = hand.canonical_points();
        for (mp, &xr) in OPENXR26_TO_MEDIAPIPE.iter().enumerate() {
            let expected = q * truth[mp] + t;
            assert!((DVec3::from_array(points[xr]) - expected).length() < 1e-12);
        }
        // Skipped joints: palm halfway along the middle metacarpal, and each
        // metacarpal base between the wrist and its MCP.
        let p = |i: usize| DVec3::from_array(points[i]);
        assert!((p(0) - (p(11) + p(12)) * 0.5).length() < 1e-12);
        for base in [6, 11, 16, 21] {
            let along =
                (p(base) - p(1)).dot(p(base + 1) - p(1)) / (p(base + 1) - p(1)).length_squared();
            assert!((0.1..0.6).contains(&along), "metacarpal {base} at {along}");
        }
        for opts in [PALM_FIT, CanonicalizeOptions::default()] {
            let out = canonicalize(
                LandmarkFormat::OpenXr26,
                side,
                &points,
                Some(&orientations),
                &opts,
            )
            .unwrap();
            assert!(max_point_error(&out.points, &truth) < 1e-9);
        }
    }
}

#[test]
fn webxr25_index_map_round_trips() {
    let mut rng = SplitMix64::new(22);
    for side in [Side::Right, Side::Left] {
        let hand = posed(side, Gesture::ThumbsUp);
        let (q, t) = (random_rotation(&mut rng), random_translation(&mut rng));
        let (points, orientations) = to_webxr25(&hand, (q, t));
        let (xr_points, _) = to_openxr26(&hand, (q, t));
        let truth = hand.canonical_points();
        for (mp, &web) in WEBXR25_TO_MEDIAPIPE.iter().enumerate() {
            assert_eq!(points[web], xr_points[OPENXR26_TO_MEDIAPIPE[mp]]);
            let expected = q * truth[mp] + t;
            assert!((DVec3::from_array(points[web]) - expected).length() < 1e-12);
        }
        // WebXR wrist is joint 0.
        assert!((DVec3::from_array(points[0]) - t).length() < 1e-12);
        for opts in [PALM_FIT, CanonicalizeOptions::default()] {
            let out = canonicalize(
                LandmarkFormat::WebXr25,
                side,
                &points,
                Some(&orientations),
                &opts,
            )
            .unwrap();
            assert!(max_point_error(&out.points, &truth) < 1e-9);
        }
    }
}

#[test]
fn canonical21_passes_through() {
    let truth = posed(Side::Left, Gesture::Fist).canonical_points();
    let input: Vec<[f64; 3]> = truth.iter().map(|p| p.to_array()).collect();
    let out = canonicalize(
        LandmarkFormat::Canonical21,
        Side::Left,
        &input,
        None,
        &CanonicalizeOptions::default(),
    )
    .unwrap();
    assert_eq!(out.frame_source, FrameSource::Given);
    assert_eq!(out.points, truth);
    assert_eq!(out.wrist_in_input, (DQuat::IDENTITY, DVec3::ZERO));
}

/// XR wrist quaternion written from the spec's words for the table hand:
/// +Y dorsal (world up), +Z towards the wrist (world −y), X = Y × Z.
fn table_xr_wrist() -> [f64; 4] {
    let y = DVec3::Z;
    let z = DVec3::NEG_Y;
    let x = y.cross(z);
    DQuat::from_mat3(&DMat3::from_cols(x, y, z)).to_array()
}

#[test]
fn tracker_convention_matches_palm_fit_on_explicit_hands() {
    for side in [Side::Right, Side::Left] {
        let points = match side {
            Side::Right => table_right_hand().to_vec(),
            Side::Left => mirror_points(&table_right_hand()),
        };
        // WebXR: wrist is joint 0; fill skipped metacarpals with the MCPs.
        let mut webxr = vec![[0.0; 3]; 25];
        for (mp, &web) in WEBXR25_TO_MEDIAPIPE.iter().enumerate() {
            webxr[web] = points[mp];
        }
        for base in [5, 10, 15, 20] {
            webxr[base] = webxr[base + 1];
        }
        let mut orientations = vec![[0.0, 0.0, 0.0, 1.0]; 25];
        // Both sides share the XR joint convention, so one quaternion serves.
        orientations[0] = table_xr_wrist();
        let tracker = canonicalize(
            LandmarkFormat::WebXr25,
            side,
            &webxr,
            Some(&orientations),
            &CanonicalizeOptions::default(),
        )
        .unwrap();
        let fit = canonicalize(LandmarkFormat::WebXr25, side, &webxr, None, &PALM_FIT).unwrap();
        assert_eq!(tracker.frame_source, FrameSource::TrackerOrientation);
        assert_eq!(fit.frame_source, FrameSource::PalmFit);
        let angle = rotation_angle(tracker.wrist_in_input.0, fit.wrist_in_input.0);
        assert!(
            angle.to_degrees() < 3.0,
            "{side}: {} deg",
            angle.to_degrees()
        );
        let (x, _, _) = axes(tracker.wrist_in_input.0);
        let thumbward = DVec3::from_array(points[1]) - DVec3::from_array(points[0]);
        match side {
            Side::Right => assert!(x.dot(thumbward) > 0.0),
            Side::Left => assert!(x.dot(thumbward) < 0.0),
        }
    }
}

#[test]
fn tracker_frame_equals_palm_fit_on_noise_free_sequences() {
    for side in [Side::Right, Side::Left] {
        let sequence = GestureSequence::demo(SequenceOptions {
            side,
            ..SequenceOptions::default()
        });
        for frame in sequence.frames(300, LandmarkFormat::OpenXr26) {
            let tracker = canonicalize(
                LandmarkFormat::OpenXr26,
                side,
                frame.points(),
                frame.orientations(),
                &CanonicalizeOptions::default(),
            )
            .unwrap();
            let fit = canonicalize(
                LandmarkFormat::OpenXr26,
                side,
                frame.points(),
                None,
                &PALM_FIT,
            )
            .unwrap();
            assert!(rotation_angle(tracker.wrist_in_input.0, fit.wrist_in_input.0) < 1e-9);
        }
    }
}

#[test]
fn tracker_frame_agrees_with_palm_fit_on_noisy_sequences() {
    for side in [Side::Right, Side::Left] {
        for format in [LandmarkFormat::OpenXr26, LandmarkFormat::WebXr25] {
            // XR hand tracking jitter is ~1 mm; orientation noise 1°.
            let sequence = GestureSequence::demo(SequenceOptions {
                position_noise_m: 0.001,
                ..SequenceOptions::sensor_like(3, side)
            });
            let (mut worst, mut sum, mut n): (f64, f64, f64) = (0.0, 0.0, 0.0);
            for frame in sequence.frames(300, format) {
                let tracker = canonicalize(
                    format,
                    side,
                    frame.points(),
                    frame.orientations(),
                    &CanonicalizeOptions::default(),
                )
                .unwrap();
                let fit = canonicalize(format, side, frame.points(), None, &PALM_FIT).unwrap();
                let angle = rotation_angle(tracker.wrist_in_input.0, fit.wrist_in_input.0);
                worst = worst.max(angle);
                sum += angle;
                n += 1.0;
            }
            // 1 mm noise on a 9 cm palm tilts a 5-point fit by ~1-2 degrees.
            let mean = (sum / n).to_degrees();
            assert!(mean < 3.0, "{side} {format}: mean {mean} deg");
            assert!(
                worst.to_degrees() < 12.0,
                "{side} {format}: worst {} deg",
                worst.to_degrees()
            );
        }
    }
}

#[test]
fn xr_joint_orientations_follow_bones() {
    let mut rng = SplitMix64::new(31);
    for side in [Side::Right, Side::Left] {
        for gesture in Gesture::ALL {
            let hand = posed(side, gesture);
            let (q, t) = (random_rotation(&mut rng), random_translation(&mut rng));
            let (points, orientations) = to_openxr26(&hand, (q, t));
            let p = |i: usize| DVec3::from_array(points[i]);
            // Wrist joint: exactly the canonical frame, XR axes.
            let wrist = DQuat::from_array(orientations[1]);
            let expected = q * DQuat::from_xyzw(0.0, 1.0, 0.0, 0.0);
            assert!(rotation_angle(wrist, expected) < 1e-9);
            // Chains: thumb 2..5, fingers base..base+4. −Z points to the child.
            let mut chains = vec![(2usize, 5usize)];
            chains.extend([6, 11, 16, 21].map(|b| (b, b + 4)));
            for (first, tip) in chains {
                for (joint, q) in orientations.iter().enumerate().take(tip).skip(first) {
                    let r = DMat3::from_quat(DQuat::from_array(*q));
                    let bone = (p(joint + 1) - p(joint)).normalize();
                    assert!((-r.z_axis - bone).length() < 1e-9, "joint {joint}");
                }
                let tip_axis = DMat3::from_quat(DQuat::from_array(orientations[tip])).z_axis;
                assert!((-tip_axis - (p(tip) - p(tip - 1)).normalize()).length() < 1e-9);
            }
        }
    }
}

#[test]
fn synthetic_xr_output_recovers_exact_canonical_points() {
    let sequence = GestureSequence::demo(SequenceOptions::default());
    for index in (0..300).step_by(7) {
        let truth = sequence.sample(index as f64 / 30.0).hand.canonical_points();
        for format in LandmarkFormat::ALL {
            let frame = sequence.observe(index, format).unwrap();
            let hand = canonicalize(
                format,
                Side::Right,
                frame.points(),
                frame.orientations(),
                &CanonicalizeOptions::default(),
            )
            .unwrap();
            assert!(max_point_error(&hand.points, &truth) < 1e-9, "{format}");
        }
    }
    // Stage frame really is y-up: the camera sits at head height.
    assert!(CAMERA_IN_XR_STAGE.1.y > 1.0);
}
