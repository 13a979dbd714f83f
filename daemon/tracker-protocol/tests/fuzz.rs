//! Arbitrary input never panics; anything accepted is finite and valid.

mod common;

use proptest::prelude::*;
use teleopd_tracker_protocol::{
    MAX_DATAGRAM, TrackerPacket, encode_binary, encode_json, parse_datagram,
};

fn check_accepted(p: &TrackerPacket) {
    p.validate().unwrap();
    for (_, h) in p.hands() {
        assert!(h.joints.iter().all(|j| j.is_finite()) && h.wrist.is_finite());
        if let Some(r) = h.radii {
            assert!(r.iter().all(|r| r.is_finite() && *r >= 0.0));
        }
    }
    // Accepted packets re-encode to something that parses the same.
    assert_eq!(parse_datagram(&encode_binary(p)).unwrap(), *p);
    assert_eq!(parse_datagram(encode_json(p).as_bytes()).unwrap(), *p);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        if let Ok(p) = parse_datagram(&bytes) {
            check_accepted(&p);
        }
    }

    #[test]
    fn random_bytes_behind_magic(tail in prop::collection::vec(any::<u8>(), 0..2000)) {
        let mut bytes = b"TLOP\x01".to_vec();
        bytes.extend_from_slice(&tail);
        if let Ok(p) = parse_datagram(&bytes) {
            check_accepted(&p);
        }
    }

    #[test]
    fn mutated_binary(edits in prop::collection::vec((0usize..1808, any::<u8>()), 1..8)) {
        let mut b = encode_binary(&common::two_hands());
        for (at, v) in edits {
            b[at] = v;
        }
        if let Ok(p) = parse_datagram(&b) {
            check_accepted(&p);
        }
    }

    #[test]
    fn mutated_json(edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let mut b = encode_json(&common::two_hands()).into_bytes();
        for (at, v) in edits {
            let i = at.index(b.len());
            b[i] = v;
        }
        if let Ok(p) = parse_datagram(&b) {
            check_accepted(&p);
        }
    }

    #[test]
    fn random_text_json(s in "\\{[ -~]{0,300}") {
        if let Ok(p) = parse_datagram(s.as_bytes()) {
            check_accepted(&p);
        }
    }
}

#[test]
fn deeply_nested_json_is_an_error_not_a_crash() {
    let mut s = String::from("{\"version\":1,\"x\":");
    let depth = (MAX_DATAGRAM - 40) / 2;
    s.push_str(&"[".repeat(depth));
    s.push_str(&"]".repeat(depth));
    s.push('}');
    assert!(s.len() <= MAX_DATAGRAM);
    assert!(parse_datagram(s.as_bytes()).is_err());
}
