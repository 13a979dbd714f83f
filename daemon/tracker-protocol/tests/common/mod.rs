//! Shared test packets.
#![allow(dead_code)]

use teleopd_tracker_protocol::{HandSample, JOINT_COUNT, Pose, SourceId, TrackerPacket};

/// Unit quaternion (x, y, z, w) for a rotation of `angle` about `axis`.
pub fn quat(axis: [f32; 3], angle: f32) -> [f32; 4] {
    let n = axis.iter().map(|c| c * c).sum::<f32>().sqrt();
    let (s, c) = (angle / 2.0).sin_cos();
    [axis[0] / n * s, axis[1] / n * s, axis[2] / n * s, c]
}

/// A hand with distinct, valid poses per joint.
pub fn hand(offset: f32) -> HandSample {
    let joints: [Pose; JOINT_COUNT] = std::array::from_fn(|i| Pose {
        position: [
            offset + 0.01 * i as f32,
            1.1 - 0.003 * i as f32,
            -0.35 - 0.004 * i as f32,
        ],
        orientation: quat([1.0, 0.5 + i as f32, -0.25], 0.1 * i as f32 + offset),
    });
    HandSample::new(joints)
}

/// Two-hand packet with a named source and a send time.
pub fn two_hands() -> TrackerPacket {
    let mut p = TrackerPacket::new(
        SourceId::name("pico-xrt").unwrap(),
        42,
        1_757_412_672_621_746_176,
    );
    p.send_time_ns = Some(1_797_271_362_997_472_386);
    p.left = Some(hand(-0.2));
    let mut right = hand(0.2);
    right.status = 0xF;
    p.right = Some(right);
    p
}

/// JSON text of a hand in XRoboToolkit's `HandJointLocations` style.
pub fn xrt_joint_strings(h: &HandSample) -> Vec<String> {
    h.joints
        .iter()
        .map(|j| {
            let v = j.to_array();
            v.iter()
                .map(|x| format!("{x}"))
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}
