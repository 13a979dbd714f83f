//! Property test: hostile sample streams and step times never produce a
//! non-finite or non-unit pose, and every increment obeys the clamp.

use glam::{DQuat, DVec3};
use proptest::prelude::*;
use teleopd_wrist::{
    Interpolation, Pose, Smoothing, StepStatus, WristMapConfig, WristMapper, WristSample,
    rotation_angle,
};

#[derive(Debug, Clone)]
enum Op {
    Push {
        dt_ns: i64,
        position: DVec3,
        orientation: DQuat,
        valid: bool,
    },
    /// Step near the newest pushed time (the realistic case).
    StepNear {
        lag_ns: i64,
    },
    /// Step with an arbitrary jump of the control clock.
    Step {
        dt_ns: i64,
    },
    Reset,
}

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        30 => -2.0..2.0f64,
        1 => -150.0..150.0f64,
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(1e300),
            Just(-1e308),
            Just(0.0),
            Just(f64::MIN_POSITIVE),
        ],
    ]
}

fn quat() -> impl Strategy<Value = DQuat> {
    prop_oneof![
        // Unit, possibly with either sign.
        12 => (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z, w)| {
            let q = DQuat::from_xyzw(x, y, z, w);
            if q.length() > 1e-3 { q.normalize() } else { DQuat::IDENTITY }
        }),
        // Slightly off-unit (accepted then normalised) or badly off.
        2 => (coord(), coord(), coord(), coord(), 0.98..1.02f64)
            .prop_map(|(x, y, z, w, s)| DQuat::from_xyzw(x, y, z, w) * s),
        1 => Just(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0)),
        1 => Just(DQuat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0)),
    ]
}

fn time_delta() -> impl Strategy<Value = i64> {
    prop_oneof![
        40 => 1..15_000_000i64,
        2 => Just(0i64),
        4 => -20_000_000..0i64,
        2 => 100_000_000..3_000_000_000i64,
        2 => -3_000_000_000..-100_000_000i64,
        1 => Just(i64::MAX),
        1 => Just(i64::MIN),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        12 => (time_delta(), (coord(), coord(), coord()), quat(), prop::bool::weighted(0.95))
            .prop_map(|(dt_ns, (x, y, z), orientation, valid)| Op::Push {
                dt_ns,
                position: DVec3::new(x, y, z),
                orientation,
                valid,
            }),
        10 => (-5_000_000..30_000_000i64).prop_map(|lag_ns| Op::StepNear { lag_ns }),
        2 => time_delta().prop_map(|dt_ns| Op::Step { dt_ns }),
        1 => Just(Op::Reset),
    ]
}

fn config() -> impl Strategy<Value = WristMapConfig> {
    (
        prop::bool::ANY,
        (-3.2..3.2f64, -3.2..3.2f64, -3.2..3.2f64),
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
        0..30_000_000u64,
        prop_oneof![Just(f64::INFINITY), 0.01..10.0f64],
        prop_oneof![Just(f64::INFINITY), 0.01..20.0f64],
        prop_oneof![
            Just(Smoothing::Off),
            (0.01..=1.0f64).prop_map(|alpha| Smoothing::Alpha { alpha }),
            (1u64..100_000_000).prop_map(|tau_ns| Smoothing::TimeConstant { tau_ns }),
        ],
        1_000_000..200_000_000u64,
    )
        .prop_map(
            |(nearest, (roll, pitch, yaw), (ox, oy, oz), delay, v, w, smoothing, stale)| {
                WristMapConfig {
                    rotation: teleopd_wrist::FrameRotation::Rpy { roll, pitch, yaw },
                    translation_offset: DVec3::new(ox, oy, oz),
                    interpolation: if nearest {
                        Interpolation::Nearest
                    } else {
                        Interpolation::Linear
                    },
                    interpolation_delay_ns: delay,
                    stale_after_ns: stale,
                    max_linear_speed_m_s: v,
                    max_angular_speed_rad_s: w,
                    smoothing,
                    ..WristMapConfig::default()
                }
            },
        )
}

fn advance(t: u64, dt: i64) -> u64 {
    t.saturating_add_signed(dt)
}

fn assert_sane(p: &Pose) -> Result<(), TestCaseError> {
    prop_assert!(p.position.is_finite(), "{:?}", p);
    prop_assert!(p.orientation.is_finite(), "{:?}", p);
    prop_assert!((p.orientation.length() - 1.0).abs() < 1e-12, "{:?}", p);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn hostile_streams_stay_safe(
        cfg in config(),
        start in prop_oneof![Just(0u64), 0..u64::MAX / 2, Just(u64::MAX - 1_000_000)],
        ops in prop::collection::vec(op(), 1..200),
    ) {
        let mut m = WristMapper::new(cfg).unwrap();
        let (mut t_push, mut t_step) = (start, start);
        let mut last_step: Option<u64> = None;
        for op in ops {
            match op {
                Op::Push { dt_ns, position, orientation, valid } => {
                    t_push = advance(t_push, dt_ns);
                    let _ = m.push(WristSample { t_ns: t_push, position, orientation, valid });
                }
                Op::Reset => {
                    m.reset();
                    last_step = None;
                }
                Op::Step { .. } | Op::StepNear { .. } => {
                    t_step = match op {
                        Op::StepNear { lag_ns } => advance(t_push, lag_ns),
                        Op::Step { dt_ns } => advance(t_step, dt_ns),
                        _ => unreachable!(),
                    };
                    let before = m.pose();
                    let s = m.step(t_step);
                    prop_assert_eq!(s.pose, m.pose());
                    if let Some(p) = &s.pose {
                        assert_sane(p)?;
                    }
                    match (before, s.pose) {
                        (Some(a), Some(b)) => {
                            let advanced = last_step.is_some_and(|l| t_step > l);
                            if !advanced
                                || matches!(s.status, StepStatus::Stale | StepStatus::NoData)
                            {
                                // Skipped: held bit-for-bit.
                                prop_assert_eq!(a, b);
                                prop_assert!(!s.clamped);
                            } else {
                                let dt = (t_step - last_step.unwrap()).min(cfg.max_step_dt_ns);
                                let dt_s = dt as f64 * 1e-9;
                                let ep = cfg.max_linear_speed_m_s * dt_s;
                                let eq = cfg.max_angular_speed_rad_s * dt_s;
                                let dp = (b.position - a.position).length();
                                let dq = rotation_angle(a.orientation, b.orientation);
                                prop_assert!(dp <= ep * (1.0 + 1e-12) + 1e-12, "dp {} > {}", dp, ep);
                                prop_assert!(dq <= eq + 1e-12, "dq {} > {}", dq, eq);
                                // Sign continuity of the applied quaternion.
                                prop_assert!(a.orientation.dot(b.orientation) >= 0.0);
                            }
                        }
                        (Some(_), None) => prop_assert!(false, "pose lost without reset"),
                        (None, _) => {}
                    }
                    last_step = Some(t_step);
                }
            }
        }
        let c = m.counters();
        prop_assert!(c.steps_clamped <= c.steps_updated + c.steps_held);
    }
}
