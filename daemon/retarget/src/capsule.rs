//! Closest points between two segments (capsule axes), for the self-collision penalty.

use glam::DVec3;

/// Closest points (on [p1,q1], on [p2,q2]) between two segments; robust to degenerate ones.
pub(crate) fn closest_points(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (DVec3, DVec3) {
    const EPS: f64 = 1e-15;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.dot(d1);
    let e = d2.dot(d2);
    let f = d2.dot(r);
    let (s, t);
    if a <= EPS && e <= EPS {
        return (p1, p2);
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let s0 = if denom > EPS {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    (p1 + d1 * s, p2 + d2 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over a fine grid of both parameters.
    fn brute(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            let a = p1.lerp(q1, i as f64 / n as f64);
            for j in 0..=n {
                best = best.min((a - p2.lerp(q2, j as f64 / n as f64)).length());
            }
        }
        best
    }

    #[test]
    fn matches_brute_force() {
        let cases = [
            (
                DVec3::ZERO,
                DVec3::X,
                DVec3::new(0.5, 1.0, -1.0),
                DVec3::new(0.5, 1.0, 1.0),
            ),
            (
                DVec3::ZERO,
                DVec3::X,
                DVec3::new(2.0, 0.0, 1.0),
                DVec3::new(3.0, 0.0, 2.0),
            ),
            (
                DVec3::ZERO,
                DVec3::X,
                DVec3::new(0.0, 1.0, 0.0),
                DVec3::new(1.0, 1.0, 0.0),
            ),
            (
                DVec3::ZERO,
                DVec3::ZERO,
                DVec3::new(0.3, 1.0, 0.0),
                DVec3::new(1.0, -1.0, 0.0),
            ),
            (
                DVec3::new(0.1, 0.2, 0.3),
                DVec3::new(-0.4, 0.9, 0.1),
                DVec3::new(0.0, 0.5, 0.5),
                DVec3::new(0.2, 0.1, -0.7),
            ),
        ];
        for (p1, q1, p2, q2) in cases {
            let (a, b) = closest_points(p1, q1, p2, q2);
            let d = (a - b).length();
            assert!((d - brute(p1, q1, p2, q2)).abs() < 2e-3, "{d}");
            assert!(d <= brute(p1, q1, p2, q2) + 1e-12);
        }
    }
}
