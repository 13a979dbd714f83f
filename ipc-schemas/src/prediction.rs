//! What the TransDexNet inference stage saw and said for one camera frame:
//! the model's raw joint angles (before any filter), the crop it was given,
//! and how long it took. The retarget stage filters these like any other
//! source's joints; the recorder keeps them so `teleopd replay --rerun infer`
//! can check a re-run against them.

use iceoryx2::prelude::ZeroCopySend;

use crate::{Fields, Header, MAX_JOINTS, Name, Visitor, joint_count};

/// Where [`JointPrediction::crop`] came from.
pub mod crop_source {
    /// The landmark stage's crop of the hand in that frame.
    pub const LANDMARKS: u8 = 0;
    /// The `[[infer]] region` of the config (no detector).
    pub const REGION: u8 = 1;
}

/// One frame's model output for one hand spec
/// (`teleop/<side>/<robot>/predicted`). A frame in which the stage found no
/// hand of its side gives `valid = 0`, so the retarget stage holds the hand
/// and counts it, as for a landmark stream that lost the hand.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.JointPrediction")]
pub struct JointPrediction {
    /// `source_id` and `capture_time_ns` are the frame's; `sequence` numbers
    /// this stream (the frame's bus sequence is `frame_sequence`).
    pub header: Header,
    /// The `[[camera]]` the frame came from.
    pub camera: Name,
    /// The hand spec whose joints these are (e.g. `shadow_right`).
    pub hand_spec: Name,
    /// The frame's `FrameHeader::frame_index` and bus sequence.
    pub frame_index: u64,
    pub frame_sequence: u64,
    /// [`crate::side`] of the hand.
    pub side: u8,
    /// 1: the model ran on a hand in this frame; 0: no hand of this side.
    pub valid: u8,
    /// 1: the crop was flipped left-right before the model (a left hand
    /// shown to a model trained on right hands).
    pub flipped: u8,
    /// [`crop_source`].
    pub crop_source: u8,
    /// Valid entries of `joints`, in the spec's DoF order.
    pub count: u32,
    /// The model's output (f32 widened, exactly), rad; locked DoFs at their
    /// locked values. Unfiltered and unchecked: may be non-finite.
    pub joints: [f64; MAX_JOINTS],
    /// The crop: centre x, y and side w, h in pixels, rotation in radians.
    pub crop: [f64; 5],
    /// Crop + model run, ns.
    pub inference_ns: u64,
}

impl Fields for JointPrediction {
    const NAME: &'static str = "JointPrediction";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("camera", &mut self.camera, "the [[camera]]");
        v.name("hand_spec", &mut self.hand_spec, "hand-spec name");
        v.scalar(
            "frame_index",
            &mut self.frame_index,
            "the source's frame index",
        );
        v.scalar(
            "frame_sequence",
            &mut self.frame_sequence,
            "the frame's bus sequence",
        );
        v.scalar("side", &mut self.side, "0 right, 1 left");
        v.scalar(
            "valid",
            &mut self.valid,
            "1 = model ran on a hand, 0 = no hand",
        );
        v.scalar("flipped", &mut self.flipped, "1 = crop flipped left-right");
        v.scalar(
            "crop_source",
            &mut self.crop_source,
            "0 landmarks, 1 config region",
        );
        v.scalar("count", &mut self.count, "valid joint entries");
        let n = joint_count(self.count);
        v.array("joints", &mut self.joints, n, "raw model output, rad");
        v.array(
            "crop",
            &mut self.crop,
            None,
            "cx, cy, w, h px; rotation rad",
        );
        v.scalar("inference_ns", &mut self.inference_ns, "crop + model, ns");
    }
}
