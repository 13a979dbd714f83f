//! Ingest stages: a source of human hands → `teleop/<side>/landmarks` and
//! `teleop/<side>/wrist_pose`. One process per configured source.

use std::net::UdpSocket;
use std::time::Duration;

use anyhow::{Context, Result};
use glam::{DQuat, DVec3};
use teleopd_bus::{Bus, Outlet, Wake, monotonic_ns};
use teleopd_ipc_schemas::{
    HandLandmarks, Header, StageStatus, WristPose, landmark_format, service, side, source_id,
    stage_state, tracker_status,
};
use teleopd_landmarks::synthetic::{GestureSequence, SequenceOptions};
use teleopd_landmarks::{CanonicalHand, CanonicalizeOptions, LandmarkFormat, LandmarkFrame, Side};
use teleopd_wrist::{StepStatus, WristMapper, WristSample};

use crate::config::{Loaded, SideName, SourceConfig};
use crate::stage::metrics::StageMetrics;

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
}

fn side_name(s: Side) -> &'static str {
    s.name()
}

fn side_byte(s: Side) -> u8 {
    match s {
        Side::Right => side::RIGHT,
        Side::Left => side::LEFT,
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

/// The per-side outlets of an ingest stage.
struct SideOutlets {
    landmarks: Outlet<HandLandmarks>,
    wrist: Outlet<WristPose>,
}

pub struct Ingest {
    bus: Bus,
    name: String,
    source: u32,
    right: SideOutlets,
    left: SideOutlets,
    status: Outlet<StageStatus>,
    metrics: StageMetrics,
    interval_ns: u64,
    opts: CanonicalizeOptions,
}

impl Ingest {
    fn new(loaded: &Loaded, name: &str) -> Result<Self> {
        let mut bus = Bus::new(&format!("ingest-{name}"))?;
        bus.set_busy_poll(loaded.config.daemon.busy_poll);
        let outlets = |s: &str| -> Result<SideOutlets> {
            Ok(SideOutlets {
                landmarks: bus.outlet(&service::landmarks(s))?,
                wrist: bus.outlet(&service::wrist_pose(s))?,
            })
        };
        let right = outlets("right")?;
        let left = outlets("left")?;
        let status = bus.outlet(&service::stage_status(&format!("ingest-{name}")))?;
        Ok(Self {
            name: name.to_string(),
            source: source_id(name),
            right,
            left,
            status,
            metrics: StageMetrics::new(&format!("ingest-{name}")),
            interval_ns: loaded.config.daemon.status_interval_ms * 1_000_000,
            opts: CanonicalizeOptions::default(),
            bus,
        })
    }

    fn outlets(&self, s: Side) -> &SideOutlets {
        match s {
            Side::Right => &self.right,
            Side::Left => &self.left,
        }
    }

    /// Canonicalise and publish one hand; a bad hand is counted, not fatal.
    fn publish_hand(
        &mut self,
        frame: &LandmarkFrame,
        sequence: u64,
        capture_ns: u64,
        status: u32,
        confidence: f32,
    ) -> Option<CanonicalHand> {
        self.metrics.received += 1;
        let hand = match frame.canonicalize(&self.opts) {
            Ok(h) => h,
            Err(e) => {
                self.metrics.rejected += 1;
                self.metrics.counters[counter::BAD_HANDS] += 1;
                tracing::debug!(source = %self.name, "bad hand skipped: {e}");
                return None;
            }
        };
        let (rot, pos) = hand.wrist_in_input;
        let mut points = [[0.0; 3]; 21];
        for (o, p) in points.iter_mut().zip(hand.points.iter()) {
            *o = p.to_array();
        }
        let msg = HandLandmarks {
            header: Header::new(self.source, sequence, capture_ns, monotonic_ns()),
            side: side_byte(frame.side),
            format: format_byte(frame.format),
            valid: 1,
            _pad: 0,
            tracker_status: status,
            confidence,
            _pad2: 0,
            points,
            wrist_position: pos.to_array(),
            wrist_orientation: rot.to_array(),
        };
        match self.outlets(frame.side).landmarks.send(&msg) {
            Ok(()) => {
                self.metrics.published += 1;
                self.metrics
                    .latency(msg.header.publish_time_ns.saturating_sub(capture_ns));
            }
            Err(e) => {
                self.metrics.dropped += 1;
                tracing::warn!("publishing landmarks: {e}");
            }
        }
        Some(hand)
    }

    /// A frame the source lost: published as `valid = 0` so the stream stays
    /// contiguous (sequence gaps then mean transport loss only) and the drop
    /// is visible in recordings.
    fn publish_lost(&mut self, s: Side, sequence: u64, capture_ns: u64) {
        let msg = HandLandmarks {
            header: Header::new(self.source, sequence, capture_ns, monotonic_ns()),
            side: side_byte(s),
            format: landmark_format::SYNTHETIC,
            valid: 0,
            _pad: 0,
            tracker_status: tracker_status::HELD,
            confidence: 0.0,
            _pad2: 0,
            points: [[0.0; 3]; 21],
            wrist_position: [0.0; 3],
            wrist_orientation: [0.0, 0.0, 0.0, 1.0],
        };
        if self.outlets(s).landmarks.send(&msg).is_err() {
            self.metrics.dropped += 1;
        }
    }

    fn publish_wrist(
        &mut self,
        s: Side,
        mapper: &mut WristMapper,
        sequence: u64,
        capture_ns: u64,
        t_ns: u64,
    ) {
        let step = mapper.step(t_ns);
        if step.status == StepStatus::Stale {
            self.metrics.counters[counter::WRIST_STALE] += 1;
        }
        if step.clamped {
            self.metrics.counters[counter::WRIST_CLAMPED] += 1;
        }
        let Some(pose) = step.pose else { return };
        let msg = WristPose {
            header: Header::new(self.source, sequence, capture_ns, monotonic_ns()),
            side: side_byte(s),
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
        if self.outlets(s).wrist.send(&msg).is_err() {
            self.metrics.dropped += 1;
        }
    }

    fn tick_status(&mut self) {
        let _ = self
            .metrics
            .report_if_due(&self.status, self.interval_ns, stage_state::RUNNING);
    }
}

fn to_side(s: SideName) -> Side {
    match s {
        SideName::Right => Side::Right,
        SideName::Left => Side::Left,
    }
}

pub fn run(loaded: &Loaded, name: &str) -> Result<()> {
    let index = loaded
        .source_names()
        .iter()
        .position(|n| n == name)
        .with_context(|| format!("no source named {name:?} in the config"))?;
    let source = loaded.sources()[index].clone();
    let mut ingest = Ingest::new(loaded, name)?;
    let mut mapper = WristMapper::new(loaded.config.wrist).context("[wrist] config")?;
    let result = match source {
        SourceConfig::Synthetic {
            side,
            rate_hz,
            seed,
            noise,
            ..
        } => run_synthetic(
            &mut ingest,
            &mut mapper,
            to_side(side),
            rate_hz,
            seed,
            noise,
        ),
        SourceConfig::File {
            path,
            speed,
            r#loop,
            ..
        } => run_file(&mut ingest, &path, speed, r#loop),
        SourceConfig::Udp { bind, rate_hz, .. } => {
            run_udp(&mut ingest, &bind, rate_hz, loaded.config.wrist)
        }
    };
    ingest.metrics.stopping(&ingest.status);
    result
}

/// Sleep until `deadline_ns` (monotonic) or a termination request.
fn sleep_until(bus: &Bus, deadline_ns: u64) -> Result<Wake> {
    let now = monotonic_ns();
    let d = Duration::from_nanos(deadline_ns.saturating_sub(now));
    Ok(bus.wait(&[], d)?)
}

fn run_synthetic(
    ingest: &mut Ingest,
    mapper: &mut WristMapper,
    s: Side,
    rate_hz: f64,
    seed: u64,
    noise: bool,
) -> Result<()> {
    let mut opts = if noise {
        SequenceOptions::sensor_like(seed, s)
    } else {
        SequenceOptions {
            seed,
            side: s,
            ..SequenceOptions::default()
        }
    };
    opts.rate_hz = rate_hz;
    let seq = GestureSequence::demo(opts);
    let period_ns = (1e9 / rate_hz) as u64;
    // Frame index = tick of the monotonic clock: a restarted source carries on
    // the same gesture and sequence numbers, so downstream gap counters see
    // exactly how many frames the outage cost.
    let mut index: u64 = monotonic_ns() / period_ns + 1;
    tracing::info!(source = %ingest.name, side = side_name(s), rate_hz, "synthetic source running");
    loop {
        let deadline = index * period_ns;
        if sleep_until(&ingest.bus, deadline)? == Wake::Terminate {
            return Ok(());
        }
        let capture = monotonic_ns();
        if capture > deadline + 2 * period_ns {
            // Fell behind (suspended, overloaded): skip, don't burst.
            index = capture / period_ns;
        }
        match seq.observe(index, LandmarkFormat::MediapipeWorld) {
            Some(frame) => {
                let lf = frame.to_landmark_frame();
                let sample = seq.sample(frame.t);
                if ingest
                    .publish_hand(
                        &lf,
                        index,
                        capture,
                        tracker_status::ACTIVE | tracker_status::POSITION_VALID,
                        1.0,
                    )
                    .is_some()
                {
                    let (q, p) = sample.wrist_in_camera;
                    let _ = mapper.push(WristSample {
                        t_ns: capture,
                        position: p,
                        orientation: q,
                        valid: true,
                    });
                }
            }
            None => {
                ingest.metrics.counters[counter::DROPPED_FRAMES] += 1;
                ingest.publish_lost(s, index, capture);
            }
        }
        ingest.publish_wrist(s, mapper, index, capture, capture);
        ingest.tick_status();
        index += 1;
    }
}

fn run_file(ingest: &mut Ingest, path: &std::path::Path, speed: f64, looping: bool) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut frames = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match LandmarkFrame::from_json_line(line) {
            Ok(f) => frames.push(f),
            Err(e) => {
                ingest.metrics.rejected += 1;
                tracing::warn!("{}:{}: skipped: {e}", path.display(), i + 1);
            }
        }
    }
    anyhow::ensure!(!frames.is_empty(), "{}: no usable frames", path.display());
    let t0 = frames[0].t;
    let mut sequence = 0u64;
    loop {
        let start = monotonic_ns();
        for f in &frames {
            let due = start + (((f.t - t0).max(0.0) / speed) * 1e9) as u64;
            if sleep_until(&ingest.bus, due)? == Wake::Terminate {
                return Ok(());
            }
            ingest.publish_hand(
                f,
                sequence,
                monotonic_ns(),
                tracker_status::ACTIVE | tracker_status::POSITION_VALID,
                1.0,
            );
            ingest.tick_status();
            sequence += 1;
        }
        if !looping {
            tracing::info!("{}: end of file", path.display());
            // Stay up (the supervisor would restart an exited stage) but idle.
            loop {
                if ingest.bus.wait(&[], Duration::from_millis(500))? == Wake::Terminate {
                    return Ok(());
                }
                ingest.tick_status();
            }
        }
    }
}

fn run_udp(
    ingest: &mut Ingest,
    bind: &str,
    rate_hz: f64,
    wrist: teleopd_wrist::WristMapConfig,
) -> Result<()> {
    use teleopd_tracker_protocol::{MAX_DATAGRAM, PacketError, SequenceFilter, parse_datagram};
    let socket = UdpSocket::bind(bind).with_context(|| format!("binding UDP {bind}"))?;
    tracing::info!(source = %ingest.name, %bind, "UDP tracker source listening");
    let mut mappers = [WristMapper::new(wrist)?, WristMapper::new(wrist)?];
    let mut filter = SequenceFilter::new(teleopd_tracker_protocol::SequenceConfig::default());
    // One byte more than the limit, to tell oversized datagrams from full ones.
    let mut buf = vec![0u8; MAX_DATAGRAM + 1];
    let period_ns = (1e9 / rate_hz) as u64;
    let mut next_tick = monotonic_ns() + period_ns;
    let mut have_data = [false; 2];
    let mut last_seq = [0u64; 2];
    // Headset clock − local clock, from the latest packet: step times are
    // converted into headset time so resampling happens in its time base.
    let mut clock_offset = [0i128; 2];
    loop {
        let now = monotonic_ns();
        // Block in recv until the next control tick (or 200 ms when idle).
        let timeout = if have_data.iter().any(|h| *h) {
            next_tick.saturating_sub(now).max(100_000)
        } else {
            200_000_000
        };
        socket.set_read_timeout(Some(Duration::from_nanos(timeout)))?;
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                let capture = monotonic_ns();
                if n > MAX_DATAGRAM {
                    ingest.metrics.counters[counter::OVERSIZED] += 1;
                    ingest.metrics.rejected += 1;
                    tracing::warn!(%from, "oversized datagram ({} > {MAX_DATAGRAM} bytes) dropped", n);
                } else {
                    match parse_datagram(&buf[..n]) {
                        Err(e) => {
                            ingest.metrics.rejected += 1;
                            let slot = if matches!(e, PacketError::TooLarge { .. }) {
                                counter::OVERSIZED
                            } else {
                                counter::BAD_PACKETS
                            };
                            ingest.metrics.counters[slot] += 1;
                            tracing::warn!(%from, "bad tracker datagram: {e}");
                        }
                        Ok(packet) => {
                            let class = filter.classify(&packet);
                            if !class.is_accepted() {
                                ingest.metrics.dropped += 1;
                                let slot = if matches!(
                                    class,
                                    teleopd_tracker_protocol::SeqClass::Duplicate
                                ) {
                                    counter::DUPLICATE
                                } else {
                                    counter::OUT_OF_ORDER
                                };
                                ingest.metrics.counters[slot] += 1;
                            } else {
                                for (s, hand) in packet.hands() {
                                    let si = usize::from(s == Side::Left);
                                    if !hand.active {
                                        continue;
                                    }
                                    if let Err(e) = hand.validate(s) {
                                        ingest.metrics.rejected += 1;
                                        ingest.metrics.counters[counter::BAD_HANDS] += 1;
                                        tracing::warn!("bad {s} hand: {e}");
                                        continue;
                                    }
                                    let lf = hand
                                        .to_landmark_frame(s, packet.timestamp_ns as f64 * 1e-9);
                                    ingest.publish_hand(
                                        &lf,
                                        packet.sequence,
                                        capture,
                                        tracker_status::ACTIVE
                                            | tracker_status::POSITION_VALID
                                            | tracker_status::ORIENTATION_VALID,
                                        1.0,
                                    );
                                    let w = hand.wrist;
                                    let sample = WristSample {
                                        t_ns: packet.timestamp_ns,
                                        position: DVec3::new(
                                            w.position[0] as f64,
                                            w.position[1] as f64,
                                            w.position[2] as f64,
                                        ),
                                        orientation: DQuat::from_xyzw(
                                            w.orientation[0] as f64,
                                            w.orientation[1] as f64,
                                            w.orientation[2] as f64,
                                            w.orientation[3] as f64,
                                        )
                                        .normalize(),
                                        valid: true,
                                    };
                                    if mappers[si].push(sample).is_err() {
                                        ingest.metrics.counters[counter::WRIST_STALE] += 1;
                                    }
                                    have_data[si] = true;
                                    clock_offset[si] =
                                        i128::from(packet.timestamp_ns) - i128::from(capture);
                                    last_seq[si] = packet.sequence;
                                }
                            }
                        }
                    }
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => tracing::warn!("UDP receive: {e}"),
        }
        if ingest.bus.wait(&[], Duration::ZERO)? == Wake::Terminate {
            return Ok(());
        }
        let now = monotonic_ns();
        if now >= next_tick {
            // Resample the wrist at the control rate, in headset time.
            for (si, s) in [Side::Right, Side::Left].into_iter().enumerate() {
                if have_data[si] {
                    let t = (i128::from(now) + clock_offset[si]).max(0) as u64;
                    ingest.publish_wrist(s, &mut mappers[si], last_seq[si], now, t);
                }
            }
            next_tick = now + period_ns;
        }
        ingest.tick_status();
    }
}
