//! The ingest stage's core: a source of human hands (a synthetic gesture
//! sample, a landmark-file frame, a tracker datagram) → the
//! `teleop/<side>/landmarks` and `teleop/<side>/wrist_pose` messages.
//!
//! Header sequences: the synthetic and file sources number their frames
//! themselves (the synthetic index follows the clock, so an outage shows as
//! a gap). The UDP source numbers each published stream itself, +1 per
//! message per stream: a sender's sequence numbers are its own business
//! (counted in `sender_gaps` / `sender_restarts`) and never reach the bus, so
//! a gap downstream means bus loss only.

mod udp;

use teleopd_ipc_schemas::{
    HandLandmarks, Header, WristPose, landmark_format, source_id, tracker_status,
};
use teleopd_landmarks::synthetic::GestureSequence;
use teleopd_landmarks::{CanonicalHand, CanonicalizeOptions, LandmarkFormat, LandmarkFrame, Side};
use teleopd_wrist::{StepStatus, WristMapConfig, WristMapper, WristSample};

use crate::metrics::StageMetrics;
use crate::{Clock, StageError};

pub use udp::{KernelDrops, UdpCore, UdpSettings};

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    pub const BAD_PACKETS: usize = 0;
    pub const OVERSIZED: usize = 1;
    pub const OUT_OF_ORDER: usize = 2;
    pub const DUPLICATE: usize = 3;
    pub const BAD_HANDS: usize = 4;
    pub const DROPPED_FRAMES: usize = 5;
    pub const WRIST_STALE: usize = 6;
    pub const WRIST_CLAMPED: usize = 7;
    /// UDP: datagrams from a sender other than the one holding the hand.
    pub const FOREIGN_DATAGRAMS: usize = 8;
    /// UDP: datagrams from peers not on the `allow` list.
    pub const NOT_ALLOWED: usize = 9;
    /// UDP with `key_file`: unsigned, wrongly keyed or forged datagrams.
    pub const UNAUTHENTICATED: usize = 10;
    /// UDP with `key_file`: authentic datagrams whose timestamp did not advance.
    pub const REPLAYED: usize = 11;
    /// UDP: datagrams the kernel dropped (socket receive buffer full).
    pub const KERNEL_DROPS: usize = 12;
    /// UDP: another sender took the hand after the holder fell silent.
    pub const HANDOVERS: usize = 13;
    /// UDP: datagrams the sender numbered but that never arrived.
    pub const SENDER_GAPS: usize = 14;
    /// UDP: the sender's numbering restarted (or jumped beyond `MAX_SEQUENCE_GAP`).
    pub const SENDER_RESTARTS: usize = 15;
}

/// Names of the [`counter`] slots, as `teleopd status` shows them.
pub const COUNTER_NAMES: [&str; 16] = [
    "bad_packets",
    "oversized",
    "out_of_order",
    "duplicate",
    "bad_hands",
    "dropped_frames",
    "wrist_stale",
    "wrist_clamped",
    "foreign_datagrams",
    "not_allowed",
    "unauthenticated",
    "replayed",
    "kernel_drops",
    "handovers",
    "sender_gaps",
    "sender_restarts",
];

/// The stage name of source `source`.
pub fn stage_name(source: &str) -> String {
    format!("ingest-{source}")
}

/// One message for the bus.
#[derive(Debug, Clone, Copy)]
pub enum IngestOutput<'a> {
    Landmarks(&'a HandLandmarks),
    Wrist(&'a WristPose),
}

/// Takes each output to the bus; returns whether it was delivered.
pub type Emit<'e> = dyn FnMut(IngestOutput<'_>) -> bool + 'e;

/// Who numbers the published messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Numbering {
    /// The sequence the caller passes (the source's own frame index).
    FromSource,
    /// +1 per message per stream (the UDP source: a sender must not control
    /// downstream counters).
    Own,
}

/// The `teleop/<side>/landmarks` message of a canonicalised hand.
pub fn landmarks_message(
    hand: &CanonicalHand,
    side: Side,
    format: LandmarkFormat,
    header: Header,
    status: u32,
    confidence: f32,
) -> HandLandmarks {
    let (rot, pos) = hand.wrist_in_input;
    let mut points = [[0.0; 3]; 21];
    for (o, p) in points.iter_mut().zip(hand.points.iter()) {
        *o = p.to_array();
    }
    HandLandmarks {
        header,
        side: side.to_byte(),
        format: format_byte(format),
        valid: 1,
        _pad: 0,
        tracker_status: status,
        confidence,
        _pad2: 0,
        points,
        wrist_position: pos.to_array(),
        wrist_orientation: rot.to_array(),
    }
}

/// The "hand lost" message (`valid = 0`) of side `side`.
pub fn lost_message(side: Side, header: Header) -> HandLandmarks {
    HandLandmarks {
        header,
        side: side.to_byte(),
        format: landmark_format::SYNTHETIC,
        valid: 0,
        _pad: 0,
        tracker_status: tracker_status::HELD,
        confidence: 0.0,
        _pad2: 0,
        points: [[0.0; 3]; 21],
        wrist_position: [0.0; 3],
        wrist_orientation: [0.0, 0.0, 0.0, 1.0],
    }
}

fn format_byte(f: LandmarkFormat) -> u8 {
    match f {
        LandmarkFormat::MediapipeWorld => landmark_format::MEDIAPIPE_WORLD,
        LandmarkFormat::OpenXr26 => landmark_format::OPENXR26,
        LandmarkFormat::WebXr25 => landmark_format::WEBXR25,
        LandmarkFormat::Canonical21 => landmark_format::CANONICAL21,
    }
}

fn side_index(s: Side) -> usize {
    usize::from(s == Side::Left)
}

/// One side's streams: their numbering and its wrist mapper.
struct SideStreams {
    landmarks_seq: u64,
    wrist_seq: u64,
    mapper: WristMapper,
}

/// Everything an ingest stage does to its source's hands, without the bus.
pub struct IngestCore {
    name: String,
    source: u32,
    opts: CanonicalizeOptions,
    numbering: Numbering,
    sides: [SideStreams; 2],
}

fn next(counter: &mut u64) -> u64 {
    let n = *counter;
    *counter += 1;
    n
}

impl IngestCore {
    /// The core of source `name` (its `source_id` stamps every header).
    pub fn new(
        name: &str,
        wrist: WristMapConfig,
        numbering: Numbering,
    ) -> Result<Self, StageError> {
        let mapper = || {
            WristMapper::new(wrist).map_err(|e| StageError::Config {
                what: "[wrist]".into(),
                message: e.to_string(),
            })
        };
        let streams = || -> Result<SideStreams, StageError> {
            Ok(SideStreams {
                landmarks_seq: 0,
                wrist_seq: 0,
                mapper: mapper()?,
            })
        };
        Ok(Self {
            name: name.to_string(),
            source: source_id(name),
            opts: CanonicalizeOptions::default(),
            numbering,
            sides: [streams()?, streams()?],
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    fn landmarks_sequence(&mut self, s: Side, input: u64) -> u64 {
        match self.numbering {
            Numbering::FromSource => input,
            Numbering::Own => next(&mut self.sides[side_index(s)].landmarks_seq),
        }
    }

    fn wrist_sequence(&mut self, s: Side, input: u64) -> u64 {
        match self.numbering {
            Numbering::FromSource => input,
            Numbering::Own => next(&mut self.sides[side_index(s)].wrist_seq),
        }
    }

    /// Canonicalise and publish one hand; a bad hand is counted, not fatal.
    #[allow(clippy::too_many_arguments)]
    pub fn hand(
        &mut self,
        frame: &LandmarkFrame,
        sequence: u64,
        capture_ns: u64,
        clock: Clock<'_>,
        status: u32,
        confidence: f32,
        metrics: &mut StageMetrics,
        emit: &mut Emit<'_>,
    ) -> Option<CanonicalHand> {
        metrics.received += 1;
        let hand = match frame.canonicalize(&self.opts) {
            Ok(h) => h,
            Err(e) => {
                metrics.rejected += 1;
                metrics.counters[counter::BAD_HANDS] += 1;
                tracing::debug!(source = %self.name, "bad hand skipped: {e}");
                return None;
            }
        };
        let sequence = self.landmarks_sequence(frame.side, sequence);
        let now_ns = clock();
        let msg = landmarks_message(
            &hand,
            frame.side,
            frame.format,
            Header::new(self.source, sequence, capture_ns, now_ns),
            status,
            confidence,
        );
        if emit(IngestOutput::Landmarks(&msg)) {
            metrics.published += 1;
            metrics.latency(now_ns.saturating_sub(capture_ns));
        } else {
            metrics.dropped += 1;
        }
        Some(hand)
    }

    /// A frame the source lost: published as `valid = 0` so the stream stays
    /// contiguous (sequence gaps then mean transport loss only) and the drop
    /// is visible in recordings.
    pub fn lost(
        &mut self,
        s: Side,
        sequence: u64,
        capture_ns: u64,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut Emit<'_>,
    ) {
        metrics.counters[counter::DROPPED_FRAMES] += 1;
        let now_ns = clock();
        let sequence = self.landmarks_sequence(s, sequence);
        let msg = lost_message(s, Header::new(self.source, sequence, capture_ns, now_ns));
        if !emit(IngestOutput::Landmarks(&msg)) {
            metrics.dropped += 1;
        }
    }

    /// A wrist sample of side `s` for the mapper; a stale one is counted.
    pub fn push_wrist(&mut self, s: Side, sample: WristSample, metrics: &mut StageMetrics) {
        if self.sides[side_index(s)].mapper.push(sample).is_err() {
            metrics.counters[counter::WRIST_STALE] += 1;
        }
    }

    /// A new tracker took over: forget the old one's samples and clock, keep
    /// the applied pose (so the next pose is clamped, not snapped to).
    pub fn reanchor_wrists(&mut self) {
        for s in &mut self.sides {
            s.mapper.reanchor();
        }
    }

    /// The mapped wrist pose of side `s` at `t_ns` (the source's time base),
    /// published stamped `capture_ns`.
    #[allow(clippy::too_many_arguments)]
    pub fn wrist(
        &mut self,
        s: Side,
        sequence: u64,
        capture_ns: u64,
        t_ns: u64,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut Emit<'_>,
    ) {
        let step = self.sides[side_index(s)].mapper.step(t_ns);
        if step.status == StepStatus::Stale {
            metrics.counters[counter::WRIST_STALE] += 1;
        }
        if step.clamped {
            metrics.counters[counter::WRIST_CLAMPED] += 1;
        }
        let Some(pose) = step.pose else { return };
        let sequence = self.wrist_sequence(s, sequence);
        let msg = WristPose {
            header: Header::new(self.source, sequence, capture_ns, clock()),
            side: s.to_byte(),
            updated: u8::from(matches!(
                step.status,
                StepStatus::Updated | StepStatus::Held
            )),
            clamped: u8::from(step.clamped),
            _pad: 0,
            status: if step.status == StepStatus::Stale {
                tracker_status::HELD
            } else {
                tracker_status::ACTIVE
                    | tracker_status::POSITION_VALID
                    | tracker_status::ORIENTATION_VALID
            },
            position: pose.position.to_array(),
            orientation: pose.orientation.to_array(),
        };
        if !emit(IngestOutput::Wrist(&msg)) {
            metrics.dropped += 1;
        }
    }

    /// Frame `index` of a synthetic gesture sequence, captured at `capture_ns`: the hand
    /// (or its loss), its wrist sample, and the mapped wrist pose.
    #[allow(clippy::too_many_arguments)]
    pub fn synthetic(
        &mut self,
        seq: &GestureSequence,
        s: Side,
        index: u64,
        capture_ns: u64,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut Emit<'_>,
    ) {
        match seq.observe(index, LandmarkFormat::MediapipeWorld) {
            Some(frame) => {
                let lf = frame.to_landmark_frame();
                let sample = seq.sample(frame.t);
                let status = tracker_status::ACTIVE | tracker_status::POSITION_VALID;
                if self
                    .hand(&lf, index, capture_ns, clock, status, 1.0, metrics, emit)
                    .is_some()
                {
                    let (q, p) = sample.wrist_in_camera;
                    self.push_wrist(
                        s,
                        WristSample {
                            t_ns: capture_ns,
                            position: p,
                            orientation: q,
                            valid: true,
                        },
                        metrics,
                    );
                }
            }
            None => self.lost(s, index, capture_ns, clock, metrics, emit),
        }
        self.wrist(s, index, capture_ns, capture_ns, clock, metrics, emit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleopd_landmarks::synthetic::SequenceOptions;

    fn run_synthetic(core: &mut IngestCore, frames: u64) -> Vec<(bool, u64, u8)> {
        let seq = GestureSequence::demo(SequenceOptions::sensor_like(7, Side::Right));
        let mut m = StageMetrics::new("ingest-test", 0);
        let mut out = Vec::new();
        for i in 0..frames {
            let t = 1_000_000 * i;
            core.synthetic(&seq, Side::Right, i, t, &|| t, &mut m, &mut |o| {
                match o {
                    IngestOutput::Landmarks(l) => out.push((true, l.header.sequence, l.valid)),
                    IngestOutput::Wrist(w) => out.push((false, w.header.sequence, w.updated)),
                }
                true
            });
        }
        assert_eq!(m.published + m.counters[counter::DROPPED_FRAMES], frames);
        out
    }

    #[test]
    fn synthetic_frames_keep_the_source_index_and_mark_lost_frames() {
        let mut core = IngestCore::new(
            "synthetic",
            WristMapConfig::default(),
            Numbering::FromSource,
        )
        .unwrap();
        let out = run_synthetic(&mut core, 300);
        let landmarks: Vec<_> = out.iter().filter(|o| o.0).collect();
        assert_eq!(
            landmarks.len(),
            300,
            "one landmark message per frame, lost or not"
        );
        for (i, l) in landmarks.iter().enumerate() {
            assert_eq!(l.1, i as u64);
        }
        assert!(
            landmarks.iter().any(|l| l.2 == 0),
            "sensor-like frames are lost sometimes"
        );
        assert!(out.iter().any(|o| !o.0), "wrist poses");
    }

    #[test]
    fn own_numbering_is_consecutive_per_stream() {
        let mut core = IngestCore::new("udp", WristMapConfig::default(), Numbering::Own).unwrap();
        let out = run_synthetic(&mut core, 200);
        for stream in [true, false] {
            let seqs: Vec<u64> = out.iter().filter(|o| o.0 == stream).map(|o| o.1).collect();
            assert!(!seqs.is_empty());
            assert!(
                seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
                "{seqs:?}"
            );
        }
    }
}
