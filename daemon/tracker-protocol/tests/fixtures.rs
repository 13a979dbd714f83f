//! Datagrams produced by clients/bridges/xrobotoolkit_bridge.py parse.
//!
//! Regenerate with
//! `python3 clients/bridges/xrobotoolkit_bridge.py --synthetic --count 1 --output daemon/tracker-protocol/tests/fixtures/bridge_synthetic.json`
//! (and `--binary --source 7 ... bridge_synthetic.bin`).

use teleopd_tracker_protocol::{
    PALM_JOINT, Side, SourceId, TrackerPacket, WRIST_JOINT, parse_datagram,
};

fn load(name: &str) -> TrackerPacket {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).unwrap();
    parse_datagram(&bytes).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

fn check_plausible(p: &TrackerPacket) {
    assert_eq!(p.hand_count(), 2);
    assert!(p.send_time_ns.is_some());
    for (side, h) in p.hands() {
        assert!(h.active);
        assert_eq!(h.wrist, h.joints[WRIST_JOINT]);
        let wrist = h.joints[WRIST_JOINT].position;
        for tip in [5, 10, 15, 20, 25] {
            let d = dist(wrist, h.joints[tip].position);
            assert!((0.05..0.25).contains(&d), "{side} tip {tip} at {d} m");
        }
        assert!(dist(wrist, h.joints[PALM_JOINT].position) < 0.06);
        // Stage frame, y up: hands at about chest height.
        assert!((0.8..1.5).contains(&wrist[1]));
        let frame = h.to_landmark_frame(side, 0.0);
        frame.validate().unwrap();
    }
    // Left hand on the left (-x).
    assert!(
        p.hand(Side::Left).unwrap().wrist.position[0]
            < p.hand(Side::Right).unwrap().wrist.position[0]
    );
}

#[test]
fn python_json_fixture() {
    let p = load("bridge_synthetic.json");
    assert_eq!(p.source, SourceId::name("synthetic").unwrap());
    check_plausible(&p);
}

#[test]
fn python_binary_fixture() {
    let p = load("bridge_synthetic.bin");
    assert_eq!(p.source, SourceId::Id(7));
    check_plausible(&p);
}
