//! canonicalize never hands out non-finite points, whatever finite input.

mod common;

use proptest::prelude::*;
use teleopd_landmarks::synthetic::{Gesture, to_openxr26};
use teleopd_landmarks::{CanonicalizeOptions, LandmarkFormat, Side, canonicalize};

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0f64..1.0,
        2 => -1e3f64..1e3,
        1 => prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
    ]
}

fn options() -> impl Strategy<Value = CanonicalizeOptions> {
    (any::<bool>(), any::<bool>()).prop_map(|(mirror, prefer_tracker_orientation)| {
        CanonicalizeOptions {
            mirror,
            prefer_tracker_orientation,
        }
    })
}

fn side() -> impl Strategy<Value = Side> {
    prop_oneof![Just(Side::Right), Just(Side::Left)]
}

fn assert_finite(
    result: Result<teleopd_landmarks::CanonicalHand, teleopd_landmarks::LandmarkError>,
) {
    if let Ok(hand) = result {
        assert!(hand.points.iter().all(|p| p.is_finite()), "{hand:?}");
        assert!(hand.wrist_in_input.0.is_finite() && hand.wrist_in_input.1.is_finite());
        assert!((hand.wrist_in_input.0.length() - 1.0).abs() < 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_mediapipe_points(points in prop::collection::vec(prop::array::uniform3(finite()), 21),
                               side in side(), opts in options()) {
        assert_finite(canonicalize(LandmarkFormat::MediapipeWorld, side, &points, None, &opts));
    }

    #[test]
    fn perturbed_real_hands(noise in prop::collection::vec(prop::array::uniform3(-0.05f64..0.05), 21),
                            side in side(), opts in options()) {
        let base = common::posed(side, Gesture::Open).canonical_points();
        let points: Vec<[f64; 3]> = base.iter().zip(&noise)
            .map(|(p, n)| [p.x + n[0], p.y + n[1], p.z + n[2]]).collect();
        assert_finite(canonicalize(LandmarkFormat::MediapipeWorld, side, &points, None, &opts));
    }

    #[test]
    fn random_xr_frames(points in prop::collection::vec(prop::array::uniform3(finite()), 26),
                        quats in prop::collection::vec(prop::array::uniform4(finite()), 26),
                        normalise in any::<bool>(), side in side(), opts in options()) {
        let quats: Vec<[f64; 4]> = if normalise {
            quats.iter().map(|q| {
                let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
                if n.is_finite() && n > 1e-3 { q.map(|c| c / n) } else { [0.0, 0.0, 0.0, 1.0] }
            }).collect()
        } else { quats };
        assert_finite(canonicalize(LandmarkFormat::OpenXr26, side, &points, Some(&quats), &opts));
    }

    #[test]
    fn xr_hand_with_random_wrist_orientation(q in prop::array::uniform4(-1.0f64..1.0), side in side()) {
        let hand = common::posed(side, Gesture::Fist);
        let (points, mut quats) = to_openxr26(&hand, (glam::DQuat::IDENTITY, glam::DVec3::ZERO));
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        prop_assume!(n > 0.1);
        quats[1] = q.map(|c| c / n);
        assert_finite(canonicalize(LandmarkFormat::OpenXr26, side, &points, Some(&quats),
                                   &CanonicalizeOptions::default()));
    }
}
