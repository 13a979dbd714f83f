//! The hand drawn on a frame (for `teleopd landmarks --overlay`): the
//! skeleton, the landmarks and the crop, into packed RGB8 rows in place.
//! Pure drawing, clipped to the frame: points off the image draw nothing.

use crate::{LANDMARKS, PixelRect};

/// MediaPipe's hand connections (the one list, in `teleopd-landmarks`).
pub use teleopd_landmarks::HAND_CONNECTIONS as CONNECTIONS;

/// An RGB8 image to draw on.
pub struct Canvas<'a> {
    pub pixels: &'a mut [u8],
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

impl Canvas<'_> {
    fn dot(&mut self, x: i64, y: i64, radius: i64, color: [u8; 3]) {
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                if dx * dx + dy * dy > radius * radius {
                    continue;
                }
                let (px, py) = (x + dx, y + dy);
                if px < 0 || py < 0 || px >= self.width as i64 || py >= self.height as i64 {
                    continue;
                }
                let i = py as usize * self.stride + 3 * px as usize;
                self.pixels[i..i + 3].copy_from_slice(&color);
            }
        }
    }

    /// A line `thickness` pixels wide (a dot stepped along it).
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], thickness: i64, color: [u8; 3]) {
        if !(a.iter().chain(&b).all(|v| v.is_finite())) {
            return;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        // Bounded: a crafted coordinate cannot make this loop for ever.
        let steps = len.ceil().clamp(1.0, 20_000.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let x = a[0] + (b[0] - a[0]) * t;
            let y = a[1] + (b[1] - a[1]) * t;
            self.dot(x.round() as i64, y.round() as i64, thickness / 2, color);
        }
    }

    /// A hand: `points` in pixels (x, y), skeleton in `color`, joints white.
    pub fn hand(&mut self, points: &[[f64; 3]; LANDMARKS], color: [u8; 3]) {
        let scale = (self.width.max(self.height) / 400).max(1) as i64;
        for (a, b) in CONNECTIONS {
            self.line(
                [points[a][0], points[a][1]],
                [points[b][0], points[b][1]],
                2 * scale,
                color,
            );
        }
        for p in points {
            if p[0].is_finite() && p[1].is_finite() {
                self.dot(
                    p[0].round() as i64,
                    p[1].round() as i64,
                    2 * scale,
                    [255, 255, 255],
                );
            }
        }
    }

    /// The outline of a rotated rectangle.
    pub fn rect(&mut self, r: &PixelRect, color: [u8; 3]) {
        let corners = corners(r);
        for i in 0..4 {
            self.line(corners[i], corners[(i + 1) % 4], 1, color);
        }
    }
}

/// A rotated rectangle's corners, clockwise on screen from the top left.
pub fn corners(r: &PixelRect) -> [[f64; 2]; 4] {
    let (s, c) = r.rotation.sin_cos();
    let (hw, hh) = (r.w / 2.0, r.h / 2.0);
    [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
        .map(|(x, y)| [r.cx + c * x - s * y, r.cy + s * x + c * y])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connections_join_every_landmark() {
        let mut seen = [false; LANDMARKS];
        for (a, b) in CONNECTIONS {
            seen[a] = true;
            seen[b] = true;
        }
        assert!(seen.iter().all(|s| *s));
    }

    #[test]
    fn a_line_is_drawn_and_clipped() {
        let mut px = vec![0u8; 10 * 10 * 3];
        let mut c = Canvas {
            pixels: &mut px,
            width: 10,
            height: 10,
            stride: 30,
        };
        c.line([-5.0, 5.0], [20.0, 5.0], 1, [9, 8, 7]);
        c.line([f64::NAN, 0.0], [1.0, 1.0], 1, [1, 1, 1]);
        c.line([0.0, 0.0], [1e300, 1e300], 1, [1, 1, 1]);
        for x in 0..10 {
            assert_eq!(&px[5 * 30 + 3 * x..5 * 30 + 3 * x + 3], &[9, 8, 7]);
        }
        assert_eq!(&px[4 * 30..4 * 30 + 3], &[0, 0, 0]);
    }

    #[test]
    fn corners_of_a_turned_square() {
        let r = PixelRect {
            cx: 10.0,
            cy: 10.0,
            w: 4.0,
            h: 4.0,
            rotation: std::f64::consts::FRAC_PI_2,
        };
        let k = corners(&r);
        // Turned 90° clockwise on screen: the top-left corner goes to the top right.
        assert!(
            (k[0][0] - 12.0).abs() < 1e-12 && (k[0][1] - 8.0).abs() < 1e-12,
            "{k:?}"
        );
    }
}
