//! In-memory packet: fixed-size, allocation-free, `Copy`.

use std::fmt;

use teleopd_landmarks::{LandmarkFormat, LandmarkFrame};

use crate::error::{JointRef, PacketError};
use crate::{QUAT_NORM_TOLERANCE, Side};

/// Joints per hand (OpenXR `XR_EXT_hand_tracking`).
pub const JOINT_COUNT: usize = 26;
/// Index of the palm joint.
pub const PALM_JOINT: usize = 0;
/// Index of the wrist joint.
pub const WRIST_JOINT: usize = 1;
/// Longest source name, in bytes of UTF-8.
pub const MAX_SOURCE_NAME_LEN: usize = 32;

/// Joint names in OpenXR order (`XR_HAND_JOINT_*_EXT`, lower case).
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "palm",
    "wrist",
    "thumb_metacarpal",
    "thumb_proximal",
    "thumb_distal",
    "thumb_tip",
    "index_metacarpal",
    "index_proximal",
    "index_intermediate",
    "index_distal",
    "index_tip",
    "middle_metacarpal",
    "middle_proximal",
    "middle_intermediate",
    "middle_distal",
    "middle_tip",
    "ring_metacarpal",
    "ring_proximal",
    "ring_intermediate",
    "ring_distal",
    "ring_tip",
    "little_metacarpal",
    "little_proximal",
    "little_intermediate",
    "little_distal",
    "little_tip",
];

/// A 6-DoF pose in the stage frame: metres, quaternion `(x, y, z, w)`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose {
    /// Position, metres.
    pub position: [f32; 3],
    /// Orientation quaternion, `(x, y, z, w)`.
    pub orientation: [f32; 4],
}

impl Pose {
    /// Origin, identity rotation.
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
    };

    /// From XRoboToolkit's `[x, y, z, qx, qy, qz, qw]`.
    pub const fn from_array(v: [f32; 7]) -> Pose {
        Pose {
            position: [v[0], v[1], v[2]],
            orientation: [v[3], v[4], v[5], v[6]],
        }
    }

    /// As `[x, y, z, qx, qy, qz, qw]`.
    pub const fn to_array(&self) -> [f32; 7] {
        let [x, y, z] = self.position;
        let [qx, qy, qz, qw] = self.orientation;
        [x, y, z, qx, qy, qz, qw]
    }

    /// Whether all seven components are finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    /// Quaternion norm, computed in f64.
    pub fn orientation_norm(&self) -> f32 {
        self.orientation
            .iter()
            .map(|&c| f64::from(c) * f64::from(c))
            .sum::<f64>()
            .sqrt() as f32
    }
}

/// One hand in one packet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSample {
    /// Whether the tracker currently tracks this hand. Joint data of an
    /// inactive hand is only checked for finiteness and must be ignored.
    pub active: bool,
    /// Tracker status bits, opaque to teleopd. Senders that have OpenXR
    /// `XrSpaceLocationFlags` put the AND over all joints here (bit 0
    /// orientation valid, 1 position valid, 2 orientation tracked, 3 position
    /// tracked); 0 means unknown.
    pub status: u64,
    /// Joint poses in OpenXR order: 0 palm, 1 wrist, 2-5 thumb, then 5 per
    /// finger from the metacarpal.
    pub joints: [Pose; JOINT_COUNT],
    /// Joint radii, metres, if the tracker reports them.
    pub radii: Option<[f32; JOINT_COUNT]>,
    /// Wrist 6-DoF pose; equals `joints[WRIST_JOINT]` unless the sender gave
    /// one explicitly.
    pub wrist: Pose,
}

impl HandSample {
    /// Active hand from its joints; wrist taken from the wrist joint.
    pub fn new(joints: [Pose; JOINT_COUNT]) -> HandSample {
        HandSample {
            active: true,
            status: 0,
            joints,
            radii: None,
            wrist: joints[WRIST_JOINT],
        }
    }

    /// Untracked hand (all-zero poses).
    pub fn inactive() -> HandSample {
        HandSample {
            active: false,
            status: 0,
            joints: [Pose::default(); JOINT_COUNT],
            radii: None,
            wrist: Pose::default(),
        }
    }

    /// Check finiteness, radii and (for active hands) unit quaternions.
    pub fn validate(&self, side: Side) -> Result<(), PacketError> {
        let poses = self
            .joints
            .iter()
            .enumerate()
            .map(|(i, p)| (JointRef::Joint(i), p))
            .chain(std::iter::once((JointRef::Wrist, &self.wrist)));
        for (joint, pose) in poses {
            if !pose.is_finite() {
                return Err(PacketError::NonFinite { hand: side, joint });
            }
            if self.active {
                let norm = pose.orientation_norm();
                if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
                    return Err(PacketError::BadQuaternion {
                        hand: side,
                        joint,
                        norm,
                    });
                }
            }
        }
        if let Some(radii) = &self.radii {
            for (joint, &radius) in radii.iter().enumerate() {
                if !(radius.is_finite() && radius >= 0.0) {
                    return Err(PacketError::BadRadius {
                        hand: side,
                        joint,
                        radius,
                    });
                }
            }
        }
        Ok(())
    }

    /// teleopd landmark frame (`openxr26`, positions and renormalised
    /// orientations in f64) at capture time `t` seconds. Meaningful for
    /// active hands only.
    pub fn to_landmark_frame(&self, side: Side, t: f64) -> LandmarkFrame {
        LandmarkFrame {
            t,
            format: LandmarkFormat::OpenXr26,
            side,
            points: self
                .joints
                .iter()
                .map(|p| p.position.map(f64::from))
                .collect(),
            orientations: Some(
                self.joints
                    .iter()
                    .map(|p| {
                        let q = p.orientation.map(f64::from);
                        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
                        if norm > 0.0 { q.map(|c| c / norm) } else { q }
                    })
                    .collect(),
            ),
        }
    }
}

/// Source name: 1..=32 bytes of UTF-8, stored inline.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SourceName {
    len: u8,
    bytes: [u8; MAX_SOURCE_NAME_LEN],
}

impl SourceName {
    /// Validate and store `name`.
    pub fn new(name: &str) -> Result<SourceName, PacketError> {
        if name.is_empty() {
            return Err(PacketError::BadSource {
                reason: "empty source name".into(),
            });
        }
        if name.len() > MAX_SOURCE_NAME_LEN {
            return Err(PacketError::SourceTooLong { len: name.len() });
        }
        let mut bytes = [0u8; MAX_SOURCE_NAME_LEN];
        bytes[..name.len()].copy_from_slice(name.as_bytes());
        Ok(SourceName {
            len: name.len() as u8,
            bytes,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only constructed from a &str, so always valid UTF-8.
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or_default()
    }
}

impl fmt::Debug for SourceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for SourceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who sent a packet: a short name or a number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SourceId {
    /// Name, e.g. `"pico-xrt"`.
    Name(SourceName),
    /// Numeric id.
    Id(u32),
}

impl SourceId {
    /// Named source; see [`SourceName::new`].
    pub fn name(name: &str) -> Result<SourceId, PacketError> {
        SourceName::new(name).map(SourceId::Name)
    }
}

impl fmt::Display for SourceId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceId::Name(n) => f.write_str(n.as_str()),
            SourceId::Id(id) => write!(f, "#{id}"),
        }
    }
}

/// One datagram's content.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerPacket {
    /// Sender id; sequence numbers are per source.
    pub source: SourceId,
    /// Sender's packet counter, +1 per datagram.
    pub sequence: u64,
    /// Capture time on the headset clock, ns (XRoboToolkit `timeStampNs`).
    pub timestamp_ns: u64,
    /// Sender's wall clock (UNIX epoch, ns) when the datagram was sent.
    pub send_time_ns: Option<u64>,
    /// Left hand, if sent.
    pub left: Option<HandSample>,
    /// Right hand, if sent.
    pub right: Option<HandSample>,
}

impl TrackerPacket {
    /// Packet without hands.
    pub fn new(source: SourceId, sequence: u64, timestamp_ns: u64) -> TrackerPacket {
        TrackerPacket {
            source,
            sequence,
            timestamp_ns,
            send_time_ns: None,
            left: None,
            right: None,
        }
    }

    /// Hand of `side`, if present.
    pub fn hand(&self, side: Side) -> Option<&HandSample> {
        match side {
            Side::Left => self.left.as_ref(),
            Side::Right => self.right.as_ref(),
        }
    }

    /// Slot of `side`.
    pub fn hand_mut(&mut self, side: Side) -> &mut Option<HandSample> {
        match side {
            Side::Left => &mut self.left,
            Side::Right => &mut self.right,
        }
    }

    /// Present hands, left first.
    pub fn hands(&self) -> impl Iterator<Item = (Side, &HandSample)> {
        [(Side::Left, &self.left), (Side::Right, &self.right)]
            .into_iter()
            .filter_map(|(side, h)| h.as_ref().map(|h| (side, h)))
    }

    /// Number of hands present (0..=2).
    pub fn hand_count(&self) -> usize {
        self.hands().count()
    }

    /// Same checks as the parsers apply to every hand.
    pub fn validate(&self) -> Result<(), PacketError> {
        self.hands().try_for_each(|(side, h)| h.validate(side))
    }
}
