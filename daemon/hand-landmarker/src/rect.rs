//! Rotated regions of interest, normalised to the frame, and the three ways
//! MediaPipe makes one: from a palm detection, from the previous frame's
//! landmarks (tracking), and the scale / shift / square step both end with.

use std::f64::consts::PI;

use crate::{LANDMARKS, PalmDetection};

/// A rotated rectangle in frame-normalised coordinates: centre and size as
/// fractions of the frame's width and height, rotation in radians (image
/// axes, y down, so a positive angle turns clockwise on screen).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NormRect {
    pub cx: f64,
    pub cy: f64,
    pub w: f64,
    pub h: f64,
    pub rotation: f64,
}

impl NormRect {
    /// The axis-aligned box (xmin, ymin, w, h) the rotation is ignored for:
    /// MediaPipe associates ROIs by this box's overlap.
    pub fn aligned_box(&self) -> [f64; 4] {
        [
            self.cx - self.w / 2.0,
            self.cy - self.h / 2.0,
            self.w,
            self.h,
        ]
    }

    pub fn is_finite(&self) -> bool {
        [self.cx, self.cy, self.w, self.h, self.rotation]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// Wraps an angle into [−π, π).
pub fn normalize_radians(a: f64) -> f64 {
    a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor()
}

/// Intersection over union of two (xmin, ymin, w, h) boxes; 0 when either is empty.
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let x0 = a[0].max(b[0]);
    let y0 = a[1].max(b[1]);
    let x1 = (a[0] + a[2]).min(b[0] + b[2]);
    let y1 = (a[1] + a[3]).min(b[1] + b[3]);
    let inter = (x1 - x0).max(0.0) * (y1 - y0).max(0.0);
    let union = a[2] * a[3] + b[2] * b[3] - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The angle that turns the direction `from → to` (normalised points, scaled
/// by the frame size so the angle is a true one in pixels) to point up:
/// MediaPipe's `target_angle: 90` rotation.
fn upright_rotation(from: [f64; 2], to: [f64; 2], width: f64, height: f64) -> f64 {
    let dx = (to[0] - from[0]) * width;
    let dy = (to[1] - from[1]) * height;
    normalize_radians(PI / 2.0 - (-dy).atan2(dx))
}

/// MediaPipe's RectTransformation with `square_long`: shift along the
/// rect's own (rotated) axes by fractions of its size, then make it a square
/// of the long side (in pixels) times `scale`.
pub fn transform(
    mut r: NormRect,
    width: f64,
    height: f64,
    scale: f64,
    shift_x: f64,
    shift_y: f64,
) -> NormRect {
    if r.rotation == 0.0 {
        r.cx += r.w * shift_x;
        r.cy += r.h * shift_y;
    } else {
        let (s, c) = r.rotation.sin_cos();
        r.cx += (width * r.w * shift_x * c - height * r.h * shift_y * s) / width;
        r.cy += (width * r.w * shift_x * s + height * r.h * shift_y * c) / height;
    }
    let long = (r.w * width).max(r.h * height);
    r.w = long / width * scale;
    r.h = long / height * scale;
    r
}

/// Palm detection → hand ROI (MediaPipe's PalmDetectionDetectionToRoi):
/// upright from the wrist keypoint (0) to the middle finger's MCP (2), the
/// box grown 2.6× and moved half its height towards the fingers, so the
/// crop holds the whole hand, not just the palm the detector saw.
pub fn palm_to_rect(palm: &PalmDetection, width: f64, height: f64) -> NormRect {
    let b = palm.bbox;
    let rotation = upright_rotation(palm.keypoints[0], palm.keypoints[2], width, height);
    let r = NormRect {
        cx: b[0] + b[2] / 2.0,
        cy: b[1] + b[3] / 2.0,
        w: b[2],
        h: b[3],
        rotation,
    };
    transform(r, width, height, 2.6, 0.0, -0.5)
}

/// The 12 landmarks MediaPipe's tracker builds the next ROI from: wrist,
/// thumb base, and each finger's MCP and PIP (fingertips move the most, so
/// they are left out).
const TRACKING_SUBSET: [usize; 12] = [0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18];

/// Landmarks (frame-normalised x, y) → the next frame's ROI (MediaPipe's
/// HandLandmarkLandmarksToRoi): upright from the wrist to the middle of the
/// MCPs, the rotated bounding box of the subset, doubled and moved a tenth
/// towards the fingers.
pub fn landmarks_to_rect(points: &[[f64; 3]; LANDMARKS], width: f64, height: f64) -> NormRect {
    let p = |i: usize| points[TRACKING_SUBSET[i]];
    let wrist = [p(0)[0], p(0)[1]];
    // ((index MCP + ring MCP) / 2 + middle MCP) / 2
    let mid = |k: usize| ((p(4)[k] + p(8)[k]) / 2.0 + p(6)[k]) / 2.0;
    let rotation = upright_rotation(wrist, [mid(0), mid(1)], width, height);
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for i in TRACKING_SUBSET {
        xmin = xmin.min(points[i][0]);
        xmax = xmax.max(points[i][0]);
        ymin = ymin.min(points[i][1]);
        ymax = ymax.max(points[i][1]);
    }
    let acx = (xmin + xmax) / 2.0;
    let acy = (ymin + ymax) / 2.0;
    let (rs, rc) = (-rotation).sin_cos();
    let (mut pxmin, mut pxmax, mut pymin, mut pymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for i in TRACKING_SUBSET {
        let ox = (points[i][0] - acx) * width;
        let oy = (points[i][1] - acy) * height;
        let px = ox * rc - oy * rs;
        let py = ox * rs + oy * rc;
        pxmin = pxmin.min(px);
        pxmax = pxmax.max(px);
        pymin = pymin.min(py);
        pymax = pymax.max(py);
    }
    let pcx = (pxmin + pxmax) / 2.0;
    let pcy = (pymin + pymax) / 2.0;
    let (s, c) = rotation.sin_cos();
    let cx = pcx * c - pcy * s + width * acx;
    let cy = pcx * s + pcy * c + height * acy;
    let r = NormRect {
        cx: cx / width,
        cy: cy / height,
        w: (pxmax - pxmin) / width,
        h: (pymax - pymin) / height,
        rotation,
    };
    transform(r, width, height, 2.0, 0.0, -0.1)
}
