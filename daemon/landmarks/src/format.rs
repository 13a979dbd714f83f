//! Input landmark layouts and their index maps onto the MediaPipe-21 order.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
/// True anatomical side of the tracked hand: the one side type of every
/// crate, defined with the hand specs.
pub use teleopd_hand_spec::{Side, UnknownSide};

/// Number of landmarks in the canonical (MediaPipe Hands) layout.
pub const LANDMARK_COUNT: usize = 21;

/// MediaPipe's hand connections (its `HAND_CONNECTIONS`) between the
/// landmarks in its order: each finger from the wrist out, then the palm's
/// edge. The skeleton every view of a hand draws (recorder scene and
/// annotations, overlays).
pub const HAND_CONNECTIONS: [(usize, usize); LANDMARK_COUNT] = [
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

/// For each MediaPipe-21 landmark, the index of the same joint in the
/// OpenXR `XR_EXT_hand_tracking` 26-joint order (palm and the four finger
/// metacarpal bases are skipped: MediaPipe has no equivalent).
pub const OPENXR26_TO_MEDIAPIPE: [usize; LANDMARK_COUNT] = [
    1, 2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 20, 22, 23, 24, 25,
];

/// For each MediaPipe-21 landmark, the index of the same joint in the WebXR
/// `XRHand` 25-joint order (the finger metacarpal bases are skipped).
pub const WEBXR25_TO_MEDIAPIPE: [usize; LANDMARK_COUNT] = [
    0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 21, 22, 23, 24,
];

const IDENTITY_21: [usize; LANDMARK_COUNT] = [
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20,
];

/// Layout (joint order, unit and frame) of incoming hand landmarks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LandmarkFormat {
    /// MediaPipe Hands 21 world landmarks: metres, camera axes
    /// (x right, y down, z away from the camera), origin near the hand centre.
    #[serde(rename = "mediapipe_world")]
    MediapipeWorld,
    /// OpenXR `XR_EXT_hand_tracking` 26 joints (palm, wrist, thumb x4,
    /// then 5 per finger starting with the metacarpal), as streamed by
    /// PICO XRoboToolkit. May carry per-joint orientations.
    #[serde(rename = "openxr26")]
    OpenXr26,
    /// WebXR `XRHand` 25 joints (wrist, thumb x4, then 5 per finger starting
    /// with the metacarpal). May carry per-joint orientations.
    #[serde(rename = "webxr25")]
    WebXr25,
    /// 21 points already in the canonical wrist frame, MediaPipe order.
    #[serde(rename = "canonical21")]
    Canonical21,
}

impl LandmarkFormat {
    /// Every supported format.
    pub const ALL: [LandmarkFormat; 4] = [
        LandmarkFormat::MediapipeWorld,
        LandmarkFormat::OpenXr26,
        LandmarkFormat::WebXr25,
        LandmarkFormat::Canonical21,
    ];

    /// Serde / CLI name.
    pub const fn name(self) -> &'static str {
        match self {
            LandmarkFormat::MediapipeWorld => "mediapipe_world",
            LandmarkFormat::OpenXr26 => "openxr26",
            LandmarkFormat::WebXr25 => "webxr25",
            LandmarkFormat::Canonical21 => "canonical21",
        }
    }

    /// Number of points a frame of this format must carry.
    pub const fn point_count(self) -> usize {
        match self {
            LandmarkFormat::MediapipeWorld | LandmarkFormat::Canonical21 => LANDMARK_COUNT,
            LandmarkFormat::OpenXr26 => 26,
            LandmarkFormat::WebXr25 => 25,
        }
    }

    /// `map[i]` is the input index of MediaPipe landmark `i`.
    pub const fn mediapipe_index_map(self) -> &'static [usize; LANDMARK_COUNT] {
        match self {
            LandmarkFormat::MediapipeWorld | LandmarkFormat::Canonical21 => &IDENTITY_21,
            LandmarkFormat::OpenXr26 => &OPENXR26_TO_MEDIAPIPE,
            LandmarkFormat::WebXr25 => &WEBXR25_TO_MEDIAPIPE,
        }
    }

    /// Input index of the wrist joint.
    pub const fn wrist_index(self) -> usize {
        self.mediapipe_index_map()[0]
    }

    /// Whether frames of this format may carry per-joint orientations
    /// (XR runtimes report joint poses; MediaPipe only positions).
    pub const fn carries_orientations(self) -> bool {
        matches!(self, LandmarkFormat::OpenXr26 | LandmarkFormat::WebXr25)
    }
}

impl fmt::Display for LandmarkFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error for an unrecognised landmark format name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} `{given}` (expected one of: {expected})")]
pub struct UnknownName {
    /// What was being parsed ("landmark format").
    pub kind: &'static str,
    /// The rejected text.
    pub given: String,
    /// Accepted names, comma separated.
    pub expected: &'static str,
}

impl FromStr for LandmarkFormat {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LandmarkFormat::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| UnknownName {
                kind: "landmark format",
                given: s.to_owned(),
                expected: "mediapipe_world, openxr26, webxr25, canonical21",
            })
    }
}

/// MediaPipe Hands landmark names; the discriminant is the canonical index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Landmark {
    Wrist = 0,
    ThumbCmc,
    ThumbMcp,
    ThumbIp,
    ThumbTip,
    IndexMcp,
    IndexPip,
    IndexDip,
    IndexTip,
    MiddleMcp,
    MiddlePip,
    MiddleDip,
    MiddleTip,
    RingMcp,
    RingPip,
    RingDip,
    RingTip,
    LittleMcp,
    LittlePip,
    LittleDip,
    LittleTip,
}

impl Landmark {
    /// All landmarks in canonical index order.
    pub const ALL: [Landmark; LANDMARK_COUNT] = [
        Landmark::Wrist,
        Landmark::ThumbCmc,
        Landmark::ThumbMcp,
        Landmark::ThumbIp,
        Landmark::ThumbTip,
        Landmark::IndexMcp,
        Landmark::IndexPip,
        Landmark::IndexDip,
        Landmark::IndexTip,
        Landmark::MiddleMcp,
        Landmark::MiddlePip,
        Landmark::MiddleDip,
        Landmark::MiddleTip,
        Landmark::RingMcp,
        Landmark::RingPip,
        Landmark::RingDip,
        Landmark::RingTip,
        Landmark::LittleMcp,
        Landmark::LittlePip,
        Landmark::LittleDip,
        Landmark::LittleTip,
    ];

    /// Canonical (MediaPipe) index.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Landmark at a canonical index, if in range.
    pub const fn from_index(index: usize) -> Option<Landmark> {
        if index < LANDMARK_COUNT {
            Some(Landmark::ALL[index])
        } else {
            None
        }
    }

    /// snake_case name, as used in error messages.
    pub const fn name(self) -> &'static str {
        const NAMES: [&str; LANDMARK_COUNT] = [
            "wrist",
            "thumb_cmc",
            "thumb_mcp",
            "thumb_ip",
            "thumb_tip",
            "index_mcp",
            "index_pip",
            "index_dip",
            "index_tip",
            "middle_mcp",
            "middle_pip",
            "middle_dip",
            "middle_tip",
            "ring_mcp",
            "ring_pip",
            "ring_dip",
            "ring_tip",
            "little_mcp",
            "little_pip",
            "little_dip",
            "little_tip",
        ];
        NAMES[self as usize]
    }
}

impl fmt::Display for Landmark {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
