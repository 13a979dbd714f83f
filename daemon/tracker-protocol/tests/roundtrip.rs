//! Both encodings carry the same content and round-trip exactly.

mod common;

use proptest::prelude::*;
use teleopd_tracker_protocol::{
    BINARY_HEADER_LEN, Encoding, HAND_BLOCK_LEN, HandSample, JOINT_COUNT, MAX_DATAGRAM, Pose, Side,
    SourceId, TrackerPacket, binary_len, encode, encode_binary, encode_json, parse_binary,
    parse_datagram, parse_json,
};

fn round_trip_both(p: &TrackerPacket) {
    let json = encode_json(p);
    assert_eq!(parse_datagram(json.as_bytes()).unwrap(), *p, "json: {json}");
    assert_eq!(parse_json(json.as_bytes()).unwrap(), *p);
    let bin = encode_binary(p);
    assert_eq!(bin.len(), binary_len(p));
    assert_eq!(parse_datagram(&bin).unwrap(), *p);
    assert_eq!(parse_binary(&bin).unwrap(), *p);
}

#[test]
fn two_hands_round_trip() {
    round_trip_both(&common::two_hands());
}

#[test]
fn variants_round_trip() {
    let mut p = common::two_hands();
    // Numeric source, no send time, one hand with radii and explicit wrist.
    p.source = SourceId::Id(u32::MAX);
    p.send_time_ns = None;
    p.left = None;
    let right = p.right.as_mut().unwrap();
    right.radii = Some(std::array::from_fn(|i| 0.005 + 0.0005 * i as f32));
    right.wrist = Pose {
        position: [0.3, 1.0, -0.4],
        orientation: common::quat([0.0, 1.0, 0.0], 0.7),
    };
    round_trip_both(&p);

    // No hands at all (heartbeat) and extreme header values.
    let mut empty =
        TrackerPacket::new(SourceId::name(&"x".repeat(32)).unwrap(), u64::MAX, u64::MAX);
    empty.send_time_ns = Some(0);
    round_trip_both(&empty);

    // Inactive hand: zero (non-unit) quaternions are allowed there.
    let mut inactive = TrackerPacket::new(SourceId::Id(0), 1, 2);
    inactive.left = Some(HandSample::inactive());
    round_trip_both(&inactive);
}

#[test]
fn json_and_binary_agree() {
    let p = common::two_hands();
    assert_eq!(
        parse_datagram(&encode(&p, Encoding::Json)).unwrap(),
        parse_datagram(&encode(&p, Encoding::Binary)).unwrap()
    );
}

#[test]
fn typical_json_size() {
    let text = std::fs::read(format!(
        "{}/tests/fixtures/bridge_synthetic.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let n = encode_json(&parse_datagram(&text).unwrap()).len();
    assert!((3000..6 * 1024).contains(&n), "{n} bytes");
}

#[test]
fn binary_sizes() {
    assert_eq!(BINARY_HEADER_LEN, 64);
    assert_eq!(HAND_BLOCK_LEN, 872);
    assert_eq!(encode_binary(&common::two_hands()).len(), 1808);
}

#[test]
fn hands_are_left_then_right_and_json_order_is_free() {
    let p = common::two_hands();
    let json = encode_json(&p);
    let left_at = json.find("\"left\"").unwrap();
    let right_at = json.find("\"right\"").unwrap();
    assert!(left_at < right_at);
    // Swap the two hand objects: same packet.
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut v2 = v.clone();
    v2["hands"].as_array_mut().unwrap().reverse();
    assert_eq!(parse_datagram(v2.to_string().as_bytes()).unwrap(), p);
    assert_eq!(
        p.hands().map(|(s, _)| s).collect::<Vec<_>>(),
        [Side::Left, Side::Right]
    );
}

#[test]
fn worst_case_json_fits_the_datagram_limit() {
    // Longest number texts the encoder can produce.
    let ugly = -1.234_567_9e-38_f32;
    let mut p = common::two_hands();
    for side in [Side::Left, Side::Right] {
        let h = p.hand_mut(side).as_mut().unwrap();
        for j in &mut h.joints {
            j.position = [ugly; 3];
            j.orientation = [-0.123_456_79, -0.123_456_79, -0.123_456_79, -0.976_870_2];
        }
        h.radii = Some([1.234_567_9e-7; JOINT_COUNT]);
        h.wrist.position = [-3.402_823_5e38; 3];
        h.status = u64::MAX;
    }
    p.sequence = u64::MAX;
    p.timestamp_ns = u64::MAX;
    p.send_time_ns = Some(u64::MAX);
    let json = encode_json(&p);
    assert!(json.len() < 9 * 1024, "{} bytes", json.len());
    assert_eq!(parse_datagram(json.as_bytes()).unwrap(), p);
}

#[test]
fn landmark_frame_conversion() {
    let mut h = common::hand(0.0);
    // Slightly off-unit quaternion (accepted): renormalised on conversion.
    h.joints[3].orientation = [0.0, 0.0, 0.0, 1.005];
    let frame = h.to_landmark_frame(Side::Right, 1.5);
    frame.validate().unwrap();
    assert_eq!(frame.points.len(), 26);
    assert_eq!(
        frame.orientations.as_ref().unwrap()[3],
        [0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(frame.points[5][0], f64::from(h.joints[5].position[0]));
}

fn finite_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        -10.0f32..10.0,
        any::<f32>().prop_filter("finite", |v| v.is_finite()),
    ]
}

fn unit_quat() -> impl Strategy<Value = [f32; 4]> {
    (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0).prop_filter_map(
        "non-zero",
        |(x, y, z, w)| {
            let n = (x * x + y * y + z * z + w * w).sqrt();
            (n > 0.1).then(|| [x / n, y / n, z / n, w / n])
        },
    )
}

fn arb_hand() -> impl Strategy<Value = HandSample> {
    (
        prop::array::uniform26((prop::array::uniform3(finite_f32()), unit_quat())),
        any::<u64>(),
        prop::option::of(prop::array::uniform26(0.0f32..0.05)),
        any::<bool>(),
    )
        .prop_map(|(joints, status, radii, explicit_wrist)| {
            let joints = joints.map(|(position, orientation)| Pose {
                position,
                orientation,
            });
            let mut h = HandSample::new(joints);
            h.status = status;
            h.radii = radii;
            if explicit_wrist {
                h.wrist = joints[0];
            }
            h
        })
}

fn arb_packet() -> impl Strategy<Value = TrackerPacket> {
    (
        prop_oneof![
            any::<u32>().prop_map(SourceId::Id),
            "[a-z0-9\\-é\"\\\\]{1,10}".prop_map(|s| SourceId::name(&s).unwrap()),
        ],
        any::<u64>(),
        any::<u64>(),
        prop::option::of(any::<u64>()),
        prop::option::of(arb_hand()),
        prop::option::of(arb_hand()),
    )
        .prop_map(
            |(source, sequence, timestamp_ns, send_time_ns, left, right)| TrackerPacket {
                source,
                sequence,
                timestamp_ns,
                send_time_ns,
                left,
                right,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_packets_round_trip(p in arb_packet()) {
        let json = encode_json(&p);
        prop_assert!(json.len() <= MAX_DATAGRAM);
        prop_assert_eq!(parse_datagram(json.as_bytes()).unwrap(), p);
        prop_assert_eq!(parse_datagram(&encode_binary(&p)).unwrap(), p);
    }
}
