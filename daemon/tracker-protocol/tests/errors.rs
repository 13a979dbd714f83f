//! Every rejection path yields its specific error.

mod common;

use serde_json::{Value, json};
use teleopd_tracker_protocol::{
    BINARY_HEADER_LEN, JointRef, MAX_DATAGRAM, PacketError, Side, SourceId, SourceName,
    encode_binary, encode_json, parse_binary, parse_datagram, parse_json,
};

const H0: usize = BINARY_HEADER_LEN; // first hand block (left)
const JOINTS: usize = 40; // joints offset within a hand block

fn binary() -> Vec<u8> {
    encode_binary(&common::two_hands())
}

fn json_value() -> Value {
    serde_json::from_str(&encode_json(&common::two_hands())).unwrap()
}

fn parse_value(v: &Value) -> Result<teleopd_tracker_protocol::TrackerPacket, PacketError> {
    parse_datagram(v.to_string().as_bytes())
}

fn put_f32(b: &mut [u8], at: usize, v: f32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn empty_and_oversized() {
    assert_eq!(parse_datagram(&[]), Err(PacketError::Empty));
    assert_eq!(parse_json(&[]), Err(PacketError::Empty));
    assert_eq!(parse_binary(&[]), Err(PacketError::Empty));
    let big = vec![b' '; MAX_DATAGRAM + 1];
    let too_large = Err(PacketError::TooLarge {
        len: MAX_DATAGRAM + 1,
        max: MAX_DATAGRAM,
    });
    assert_eq!(parse_datagram(&big), too_large);
    assert_eq!(parse_json(&big), too_large);
    assert_eq!(parse_binary(&big), too_large);
    // A valid JSON packet padded past the limit is rejected unparsed.
    let mut text = encode_json(&common::two_hands());
    text.push_str(&" ".repeat(MAX_DATAGRAM + 1 - text.len()));
    assert!(matches!(
        parse_datagram(text.as_bytes()),
        Err(PacketError::TooLarge { .. })
    ));
    text.truncate(MAX_DATAGRAM);
    assert!(
        parse_datagram(text.as_bytes()).is_ok(),
        "exactly MAX_DATAGRAM is fine"
    );
}

#[test]
fn truncated_binary_at_every_length() {
    let full = binary();
    for len in 1..full.len() {
        let needed = if len < BINARY_HEADER_LEN {
            BINARY_HEADER_LEN
        } else {
            full.len()
        };
        assert_eq!(
            parse_datagram(&full[..len]),
            Err(PacketError::Truncated { needed, got: len }),
            "prefix of {len} bytes"
        );
    }
    assert!(parse_datagram(&full).is_ok());
}

#[test]
fn truncated_json_at_every_length() {
    let full = encode_json(&common::two_hands());
    for len in 0..full.len() {
        let err = parse_datagram(&full.as_bytes()[..len]).unwrap_err();
        let expected = match len {
            0 => matches!(err, PacketError::Empty),
            _ => matches!(err, PacketError::Json { .. }),
        };
        assert!(expected, "prefix of {len} bytes: {err:?}");
    }
}

#[test]
fn trailing_bytes_and_bad_magic() {
    let mut b = binary();
    b.push(0);
    assert_eq!(
        parse_datagram(&b),
        Err(PacketError::TrailingBytes { extra: 1 })
    );
    assert_eq!(
        parse_datagram(b"GARBAGE!"),
        Err(PacketError::BadMagic { found: *b"GARB" })
    );
    assert_eq!(
        parse_datagram(b"X"),
        Err(PacketError::BadMagic {
            found: [b'X', 0, 0, 0]
        })
    );
    assert_eq!(
        parse_datagram(b" \n "),
        Err(PacketError::BadMagic { found: *b" \n \0" })
    );
    assert!(matches!(
        parse_datagram(b"[1,2]"),
        Err(PacketError::BadMagic { .. })
    ));
}

#[test]
fn unsupported_version() {
    let mut b = binary();
    b[4] = 2;
    assert_eq!(
        parse_datagram(&b),
        Err(PacketError::UnsupportedVersion { version: 2 })
    );
    assert_eq!(
        parse_datagram(&b[..5]),
        Err(PacketError::UnsupportedVersion { version: 2 }),
        "version is checked before the header length"
    );
    let mut v = json_value();
    v["version"] = json!(2);
    assert_eq!(
        parse_value(&v),
        Err(PacketError::UnsupportedVersion { version: 2 })
    );
    // A future schema missing v1 fields still reports the version.
    let v = json!({"version": 7, "frames": []});
    assert_eq!(
        parse_value(&v),
        Err(PacketError::UnsupportedVersion { version: 7 })
    );
}

#[test]
fn reserved_flags() {
    let mut b = binary();
    b[5] |= 0x80;
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadFlags { what: "header", .. })
    ));
    let mut b = binary();
    b[H0 + 1] |= 0x04;
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadFlags { what: "hand", .. })
    ));
}

#[test]
fn json_errors() {
    for text in ["{", "{abc}", "{\"version\":1}", "{}"] {
        assert!(
            matches!(
                parse_datagram(text.as_bytes()),
                Err(PacketError::Json { .. })
            ),
            "{text}"
        );
    }
    for field in ["version", "source", "sequence", "timestamp_ns", "hands"] {
        let mut v = json_value();
        v.as_object_mut().unwrap().remove(field);
        let err = parse_value(&v).unwrap_err();
        assert!(
            matches!(&err, PacketError::Json { msg } if msg.contains(field)),
            "missing {field}: {err}"
        );
    }
    for field in ["side", "active"] {
        let mut v = json_value();
        v["hands"][0].as_object_mut().unwrap().remove(field);
        assert!(
            matches!(parse_value(&v), Err(PacketError::Json { .. })),
            "missing {field}"
        );
    }
    let mut v = json_value();
    v["sequence"] = json!("42");
    assert!(matches!(parse_value(&v), Err(PacketError::Json { .. })));
    let mut v = json_value();
    v["hands"][0]["joints"][0] = json!(["a", 0, 0, 0, 0, 0, 1]);
    assert!(matches!(parse_value(&v), Err(PacketError::Json { .. })));
    let mut v = json_value();
    v["timestamp_ns"] = json!(-1);
    assert!(matches!(parse_value(&v), Err(PacketError::Json { .. })));
}

#[test]
fn source_errors() {
    let mut v = json_value();
    v["source"] = json!("x".repeat(33));
    assert_eq!(parse_value(&v), Err(PacketError::SourceTooLong { len: 33 }));
    assert_eq!(
        SourceName::new(&"é".repeat(17)),
        Err(PacketError::SourceTooLong { len: 34 })
    );
    for bad in [json!(""), json!(4_294_967_296u64), json!(-1)] {
        let mut v = json_value();
        v["source"] = bad.clone();
        assert!(
            matches!(parse_value(&v), Err(PacketError::BadSource { .. })),
            "{bad}"
        );
    }
    let mut b = binary();
    b[7] = 33;
    assert_eq!(
        parse_datagram(&b),
        Err(PacketError::SourceTooLong { len: 33 })
    );
    let mut b = binary();
    b[32] = 0xFF;
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadSource { .. })
    ));
    let mut b = binary();
    b[7] = 0;
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadSource { .. })
    ));
    assert!(SourceId::name("").is_err());
}

#[test]
fn hand_count_and_side_errors() {
    let mut v = json_value();
    let extra = v["hands"][0].clone();
    v["hands"].as_array_mut().unwrap().push(extra);
    assert_eq!(parse_value(&v), Err(PacketError::TooManyHands { got: 3 }));
    let mut b = binary();
    b[6] = 3;
    assert_eq!(
        parse_datagram(&b),
        Err(PacketError::TooManyHands { got: 3 })
    );

    let mut v = json_value();
    v["hands"][1]["side"] = json!("left");
    assert_eq!(
        parse_value(&v),
        Err(PacketError::DuplicateHand { side: Side::Left })
    );
    let mut b = binary();
    b[H0 + 872] = 0;
    assert_eq!(
        parse_datagram(&b),
        Err(PacketError::DuplicateHand { side: Side::Left })
    );

    let mut v = json_value();
    v["hands"][0]["side"] = json!("middle");
    assert_eq!(
        parse_value(&v),
        Err(PacketError::BadSide {
            found: "middle".into()
        })
    );
    let mut b = binary();
    b[H0] = 2;
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadSide { .. })
    ));
}

#[test]
fn joint_shape_errors() {
    let mut v = json_value();
    v["hands"][0].as_object_mut().unwrap().remove("joints");
    assert_eq!(
        parse_value(&v),
        Err(PacketError::MissingJoints { hand: Side::Left })
    );
    v["hands"][0]["active"] = json!(false);
    assert!(
        parse_value(&v).unwrap().left.is_some(),
        "inactive hand may omit joints"
    );

    for n in [0usize, 25, 27, 100] {
        let mut v = json_value();
        let joints = v["hands"][1]["joints"].as_array_mut().unwrap();
        let first = joints[0].clone();
        joints.resize(n, first);
        assert_eq!(
            parse_value(&v),
            Err(PacketError::WrongJointCount {
                hand: Side::Right,
                got: n
            })
        );
    }

    let mut v = json_value();
    v["hands"][0]["joints"][4] = json!([0, 0, 0, 0, 0, 1]);
    assert_eq!(
        parse_value(&v),
        Err(PacketError::WrongValueCount {
            hand: Side::Left,
            joint: JointRef::Joint(4),
            got: 6
        })
    );
    let mut v = json_value();
    v["hands"][0]["joints"][5] = json!("0,0,0,0,0,0,1,0");
    assert_eq!(
        parse_value(&v),
        Err(PacketError::WrongValueCount {
            hand: Side::Left,
            joint: JointRef::Joint(5),
            got: 8
        })
    );
    let mut v = json_value();
    v["hands"][0]["joints"][5] = json!({"s": 15});
    assert_eq!(
        parse_value(&v),
        Err(PacketError::WrongValueCount {
            hand: Side::Left,
            joint: JointRef::Joint(5),
            got: 0
        })
    );
    let mut v = json_value();
    v["hands"][0]["wrist"] = json!([0, 0, 1]);
    assert_eq!(
        parse_value(&v),
        Err(PacketError::WrongValueCount {
            hand: Side::Left,
            joint: JointRef::Wrist,
            got: 3
        })
    );
    let mut v = json_value();
    v["hands"][0]["joints"][6] = json!("0,0,zero,0,0,0,1");
    assert_eq!(
        parse_value(&v),
        Err(PacketError::BadNumber {
            hand: Side::Left,
            joint: JointRef::Joint(6)
        })
    );
    let mut v = json_value();
    v["hands"][0]["joints"][6] = json!("");
    assert!(matches!(
        parse_value(&v),
        Err(PacketError::WrongValueCount { got: 1, .. })
    ));
}

#[test]
fn non_finite_values() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        for component in 0..7 {
            let mut b = binary();
            put_f32(&mut b, H0 + JOINTS + 32 * 9 + 4 * component, bad);
            assert_eq!(
                parse_datagram(&b),
                Err(PacketError::NonFinite {
                    hand: Side::Left,
                    joint: JointRef::Joint(9)
                })
            );
        }
        let mut b = binary();
        put_f32(&mut b, H0 + 872 + 12, bad);
        assert_eq!(
            parse_datagram(&b),
            Err(PacketError::NonFinite {
                hand: Side::Right,
                joint: JointRef::Wrist
            })
        );
    }
    // JSON numbers overflowing f32 are rejected by serde_json itself.
    let mut v = json_value();
    v["hands"][1]["joints"][25][0] = json!(1e39);
    let err = parse_value(&v).unwrap_err();
    assert!(
        matches!(&err, PacketError::Json { msg } if msg.contains("out of range")),
        "{err}"
    );
    // The encoder writes non-finite values as null: rejected too.
    let mut p = common::two_hands();
    p.left.as_mut().unwrap().joints[0].position[1] = f32::NAN;
    assert!(matches!(
        parse_datagram(encode_json(&p).as_bytes()),
        Err(PacketError::Json { .. })
    ));
    assert_eq!(
        parse_datagram(&encode_binary(&p)),
        Err(PacketError::NonFinite {
            hand: Side::Left,
            joint: JointRef::Joint(0)
        })
    );
    assert!(p.validate().is_err());
}

#[test]
fn bad_quaternions() {
    for (q, norm) in [
        ([0.0, 0.0, 0.0, 0.0], 0.0),
        ([0.0, 0.0, 0.0, 1.5], 1.5),
        ([0.6, 0.0, 0.0, 0.6], 0.848_528_15),
    ] {
        let mut v = json_value();
        v["hands"][1]["joints"][12] = json!([0.1, 0.2, 0.3, q[0], q[1], q[2], q[3]]);
        assert_eq!(
            parse_value(&v),
            Err(PacketError::BadQuaternion {
                hand: Side::Right,
                joint: JointRef::Joint(12),
                norm
            })
        );
        // Not checked on inactive hands.
        v["hands"][1]["active"] = json!(false);
        assert!(parse_value(&v).is_ok());
    }
    let mut v = json_value();
    v["hands"][0]["wrist"] = json!([0, 0, 0, 0, 0, 0, 2]);
    assert!(matches!(
        parse_value(&v),
        Err(PacketError::BadQuaternion {
            joint: JointRef::Wrist,
            ..
        })
    ));
    // Within tolerance (few printed decimals) is accepted.
    let mut v = json_value();
    v["hands"][0]["joints"][0] = json!("0,0,0,0.7071,0,0,0.7071");
    assert!(parse_value(&v).is_ok());
}

#[test]
fn radius_errors() {
    let mut v = json_value();
    v["hands"][0]["radii"] = json!(vec![-0.01; 26]);
    assert_eq!(
        parse_value(&v),
        Err(PacketError::BadRadius {
            hand: Side::Left,
            joint: 0,
            radius: -0.01
        })
    );
    let mut v = json_value();
    v["hands"][0]["radii"] = json!(vec![0.01; 25]);
    assert!(matches!(parse_value(&v), Err(PacketError::Json { .. })));

    let mut p = common::two_hands();
    p.right.as_mut().unwrap().radii = Some([0.01; 26]);
    let mut b = encode_binary(&p);
    put_f32(&mut b, H0 + 872 + JOINTS + 32 * 3 + 28, f32::NAN);
    assert!(matches!(
        parse_datagram(&b),
        Err(PacketError::BadRadius {
            hand: Side::Right,
            joint: 3,
            ..
        })
    ));

    // XRoboToolkit objects: "r" on some joints but not all.
    let h = common::hand(0.0);
    let mut joints: Vec<Value> = common::xrt_joint_strings(&h)
        .into_iter()
        .map(|p| json!({"p": p, "r": 0.01}))
        .collect();
    joints[17] = json!({"p": common::xrt_joint_strings(&h)[17]});
    let v = json!({"version":1,"source":"s","sequence":1,"timestamp_ns":1,
        "hands":[{"side":"left","active":true,"joints":joints}]});
    assert_eq!(
        parse_value(&v),
        Err(PacketError::MissingRadius {
            hand: Side::Left,
            joint: 17
        })
    );
}

#[test]
fn messages_are_specific() {
    let e = PacketError::NonFinite {
        hand: Side::Right,
        joint: JointRef::Joint(10),
    };
    assert_eq!(
        e.to_string(),
        "right hand joint 10 (index_tip): non-finite value"
    );
    let e = PacketError::WrongJointCount {
        hand: Side::Left,
        got: 21,
    };
    assert!(e.to_string().contains("21 joints, expected 26"));
    let e = PacketError::BadMagic { found: *b"GARB" };
    assert!(e.to_string().contains("TLOP"), "{e}");
    let e = PacketError::UnsupportedVersion { version: 3 };
    assert!(e.to_string().contains('3') && e.to_string().contains('1'));
}
