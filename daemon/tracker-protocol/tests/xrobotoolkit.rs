//! XRoboToolkit-shaped JSON maps onto the protocol directly.

mod common;

use serde_json::json;
use teleopd_tracker_protocol::{JointRef, PacketError, Side, SourceId, parse_datagram};

fn parse(v: &serde_json::Value) -> Result<teleopd_tracker_protocol::TrackerPacket, PacketError> {
    parse_datagram(v.to_string().as_bytes())
}

#[test]
fn string_joints_parse() {
    let h = common::hand(0.1);
    let v = json!({
        "version": 1, "source": "pico", "sequence": 3, "timestamp_ns": 99,
        "hands": [{"side": "right", "active": true, "joints": common::xrt_joint_strings(&h)}]
    });
    let p = parse(&v).unwrap();
    assert_eq!(p.right.unwrap(), h);
    assert!(p.left.is_none());
    assert_eq!(p.source, SourceId::name("pico").unwrap());
}

#[test]
fn hand_joint_locations_objects_with_aliases() {
    // XRoboToolkit's own field names: isActive (int), HandJointLocations of
    // {"p","s","r"}, timeStampNs; its extra fields (count, scale) ignored.
    let h = common::hand(-0.1);
    let locations: Vec<_> = common::xrt_joint_strings(&h)
        .into_iter()
        .enumerate()
        .map(|(i, p)| json!({"p": p, "s": if i == 3 { 0x7 } else { 0xF }, "r": 0.01}))
        .collect();
    let v = json!({
        "version": 1, "source": 12, "sequence": 0, "timeStampNs": 1757412672621746176u64,
        "predictTime": 0, "Head": {"pose": "0,0,0,0,0,0,1"},
        "hands": [{"side": "left", "isActive": 1, "count": 26, "scale": 1.0,
                   "HandJointLocations": locations}]
    });
    let p = parse(&v).unwrap();
    assert_eq!(p.timestamp_ns, 1757412672621746176);
    assert_eq!(p.source, SourceId::Id(12));
    let left = p.left.unwrap();
    assert!(left.active);
    assert_eq!(left.joints, h.joints);
    assert_eq!(left.status, 0x7, "AND of per-joint status bits");
    assert_eq!(left.radii, Some([0.01; 26]));
    assert_eq!(left.wrist, h.joints[1]);
}

#[test]
fn isactive_zero_is_inactive_and_whitespace_in_strings_is_fine() {
    let mut joints = vec!["0, 0, 0, 0, 0, 0, 0".to_string(); 26];
    joints[0] = " 1.5E-01 ,+2,-3e0,0,0,0,0 ".into();
    let v = json!({"version":1,"source":"s","sequence":1,"timestamp_ns":1,
        "hands":[{"side":"right","isActive":0,"HandJointLocations":joints}]});
    let right = parse(&v).unwrap().right.unwrap();
    assert!(!right.active);
    assert_eq!(right.joints[0].position, [0.15, 2.0, -3.0]);
}

#[test]
fn nan_and_inf_strings_are_rejected() {
    // std::stod (XRoboToolkit's C++ side) and Rust both read "nan"/"inf".
    for bad in ["nan", "NaN", "inf", "-inf", "infinity", "1e39"] {
        let h = common::hand(0.0);
        let mut joints = common::xrt_joint_strings(&h);
        joints[7] = format!("0.1,{bad},0.3,0,0,0,1");
        let v = json!({"version":1,"source":"s","sequence":1,"timestamp_ns":1,
            "hands":[{"side":"left","active":true,"joints":joints}]});
        assert_eq!(
            parse(&v),
            Err(PacketError::NonFinite {
                hand: Side::Left,
                joint: JointRef::Joint(7)
            }),
            "{bad}"
        );
        // Also when the hand is inactive: values must always be finite.
        let v = json!({"version":1,"source":"s","sequence":1,"timestamp_ns":1,
            "hands":[{"side":"left","active":false,"joints":joints}]});
        assert!(
            matches!(parse(&v), Err(PacketError::NonFinite { .. })),
            "{bad}"
        );
    }
}

#[test]
fn python_style_nan_literal_is_invalid_json() {
    let h = common::hand(0.0);
    let mut joints: Vec<String> = h
        .joints
        .iter()
        .map(|j| format!("{:?}", j.to_array()))
        .collect();
    joints[2] = "[NaN,0,0,0,0,0,1]".into();
    let text = format!(
        r#"{{"version":1,"source":"s","sequence":1,"timestamp_ns":1,"hands":[{{"side":"left","active":true,"joints":[{}]}}]}}"#,
        joints.join(",")
    );
    assert!(matches!(
        parse_datagram(text.as_bytes()),
        Err(PacketError::Json { .. })
    ));
}

#[test]
fn unknown_fields_are_ignored_everywhere() {
    let h = common::hand(0.0);
    let joints: Vec<_> = h.joints.iter().map(|j| j.to_array()).collect();
    let v = json!({"version":1,"source":"s","sequence":1,"timestamp_ns":1,"future":{"x":[1,2]},
        "hands":[{"side":"left","active":true,"joints":joints,"confidence":0.9}]});
    assert_eq!(parse(&v).unwrap().left.unwrap(), h);
}
