//! Gesture library: named hand poses (plus a waving wrist motion).

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::skeleton::{FingerPose, HandPose, HandSkeleton, ThumbPose};
use crate::format::{Landmark, Side};

/// Wave oscillation frequency, Hz (a relaxed "hello" wave).
pub const WAVE_FREQUENCY_HZ: f64 = 1.6;
/// Wave amplitude: radial/ulnar deviation about the palm normal, radians.
pub const WAVE_AMPLITUDE_RAD: f64 = 0.38;

/// A named hand gesture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gesture {
    /// Flat hand, fingers slightly spread.
    Open,
    /// Closed fist, thumb over the fingers.
    Fist,
    /// Thumb and index fingertips touching, other fingers relaxed.
    Pinch,
    /// Index extended, others curled.
    Point,
    /// Index and middle extended in a V.
    Peace,
    /// Fist with the thumb extended.
    ThumbsUp,
    /// Open hand waving side to side at the wrist.
    Wave,
}

impl Gesture {
    /// Every gesture.
    pub const ALL: [Gesture; 7] = [
        Gesture::Open,
        Gesture::Fist,
        Gesture::Pinch,
        Gesture::Point,
        Gesture::Peace,
        Gesture::ThumbsUp,
        Gesture::Wave,
    ];

    /// snake_case name.
    pub const fn name(self) -> &'static str {
        match self {
            Gesture::Open => "open",
            Gesture::Fist => "fist",
            Gesture::Pinch => "pinch",
            Gesture::Point => "point",
            Gesture::Peace => "peace",
            Gesture::ThumbsUp => "thumbs_up",
            Gesture::Wave => "wave",
        }
    }

    /// Peak wrist deviation while holding this gesture, radians.
    pub const fn wave_amplitude(self) -> f64 {
        match self {
            Gesture::Wave => WAVE_AMPLITUDE_RAD,
            _ => 0.0,
        }
    }

    /// Joint angles of this gesture on `skeleton` (pinch is solved so the
    /// tips meet on this particular skeleton).
    pub fn pose(self, skeleton: &HandSkeleton) -> HandPose {
        let open = FingerPose::from_degrees(6.0, 0.0, 6.0, 4.0);
        let curled = FingerPose::from_degrees(85.0, 0.0, 100.0, 55.0);
        let spread = |f: FingerPose, abduction_deg: f64| FingerPose {
            mcp_abduction: abduction_deg.to_radians(),
            ..f
        };
        match self {
            Gesture::Open | Gesture::Wave => HandPose {
                thumb: ThumbPose::from_degrees(-5.0, 0.0, 5.0, 5.0),
                fingers: [
                    spread(open, 5.0),
                    open,
                    spread(open, -4.0),
                    spread(open, -8.0),
                ],
            },
            Gesture::Fist => thumb_over(skeleton, [curled; 4], 1),
            Gesture::Point => thumb_over(skeleton, [open, curled, curled, curled], 1),
            Gesture::Peace => thumb_over(
                skeleton,
                [spread(open, 10.0), spread(open, -8.0), curled, curled],
                2,
            ),
            Gesture::ThumbsUp => HandPose {
                thumb: ThumbPose::from_degrees(-15.0, 5.0, 0.0, 0.0),
                fingers: [curled; 4],
            },
            Gesture::Pinch => pinch_pose(skeleton),
        }
    }
}

/// Index pose of the pinch (degrees); the thumb is solved to meet its tip.
const PINCH_INDEX: [f64; 4] = [45.0, 0.0, 50.0, 20.0];
/// IP flexion as a fraction of thumb MCP flexion (coupled in the solve:
/// 3 unknowns for a 3-D target).
const THUMB_IP_PER_MCP: f64 = 0.6;
/// A thumb resting across curled fingers lies this far palmar of their
/// middle phalanges (finger thickness), metres.
const THUMB_OVER_FINGER_OFFSET: f64 = 0.012;

/// Thumb tip resting across the middle phalanx of `finger` (0 = index).
fn thumb_over(skeleton: &HandSkeleton, fingers: [FingerPose; 4], finger: usize) -> HandPose {
    let start = HandPose {
        thumb: ThumbPose::from_degrees(40.0, 10.0, 30.0, 18.0),
        fingers,
    };
    let points = skeleton.pose(Side::Right, &start).canonical_points();
    let pip = 6 + 4 * finger;
    let target = (points[pip] + points[pip + 1]) * 0.5 - DVec3::Y * THUMB_OVER_FINGER_OFFSET;
    solve_thumb(skeleton, start, |_| target)
}

/// Thumb-to-index pinch with the other fingers relaxed.
fn pinch_pose(skeleton: &HandSkeleton) -> HandPose {
    let relaxed = FingerPose::from_degrees(25.0, 0.0, 30.0, 15.0);
    let [f, a, p, d] = PINCH_INDEX;
    let start = HandPose {
        thumb: ThumbPose::from_degrees(20.0, 40.0, 20.0, 12.0),
        fingers: [
            FingerPose::from_degrees(f, a, p, d),
            relaxed,
            FingerPose {
                mcp_abduction: (-4f64).to_radians(),
                ..relaxed
            },
            FingerPose {
                mcp_abduction: (-8f64).to_radians(),
                ..relaxed
            },
        ],
    };
    solve_thumb(skeleton, start, |points| points[Landmark::IndexTip.index()])
}

/// Damped Gauss–Newton on (CMC flexion, CMC abduction, MCP flexion) so the
/// thumb tip reaches `target(points)`. Runs once per gesture, not per frame.
fn solve_thumb(
    skeleton: &HandSkeleton,
    start: HandPose,
    target: impl Fn(&[DVec3; 21]) -> DVec3,
) -> HandPose {
    let with_thumb = |params: [f64; 3]| HandPose {
        thumb: ThumbPose {
            cmc_flexion: params[0],
            cmc_abduction: params[1],
            mcp_flexion: params[2],
            ip_flexion: params[2] * THUMB_IP_PER_MCP,
        },
        ..start
    };
    let residual = |params: [f64; 3]| {
        let points = skeleton
            .pose(Side::Right, &with_thumb(params))
            .canonical_points();
        points[Landmark::ThumbTip.index()] - target(&points)
    };
    let mut params = [
        start.thumb.cmc_flexion,
        start.thumb.cmc_abduction,
        start.thumb.mcp_flexion,
    ];
    const STEP: f64 = 1e-6;
    const DAMPING: f64 = 1e-6;
    for _ in 0..50 {
        let r = residual(params);
        if r.length() < 1e-7 {
            break;
        }
        let columns: [DVec3; 3] = std::array::from_fn(|k| {
            let (mut plus, mut minus) = (params, params);
            plus[k] += STEP;
            minus[k] -= STEP;
            (residual(plus) - residual(minus)) / (2.0 * STEP)
        });
        let j = DMat3::from_cols(columns[0], columns[1], columns[2]);
        let normal = j.transpose() * j + DMat3::IDENTITY * DAMPING;
        // Small steps keep the solve in the anatomical basin it starts in.
        let delta = (normal.inverse() * (j.transpose() * r)).clamp_length_max(0.2);
        for (param, step) in params.iter_mut().zip(delta.to_array()) {
            *param -= step;
        }
    }
    with_thumb(params)
}
