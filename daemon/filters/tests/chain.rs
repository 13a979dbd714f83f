//! Deterministic tests of the filter chain.

use teleopd_filters::{
    FilterChain, FilterConfig, FilterError, InputRejection, JointLimits, LowPass, MAX_JOINTS,
    RateLimiter, StepOutcome, Synergy,
};

const TOL: f64 = 1e-12;

fn lim(lower: f64, upper: f64, v: f64, a: f64) -> JointLimits {
    JointLimits {
        lower,
        upper,
        max_velocity: v,
        max_acceleration: a,
    }
}

fn cfg(low_pass: LowPass, rate_limit: bool) -> FilterConfig {
    FilterConfig {
        low_pass,
        rate_limit,
        ..FilterConfig::default()
    }
}

/// Asserts finite, inside effective bounds, couplings hold.
fn assert_safe(chain: &FilterChain, out: &[f64]) {
    assert_eq!(out, chain.current());
    for (j, &q) in out.iter().enumerate() {
        assert!(q.is_finite(), "joint {j} = {q}");
        assert!(
            q >= chain.effective_lower()[j] && q <= chain.limits()[j].upper,
            "joint {j} = {q}"
        );
    }
    for &(d, m) in chain.couplings() {
        assert!(
            out[d] <= out[m],
            "coupling {d}<={m}: {} > {}",
            out[d],
            out[m]
        );
    }
}

/// Runs `steps` steps of a constant input, checking exact rate bounds each step.
/// Returns the trajectory of joint 0.
fn run_checked(chain: &mut FilterChain, input: &[f64], dt: f64, steps: usize) -> Vec<f64> {
    let n = chain.num_joints();
    let mut out = vec![0.0; n];
    let mut prev_y = chain.current().to_vec();
    let mut prev_v = chain.velocity().to_vec();
    let mut traj = vec![prev_y[0]];
    for _ in 0..steps {
        let corrections = chain.counters().guard_corrections;
        assert_eq!(chain.step(input, dt, &mut out), StepOutcome::Accepted);
        assert_safe(chain, &out);
        let corrected = chain.counters().guard_corrections != corrections;
        let v = chain.velocity().to_vec();
        for j in 0..n {
            let l = chain.limits()[j];
            let dy = out[j] - prev_y[j];
            // no couplings here: a guard clamp only ever shortens the move
            assert!(
                dy.abs() <= l.max_velocity * dt + TOL,
                "joint {j}: |dy| {dy}"
            );
            assert!(v[j].abs() <= l.max_velocity + TOL);
            if !corrected {
                let dv = v[j] - prev_v[j];
                assert!(
                    dv.abs() <= l.max_acceleration * dt + TOL,
                    "joint {j}: dv {dv}"
                );
            }
            // output and velocity agree
            assert!(
                (dy - v[j] * dt).abs() <= TOL,
                "joint {j}: dy {dy} v {} dt {dt}",
                v[j]
            );
        }
        prev_y.copy_from_slice(&out);
        prev_v = v;
        traj.push(out[0]);
    }
    traj
}

#[test]
fn step_input_respects_exact_rate_limits_and_lands_without_overshoot() {
    for &(v, a, dt) in &[
        (2.0, 20.0, 0.01),
        (1.0, 1000.0, 0.001),
        (5.0, 3.0, 0.02),
        (0.3, 0.7, 0.1),
    ] {
        let l = lim(-1.0, 1.5, v, a);
        let mut chain =
            FilterChain::new(&[l, l], &[], cfg(LowPass::Off, true), &[0.0, 0.0]).unwrap();
        let traj = run_checked(&mut chain, &[1.2, -0.7], dt, 20_000);
        // monotone, no overshoot, exact landing
        for w in traj.windows(2) {
            assert!(w[1] >= w[0] - TOL);
            assert!(w[1] <= 1.2 + TOL);
        }
        assert!(
            (chain.current()[0] - 1.2).abs() <= TOL,
            "{:?}",
            chain.current()
        );
        assert!((chain.current()[1] + 0.7).abs() <= TOL);
        assert!(chain.velocity().iter().all(|v| v.abs() <= TOL));
        assert_eq!(chain.counters().accepted, 20_000);
    }
}

#[test]
fn reaches_max_velocity_and_brakes_at_max_deceleration() {
    let (v, a, dt) = (1.0, 10.0, 0.001);
    let l = lim(-5.0, 5.0, v, a);
    let mut chain = FilterChain::new(&[l], &[], cfg(LowPass::Off, true), &[0.0]).unwrap();
    let mut out = [0.0f64];
    let mut vmax_seen: f64 = 0.0;
    let mut steps = 0;
    while (out[0] - 3.0).abs() > 1e-12 && steps < 100_000 {
        chain.step(&[3.0], dt, &mut out);
        vmax_seen = vmax_seen.max(chain.velocity()[0]);
        steps += 1;
    }
    assert!((vmax_seen - v).abs() < 1e-12);
    // time-optimal: 3 m at 1 m/s plus 0.1 s accel/decel ramp -> 3.1 s
    assert!((3090..=3110).contains(&steps), "{steps}");
}

#[test]
fn target_reversal_overshoots_only_as_physics_demands_and_stays_in_limits() {
    // Rush to the upper limit, then the target flips: acceleration limit wins
    // over the target, but the position never passes the limit.
    let l = lim(-1.0, 1.0, 4.0, 10.0);
    let mut chain = FilterChain::new(&[l], &[], cfg(LowPass::Off, true), &[-1.0]).unwrap();
    run_checked(&mut chain, &[1.0], 0.005, 150);
    let traj = run_checked(&mut chain, &[-1.0], 0.005, 2000);
    assert!(traj.iter().all(|&q| q <= 1.0));
    assert!((traj.last().unwrap() + 1.0).abs() < TOL);
    assert_eq!(
        chain.counters().guard_corrections,
        0,
        "{:?}",
        chain.counters()
    );
}

#[test]
fn random_inputs_respect_exact_rate_limits() {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let limits: Vec<_> = (0..MAX_JOINTS)
        .map(|j| {
            lim(
                -1.0 - j as f64 * 0.1,
                1.0 + j as f64 * 0.05,
                0.5 + j as f64,
                5.0 + 10.0 * j as f64,
            )
        })
        .collect();
    for jitter in [false, true] {
        let mut chain = FilterChain::new(
            &limits,
            &[],
            cfg(LowPass::CutoffHz(8.0), true),
            &[0.0; MAX_JOINTS],
        )
        .unwrap();
        let mut input = [0.0; MAX_JOINTS];
        for _ in 0..200 {
            for (j, x) in input.iter_mut().enumerate() {
                *x = limits[j].lower - 0.4 + rnd() * (limits[j].upper - limits[j].lower + 0.8);
            }
            let dt = if jitter { 0.001 + rnd() * 0.02 } else { 0.004 };
            run_checked(&mut chain, &input, dt, 1 + (rnd() * 40.0) as usize);
        }
        let c = chain.counters();
        if jitter {
            // A dt that grows near a limit lengthens the braking distance
            // beyond what was planned: the limit wins (guard clamp, counted).
            assert!(c.guard_corrections * 20 < c.accepted, "{c:?}");
        } else {
            // With a constant dt the guard never has to act on uncoupled joints.
            assert_eq!(c.guard_corrections, 0, "{c:?}");
        }
    }
}

#[test]
fn low_pass_alpha_matches_closed_form() {
    let l = lim(-10.0, 10.0, 1.0, 1.0);
    let a = 0.13;
    let mut chain = FilterChain::new(&[l], &[], cfg(LowPass::Alpha(a), false), &[1.0]).unwrap();
    let mut out = [0.0];
    for k in 1..=300 {
        chain.step(&[4.0], 0.01, &mut out);
        let expect = 4.0 + (1.0 - 4.0) * (1.0f64 - a).powi(k);
        assert!(
            (out[0] - expect).abs() < 1e-12,
            "k {k}: {} vs {expect}",
            out[0]
        );
    }
}

#[test]
fn low_pass_cutoff_matches_closed_form_at_any_rate() {
    let l = lim(-10.0, 10.0, 1.0, 1.0);
    let fc = 3.0;
    for &dt in &[0.001, 0.004, 1.0 / 90.0, 0.05] {
        let mut chain =
            FilterChain::new(&[l], &[], cfg(LowPass::CutoffHz(fc), false), &[-2.0]).unwrap();
        let mut out = [0.0];
        for k in 1..=(1.0 / dt) as usize {
            chain.step(&[2.0], dt, &mut out);
            let t = k as f64 * dt;
            let expect = 2.0 - 4.0 * (-std::f64::consts::TAU * fc * t).exp();
            assert!(
                (out[0] - expect).abs() < 1e-12,
                "dt {dt} t {t}: {} vs {expect}",
                out[0]
            );
        }
    }
}

#[test]
fn low_pass_and_rate_limit_converge_without_overshoot() {
    let l = lim(0.0, 1.6, 3.0, 30.0);
    for lp in [
        LowPass::Off,
        LowPass::Alpha(0.3),
        LowPass::Alpha(1.0),
        LowPass::CutoffHz(5.0),
    ] {
        let mut chain = FilterChain::new(&[l, l], &[], cfg(lp, true), &[0.1, 1.5]).unwrap();
        let mut out = [0.0; 2];
        let mut prev = [0.1, 1.5];
        for _ in 0..5000 {
            chain.step(&[1.6, 0.0], 0.002, &mut out);
            assert!(out[0] >= prev[0] - TOL && out[0] <= 1.6);
            assert!(out[1] <= prev[1] + TOL && out[1] >= 0.0);
            prev = out;
        }
        assert!(
            (out[0] - 1.6).abs() < 1e-9 && out[1].abs() < 1e-9,
            "{lp:?}: {out:?}"
        );
    }
}

#[test]
fn coupling_splits_sum_equally() {
    let l = lim(0.0, 1.6, 1.0, 1.0);
    let syn = [Synergy::CoupledDistal {
        distal: 0,
        middle: 1,
    }];
    let mut chain = FilterChain::new(&[l, l], &syn, cfg(LowPass::Off, false), &[0.9, 0.3]).unwrap();
    assert_eq!(chain.current(), &[0.6, 0.6]);
    let mut out = [0.0; 2];
    chain.step(&[1.0, 0.2], 0.01, &mut out);
    assert_eq!(out, [0.6, 0.6]);
    chain.step(&[0.2, 1.0], 0.01, &mut out);
    assert_eq!(out, [0.2, 1.0]);
}

#[test]
fn coupling_limits_win_over_sum() {
    // Middle limited to 0.5: split of 1.6+0.4 = 1.0 each exceeds it -> both 0.5.
    let d = lim(0.0, 1.6, 1.0, 1.0);
    let m = lim(-0.5, 0.5, 1.0, 1.0);
    let syn = [
        Synergy::CoupledDistal {
            distal: 0,
            middle: 1,
        },
        Synergy::Floor { joint: 0, min: 0.2 },
    ];
    let mut chain = FilterChain::new(&[d, m], &syn, cfg(LowPass::Off, false), &[0.0, 0.0]).unwrap();
    // floor lifts distal to 0.2 > middle 0: split 0.1 each, distal floored to 0.2, middle lifted
    assert_eq!(chain.current(), &[0.2, 0.2]);
    let mut out = [0.0; 2];
    chain.step(&[1.6, 0.4], 0.01, &mut out);
    assert_eq!(out, [0.5, 0.5]);
    chain.step(&[0.3, -0.5], 0.01, &mut out);
    assert_eq!(out, [0.2, 0.2]);
    assert_eq!(chain.effective_lower(), &[0.2, -0.5]);
}

#[test]
fn floor_is_enforced() {
    let l = lim(-0.3, 1.5, 2.0, 20.0);
    let syn = [Synergy::Floor { joint: 1, min: 0.0 }];
    let mut chain =
        FilterChain::new(&[l, l], &syn, FilterConfig::default(), &[-0.2, -0.2]).unwrap();
    assert_eq!(chain.current(), &[-0.2, 0.0]);
    let mut out = [0.0; 2];
    for _ in 0..100 {
        chain.step(&[-0.3, -0.3], 0.01, &mut out);
        assert!(out[1] >= 0.0);
    }
    assert_eq!(out, [-0.3, 0.0]);
}

#[test]
fn coupling_holds_every_step_and_guard_overrides_rate() {
    // Distal fast, middle slow: the rate limiter alone would let distal pass
    // middle; the guard keeps the coupling and counts the correction.
    let fast = lim(0.0, 1.6, 10.0, 500.0);
    let slow = lim(0.0, 1.6, 0.5, 5.0);
    let syn = [Synergy::CoupledDistal {
        distal: 0,
        middle: 1,
    }];
    let mut chain = FilterChain::new(
        &[fast, slow],
        &syn,
        cfg(LowPass::Alpha(0.5), true),
        &[0.0, 0.0],
    )
    .unwrap();
    let mut out = [0.0; 2];
    for k in 0..2000 {
        let t = k as f64 * 0.005;
        let x = 0.8 + 0.7 * (t * 3.0).sin();
        chain.step(&[x, x], 0.005, &mut out);
        assert_safe(&chain, &out);
    }
    assert!(chain.counters().guard_corrections > 0);
}

#[test]
fn rejections_hold_output_count_and_zero_velocity() {
    let l = lim(-1.0, 1.0, 1.0, 10.0);
    let mut chain =
        FilterChain::new(&[l, l], &[], cfg(LowPass::CutoffHz(4.0), true), &[0.0, 0.0]).unwrap();
    let mut out = [0.0; 2];
    for _ in 0..20 {
        chain.step(&[0.9, -0.9], 0.01, &mut out);
    }
    let held = out;
    assert!(chain.velocity()[0] > 0.0);
    let snapshot = chain.clone();

    let cases: &[(&[f64], f64, InputRejection)] = &[
        (&[f64::NAN, 0.0], 0.01, InputRejection::NonFinite),
        (&[0.0, f64::INFINITY], 0.01, InputRejection::NonFinite),
        (&[f64::NEG_INFINITY, 0.0], 0.01, InputRejection::NonFinite),
        (&[1.51, 0.0], 0.01, InputRejection::OutOfRange),
        (&[0.0, -1.500_001], 0.01, InputRejection::OutOfRange),
        (&[1e300, 0.0], 0.01, InputRejection::OutOfRange),
        (&[0.0, 0.0], 0.0, InputRejection::BadTimeStep),
        (&[0.0, 0.0], -0.01, InputRejection::BadTimeStep),
        (&[0.0, 0.0], f64::NAN, InputRejection::BadTimeStep),
        (&[0.0, 0.0], f64::INFINITY, InputRejection::BadTimeStep),
        (&[0.0, 0.0], 1.000_001, InputRejection::BadTimeStep),
        (&[0.0], 0.01, InputRejection::WrongLength),
        (&[0.0, 0.0, 0.0], 0.01, InputRejection::WrongLength),
    ];
    for (i, &(input, dt, reason)) in cases.iter().enumerate() {
        out = [7.0, 7.0];
        assert_eq!(
            chain.step(input, dt, &mut out),
            StepOutcome::Rejected(reason),
            "case {i}"
        );
        assert_eq!(out, held, "case {i}");
        assert_eq!(chain.current(), &held);
        assert_eq!(chain.velocity(), &[0.0, 0.0]);
    }
    // wrong output length: rejected, output untouched
    let mut short = [7.0];
    assert_eq!(
        chain.step(&[0.0, 0.0], 0.01, &mut short),
        StepOutcome::Rejected(InputRejection::WrongLength)
    );
    assert_eq!(short, [7.0]);

    let c = *chain.counters();
    assert_eq!(c.accepted, 20);
    assert_eq!(c.non_finite, 3);
    assert_eq!(c.out_of_range, 3);
    assert_eq!(c.bad_time_step, 5);
    assert_eq!(c.wrong_length, 3);
    assert_eq!(c.rejected(), 14);
    assert_eq!(c.get(InputRejection::BadTimeStep), 5);

    // Nothing but velocity changed: the next step equals that of the snapshot
    // reset to its own pose (zero velocity, same low-pass state position).
    let mut a = [0.0; 2];
    chain.step(&[0.5, 0.5], 0.01, &mut a);
    let mut b = [0.0; 2];
    let mut snap = snapshot;
    snap.step(&[0.0, 0.0], 2.0, &mut b); // rejected: zero velocity only
    snap.step(&[0.5, 0.5], 0.01, &mut b);
    assert_eq!(a, b);

    // margin boundary itself is accepted
    assert!(chain.step(&[1.5, -1.5], 0.01, &mut out).is_accepted());
    // dt == MAX_DT is accepted
    assert!(chain.step(&[0.0, 0.0], 1.0, &mut out).is_accepted());
}

#[test]
fn reject_reason_display() {
    for r in [
        InputRejection::NonFinite,
        InputRejection::OutOfRange,
        InputRejection::BadTimeStep,
        InputRejection::WrongLength,
    ] {
        assert!(!r.to_string().is_empty());
    }
}

#[test]
fn reset_jumps_clamped_with_zero_velocity() {
    let l = lim(-1.0, 1.0, 1.0, 10.0);
    let syn = [Synergy::CoupledDistal {
        distal: 1,
        middle: 0,
    }];
    let mut chain = FilterChain::new(&[l, l], &syn, FilterConfig::default(), &[0.0, 0.0]).unwrap();
    let mut out = [0.0; 2];
    for _ in 0..30 {
        chain.step(&[1.0, 1.0], 0.01, &mut out);
    }
    chain.reset(&[5.0, 0.2]).unwrap();
    assert_eq!(chain.current(), &[1.0, 0.2]);
    assert_eq!(chain.velocity(), &[0.0, 0.0]);
    chain.reset(&[-0.5, 0.5]).unwrap();
    assert_eq!(chain.current(), &[0.0, 0.0]);
    assert_eq!(
        chain.reset(&[f64::NAN, 0.0]),
        Err(InputRejection::NonFinite)
    );
    assert_eq!(chain.reset(&[0.0]), Err(InputRejection::WrongLength));
    assert_eq!(chain.current(), &[0.0, 0.0]);
    // the low-pass state jumped too: with the target at the pose nothing moves
    chain.step(&[0.0, 0.0], 0.01, &mut out);
    assert_eq!(out, [0.0, 0.0]);
}

#[test]
fn disabled_stages_still_guarded() {
    let l = lim(-1.0, 1.0, 1.0, 10.0);
    let syn = [
        Synergy::CoupledDistal {
            distal: 0,
            middle: 1,
        },
        Synergy::Floor {
            joint: 1,
            min: -0.5,
        },
    ];
    let config = FilterConfig {
        clamp: false,
        synergies: false,
        low_pass: LowPass::Off,
        rate_limit: false,
        reject_margin: 0.5,
    };
    let mut chain = FilterChain::new(&[l, l], &syn, config, &[0.0, 0.0]).unwrap();
    let mut out = [0.0; 2];
    chain.step(&[1.4, -1.4], 0.01, &mut out);
    assert_safe(&chain, &out);
    assert_eq!(out, [0.25, 0.25]);
    assert_eq!(chain.counters().guard_corrections, 1);
}

#[test]
fn deterministic_bit_for_bit() {
    let l = lim(-1.0, 1.0, 2.0, 40.0);
    let syn = [Synergy::CoupledDistal {
        distal: 0,
        middle: 1,
    }];
    let mk = || {
        FilterChain::new(
            &[l, l, l],
            &syn,
            cfg(LowPass::CutoffHz(6.0), true),
            &[0.0; 3],
        )
        .unwrap()
    };
    let (mut a, mut b) = (mk(), mk());
    let (mut oa, mut ob) = ([0.0; 3], [0.0; 3]);
    for k in 0..500 {
        let x = [
            (k as f64 * 0.1).sin(),
            (k as f64 * 0.07).cos(),
            (k % 7) as f64 * 0.2 - 0.6,
        ];
        a.step(&x, 0.004, &mut oa);
        b.step(&x, 0.004, &mut ob);
        assert_eq!(oa.map(f64::to_bits), ob.map(f64::to_bits));
    }
}

#[test]
fn standalone_rate_limiter() {
    let rl = RateLimiter {
        max_velocity: 1.0,
        max_acceleration: 4.0,
    };
    let (mut y, mut v) = (0.0, 0.0);
    for _ in 0..1000 {
        let (y2, v2) = rl.step(y, v, 0.5, 0.01);
        assert!((v2 - v).abs() <= 0.04 + TOL && v2.abs() <= 1.0 && y2 <= 0.5 + TOL);
        (y, v) = (y2, v2);
    }
    assert!((y - 0.5).abs() < TOL && v.abs() < TOL);
}

#[test]
fn new_validates_everything() {
    let ok = lim(-1.0, 1.0, 1.0, 1.0);
    let c = FilterConfig::default();
    let e = |limits: &[JointLimits], syn: &[Synergy], c: FilterConfig, init: &[f64]| {
        FilterChain::new(limits, syn, c, init).unwrap_err()
    };
    assert_eq!(e(&[], &[], c, &[]), FilterError::JointCount(0));
    assert_eq!(
        e(&[ok; MAX_JOINTS + 1], &[], c, &[0.0; MAX_JOINTS + 1]),
        FilterError::JointCount(33)
    );
    for bad in [
        lim(f64::NAN, 1.0, 1.0, 1.0),
        lim(-1.0, f64::INFINITY, 1.0, 1.0),
        lim(1.0, 1.0, 1.0, 1.0),
        lim(1.0, -1.0, 1.0, 1.0),
        lim(-f64::MAX, f64::MAX, 1.0, 1.0),
        lim(-1.0, 1.0, 0.0, 1.0),
        lim(-1.0, 1.0, -1.0, 1.0),
        lim(-1.0, 1.0, f64::INFINITY, 1.0),
        lim(-1.0, 1.0, 1.0, 0.0),
        lim(-1.0, 1.0, 1.0, f64::NAN),
    ] {
        assert!(
            matches!(
                e(&[ok, bad], &[], c, &[0.0, 0.0]),
                FilterError::InvalidLimits { joint: 1, .. }
            ),
            "{bad:?}"
        );
    }
    let two = [ok, ok];
    let z = [0.0, 0.0];
    for syn in [
        vec![Synergy::CoupledDistal {
            distal: 0,
            middle: 2,
        }],
        vec![Synergy::CoupledDistal {
            distal: 1,
            middle: 1,
        }],
        vec![Synergy::Floor { joint: 2, min: 0.0 }],
        vec![Synergy::Floor {
            joint: 0,
            min: f64::NAN,
        }],
        vec![Synergy::Floor { joint: 0, min: 1.0 }],
    ] {
        assert!(
            matches!(
                e(&two, &syn, c, &z),
                FilterError::InvalidSynergy { index: 0, .. }
            ),
            "{syn:?}"
        );
    }
    let three = [ok, ok, ok];
    let overlap = [
        Synergy::CoupledDistal {
            distal: 0,
            middle: 1,
        },
        Synergy::CoupledDistal {
            distal: 1,
            middle: 2,
        },
    ];
    assert!(matches!(
        e(&three, &overlap, c, &[0.0; 3]),
        FilterError::InvalidSynergy { index: 1, .. }
    ));
    let infeasible = [
        Synergy::Floor { joint: 0, min: 0.6 },
        Synergy::CoupledDistal {
            distal: 0,
            middle: 1,
        },
    ];
    let low_middle = [ok, lim(-1.0, 0.5, 1.0, 1.0)];
    assert!(matches!(
        e(&low_middle, &infeasible, c, &z),
        FilterError::InvalidSynergy { index: 1, .. }
    ));
    for lp in [
        LowPass::Alpha(0.0),
        LowPass::Alpha(1.5),
        LowPass::Alpha(f64::NAN),
        LowPass::CutoffHz(0.0),
        LowPass::CutoffHz(f64::INFINITY),
    ] {
        let c = FilterConfig { low_pass: lp, ..c };
        assert!(matches!(
            e(&two, &[], c, &z),
            FilterError::InvalidLowPass(_)
        ));
    }
    for m in [-0.1, f64::NAN, f64::INFINITY] {
        let c = FilterConfig {
            reject_margin: m,
            ..c
        };
        assert!(matches!(
            e(&two, &[], c, &z),
            FilterError::InvalidRejectMargin(_)
        ));
    }
    assert_eq!(
        e(&two, &[], c, &[0.0]),
        FilterError::InitialLength {
            expected: 2,
            got: 1
        }
    );
    assert_eq!(
        e(&two, &[], c, &[0.0, f64::NAN]),
        FilterError::InitialNonFinite(1)
    );
    assert!(!FilterError::JointCount(0).to_string().is_empty());
    // initial is clamped
    let ch = FilterChain::new(&two, &[], c, &[5.0, -5.0]).unwrap();
    assert_eq!(ch.current(), &[1.0, -1.0]);
}

/// A first input far outside the limits (a crafted first packet, a broken
/// model's first output) is refused like any later one, and counted; it is
/// not clamped into a jump to the limit. A good input then starts the chain.
#[test]
fn a_first_input_far_outside_the_limits_is_refused_not_clamped() {
    let l = lim(-1.0, 1.0, 1.0, 10.0);
    let mut chain = FilterChain::new(&[l, l], &[], FilterConfig::default(), &[0.0, 0.0]).unwrap();
    let mut out = [9.0; 2];
    let s = chain.step_at(&[50.0, 0.0], 0.0, &mut out);
    assert_eq!(s.outcome, StepOutcome::Rejected(InputRejection::OutOfRange));
    assert_eq!(out, [0.0, 0.0], "the initial pose is held");
    assert_eq!(chain.counters().out_of_range, 1);
    let s = chain.step_at(&[0.5, 0.0], 0.01, &mut out);
    assert_eq!(s.outcome, StepOutcome::Accepted);
    assert_eq!(out, [0.5, 0.0], "the first good input starts the chain");
    // A non-finite first input: the initial pose, counted.
    let mut chain = FilterChain::new(&[l, l], &[], FilterConfig::default(), &[0.25, 0.0]).unwrap();
    let s = chain.step_at(&[f64::NAN, 0.0], 0.0, &mut out);
    assert_eq!(s.outcome, StepOutcome::Rejected(InputRejection::NonFinite));
    assert_eq!(out, [0.25, 0.0]);
    assert_eq!(chain.counters().non_finite, 1);
}
