//! The camera stage: one `[[camera]]` source, its frames published once into
//! shared memory on `teleop/camera/<name>/frames` and read in place by every
//! subscriber (`teleopd_bus::FrameOutlet`). Sources: an image folder and a
//! video file (`teleopd-camera`), played at their rate on absolute
//! deadlines (or as fast as possible with `pace = false`), and a V4L2
//! device, at the camera's own pace: opened, streamed, and on a missing
//! device, a read error or a stall closed and opened again with the
//! supervisor's backoff, the stage itself staying up.

use std::time::{Duration, Instant};

use std::path::PathBuf;

use anyhow::{Context, Result};
use teleopd_bus::{Bus, FrameOutlet, Outlet, Wake, monotonic_ns};
use teleopd_camera::v4l2::device::{self as v4l2_device, Camera};
use teleopd_camera::v4l2::{SequenceTracker, capture_time_ns, stall_after_ms};
use teleopd_camera::video::{self, VideoError, VideoInfo, VideoReader};
use teleopd_camera::{ImageFolder, ImageReader};
use teleopd_ipc_schemas::{
    FrameHeader, Header, PixelFormat, StageStatus, service, source_id, stage_state,
};

use crate::config::{CameraConfig, CameraKind, Loaded};
use crate::restart::{RestartDecision, RestartPolicy, RestartState};
use crate::stage::metrics::StageMetrics;
use crate::topology::{StageDef, StageView};

pub const DEF: StageDef = StageDef {
    kind: "camera",
    arg: Some("name"),
    counter_names: &COUNTER_NAMES,
    gauges: &[],
    run: |loaded, _, name| run(loaded, name.unwrap_or_default()),
    view,
};

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    /// Images that could not be read or decoded (skipped, named in the log).
    pub const CORRUPT: usize = 0;
    /// Times the source started over at its first image.
    pub const LOOPS: usize = 1;
    /// Frames due while the stage could not keep up (skipped, not queued).
    pub const LATE: usize = 2;
    /// Times no frame came for the stall timeout (device reopened, decoder restarted).
    pub const STALLS: usize = 3;
    /// A device that could not be opened or failed while streaming (retried with backoff).
    pub const DEVICE_ERRORS: usize = 4;
    /// Frames the driver dropped (gaps in its sequence: the stage fell behind).
    pub const DROPPED: usize = 5;
}

pub const COUNTER_NAMES: [&str; 6] = [
    "corrupt",
    "loops",
    "late",
    "stalls",
    "device_errors",
    "dropped",
];

fn view(s: &StageStatus, _: &[String]) -> StageView {
    let mut line = format!("{:.0}fps", s.rate_hz);
    for (i, what) in [
        (counter::CORRUPT, "corrupt"),
        (counter::STALLS, "stalls"),
        (counter::DEVICE_ERRORS, "device errors"),
    ] {
        if s.counters[i] > 0 {
            line += &format!(" {} {what}", s.counters[i]);
        }
    }
    StageView {
        line,
        json: None,
        state: None,
    }
}

/// `teleopd check`: what each V4L2 camera would run at now, or why it
/// cannot be opened (not an error: the stage waits for the device).
pub fn describe_devices(loaded: &Loaded) -> Vec<String> {
    loaded
        .config
        .cameras
        .iter()
        .map(|c| c.get_ref())
        .filter(|c| c.kind == CameraKind::V4l2)
        .map(|c| {
            let device = c.source_path();
            match v4l2_device::probe(device, &c.v4l2_request()) {
                Ok((info, n)) => format!(
                    "camera {}: {} ({}, {}): {n}",
                    c.name,
                    device.display(),
                    info.driver,
                    info.card
                ),
                Err(e) => format!(
                    "camera {}: not available now ({e}); the stage retries until it is",
                    c.name
                ),
            }
        })
        .collect()
}

/// Where a camera's frames come from.
enum Source {
    Folder {
        folder: ImageFolder,
        reader: ImageReader,
        pixels: Vec<u8>,
        index: usize,
    },
    Video {
        path: PathBuf,
        info: VideoInfo,
        reader: VideoReader,
        stall_ms: Option<u64>,
    },
}

/// What one due frame came to.
enum Step {
    Sent,
    Skipped,
    End,
}

impl Source {
    fn open(cam: &CameraConfig) -> Result<Self> {
        Ok(match cam.kind {
            CameraKind::Folder => Source::Folder {
                folder: ImageFolder::open(&cam.path)?,
                reader: ImageReader::default(),
                pixels: Vec::new(),
                index: 0,
            },
            CameraKind::Video => {
                let info = video::probe(&cam.path)?;
                Source::Video {
                    path: cam.path.clone(),
                    info,
                    reader: VideoReader::open(&cam.path, info)?,
                    stall_ms: cam.stall_ms,
                }
            }
            CameraKind::V4l2 => unreachable!("a device is run by run_device"),
        })
    }

    /// The largest frame it can send (the outlet's size), and its own rate.
    fn frame_bytes_and_fps(&mut self) -> Result<(usize, Option<f64>)> {
        match self {
            Source::Folder { folder, reader, .. } => {
                let max = folder
                    .files()
                    .iter()
                    .filter_map(|f| reader.probe(f).ok())
                    .map(|s| s.rgb8_len())
                    .max()
                    .with_context(|| format!("no readable image in {}", folder.dir().display()))?;
                Ok((max, None))
            }
            Source::Video { info, .. } => Ok((info.size.rgb8_len(), info.fps)),
        }
    }

    /// Start over at the first frame.
    fn restart(&mut self) -> Result<()> {
        match self {
            Source::Folder { index, .. } => *index = 0,
            Source::Video {
                path, info, reader, ..
            } => *reader = VideoReader::open(path, *info)?,
        }
        Ok(())
    }

    /// Publish the next frame, with `header` (its sizes and index filled here).
    fn next(
        &mut self,
        outlet: &FrameOutlet,
        header: Header,
        metrics: &mut StageMetrics,
        name: &str,
    ) -> Result<Step> {
        match self {
            Source::Folder {
                folder,
                reader,
                pixels,
                index,
            } => {
                let Some(path) = folder.files().get(*index) else {
                    return Ok(Step::End);
                };
                let frame_index = *index as u64;
                *index += 1;
                match reader.read_rgb8(path, pixels) {
                    Ok(size) if size.rgb8_len() <= outlet.max_bytes() => {
                        let mut loan = outlet.loan(pixels.len())?;
                        loan.pixels_mut().copy_from_slice(pixels);
                        let mut h =
                            FrameHeader::packed(header, size.width, size.height, PixelFormat::Rgb8);
                        h.frame_index = frame_index;
                        *loan.header_mut() = h;
                        loan.send()?;
                        Ok(Step::Sent)
                    }
                    Ok(size) => {
                        metrics.counters[counter::CORRUPT] += 1;
                        tracing::warn!(
                            camera = name,
                            "{}: {}×{} is larger than the folder's largest readable image at start; skipped",
                            path.display(),
                            size.width,
                            size.height
                        );
                        Ok(Step::Skipped)
                    }
                    Err(e) => {
                        metrics.counters[counter::CORRUPT] += 1;
                        tracing::warn!(camera = name, "{e}; skipped");
                        Ok(Step::Skipped)
                    }
                }
            }
            Source::Video {
                info,
                reader,
                stall_ms,
                ..
            } => {
                let size = info.size;
                // The decoder's first frame waits for FFmpeg's start-up (a
                // busy machine: seconds), the others for the stall timeout.
                let interval = teleopd_camera::v4l2::Interval::of_rate(info.fps.unwrap_or(30.0));
                let stall = stall_after_ms(*stall_ms, interval);
                let wait = if reader.frames() == 0 {
                    stall.max(FIRST_VIDEO_FRAME_MS)
                } else {
                    stall
                };
                reader.set_stall_timeout(Some(Duration::from_millis(wait)));
                // Decoded straight into shared memory: the pipe's bytes land in the loan.
                let mut loan = outlet.loan(size.rgb8_len())?;
                match reader.next_frame(loan.pixels_mut()) {
                    Ok(true) => {
                        let mut h =
                            FrameHeader::packed(header, size.width, size.height, PixelFormat::Rgb8);
                        h.frame_index = reader.frames() - 1;
                        *loan.header_mut() = h;
                        loan.send()?;
                        Ok(Step::Sent)
                    }
                    Ok(false) => Ok(Step::End),
                    Err(e @ VideoError::Stalled { .. }) => {
                        metrics.counters[counter::STALLS] += 1;
                        tracing::warn!(camera = name, "{e}; the decoder is restarted");
                        Ok(Step::End)
                    }
                    Err(e) => {
                        metrics.counters[counter::CORRUPT] += 1;
                        tracing::warn!(camera = name, "{e}; the rest of this pass is skipped");
                        Ok(Step::End)
                    }
                }
            }
        }
    }
}

pub fn run(loaded: &Loaded, name: &str) -> Result<()> {
    let cam = loaded
        .config
        .cameras
        .iter()
        .map(|c| c.get_ref())
        .find(|c| c.name == name)
        .with_context(|| format!("no [[camera]] named {name:?} in the config"))?
        .clone();
    let stage = DEF.kind.to_string() + "-" + name;
    let mut bus = Bus::new(&stage)?;
    bus.set_busy_poll(loaded.config.daemon.busy_poll);
    let status = bus.outlet(&service::stage_status(&stage))?;
    let mut metrics = StageMetrics::new(&stage);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;
    if cam.kind == CameraKind::V4l2 {
        let mut stage = DeviceStage {
            loaded,
            cam: &cam,
            name,
            bus: &bus,
            status: &status,
            metrics: &mut metrics,
            interval_ns,
            id: source_id(&stage),
        };
        return stage.run();
    }
    let mut source = Source::open(&cam).with_context(|| format!("camera {name}"))?;
    let (max_bytes, fps) = source
        .frame_bytes_and_fps()
        .with_context(|| format!("camera {name}"))?;
    let outlet = FrameOutlet::new(&bus, &service::camera_frames(name), max_bytes)?;
    let id = source_id(&stage);
    let rate_hz = cam.rate(fps);
    let period_ns = (1e9 / rate_hz) as u64;
    tracing::info!(camera = name, kind = ?cam.kind, rate_hz, pace = cam.pace, "camera running");

    let mut sequence = 0u64;
    // Frames published since the pass began (skipped ones do not count).
    let mut sent_this_pass = 0u64;
    let mut deadline = monotonic_ns();
    loop {
        metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
        let until = if cam.pace { deadline } else { 0 };
        // Sleep to the deadline; a signal that only interrupts (SIGCONT) does
        // not end it. Unpaced, only look for a termination request.
        loop {
            let now = monotonic_ns();
            let wait = Duration::from_nanos(until.saturating_sub(now).min(interval_ns));
            if bus.wait(&[], wait)? == Wake::Terminate {
                metrics.stopping(&status);
                return Ok(());
            }
            if monotonic_ns() >= until {
                break;
            }
            metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
        }
        let capture = monotonic_ns();
        let header = Header::new(id, sequence, capture, capture);
        match source.next(&outlet, header, &mut metrics, name)? {
            Step::Sent => {
                sequence += 1;
                sent_this_pass += 1;
                metrics.published += 1;
                metrics.latency(monotonic_ns().saturating_sub(capture));
            }
            Step::Skipped => {}
            Step::End => {
                if sent_this_pass == 0 {
                    // Nothing sent in a whole pass: not a camera to loop over
                    // (and no busy loop over unreadable files).
                    anyhow::bail!(
                        "camera {name}: no frame could be read from {}",
                        cam.source_path().display()
                    );
                }
                if cam.r#loop {
                    source.restart().with_context(|| format!("camera {name}"))?;
                    sent_this_pass = 0;
                    metrics.counters[counter::LOOPS] += 1;
                    continue;
                }
                // Played once: stay up (a finished source is not a crash) and report.
                deadline = monotonic_ns() + interval_ns;
                continue;
            }
        }
        deadline += period_ns;
        let now = monotonic_ns();
        if cam.pace && now > deadline + 2 * period_ns {
            // Fell behind (a slow disk, a paused process): skip, don't burst.
            let behind = (now - deadline) / period_ns;
            metrics.counters[counter::LATE] += behind;
            deadline += behind * period_ns;
        }
    }
}

/// FFmpeg's first frame of a pass may take seconds on a loaded machine
/// (its start-up alone is about 0.3 s): only later frames count as a stall
/// at the configured timeout.
const FIRST_VIDEO_FRAME_MS: u64 = 10_000;

/// The longest one wait on the device lasts: status reports and a
/// termination request are seen within it.
const DEVICE_POLL: Duration = Duration::from_millis(100);

/// How a stream from a device ended.
enum Ended {
    Terminate,
    Stalled(u64),
    Failed(v4l2_device::DeviceError),
}

/// A V4L2 camera's stage: open, stream, and on a failure close and open
/// again after the supervisor's backoff (`[daemon] restart_backoff_ms`,
/// doubling to `restart_backoff_max_ms`, fresh after a healthy stream);
/// never a budget that gives up — a camera unplugged for an hour is
/// waited for, with one warning per try.
struct DeviceStage<'a> {
    loaded: &'a Loaded,
    cam: &'a CameraConfig,
    name: &'a str,
    bus: &'a Bus,
    status: &'a Outlet<StageStatus>,
    metrics: &'a mut StageMetrics,
    interval_ns: u64,
    id: u32,
}

impl DeviceStage<'_> {
    fn run(&mut self) -> Result<()> {
        let name = self.name;
        let device = self.cam.source_path().to_path_buf();
        let req = self.cam.v4l2_request();
        let mut retry = RestartState::new(RestartPolicy {
            budget: u32::MAX,
            ..RestartPolicy::from_config(&self.loaded.config.daemon)
        });
        let mut outlet: Option<FrameOutlet> = None;
        let mut frames = SequenceTracker::default();
        let mut sequence = 0u64;
        tracing::info!(camera = name, device = %device.display(), "camera running");
        loop {
            let opened_at = Instant::now();
            match Camera::open(&device, &req) {
                Ok(mut camera) => {
                    let n = camera.negotiated();
                    let info = camera.info();
                    tracing::info!(
                        camera = name,
                        "{} ({}, {}, {}): {n}",
                        device.display(),
                        info.driver,
                        info.card,
                        info.bus
                    );
                    // Sized for this mode; a reopen that set a larger one
                    // replaces it (subscribers keep the service).
                    if outlet.as_ref().is_none_or(|o| o.max_bytes() < n.rgb8_len()) {
                        // The old publisher goes before the new one comes.
                        drop(outlet.take());
                        outlet = Some(FrameOutlet::new(
                            self.bus,
                            &service::camera_frames(name),
                            n.rgb8_len(),
                        )?);
                    }
                    frames.restart();
                    let stall_ms = stall_after_ms(self.cam.stall_ms, n.interval);
                    let outlet = outlet.as_ref().expect("made above");
                    match self.stream(&mut camera, outlet, &mut frames, &mut sequence, stall_ms)? {
                        Ended::Terminate => return Ok(()),
                        Ended::Stalled(ms) => {
                            self.metrics.counters[counter::STALLS] += 1;
                            tracing::warn!(
                                camera = name,
                                "{}: no frame for {ms} ms: stalled; reopening it",
                                device.display()
                            );
                        }
                        Ended::Failed(e) => {
                            self.metrics.counters[counter::DEVICE_ERRORS] += 1;
                            tracing::warn!(camera = name, "{e}; reopening it");
                        }
                    }
                }
                Err(e) => {
                    self.metrics.counters[counter::DEVICE_ERRORS] += 1;
                    tracing::warn!(
                        camera = name,
                        "{e}; retrying in {} ms",
                        retry.backoff().as_millis()
                    );
                }
            }
            let RestartDecision::At(at) = retry.on_exit(opened_at, Instant::now()) else {
                unreachable!("no budget to exhaust");
            };
            if self.idle_until(at)? {
                return Ok(());
            }
        }
    }

    /// Report status until `at`; true on a termination request.
    fn idle_until(&mut self, at: Instant) -> Result<bool> {
        loop {
            self.metrics
                .report_if_due(self.status, self.interval_ns, stage_state::RUNNING)?;
            let left = at.saturating_duration_since(Instant::now());
            if self.bus.wait(&[], left.min(DEVICE_POLL))? == Wake::Terminate {
                self.metrics.stopping(self.status);
                return Ok(true);
            }
            if left.is_zero() {
                return Ok(false);
            }
        }
    }

    fn stream(
        &mut self,
        camera: &mut Camera,
        outlet: &FrameOutlet,
        frames: &mut SequenceTracker,
        sequence: &mut u64,
        stall_ms: u64,
    ) -> Result<Ended> {
        let n = camera.negotiated();
        let stall = Duration::from_millis(stall_ms);
        let mut last_frame = Instant::now();
        loop {
            self.metrics
                .report_if_due(self.status, self.interval_ns, stage_state::RUNNING)?;
            if self.bus.wait(&[], Duration::ZERO)? == Wake::Terminate {
                self.metrics.stopping(self.status);
                return Ok(Ended::Terminate);
            }
            let left = stall.saturating_sub(last_frame.elapsed());
            if left.is_zero() {
                return Ok(Ended::Stalled(stall_ms));
            }
            let frame = match camera.capture(left.min(DEVICE_POLL)) {
                Ok(Some(f)) => f,
                Ok(None) => continue,
                Err(e) => return Ok(Ended::Failed(e)),
            };
            last_frame = Instant::now();
            let now = monotonic_ns();
            let m = frame.meta;
            // The driver's stamp (CLOCK_MONOTONIC, the bus's clock); now if it has none.
            let capture = capture_time_ns(m.flags, m.sec, m.usec, now).unwrap_or(now);
            let (frame_index, missed) = frames.next(m.sequence);
            self.metrics.counters[counter::DROPPED] += missed;
            let mut loan = outlet.loan(n.rgb8_len())?;
            match frame.convert_into(loan.pixels_mut()) {
                Ok(()) => {
                    let header = Header::new(self.id, *sequence, capture, monotonic_ns());
                    let mut h = FrameHeader::packed(header, n.width, n.height, PixelFormat::Rgb8);
                    h.frame_index = frame_index;
                    *loan.header_mut() = h;
                    loan.send()?;
                    *sequence += 1;
                    self.metrics.published += 1;
                    self.metrics.latency(monotonic_ns().saturating_sub(capture));
                }
                Err(e) => {
                    // Unsent: the loan goes back. Logged at a bounded rate
                    // (a camera sending only garbage is 30 a second).
                    let c = &mut self.metrics.counters[counter::CORRUPT];
                    *c += 1;
                    if *c <= 3 || c.is_multiple_of(100) {
                        tracing::warn!(
                            camera = self.name,
                            "{}: frame {frame_index}: {e}; skipped ({} so far)",
                            camera.path().display(),
                            *c
                        );
                    }
                }
            }
        }
    }
}
