//! Parametric human hand: bone lengths + joint angles → landmarks and
//! joint frames in the canonical wrist frame.

use glam::{DMat3, DQuat, DVec3};

use crate::canonical::{mirror_quat, mirror_x, palm_frame};
use crate::format::{LANDMARK_COUNT, OPENXR26_TO_MEDIAPIPE, Side};

/// Number of joints in the OpenXR layout, the superset every output uses.
pub const XR_JOINT_COUNT: usize = 26;

// Average adult hand, metres, joint centre to joint centre (the last
// segment runs to the fingertip landmark, so it includes ~4-5 mm of pad).
// Approximate sources: phalanx lengths from Buryanov & Kotiuk, "Proportions
// of hand segments", Int. J. Morphol. 28(3), 2010; metacarpal and palm
// dimensions from Garrett, "The adult human hand", Human Factors 13(2),
// 1971, scaled so wrist-crease to middle fingertip is ~185 mm (ANSUR II
// 2012 hand length, mixed sexes ~ 180-190 mm).

/// Phalanx segment lengths (proximal, middle, distal-to-tip) per finger:
/// index, middle, ring, little.
const PHALANX_LENGTHS: [[f64; 3]; 4] = [
    [0.040, 0.023, 0.021],
    [0.045, 0.027, 0.022],
    [0.042, 0.026, 0.022],
    [0.033, 0.018, 0.020],
];

/// MCP joint centres relative to the wrist landmark in a right-hand model
/// frame (x radial, y dorsal, z distal). The slight palmar offsets of the
/// outer MCPs are the transverse metacarpal arch.
const MCP_POSITIONS: [[f64; 3]; 4] = [
    [0.023, -0.004, 0.086],
    [0.001, 0.000, 0.090],
    [-0.019, -0.003, 0.084],
    [-0.037, -0.008, 0.075],
];

/// Finger rays fan out from a point proximal of the wrist: sets the rest
/// direction (splay) of each finger in the open hand.
const FAN_ORIGIN: [f64; 3] = [0.0, 0.0, -0.10];

/// Fraction of wrist→MCP at which each finger's metacarpal base (the XR
/// `*_METACARPAL` joint, carpometacarpal) sits.
const METACARPAL_BASE_FRACTION: f64 = 0.3;

/// Thumb carpometacarpal joint (MediaPipe landmark 1), model frame.
const THUMB_CMC: [f64; 3] = [0.024, -0.012, 0.028];
/// Thumb segment lengths: metacarpal, proximal phalanx, distal-to-tip.
const THUMB_LENGTHS: [f64; 3] = [0.046, 0.032, 0.027];
/// Rest direction of the thumb metacarpal (radial, distal, a bit palmar).
const THUMB_REST_DIRECTION: [f64; 3] = [0.60, -0.18, 0.78];
/// Rough thumbnail direction at rest: the thumb is pronated ~ 90° relative
/// to the fingers, so its "dorsal" faces mostly radially.
const THUMB_REST_NAIL: [f64; 3] = [0.8, 0.6, 0.0];

/// Angles of one long finger, radians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FingerPose {
    /// MCP flexion; positive curls towards the palm.
    pub mcp_flexion: f64,
    /// MCP abduction; positive moves the finger radially (towards the thumb).
    pub mcp_abduction: f64,
    /// PIP flexion; positive curls.
    pub pip_flexion: f64,
    /// DIP flexion; positive curls.
    pub dip_flexion: f64,
}

/// Angles of the thumb, radians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ThumbPose {
    /// CMC flexion; positive moves the thumb across the palm (ulnarly).
    pub cmc_flexion: f64,
    /// CMC (palmar) abduction; positive lifts the thumb away from the palm.
    pub cmc_abduction: f64,
    /// MCP flexion; positive curls towards the thumb pad.
    pub mcp_flexion: f64,
    /// IP flexion; positive curls towards the thumb pad.
    pub ip_flexion: f64,
}

/// Full hand articulation. Fingers in order index, middle, ring, little.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HandPose {
    /// Thumb angles.
    pub thumb: ThumbPose,
    /// Index, middle, ring, little.
    pub fingers: [FingerPose; 4],
}

impl FingerPose {
    /// Pose from degrees (MCP flexion, MCP abduction, PIP, DIP).
    pub fn from_degrees(mcp_flexion: f64, mcp_abduction: f64, pip: f64, dip: f64) -> Self {
        FingerPose {
            mcp_flexion: mcp_flexion.to_radians(),
            mcp_abduction: mcp_abduction.to_radians(),
            pip_flexion: pip.to_radians(),
            dip_flexion: dip.to_radians(),
        }
    }

    fn lerp(self, other: Self, s: f64) -> Self {
        FingerPose {
            mcp_flexion: lerp(self.mcp_flexion, other.mcp_flexion, s),
            mcp_abduction: lerp(self.mcp_abduction, other.mcp_abduction, s),
            pip_flexion: lerp(self.pip_flexion, other.pip_flexion, s),
            dip_flexion: lerp(self.dip_flexion, other.dip_flexion, s),
        }
    }
}

impl ThumbPose {
    /// Pose from degrees (CMC flexion, CMC abduction, MCP, IP).
    pub fn from_degrees(cmc_flexion: f64, cmc_abduction: f64, mcp: f64, ip: f64) -> Self {
        ThumbPose {
            cmc_flexion: cmc_flexion.to_radians(),
            cmc_abduction: cmc_abduction.to_radians(),
            mcp_flexion: mcp.to_radians(),
            ip_flexion: ip.to_radians(),
        }
    }

    fn lerp(self, other: Self, s: f64) -> Self {
        ThumbPose {
            cmc_flexion: lerp(self.cmc_flexion, other.cmc_flexion, s),
            cmc_abduction: lerp(self.cmc_abduction, other.cmc_abduction, s),
            mcp_flexion: lerp(self.mcp_flexion, other.mcp_flexion, s),
            ip_flexion: lerp(self.ip_flexion, other.ip_flexion, s),
        }
    }
}

impl HandPose {
    /// Joint-space interpolation: `s = 0` gives `self`, `s = 1` gives `other`.
    pub fn lerp(&self, other: &HandPose, s: f64) -> HandPose {
        HandPose {
            thumb: self.thumb.lerp(other.thumb, s),
            fingers: [0, 1, 2, 3].map(|i| self.fingers[i].lerp(other.fingers[i], s)),
        }
    }
}

fn lerp(a: f64, b: f64, s: f64) -> f64 {
    a + (b - a) * s
}

/// A posed hand in the canonical wrist frame, in the OpenXR 26-joint order
/// (the superset of every supported layout).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosedHand {
    /// Anatomical side.
    pub side: Side,
    /// Joint positions, canonical frame, OpenXR order.
    pub joints: [DVec3; XR_JOINT_COUNT],
    /// Bone frames, canonical frame, OpenXR order: +y dorsal, +z distal
    /// along the bone that starts at the joint (tips: the distal phalanx).
    pub bone_frames: [DQuat; XR_JOINT_COUNT],
}

impl PosedHand {
    /// The 21 MediaPipe-order landmarks, canonical frame.
    pub fn canonical_points(&self) -> [DVec3; LANDMARK_COUNT] {
        OPENXR26_TO_MEDIAPIPE.map(|i| self.joints[i])
    }

    /// The same pose on the other hand (mirror through canonical x = 0).
    pub fn mirrored(&self) -> PosedHand {
        PosedHand {
            side: self.side.opposite(),
            joints: self.joints.map(mirror_x),
            bone_frames: self.bone_frames.map(mirror_quat),
        }
    }
}

/// Bone geometry of one hand, stored for a right hand in the canonical frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSkeleton {
    mcp: [DVec3; 4],
    metacarpal_base: [DVec3; 4],
    finger_rest: [DQuat; 4],
    phalanx_lengths: [[f64; 3]; 4],
    thumb_cmc: DVec3,
    thumb_rest: DQuat,
    thumb_lengths: [f64; 3],
}

impl Default for HandSkeleton {
    fn default() -> Self {
        HandSkeleton::average_adult()
    }
}

impl HandSkeleton {
    /// Average adult hand (hand length ~ 185 mm).
    pub fn average_adult() -> HandSkeleton {
        let mcp = MCP_POSITIONS.map(DVec3::from_array);
        let fan = DVec3::from_array(FAN_ORIGIN);
        let finger_rest = mcp.map(|m| frame_from_distal_dorsal(m - fan, DVec3::Y));
        let thumb_rest = frame_from_distal_dorsal(
            DVec3::from_array(THUMB_REST_DIRECTION),
            DVec3::from_array(THUMB_REST_NAIL),
        );
        let model = HandSkeleton {
            mcp,
            metacarpal_base: mcp.map(|m| m * METACARPAL_BASE_FRACTION),
            finger_rest,
            phalanx_lengths: PHALANX_LENGTHS,
            thumb_cmc: DVec3::from_array(THUMB_CMC),
            thumb_rest,
            thumb_lengths: THUMB_LENGTHS,
        };
        // The palm is rigid in this model, so re-expressing the model frame in
        // its own palm-fit frame once makes every posed output exactly
        // canonical (what `canonicalize` would compute).
        let mut palm = [DVec3::ZERO; LANDMARK_COUNT];
        for (finger, &m) in model.mcp.iter().enumerate() {
            palm[5 + 4 * finger] = m;
        }
        let model_to_canonical = palm_frame(Side::Right, &palm)
            .expect("built-in palm geometry is well formed")
            .inverse();
        model.transformed(model_to_canonical)
    }

    /// Uniformly scaled copy (e.g. 0.9 for a small hand).
    pub fn scaled(&self, factor: f64) -> HandSkeleton {
        HandSkeleton {
            mcp: self.mcp.map(|p| p * factor),
            metacarpal_base: self.metacarpal_base.map(|p| p * factor),
            phalanx_lengths: self.phalanx_lengths.map(|f| f.map(|l| l * factor)),
            thumb_cmc: self.thumb_cmc * factor,
            thumb_lengths: self.thumb_lengths.map(|l| l * factor),
            ..*self
        }
    }

    fn transformed(&self, r: DQuat) -> HandSkeleton {
        HandSkeleton {
            mcp: self.mcp.map(|p| r * p),
            metacarpal_base: self.metacarpal_base.map(|p| r * p),
            finger_rest: self.finger_rest.map(|q| (r * q).normalize()),
            thumb_cmc: r * self.thumb_cmc,
            thumb_rest: (r * self.thumb_rest).normalize(),
            ..*self
        }
    }

    /// Forward kinematics for `side` (left = mirror image of right).
    pub fn pose(&self, side: Side, pose: &HandPose) -> PosedHand {
        let mut joints = [DVec3::ZERO; XR_JOINT_COUNT];
        let mut frames = [DQuat::IDENTITY; XR_JOINT_COUNT];

        // Palm joint: centre of the middle metacarpal (OpenXR definition).
        joints[0] = (self.metacarpal_base[1] + self.mcp[1]) * 0.5;

        let (thumb_points, thumb_frames) = self.thumb_chain(&pose.thumb);
        joints[2..6].copy_from_slice(&thumb_points);
        frames[2..5].copy_from_slice(&thumb_frames);
        frames[5] = thumb_frames[2];

        for finger in 0..4 {
            let base = 6 + 5 * finger;
            let (points, bones) = self.finger_chain(finger, &pose.fingers[finger]);
            joints[base] = self.metacarpal_base[finger];
            frames[base] =
                frame_from_distal_dorsal(self.mcp[finger] - self.metacarpal_base[finger], DVec3::Y);
            joints[base + 1..base + 5].copy_from_slice(&points);
            frames[base + 1..base + 4].copy_from_slice(&bones);
            frames[base + 4] = bones[2];
        }

        let right = PosedHand {
            side: Side::Right,
            joints,
            bone_frames: frames,
        };
        match side {
            Side::Right => right,
            Side::Left => right.mirrored(),
        }
    }

    /// MCP, PIP, DIP, tip positions and the three phalanx frames.
    fn finger_chain(&self, finger: usize, pose: &FingerPose) -> ([DVec3; 4], [DQuat; 3]) {
        let [l1, l2, l3] = self.phalanx_lengths[finger];
        let proximal = self.finger_rest[finger]
            * DQuat::from_rotation_y(pose.mcp_abduction)
            * DQuat::from_rotation_x(pose.mcp_flexion);
        let middle = proximal * DQuat::from_rotation_x(pose.pip_flexion);
        let distal = middle * DQuat::from_rotation_x(pose.dip_flexion);
        let mcp = self.mcp[finger];
        let pip = mcp + proximal * DVec3::Z * l1;
        let dip = pip + middle * DVec3::Z * l2;
        let tip = dip + distal * DVec3::Z * l3;
        ([mcp, pip, dip, tip], [proximal, middle, distal])
    }

    /// CMC, MCP, IP, tip positions and the three thumb bone frames.
    fn thumb_chain(&self, pose: &ThumbPose) -> ([DVec3; 4], [DQuat; 3]) {
        let [l1, l2, l3] = self.thumb_lengths;
        // Local axes: +z along the bone, +y nail side, +x = y × z (palmar at
        // rest). Abduction about y lifts the thumb off the palm; flexion
        // about x sweeps it towards the pad side (across the palm).
        let metacarpal = self.thumb_rest
            * DQuat::from_rotation_y(pose.cmc_abduction)
            * DQuat::from_rotation_x(pose.cmc_flexion);
        let proximal = metacarpal * DQuat::from_rotation_x(pose.mcp_flexion);
        let distal = proximal * DQuat::from_rotation_x(pose.ip_flexion);
        let cmc = self.thumb_cmc;
        let mcp = cmc + metacarpal * DVec3::Z * l1;
        let ip = mcp + proximal * DVec3::Z * l2;
        let tip = ip + distal * DVec3::Z * l3;
        ([cmc, mcp, ip, tip], [metacarpal, proximal, distal])
    }
}

/// Right-handed frame with +z along `distal` and +y as close to `dorsal` as
/// orthogonality allows.
fn frame_from_distal_dorsal(distal: DVec3, dorsal: DVec3) -> DQuat {
    let z = distal.normalize();
    let y = (dorsal - z * dorsal.dot(z)).normalize();
    DQuat::from_mat3(&DMat3::from_cols(y.cross(z), y, z)).normalize()
}
