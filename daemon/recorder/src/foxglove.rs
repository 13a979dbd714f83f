//! Extra channels for Foxglove: frame transforms, a 3-D scene of the hand
//! landmarks, and `sensor_msgs/msg/JointState` (CDR) for the hand states.
//!
//! Frames: a [`WristPose`] becomes the transform `robot` → `<side>_wrist`; a
//! [`HandLandmarks`] becomes `tracker` → `<side>_hand` (its wrist pose in the
//! source frame) plus a `foxglove.SceneUpdate` drawn in `<side>_hand` (the
//! canonical wrist frame the points are in): one sphere per landmark and a
//! line list for the bones. Timestamps are the header's `capture_time_ns`
//! (CLOCK_MONOTONIC).

use serde_json::{Value, json};
use teleopd_ipc_schemas::{HandLandmarks, HandState, WristPose, side};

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

/// MediaPipe hand connections (landmark index pairs).
pub const BONES: [(usize, usize); 21] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 4),
    (0, 5),
    (5, 6),
    (6, 7),
    (7, 8),
    (5, 9),
    (9, 10),
    (10, 11),
    (11, 12),
    (9, 13),
    (13, 14),
    (14, 15),
    (15, 16),
    (13, 17),
    (0, 17),
    (17, 18),
    (18, 19),
    (19, 20),
];

/// `right` or `left`.
pub fn side_name(s: u8) -> &'static str {
    if s == side::LEFT { "left" } else { "right" }
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// Non-finite numbers are not JSON; Foxglove gets 0 for them.
fn num(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

fn xyz(p: &[f64; 3]) -> Value {
    json!({"x": num(p[0]), "y": num(p[1]), "z": num(p[2])})
}

fn quat(q: &[f64; 4]) -> Value {
    json!({"x": num(q[0]), "y": num(q[1]), "z": num(q[2]), "w": num(q[3])})
}

fn transforms(parent: &str, child: &str, ns: u64, t: &[f64; 3], r: &[f64; 4]) -> Vec<u8> {
    let v = json!({"transforms": [{
        "timestamp": stamp(ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": xyz(t),
        "rotation": quat(r),
    }]});
    serde_json::to_vec(&v).expect("JSON value serialises")
}

/// `robot` → `<side>_wrist`.
pub fn wrist_transform(w: &WristPose) -> Vec<u8> {
    transforms(
        "robot",
        &format!("{}_wrist", side_name(w.side)),
        w.header.capture_time_ns,
        &w.position,
        &w.orientation,
    )
}

/// `tracker` → `<side>_hand`.
pub fn landmarks_transform(l: &HandLandmarks) -> Vec<u8> {
    transforms(
        "tracker",
        &format!("{}_hand", side_name(l.side)),
        l.header.capture_time_ns,
        &l.wrist_position,
        &l.wrist_orientation,
    )
}

/// Spheres (8 mm) at the landmarks and a line list for the bones, in `<side>_hand`.
/// A "hand lost" message (`valid == 0`) deletes the entity instead.
pub fn landmarks_scene(l: &HandLandmarks) -> Vec<u8> {
    let side = side_name(l.side);
    let id = format!("{side}_hand");
    let ts = stamp(l.header.capture_time_ns);
    let v = if l.valid == 0 {
        json!({"deletions": [{"timestamp": ts, "type": 0, "id": id}], "entities": []})
    } else {
        let identity = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
        let color = if l.side == side::LEFT {
            json!({"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0})
        } else {
            json!({"r": 1.0, "g": 0.4, "b": 0.2, "a": 1.0})
        };
        let spheres: Vec<Value> = l
            .points
            .iter()
            .map(|p| {
                json!({"pose": {"position": xyz(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                       "size": {"x": 0.008, "y": 0.008, "z": 0.008}, "color": color})
            })
            .collect();
        let points: Vec<Value> = BONES
            .iter()
            .flat_map(|&(a, b)| [xyz(&l.points[a]), xyz(&l.points[b])])
            .collect();
        json!({"deletions": [], "entities": [{
            "timestamp": ts, "frame_id": id, "id": id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": true, "metadata": [],
            "arrows": [], "cubes": [], "spheres": spheres, "cylinders": [],
            "lines": [{"type": 2, "pose": identity, "thickness": 0.003, "scale_invariant": false,
                       "points": points, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                       "colors": [], "indices": []}],
            "triangles": [], "texts": [], "models": []}]})
    };
    serde_json::to_vec(&v).expect("JSON value serialises")
}

/// Little-endian CDR (XCDR1, as ROS 2 writes it): alignment is relative to the
/// byte after the 4-byte encapsulation header.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Self {
        Self(vec![0x00, 0x01, 0x00, 0x00])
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
/// (`joint_<i>` past its end); stamp = capture time (CLOCK_MONOTONIC).
pub fn joint_state_cdr(s: &HandState, names: &[String]) -> Vec<u8> {
    let n = (s.count as usize).min(s.position.len());
    let ns = s.header.capture_time_ns;
    let mut c = Cdr::new();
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
    c.f64s(&s.effort[..n]);
    c.0
}
