//! A hand as a camera's landmark stage found it in one frame: where it is in
//! the image (for drawing it on the video, and the crop later stages cut),
//! next to the metric landmarks it publishes on `teleop/<side>/landmarks`.

use iceoryx2::prelude::ZeroCopySend;

use crate::{Fields, Header, LANDMARKS, Name, Visitor};

/// One hand in one camera frame (`teleop/camera/<name>/hands`). A frame
/// with no hand gives one message with `valid = 0`, so a viewer clears the
/// drawing and every frame has a message.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("teleopd.HandImageLandmarks")]
pub struct HandImageLandmarks {
    /// `capture_time_ns` is the frame's; `sequence` numbers this stream.
    pub header: Header,
    /// The `[[camera]]` the frame came from.
    pub camera: Name,
    /// The frame's `FrameHeader::frame_index` and bus sequence.
    pub frame_index: u64,
    pub frame_sequence: u64,
    /// The frame's size (pixels).
    pub width: u32,
    pub height: u32,
    /// [`crate::side`]: the operator's true hand (the camera's mirroring undone).
    pub side: u8,
    /// 1: a hand; 0: none in this frame.
    pub valid: u8,
    /// 1: its crop came from the palm detector this frame; 0: tracked from the last.
    pub detected: u8,
    /// Which of the frame's hands this is (0, 1), and how many there are.
    pub hand_index: u8,
    pub hand_count: u32,
    /// Landmark model's hand presence, 0..1.
    pub presence: f32,
    /// Confidence in `side`, 0.5..1.
    pub handedness: f32,
    /// 21 MediaPipe landmarks: x, y in pixels of this frame; z relative depth
    /// in pixels (the wrist's is ≈ 0, smaller is nearer the camera).
    pub points: [[f64; 3]; LANDMARKS],
    /// The crop the landmarks were found in: centre x, y and side w, h in
    /// pixels, rotation in radians (image axes, y down).
    pub crop: [f64; 5],
}

impl Fields for HandImageLandmarks {
    const NAME: &'static str = "HandImageLandmarks";
    fn visit<V: Visitor>(&mut self, v: &mut V) {
        v.object("header", &mut self.header, "");
        v.name("camera", &mut self.camera, "the [[camera]]");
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
        v.scalar("width", &mut self.width, "frame width, px");
        v.scalar("height", &mut self.height, "frame height, px");
        v.scalar("side", &mut self.side, "0 right, 1 left (true hand)");
        v.scalar(
            "valid",
            &mut self.valid,
            "1 = a hand, 0 = none in this frame",
        );
        v.scalar(
            "detected",
            &mut self.detected,
            "1 = palm detector ran for it",
        );
        v.scalar(
            "hand_index",
            &mut self.hand_index,
            "which hand of the frame",
        );
        v.scalar("hand_count", &mut self.hand_count, "hands in the frame");
        v.scalar("presence", &mut self.presence, "0..1");
        v.scalar(
            "handedness",
            &mut self.handedness,
            "confidence in side, 0.5..1",
        );
        v.vec3s(
            "points",
            &mut self.points,
            "21 MediaPipe landmarks: x, y px; z relative depth px",
        );
        v.array(
            "crop",
            &mut self.crop,
            None,
            "cx, cy, w, h px; rotation rad",
        );
    }
}
