//! Extra channels for Foxglove: frame transforms, a 3-D scene of the hand
//! landmarks, and `sensor_msgs/msg/JointState` (CDR) for the hand states.
//!
//! Frames: a [`WristPose`] becomes the transform `robot` → `<side>_wrist`; a
//! [`HandLandmarks`] becomes `tracker` → `<side>_hand` (its wrist pose in the
//! source frame) plus a `foxglove.SceneUpdate` drawn in `<side>_hand` (the
//! canonical wrist frame the points are in): one sphere per landmark and a
//! line list for the bones. Timestamps are the header's `capture_time_ns` on
//! the file's clock (Unix epoch: the caller passes the converted stamp, see
//! [`crate::TimeBase`]).

use teleopd_ipc_schemas::{HandLandmarks, HandState, WristPose, side};

use crate::json_text::JsonText;

/// `foxglove.FrameTransforms`, JSON Schema (the field names of Foxglove's schema).
pub const FRAME_TRANSFORMS_SCHEMA: &str = r#"{"title":"foxglove.FrameTransforms","type":"object","properties":{"transforms":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"rotation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}}"#;

/// `foxglove.SceneUpdate`, JSON Schema (the subset of Foxglove's schema used here;
/// every SceneEntity array is present, unused ones empty).
pub const SCENE_UPDATE_SCHEMA: &str = r#"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"type":{"type":"integer","description":"0 MATCHING_ID, 1 ALL"},"id":{"type":"string"}}}},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"arrows":{"type":"array"},"cubes":{"type":"array"},"spheres":{"type":"array","items":{"type":"object","properties":{"pose":{"type":"object"},"size":{"type":"object"},"color":{"type":"object"}}}},"cylinders":{"type":"array"},"lines":{"type":"array","items":{"type":"object","properties":{"type":{"type":"integer"},"pose":{"type":"object"},"thickness":{"type":"number"},"scale_invariant":{"type":"boolean"},"points":{"type":"array"},"color":{"type":"object"},"colors":{"type":"array"},"indices":{"type":"array"}}}},"triangles":{"type":"array"},"texts":{"type":"array"},"models":{"type":"array"}}}}}}"#;

/// `sensor_msgs/msg/JointState`, ros2msg schema text with its dependencies.
pub const JOINT_STATE_MSG: &str = "std_msgs/Header header\n\
string[] name\n\
float64[] position\n\
float64[] velocity\n\
float64[] effort\n\
================================================================================\n\
MSG: std_msgs/Header\n\
builtin_interfaces/Time stamp\n\
string frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\n\
int32 sec\n\
uint32 nanosec\n";

/// MediaPipe hand connections (landmark index pairs): the one list.
pub const BONES: [(usize, usize); 21] = teleopd_landmarks::HAND_CONNECTIONS;

/// `right` or `left`.
pub fn side_name(s: u8) -> &'static str {
    if s == side::LEFT { "left" } else { "right" }
}

/// A Foxglove `Time` (`{"sec", "nsec"}`) of `ns`.
pub(crate) fn stamp(w: &mut JsonText<'_>, ns: u64) {
    w.begin_object();
    w.key("sec");
    w.value(&(ns / 1_000_000_000));
    w.key("nsec");
    w.value(&(ns % 1_000_000_000));
    w.end_object();
}

/// Non-finite numbers are not JSON; Foxglove gets 0 for them.
fn num(w: &mut JsonText<'_>, k: &str, x: f64) {
    w.key(k);
    w.value(&if x.is_finite() { x } else { 0.0 });
}

fn xyz(w: &mut JsonText<'_>, p: &[f64; 3]) {
    w.begin_object();
    num(w, "x", p[0]);
    num(w, "y", p[1]);
    num(w, "z", p[2]);
    w.end_object();
}

fn quat(w: &mut JsonText<'_>, q: &[f64; 4]) {
    w.begin_object();
    num(w, "x", q[0]);
    num(w, "y", q[1]);
    num(w, "z", q[2]);
    num(w, "w", q[3]);
    w.end_object();
}

fn transforms(
    out: &mut Vec<u8>,
    parent: &str,
    (side, child): (&str, &str),
    ns: u64,
    t: &[f64; 3],
    r: &[f64; 4],
) {
    let mut w = JsonText::new(out);
    w.begin_object();
    w.key("transforms");
    w.begin_array();
    w.begin_object();
    w.key("timestamp");
    stamp(&mut w, ns);
    w.key("parent_frame_id");
    w.value(parent);
    w.key("child_frame_id");
    w.raw(&format!("\"{side}_{child}\""));
    w.key("translation");
    xyz(&mut w, t);
    w.key("rotation");
    quat(&mut w, r);
    w.end_object();
    w.end_array();
    w.end_object();
}

/// `robot` → `<side>_wrist` at `stamp_ns`, as `foxglove.FrameTransforms`
/// JSON into `out`.
pub fn wrist_transform(wp: &WristPose, stamp_ns: u64, out: &mut Vec<u8>) {
    let child = (side_name(wp.side), "wrist");
    let t = stamp_ns;
    transforms(out, "robot", child, t, &wp.position, &wp.orientation);
}

/// `tracker` → `<side>_hand` at `stamp_ns`, as `foxglove.FrameTransforms`
/// JSON into `out`.
pub fn landmarks_transform(l: &HandLandmarks, stamp_ns: u64, out: &mut Vec<u8>) {
    let child = (side_name(l.side), "hand");
    let t = stamp_ns;
    transforms(
        out,
        "tracker",
        child,
        t,
        &l.wrist_position,
        &l.wrist_orientation,
    );
}

const IDENTITY_POSE: &str =
    r#"{"position":{"x":0.0,"y":0.0,"z":0.0},"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}"#;
const SPHERE_SIZE: &str = r#"{"x":0.008,"y":0.008,"z":0.008}"#;
const RIGHT_COLOR: &str = r#"{"r":1.0,"g":0.4,"b":0.2,"a":1.0}"#;
const LEFT_COLOR: &str = r#"{"r":0.2,"g":0.6,"b":1.0,"a":1.0}"#;
const BONE_COLOR: &str = r#"{"r":1.0,"g":1.0,"b":1.0,"a":1.0}"#;
/// [`BONES`] as the flat index list of a LINE_LIST.
const BONE_INDICES: &str = "[0,1,1,2,2,3,3,4,0,5,5,6,6,7,7,8,5,9,9,10,10,11,11,12,9,13,13,14,14,15,15,16,13,17,0,17,17,18,18,19,19,20]";

/// Spheres (8 mm) at the landmarks and a line list for the bones, in
/// `<side>_hand` at `stamp_ns`, as `foxglove.SceneUpdate` JSON into `out`. A
/// "hand lost" message (`valid == 0`) deletes the entity instead.
pub fn landmarks_scene(l: &HandLandmarks, stamp_ns: u64, out: &mut Vec<u8>) {
    let id = if l.side == side::LEFT {
        "\"left_hand\""
    } else {
        "\"right_hand\""
    };
    let ts = stamp_ns;
    let mut w = JsonText::new(out);
    w.begin_object();
    w.key("deletions");
    w.begin_array();
    if l.valid == 0 {
        w.begin_object();
        w.key("timestamp");
        stamp(&mut w, ts);
        w.key("type");
        w.value(&0);
        w.key("id");
        w.raw(id);
        w.end_object();
        w.end_array();
        w.key("entities");
        w.raw("[]");
        w.end_object();
        return;
    }
    w.end_array();
    w.key("entities");
    w.begin_array();
    w.begin_object();
    w.key("timestamp");
    stamp(&mut w, ts);
    w.key("frame_id");
    w.raw(id);
    w.key("id");
    w.raw(id);
    w.key("lifetime");
    w.raw(r#"{"sec":0,"nsec":0}"#);
    w.key("frame_locked");
    w.raw("true");
    for empty in ["metadata", "arrows", "cubes"] {
        w.key(empty);
        w.raw("[]");
    }
    let color = if l.side == side::LEFT {
        LEFT_COLOR
    } else {
        RIGHT_COLOR
    };
    w.key("spheres");
    w.begin_array();
    for p in &l.points {
        w.begin_object();
        w.key("pose");
        w.begin_object();
        w.key("position");
        xyz(&mut w, p);
        w.key("orientation");
        w.raw(r#"{"x":0.0,"y":0.0,"z":0.0,"w":1.0}"#);
        w.end_object();
        w.key("size");
        w.raw(SPHERE_SIZE);
        w.key("color");
        w.raw(color);
        w.end_object();
    }
    w.end_array();
    w.key("cylinders");
    w.raw("[]");
    w.key("lines");
    w.begin_array();
    w.begin_object();
    w.key("type");
    w.value(&2);
    w.key("pose");
    w.raw(IDENTITY_POSE);
    w.key("thickness");
    w.value(&0.003);
    w.key("scale_invariant");
    w.raw("false");
    // Each landmark once, the bones as index pairs into them: a third of the
    // numbers of one point pair per bone.
    w.key("points");
    w.begin_array();
    for p in &l.points {
        xyz(&mut w, p);
    }
    w.end_array();
    w.key("color");
    w.raw(BONE_COLOR);
    w.key("colors");
    w.raw("[]");
    w.key("indices");
    w.raw(BONE_INDICES);
    w.end_object();
    w.end_array();
    for empty in ["triangles", "texts", "models"] {
        w.key(empty);
        w.raw("[]");
    }
    w.end_object();
    w.end_array();
    w.end_object();
}

/// Little-endian CDR (XCDR1, as ROS 2 writes it): alignment is relative to the
/// byte after the 4-byte encapsulation header.
struct Cdr<'a>(&'a mut Vec<u8>);

impl<'a> Cdr<'a> {
    fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self(out)
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }
}

/// `sensor_msgs/msg/JointState` in CDR: `count` joints, named from `names`
/// (`joint_<i>` past its end), stamp `stamp_ns` (the capture time on the
/// file's clock), efforts times `effort_scale` (to N or N·m, see
/// [`crate::ServiceSpec::effort_scale`]); into `out`.
pub fn joint_state_cdr(
    s: &HandState,
    names: &[String],
    stamp_ns: u64,
    effort_scale: f64,
    out: &mut Vec<u8>,
) {
    let n = (s.count as usize).min(s.position.len());
    let ns = stamp_ns;
    let mut c = Cdr::new(out);
    c.i32((ns / 1_000_000_000).min(i32::MAX as u64) as i32);
    c.u32((ns % 1_000_000_000) as u32);
    c.string(s.hand_spec.as_str());
    c.u32(n as u32);
    for i in 0..n {
        match names.get(i) {
            Some(name) => c.string(name),
            None => c.string(&format!("joint_{i}")),
        }
    }
    c.f64s(&s.position[..n]);
    c.f64s(&s.velocity[..n]);
    c.u32(n as u32);
    for &e in &s.effort[..n] {
        c.f64(e * effort_scale);
    }
}

/// `std_msgs/msg/String`, ros2msg schema text.
pub const STRING_MSG: &str = "string data\n";

/// `std_msgs/msg/String` in CDR (a URDF for `/robot_description`), into `out`.
pub fn string_cdr(text: &str, out: &mut Vec<u8>) {
    let mut c = Cdr::new(out);
    c.string(text);
}

#[cfg(test)]
mod tests {
    use serde_json::{Value, json};

    use super::*;
    use crate::Message;

    /// The documents as a `serde_json::Value` tree (how they were first built).
    fn stamp_v(ns: u64) -> Value {
        json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
    }
    fn xyz_v(p: &[f64; 3]) -> Value {
        let n = |x: f64| if x.is_finite() { x } else { 0.0 };
        json!({"x": n(p[0]), "y": n(p[1]), "z": n(p[2])})
    }

    fn landmarks(valid: u8, left: bool) -> HandLandmarks {
        let mut l = HandLandmarks::zeroed();
        l.header.capture_time_ns = 12_345_678_901;
        l.valid = valid;
        l.side = if left { side::LEFT } else { side::RIGHT };
        for (i, p) in l.points.iter_mut().enumerate() {
            *p = [0.01 * i as f64, -0.003 * i as f64, 1.0 / (i + 1) as f64];
        }
        l.points[3][1] = f64::NAN;
        l.wrist_position = [0.1, f64::INFINITY, -0.3];
        l.wrist_orientation = [0.0, 0.0, 0.38268343236, 0.92387953251];
        l
    }

    #[test]
    fn scene_matches_the_value_tree() {
        for left in [false, true] {
            let l = landmarks(1, left);
            let id = format!("{}_hand", side_name(l.side));
            let color = if left {
                json!({"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0})
            } else {
                json!({"r": 1.0, "g": 0.4, "b": 0.2, "a": 1.0})
            };
            let spheres: Vec<Value> = l.points.iter().map(|p| json!({
                "pose": {"position": xyz_v(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                "size": {"x": 0.008, "y": 0.008, "z": 0.008}, "color": color})).collect();
            let points: Vec<Value> = l.points.iter().map(xyz_v).collect();
            let indices: Vec<usize> = BONES.iter().flat_map(|&(a, b)| [a, b]).collect();
            let expected = json!({"deletions": [], "entities": [{
                "timestamp": stamp_v(l.header.capture_time_ns), "frame_id": id, "id": id,
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": true, "metadata": [],
                "arrows": [], "cubes": [], "spheres": spheres, "cylinders": [],
                "lines": [{"type": 2,
                    "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                    "thickness": 0.003, "scale_invariant": false, "points": points,
                    "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "colors": [], "indices": indices}],
                "triangles": [], "texts": [], "models": []}]});
            let mut out = Vec::new();
            landmarks_scene(&l, l.header.capture_time_ns, &mut out);
            let got: Value = serde_json::from_slice(&out).unwrap();
            assert_eq!(got, expected);
        }
        let l = landmarks(0, false);
        let mut out = Vec::new();
        landmarks_scene(&l, l.header.capture_time_ns, &mut out);
        let got: Value = serde_json::from_slice(&out).unwrap();
        let expected = json!({"deletions": [{"timestamp": stamp_v(l.header.capture_time_ns),
            "type": 0, "id": "right_hand"}], "entities": []});
        assert_eq!(got, expected);
    }

    #[test]
    fn transforms_match_the_value_tree() {
        let l = landmarks(1, true);
        let mut out = Vec::new();
        landmarks_transform(&l, l.header.capture_time_ns, &mut out);
        let got: Value = serde_json::from_slice(&out).unwrap();
        let q = l.wrist_orientation;
        let expected = json!({"transforms": [{
            "timestamp": stamp_v(l.header.capture_time_ns),
            "parent_frame_id": "tracker", "child_frame_id": "left_hand",
            "translation": xyz_v(&l.wrist_position),
            "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}]});
        assert_eq!(got, expected);

        let mut w = WristPose::zeroed();
        w.position = [1.0, 2.0, 3.0];
        w.orientation = [0.0, 0.0, 0.0, 1.0];
        wrist_transform(&w, 5_000_000_001, &mut out);
        let got: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(got["transforms"][0]["child_frame_id"], "right_wrist");
        assert_eq!(
            got["transforms"][0]["timestamp"],
            json!({"sec": 5, "nsec": 1})
        );
        assert_eq!(got["transforms"][0]["parent_frame_id"], "robot");
        assert_eq!(
            got["transforms"][0]["translation"],
            json!({"x": 1.0, "y": 2.0, "z": 3.0})
        );
    }
}
