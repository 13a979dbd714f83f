//! Palm detector outputs → palm detections (MediaPipe's
//! TensorsToDetections, weighted NMS and letterbox removal with the palm
//! model's options). Buffers are kept between frames: no allocation once built.

use crate::PalmDetection;
use crate::anchors::{ANCHORS, palm_anchors};
use crate::rect::iou;

/// Palm detector input side (pixels).
pub const PALM_INPUT: usize = 192;
/// Values per detector row: box (x, y, w, h) then 7 keypoints (x, y).
pub const PALM_COORDS: usize = 18;
/// Keypoints per palm: 0 is the wrist centre, 2 the middle finger's MCP;
/// the others are not documented by MediaPipe and unused here.
pub const PALM_KEYPOINTS: usize = 7;

/// Score logits are clipped to ±100 before the sigmoid (MediaPipe's
/// `score_clipping_thresh`), so a crafted model cannot make exp overflow.
const SCORE_CLIP: f32 = 100.0;
/// Detections overlapping the cluster's best by more than this IoU are
/// merged into it (MediaPipe's `min_suppression_threshold`).
const NMS_IOU: f64 = 0.3;

/// Decodes detector outputs; owns the anchors and the scratch lists.
pub struct PalmDecoder {
    anchors: Vec<[f64; 2]>,
    /// Candidates with their anchor index (the tie-break of the sort).
    candidates: Vec<(PalmDetection, usize)>,
    rest: Vec<(PalmDetection, usize)>,
}

impl Default for PalmDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl PalmDecoder {
    pub fn new() -> Self {
        Self {
            anchors: palm_anchors(PALM_INPUT),
            candidates: Vec::with_capacity(ANCHORS),
            rest: Vec::with_capacity(ANCHORS),
        }
    }

    /// Decodes `boxes` (ANCHORS × 18) and `logits` (ANCHORS) into at most
    /// `out.len()` palms in frame-normalised coordinates, best first, for a
    /// frame letterboxed with `pad` = (pad_x, pad_y) per side as fractions of
    /// the detector input. Returns how many were written. Rows with a
    /// non-finite value are ignored (a broken model gives no palm, not NaN).
    pub fn decode(
        &mut self,
        boxes: &[f32],
        logits: &[f32],
        min_score: f32,
        pad: [f64; 2],
        out: &mut [PalmDetection],
    ) -> usize {
        debug_assert_eq!(boxes.len(), ANCHORS * PALM_COORDS);
        debug_assert_eq!(logits.len(), ANCHORS);
        self.candidates.clear();
        let scale = PALM_INPUT as f64;
        for (i, (row, &logit)) in boxes.chunks_exact(PALM_COORDS).zip(logits).enumerate() {
            let score = 1.0 / (1.0 + (-logit.clamp(-SCORE_CLIP, SCORE_CLIP)).exp());
            if score.is_nan() || score < min_score || row.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let a = self.anchors[i];
            let r = |k: usize| f64::from(row[k]) / scale;
            let (cx, cy, w, h) = (r(0) + a[0], r(1) + a[1], r(2), r(3));
            let mut keypoints = [[0.0; 2]; PALM_KEYPOINTS];
            for (k, kp) in keypoints.iter_mut().enumerate() {
                *kp = [r(4 + 2 * k) + a[0], r(5 + 2 * k) + a[1]];
            }
            let palm = PalmDetection {
                score,
                bbox: [cx - w / 2.0, cy - h / 2.0, w, h],
                keypoints,
            };
            self.candidates.push((palm, i));
        }
        // Best first; equal scores keep the anchor order (a total, stable order).
        self.candidates
            .sort_unstable_by(|a, b| b.0.score.total_cmp(&a.0.score).then(a.1.cmp(&b.1)));
        let n = self.weighted_nms(out);
        let sx = 1.0 - 2.0 * pad[0];
        let sy = 1.0 - 2.0 * pad[1];
        for d in &mut out[..n] {
            d.bbox = [
                (d.bbox[0] - pad[0]) / sx,
                (d.bbox[1] - pad[1]) / sy,
                d.bbox[2] / sx,
                d.bbox[3] / sy,
            ];
            for kp in &mut d.keypoints {
                *kp = [(kp[0] - pad[0]) / sx, (kp[1] - pad[1]) / sy];
            }
        }
        n
    }

    /// MediaPipe's WEIGHTED non-maximum suppression over the sorted
    /// candidates: each cluster (everything overlapping its best by more
    /// than [`NMS_IOU`]) becomes one detection whose box corners and
    /// keypoints are the score-weighted means and whose score is the best's.
    fn weighted_nms(&mut self, out: &mut [PalmDetection]) -> usize {
        let mut n = 0;
        while n < out.len() && !self.candidates.is_empty() {
            let top = self.candidates[0].0;
            let mut weight = 0.0;
            let mut corners = [0.0; 4];
            let mut keypoints = [[0.0; 2]; PALM_KEYPOINTS];
            self.rest.clear();
            for c in &self.candidates {
                let d = &c.0;
                if iou(&d.bbox, &top.bbox) > NMS_IOU {
                    let s = f64::from(d.score);
                    weight += s;
                    let b = d.bbox;
                    for (acc, v) in corners
                        .iter_mut()
                        .zip([b[0], b[1], b[0] + b[2], b[1] + b[3]])
                    {
                        *acc += s * v;
                    }
                    for (k, kp) in keypoints.iter_mut().zip(&d.keypoints) {
                        k[0] += s * kp[0];
                        k[1] += s * kp[1];
                    }
                } else {
                    self.rest.push(*c);
                }
            }
            if weight > 0.0 {
                let c = corners.map(|v| v / weight);
                out[n] = PalmDetection {
                    score: top.score,
                    bbox: [c[0], c[1], c[2] - c[0], c[3] - c[1]],
                    keypoints: keypoints.map(|k| [k[0] / weight, k[1] / weight]),
                };
                n += 1;
            }
            if self.rest.len() == self.candidates.len() {
                // The best overlaps nothing, not even itself (an empty box): drop it.
                self.rest.remove(0);
            }
            std::mem::swap(&mut self.candidates, &mut self.rest);
        }
        n
    }
}
