//! Scalar stages, usable on their own: the low-pass and the second-order
//! rate limiter.

use crate::config::LowPass;

/// `x` clamped to `[lo, hi]` (`lo <= hi`). Never panics; a NaN `x` gives `lo`.
#[inline]
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    x.max(lo).min(hi)
}

impl LowPass {
    /// The smoothing factor `a` used for a step of `dt` seconds (1 when off).
    #[inline]
    pub fn alpha(&self, dt: f64) -> f64 {
        match *self {
            LowPass::Off => 1.0,
            LowPass::Alpha(a) => a,
            // 1 - exp(-x) without cancellation for small x.
            LowPass::CutoffHz(fc) => -(-std::f64::consts::TAU * fc * dt).exp_m1(),
        }
    }

    /// One step: `y + a (x - y)`, exactly `x` when `a >= 1`.
    #[inline]
    pub fn apply(&self, y: f64, x: f64, dt: f64) -> f64 {
        let a = self.alpha(dt);
        if a >= 1.0 { x } else { y + a * (x - y) }
    }
}

/// Largest speed (>= 0) from which a discrete-time command, decelerating by at
/// most `max_acceleration * dt` per step, can stop within `distance`.
///
/// With `h = a·dt`, moving at `m·h` this step and at `(m-1)·h, (m-2)·h, …`
/// afterwards covers `D(m) = h·dt·(n+1)·(m - n/2)` with `n = ⌊m⌋` (exact, piecewise
/// linear). This returns `h·D⁻¹(distance)`. For `distance <= h·dt` it equals
/// `distance / dt` (land in one step); for large distances it tends to the
/// continuous `sqrt(2·a·distance)` from below, which is used when `dt` is so
/// small that the discrete form under/overflows.
pub fn braking_speed(distance: f64, max_acceleration: f64, dt: f64) -> f64 {
    if distance.is_nan() || distance <= 0.0 {
        return 0.0;
    }
    let h = max_acceleration * dt;
    let hd = h * dt;
    let e = distance / hd;
    if hd.is_nan() || hd <= 0.0 || !e.is_finite() {
        return (2.0 * max_acceleration * distance).sqrt();
    }
    // n = largest integer with n(n+1)/2 <= e; fix rounding of the closed form.
    let mut n = (((1.0 + 8.0 * e).sqrt() - 1.0) * 0.5).floor();
    if (n + 1.0) * (n + 2.0) * 0.5 <= e {
        n += 1.0;
    }
    if n >= 1.0 && n * (n + 1.0) * 0.5 > e {
        n -= 1.0;
    }
    h * (e / (n + 1.0) + 0.5 * n)
}

/// Second-order rate limiter for one joint.
///
/// Per step with target `x`, position `y` and previous commanded velocity `v₀`:
///
/// ```text
/// e   = x - y
/// v_d = sign(e) · min(|e|/dt, max_velocity, braking_speed(|e|, max_acceleration, dt))
/// v   = clamp(v_d, v₀ - a·dt, v₀ + a·dt)     // acceleration
/// v   = clamp(v,  -max_velocity, max_velocity) // only binds if |v₀| > max_velocity
/// y' = y + v·dt                              // = x exactly when v = e/dt
/// ```
///
/// So `|v| <= max_velocity` and, when `|v₀| <= max_velocity`,
/// `|v - v₀| <= max_acceleration·dt`, exactly (up to one rounding). With a
/// constant target it converges without overshoot (the braking bound is the
/// exact discrete one), landing on the target exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimiter {
    /// rad/s, `> 0`.
    pub max_velocity: f64,
    /// rad/s², `> 0`.
    pub max_acceleration: f64,
}

impl RateLimiter {
    /// One step; returns `(new position, new velocity)`. `dt > 0`.
    #[inline]
    pub fn step(&self, y: f64, v_prev: f64, target: f64, dt: f64) -> (f64, f64) {
        let e = target - y;
        let dist = e.abs();
        let reach =
            (dist / dt)
                .min(self.max_velocity)
                .min(braking_speed(dist, self.max_acceleration, dt));
        let v_d = if e < 0.0 { -reach } else { reach };
        let h = self.max_acceleration * dt;
        let v = clamp(v_d, v_prev - h, v_prev + h);
        let v = clamp(v, -self.max_velocity, self.max_velocity);
        if v == v_d && reach == dist / dt {
            // Landing step: land on the target exactly, not one rounding off.
            (target, v)
        } else {
            (y + v * dt, v)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance covered by moving at `v` now and braking at `h` per step after.
    fn brake_distance(v: f64, h: f64, dt: f64) -> f64 {
        let mut d = 0.0;
        let mut s = v;
        while s > 0.0 {
            d += s * dt;
            s -= h;
        }
        d
    }

    #[test]
    fn braking_speed_is_the_exact_discrete_bound() {
        let (a, dt) = (7.0, 0.01);
        let h = a * dt;
        for i in 1..2000 {
            let dist = i as f64 * 1.37e-4;
            let v = braking_speed(dist, a, dt);
            let d = brake_distance(v, h, dt);
            assert!((d - dist).abs() <= 1e-12, "dist {dist} v {v} covered {d}");
            // and a hair faster would overshoot
            assert!(brake_distance(v * (1.0 + 1e-6) + 1e-9, h, dt) > dist);
            assert!(v <= (2.0 * a * dist).sqrt() + 1e-12);
        }
        assert_eq!(braking_speed(0.0, a, dt), 0.0);
        assert_eq!(braking_speed(-1.0, a, dt), 0.0);
        assert_eq!(braking_speed(f64::NAN, a, dt), 0.0);
        assert!((braking_speed(1e-5, a, dt) - 1e-5 / dt).abs() < 1e-15);
    }

    #[test]
    fn braking_speed_extremes_are_not_nan() {
        for &d in &[1e-300, 1e-3, 1.0, 1e300, f64::MAX] {
            for &a in &[1e-300, 1.0, 1e300, f64::MAX] {
                for &dt in &[5e-324, 1e-200, 1e-6, 1.0] {
                    let v = braking_speed(d, a, dt);
                    assert!(!v.is_nan() && v >= 0.0, "{d} {a} {dt} -> {v}");
                }
            }
        }
    }

    #[test]
    fn low_pass_alpha() {
        assert_eq!(LowPass::Off.alpha(0.01), 1.0);
        assert_eq!(LowPass::Off.apply(3.0, 5.0, 0.01), 5.0);
        assert_eq!(LowPass::Alpha(0.25).apply(0.0, 4.0, 123.0), 1.0);
        let a = LowPass::CutoffHz(2.0).alpha(0.01);
        assert!((a - (1.0 - (-std::f64::consts::TAU * 0.02f64).exp())).abs() < 1e-15);
        assert_eq!(LowPass::CutoffHz(f64::MAX).alpha(1.0), 1.0);
    }
}
