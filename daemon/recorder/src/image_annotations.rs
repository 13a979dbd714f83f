//! The hand drawn on a camera's video: a frame's [`HandImageLandmarks`] as
//! one `foxglove.ImageAnnotations` (JSON), which Foxglove's Image panel
//! draws over the frame whose `timestamp` it carries.
//!
//! Per hand: the 21 MediaPipe connections as a LINE_LIST, the 21 landmarks
//! as POINTS, the (rotated) crop the landmark model saw as a LINE_LOOP of its
//! four corners, and a label with the side and the hand presence. A frame
//! without a hand (`valid = 0`) gives an empty ImageAnnotations, so the
//! drawing of the last hand is cleared.
//!
//! The stamp is the frame's capture time on the file's clock, the same
//! number the frame's CompressedImage / RawImage `timestamp` holds: Foxglove
//! pairs annotations with images by it.

use std::io::Write as _;

use teleopd_ipc_schemas::{HandImageLandmarks, side};

use crate::foxglove::{BONES, side_name, stamp};
use crate::json_text::JsonText;

/// The MCAP schema name.
pub const IMAGE_ANNOTATIONS_SCHEMA_NAME: &str = "foxglove.ImageAnnotations";

/// `foxglove.ImageAnnotations`, JSON Schema (the subset of Foxglove's schema
/// used here: its field names and types).
pub const IMAGE_ANNOTATIONS_SCHEMA: &str = r#"{"title":"foxglove.ImageAnnotations","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"circles":{"type":"array","items":{"type":"object"}},"points":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"type":{"type":"integer","description":"0 UNKNOWN, 1 POINTS, 2 LINE_LOOP, 3 LINE_STRIP, 4 LINE_LIST"},"points":{"type":"array","items":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}}},"outline_color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}},"outline_colors":{"type":"array"},"fill_color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}},"thickness":{"type":"number"}}}},"texts":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}},"text":{"type":"string"},"font_size":{"type":"number"},"text_color":{"type":"object"},"background_color":{"type":"object"}}}}}}"#;

/// Foxglove's `PointsAnnotationType` values.
pub mod points_type {
    pub const POINTS: u8 = 1;
    pub const LINE_LOOP: u8 = 2;
    pub const LINE_LIST: u8 = 4;
}

/// The most hands one frame's annotations hold: one per side (the landmark
/// stage keeps the surer hand when two claim the same side).
pub const MAX_FRAME_HANDS: usize = 2;

// Colours as in the 3-D scene (`foxglove::landmarks_scene`): right orange,
// left blue; the crop in the hand's colour, half transparent.
const RIGHT: &str = r#"{"r":1.0,"g":0.4,"b":0.2,"a":1.0}"#;
const LEFT: &str = r#"{"r":0.2,"g":0.6,"b":1.0,"a":1.0}"#;
const RIGHT_CROP: &str = r#"{"r":1.0,"g":0.4,"b":0.2,"a":0.5}"#;
const LEFT_CROP: &str = r#"{"r":0.2,"g":0.6,"b":1.0,"a":0.5}"#;
const WHITE: &str = r#"{"r":1.0,"g":1.0,"b":1.0,"a":1.0}"#;
const LABEL_BACKGROUND: &str = r#"{"r":0.0,"g":0.0,"b":0.0,"a":0.6}"#;
const NO_FILL: &str = r#"{"r":0.0,"g":0.0,"b":0.0,"a":0.0}"#;

/// Line and point sizes are image pixels (Foxglove scales them with the
/// image): given for a 640-pixel frame, MediaPipe's reference size and a
/// common webcam width, and scaled with the frame's larger side, so the
/// drawing covers the same share of the picture at any resolution.
const REFERENCE_SIDE_PX: f64 = 640.0;
const BONE_PX: f64 = 2.0;
const POINT_PX: f64 = 5.0;
const CROP_PX: f64 = 1.5;
const FONT_PX: f64 = 14.0;

/// A rotated rectangle's corners (`crop`: centre x, y, width, height in
/// pixels, rotation in radians, image axes with y down), clockwise on screen
/// from the top left of the unrotated rectangle — the rotation the landmark
/// model's crop was cut with (`teleopd_hand_landmarker::overlay::corners`).
pub fn crop_corners(crop: &[f64; 5]) -> [[f64; 2]; 4] {
    let [cx, cy, w, h, rotation] = *crop;
    let (s, c) = rotation.sin_cos();
    let (hw, hh) = (w / 2.0, h / 2.0);
    [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
        .map(|(x, y)| [cx + c * x - s * y, cy + s * x + c * y])
}

/// Collects the messages of one camera frame (they arrive together: hand
/// 0 .. `hand_count` − 1 of one `frame_sequence`) so the frame gets one
/// ImageAnnotations with every hand: Foxglove shows the newest annotation
/// message for an image, so one message per hand would show only the last.
#[derive(Debug, Clone, Default)]
pub struct FrameHands {
    hands: [HandImageLandmarks; MAX_FRAME_HANDS],
    len: usize,
}

impl FrameHands {
    /// Take `m`; `draw` gets every frame that is complete now, oldest first:
    /// an earlier frame left incomplete (a message of it lost) when `m` is
    /// of another frame, then `m`'s frame once its last hand is in. A
    /// `valid = 0` message is a frame of its own (no hand).
    pub fn push<E>(
        &mut self,
        m: &HandImageLandmarks,
        mut draw: impl FnMut(&[HandImageLandmarks]) -> Result<(), E>,
    ) -> Result<(), E> {
        if self.len > 0 && !self.same_frame(m) {
            self.flush(&mut draw)?;
        }
        if m.valid == 0 {
            return draw(std::slice::from_ref(m));
        }
        if self.len == MAX_FRAME_HANDS {
            // More hands than a frame has: a crafted count; drawn as they come.
            self.flush(&mut draw)?;
        }
        self.hands[self.len] = *m;
        self.len += 1;
        if u32::from(m.hand_index) + 1 >= m.hand_count || self.len == MAX_FRAME_HANDS {
            self.flush(&mut draw)?;
        }
        Ok(())
    }

    /// Draw what is waiting (a frame whose last hand never came).
    pub fn flush<E>(
        &mut self,
        mut draw: impl FnMut(&[HandImageLandmarks]) -> Result<(), E>,
    ) -> Result<(), E> {
        if self.len == 0 {
            return Ok(());
        }
        let n = std::mem::take(&mut self.len);
        draw(&self.hands[..n])
    }

    fn same_frame(&self, m: &HandImageLandmarks) -> bool {
        let first = &self.hands[0];
        let last = &self.hands[self.len - 1];
        m.valid != 0
            && m.header.source_id == first.header.source_id
            && m.frame_sequence == first.frame_sequence
            && m.header.capture_time_ns == first.header.capture_time_ns
            && m.hand_index > last.hand_index
    }
}

/// Non-finite numbers are not JSON; Foxglove gets 0 for them.
fn finite(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

fn point(w: &mut JsonText<'_>, x: f64, y: f64) {
    w.begin_object();
    w.key("x");
    w.value(&finite(x));
    w.key("y");
    w.value(&finite(y));
    w.end_object();
}

/// One PointsAnnotation of `points` (x, y).
fn points_annotation(
    w: &mut JsonText<'_>,
    stamp_ns: u64,
    kind: u8,
    points: impl Iterator<Item = [f64; 2]>,
    color: &str,
    thickness: f64,
) {
    w.begin_object();
    w.key("timestamp");
    stamp(w, stamp_ns);
    w.key("type");
    w.value(&kind);
    w.key("points");
    w.begin_array();
    for [x, y] in points {
        point(w, x, y);
    }
    w.end_array();
    w.key("outline_color");
    w.raw(color);
    w.key("outline_colors");
    w.raw("[]");
    w.key("fill_color");
    w.raw(NO_FILL);
    w.key("thickness");
    w.value(&thickness);
    w.end_object();
}

/// The ImageAnnotations of one frame's `hands` (its valid ones; none: an
/// empty one) at `stamp_ns` (the frame's capture time on the file's clock),
/// as JSON into `out` (cleared first).
pub fn image_annotations(hands: &[HandImageLandmarks], stamp_ns: u64, out: &mut Vec<u8>) {
    let mut w = JsonText::new(out);
    let valid = || hands.iter().filter(|h| h.valid != 0);
    w.begin_object();
    w.key("timestamp");
    stamp(&mut w, stamp_ns);
    w.key("circles");
    w.raw("[]");
    w.key("points");
    w.begin_array();
    for h in valid() {
        let scale = f64::from(h.width.max(h.height)).max(1.0) / REFERENCE_SIDE_PX;
        let left = h.side == side::LEFT;
        let xy = |i: usize| [h.points[i][0], h.points[i][1]];
        let bones = BONES.iter().flat_map(|&(a, b)| [xy(a), xy(b)]);
        let color = if left { LEFT } else { RIGHT };
        points_annotation(
            &mut w,
            stamp_ns,
            points_type::LINE_LIST,
            bones,
            color,
            BONE_PX * scale,
        );
        let joints = (0..h.points.len()).map(xy);
        points_annotation(
            &mut w,
            stamp_ns,
            points_type::POINTS,
            joints,
            WHITE,
            POINT_PX * scale,
        );
        let crop = crop_corners(&h.crop).into_iter();
        let crop_color = if left { LEFT_CROP } else { RIGHT_CROP };
        points_annotation(
            &mut w,
            stamp_ns,
            points_type::LINE_LOOP,
            crop,
            crop_color,
            CROP_PX * scale,
        );
    }
    w.end_array();
    w.key("texts");
    w.begin_array();
    for h in valid() {
        let scale = f64::from(h.width.max(h.height)).max(1.0) / REFERENCE_SIDE_PX;
        let font = FONT_PX * scale;
        // Above the crop's highest corner, at its leftmost x; inside the
        // image (the position is the text's bottom left).
        let corners = crop_corners(&h.crop);
        let x = corners
            .iter()
            .map(|c| finite(c[0]))
            .fold(f64::INFINITY, f64::min);
        let y = corners
            .iter()
            .map(|c| finite(c[1]))
            .fold(f64::INFINITY, f64::min);
        let x = x.clamp(0.0, f64::from(h.width).max(0.0));
        let y = (y - font * 0.3).clamp(font, f64::from(h.height).max(font));
        let mut label = [0u8; 48];
        let n = {
            let mut cursor = std::io::Cursor::new(&mut label[..]);
            let presence = if h.presence.is_finite() {
                h.presence
            } else {
                0.0
            };
            let how = if h.detected != 0 { " palm" } else { "" };
            // Fits: "right 0.00 palm" at most, whatever the presence value.
            let _ = write!(
                cursor,
                "{} {:.2}{how}",
                side_name(h.side),
                presence.clamp(0.0, 1.0)
            );
            cursor.position() as usize
        };
        let text = std::str::from_utf8(&label[..n]).unwrap_or("hand");
        w.begin_object();
        w.key("timestamp");
        stamp(&mut w, stamp_ns);
        w.key("position");
        point(&mut w, x, y);
        w.key("text");
        w.value(text);
        w.key("font_size");
        w.value(&font);
        w.key("text_color");
        w.raw(WHITE);
        w.key("background_color");
        w.raw(LABEL_BACKGROUND);
        w.end_object();
    }
    w.end_array();
    w.end_object();
}

#[cfg(test)]
mod tests {
    use serde_json::Value;
    use teleopd_ipc_schemas::LANDMARKS;

    use super::*;

    fn hand(side: u8, index: u8, count: u32, frame: u64) -> HandImageLandmarks {
        let mut h = HandImageLandmarks {
            side,
            valid: 1,
            hand_index: index,
            hand_count: count,
            frame_sequence: frame,
            frame_index: frame,
            width: 1280,
            height: 720,
            presence: 0.93,
            handedness: 0.99,
            crop: [640.0, 360.0, 200.0, 100.0, std::f64::consts::FRAC_PI_2],
            ..HandImageLandmarks::default()
        };
        h.header.capture_time_ns = 1_000_000 * (frame + 1);
        h.header.sequence = frame * 2 + u64::from(index);
        for (i, p) in h.points.iter_mut().enumerate() {
            *p = [100.0 + i as f64, 200.0 + 2.0 * i as f64, -(i as f64)];
        }
        h
    }

    fn parse(out: &[u8]) -> Value {
        serde_json::from_slice(out).expect("valid JSON")
    }

    fn xy(v: &Value) -> [f64; 2] {
        [v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap()]
    }

    #[test]
    fn a_hand_is_its_skeleton_points_crop_and_label() {
        let h = hand(side::RIGHT, 0, 1, 7);
        let mut out = Vec::new();
        image_annotations(&[h], 1_234_000_000_567, &mut out);
        let doc = parse(&out);
        assert_eq!(doc["timestamp"]["sec"], 1_234);
        assert_eq!(doc["timestamp"]["nsec"], 567);
        let p = doc["points"].as_array().unwrap();
        assert_eq!(p.len(), 3);
        // Skeleton: a LINE_LIST of 2 points per connection, 21 connections.
        assert_eq!(p[0]["type"], 4);
        let bones = p[0]["points"].as_array().unwrap();
        assert_eq!(bones.len(), 2 * 21);
        assert_eq!(BONES.len(), 21);
        for (k, &(a, b)) in BONES.iter().enumerate() {
            assert_eq!(xy(&bones[2 * k]), [h.points[a][0], h.points[a][1]]);
            assert_eq!(xy(&bones[2 * k + 1]), [h.points[b][0], h.points[b][1]]);
        }
        // MediaPipe's connections: the palm 5-9-13-17 and 0-17 among them.
        for pair in [(5, 9), (9, 13), (13, 17), (0, 17), (0, 1), (19, 20)] {
            assert!(BONES.contains(&pair), "{pair:?}");
        }
        // The landmarks, every one.
        assert_eq!(p[1]["type"], 1);
        assert_eq!(p[1]["points"].as_array().unwrap().len(), LANDMARKS);
        // The crop: a closed loop of its 4 corners.
        assert_eq!(p[2]["type"], 2);
        assert_eq!(p[2]["points"].as_array().unwrap().len(), 4);
        for a in p {
            assert_eq!(a["timestamp"], doc["timestamp"]);
            assert!(a["thickness"].as_f64().unwrap() > 0.0);
        }
        // The right hand's colour.
        assert_eq!(p[0]["outline_color"]["r"], 1.0);
        let t = doc["texts"].as_array().unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!(t[0]["text"], "right 0.93");
        let [x, y] = xy(&t[0]["position"]);
        assert!((0.0..=1280.0).contains(&x) && (0.0..=720.0).contains(&y));
        assert_eq!(doc["circles"], serde_json::json!([]));
    }

    #[test]
    fn a_rotated_crop_has_its_corners_turned() {
        // 200 × 100 centred at (640, 360), turned a quarter turn (y down:
        // clockwise on screen): it stands 100 wide and 200 tall.
        let c = crop_corners(&[640.0, 360.0, 200.0, 100.0, std::f64::consts::FRAC_PI_2]);
        let expected = [
            [690.0, 260.0],
            [690.0, 460.0],
            [590.0, 460.0],
            [590.0, 260.0],
        ];
        for (got, want) in c.iter().zip(expected) {
            assert!(
                (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
                "{c:?}"
            );
        }
        // Unrotated: the axis-aligned box, clockwise from the top left.
        let c = crop_corners(&[10.0, 20.0, 4.0, 6.0, 0.0]);
        assert_eq!(c, [[8.0, 17.0], [12.0, 17.0], [12.0, 23.0], [8.0, 23.0]]);
        // 30°: every corner at the half diagonal from the centre, the first
        // edge along the rotation.
        let a = 30f64.to_radians();
        let c = crop_corners(&[0.0, 0.0, 2.0, 2.0, a]);
        for p in c {
            assert!((p[0].hypot(p[1]) - 2f64.sqrt()).abs() < 1e-12);
        }
        let edge = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
        assert!((edge[1].atan2(edge[0]) - a).abs() < 1e-12);
        // And the annotation carries exactly these corners.
        let h = hand(side::LEFT, 0, 1, 0);
        let mut out = Vec::new();
        image_annotations(&[h], 0, &mut out);
        let doc = parse(&out);
        let loop_points: Vec<[f64; 2]> = doc["points"][2]["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(xy)
            .collect();
        assert_eq!(loop_points, crop_corners(&h.crop).to_vec());
        // The left hand's colour differs from the right's.
        assert_eq!(doc["points"][0]["outline_color"]["b"], 1.0);
        assert_eq!(doc["texts"][0]["text"], "left 0.93");
    }

    #[test]
    fn no_hand_is_an_empty_drawing() {
        let mut none = hand(side::RIGHT, 0, 0, 3);
        none.valid = 0;
        let mut out = Vec::new();
        image_annotations(&[none], 5_000_000_001, &mut out);
        let doc = parse(&out);
        assert_eq!(
            doc,
            serde_json::json!({"timestamp": {"sec": 5, "nsec": 1}, "circles": [], "points": [], "texts": []})
        );
    }

    #[test]
    fn non_finite_numbers_become_zero_and_labels_fit() {
        let mut h = hand(side::RIGHT, 0, 1, 0);
        h.points[4] = [f64::NAN, f64::INFINITY, 0.0];
        h.crop = [f64::NAN; 5];
        h.presence = f32::NAN;
        h.detected = 1;
        let mut out = Vec::new();
        image_annotations(&[h], 0, &mut out);
        let doc = parse(&out);
        assert_eq!(doc["texts"][0]["text"], "right 0.00 palm");
        for p in doc["points"][2]["points"].as_array().unwrap() {
            assert_eq!(xy(p), [0.0, 0.0]);
        }
        h.presence = 1e30;
        image_annotations(&[h], 0, &mut out);
        assert_eq!(parse(&out)["texts"][0]["text"], "right 1.00 palm");
    }

    fn group(messages: &[HandImageLandmarks]) -> (Vec<Vec<(u64, u8)>>, FrameHands) {
        let mut frames = Vec::new();
        let mut g = FrameHands::default();
        for m in messages {
            g.push(m, |hands| {
                frames.push(hands.iter().map(|h| (h.frame_sequence, h.side)).collect());
                Ok::<_, ()>(())
            })
            .unwrap();
        }
        (frames, g)
    }

    #[test]
    fn a_frames_hands_are_drawn_together() {
        let mut none = hand(side::RIGHT, 0, 0, 2);
        none.valid = 0;
        let (frames, mut g) = group(&[
            hand(side::RIGHT, 0, 2, 0),
            hand(side::LEFT, 1, 2, 0),
            hand(side::RIGHT, 0, 1, 1),
            none,
            // Frame 3's second hand was lost: drawn alone when frame 4 comes.
            hand(side::RIGHT, 0, 2, 3),
            hand(side::LEFT, 0, 2, 4),
        ]);
        assert_eq!(
            frames,
            vec![
                vec![(0, side::RIGHT), (0, side::LEFT)],
                vec![(1, side::RIGHT)],
                vec![(2, side::RIGHT)],
                vec![(3, side::RIGHT)],
            ]
        );
        // Frame 4 waits for its second hand; a flush draws what came.
        let mut rest = Vec::new();
        g.flush(|h| {
            rest.push(h.len());
            Ok::<_, ()>(())
        })
        .unwrap();
        assert_eq!(rest, [1]);
        // A crafted count beyond two hands never holds more than two.
        let (frames, _) = group(&[
            hand(side::RIGHT, 0, 9, 5),
            hand(side::LEFT, 1, 9, 5),
            hand(side::LEFT, 2, 9, 5),
        ]);
        assert_eq!(frames, vec![vec![(5, side::RIGHT), (5, side::LEFT)]]);
    }
}
