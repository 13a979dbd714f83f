//! The recorder stage loop the binary runs.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::time::{Duration, Instant};

use teleopd_bus::{Bus, BusError, Inlet, StreamInfo, Wake, Wakeable};
use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, HandState, JointTargets, StageStatus, WristPose,
};

use crate::codec::Message;
use crate::{MessageKind, Recorder, RecorderError, RecorderOptions, RecordingSummary, ServiceSpec};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("subscribing: {0}")]
    Bus(#[from] BusError),
    #[error(transparent)]
    Recorder(#[from] RecorderError),
}

enum AnyInlet {
    Landmarks(Inlet<HandLandmarks>),
    Wrist(Inlet<WristPose>),
    Targets(Inlet<JointTargets>),
    Command(Inlet<HandCommand>),
    State(Inlet<HandState>),
    Status(Inlet<StageStatus>),
}

impl AnyInlet {
    fn open(bus: &Bus, s: &ServiceSpec) -> Result<Self, BusError> {
        Ok(match s.kind {
            MessageKind::HandLandmarks => AnyInlet::Landmarks(bus.inlet(&s.service)?),
            MessageKind::WristPose => AnyInlet::Wrist(bus.inlet(&s.service)?),
            MessageKind::JointTargets => AnyInlet::Targets(bus.inlet(&s.service)?),
            MessageKind::HandCommand => AnyInlet::Command(bus.inlet(&s.service)?),
            MessageKind::HandState => AnyInlet::State(bus.inlet(&s.service)?),
            MessageKind::StageStatus => AnyInlet::Status(bus.inlet(&s.service)?),
        })
    }

    fn wakeable(&self) -> &dyn Wakeable {
        match self {
            AnyInlet::Landmarks(i) => i,
            AnyInlet::Wrist(i) => i,
            AnyInlet::Targets(i) => i,
            AnyInlet::Command(i) => i,
            AnyInlet::State(i) => i,
            AnyInlet::Status(i) => i,
        }
    }

    /// Record everything waiting on this inlet.
    fn drain(&self, idx: usize, rec: &mut Recorder) -> Result<(), RunError> {
        fn go<T: Message>(i: &Inlet<T>, idx: usize, rec: &mut Recorder) -> Result<(), RunError> {
            while let Some(m) = i.try_recv()? {
                rec.record(idx, &m)?;
            }
            Ok(())
        }
        match self {
            AnyInlet::Landmarks(i) => go(i, idx, rec),
            AnyInlet::Wrist(i) => go(i, idx, rec),
            AnyInlet::Targets(i) => go(i, idx, rec),
            AnyInlet::Command(i) => go(i, idx, rec),
            AnyInlet::State(i) => go(i, idx, rec),
            AnyInlet::Status(i) => go(i, idx, rec),
        }
    }
}

/// Says how to record a discovered stream (`None`: leave it out).
type Accept<'a> = Box<dyn FnMut(&StreamInfo, MessageKind) -> Option<ServiceSpec> + 'a>;

/// How the recorder picks up streams that appear while it runs.
pub struct Discovery<'a> {
    interval: Duration,
    accept: Accept<'a>,
    /// Streams that could not be opened (other QoS settings): not retried.
    unusable: Vec<String>,
}

impl<'a> Discovery<'a> {
    /// List the bus every `interval`; `accept` says how to record a stream of
    /// a known message kind that is not recorded yet (`None`: leave it out).
    pub fn new(
        interval: Duration,
        accept: impl FnMut(&StreamInfo, MessageKind) -> Option<ServiceSpec> + 'a,
    ) -> Self {
        Self {
            interval,
            accept: Box::new(accept),
            unusable: Vec::new(),
        }
    }

    /// Every `teleop/…` stream of a known kind, without joint names.
    pub fn all_teleop_streams(interval: Duration) -> Self {
        Self::new(interval, |info, kind| {
            info.service
                .starts_with("teleop/")
                .then(|| ServiceSpec::new(info.service.clone(), kind))
        })
    }

    /// Streams to add now: listed, of a known kind, not recorded yet, accepted.
    fn find(&mut self, streams: &[StreamInfo], recorded: &[ServiceSpec]) -> Vec<ServiceSpec> {
        streams
            .iter()
            .filter(|i| !recorded.iter().any(|r| r.service == i.service))
            .filter(|i| !self.unusable.contains(&i.service))
            .filter_map(|i| {
                let kind = MessageKind::from_bus_type_name(&i.type_name)?;
                (self.accept)(i, kind)
            })
            .collect()
    }
}

/// Lists the bus every `interval` on its own thread (listing reads every
/// service's static config file: work kept off the recording loop) until
/// `stop`; each listing goes to `tx`, newest only.
fn list_streams_every(interval: Duration, stop: &AtomicBool, tx: &SyncSender<Vec<StreamInfo>>) {
    let step = Duration::from_millis(20).min(interval);
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(step);
        if last.elapsed() < interval {
            continue;
        }
        last = Instant::now();
        match teleopd_bus::list_streams() {
            // Full: the loop has not taken the previous listing yet; skip.
            Ok(streams) => _ = tx.try_send(streams),
            Err(e) => tracing::warn!("recorder: {e}"),
        }
    }
}

/// Sets the flag when dropped (every way out of the recording loop).
struct StopOnDrop<'a>(&'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Record `services` from `bus` into `out_dir` until SIGTERM/SIGINT (seen by
/// [`Bus::wait`]) or until `tick` returns false.
///
/// Every service is subscribed at start (services that have no publisher yet
/// are created, so sources started later are recorded from their first
/// message; the supervisor starts the recorder before the sources). With
/// `discovery`, streams that appear later are added as they are found.
///
/// `tick` is called at least every 250 ms with the recorder (for status:
/// [`Recorder::gaps`], [`Recorder::messages`], [`Recorder::files`]).
///
/// A write error (disk full, unwritable path) is logged, ends recording, and
/// is returned; the files up to the last flush stay readable (`teleopd recover`).
/// On a clean stop the file is finished (summary, `teleopd.gaps`).
pub fn run_recorder(
    bus: &Bus,
    services: &[ServiceSpec],
    out_dir: &Path,
    options: RecorderOptions,
    mut discovery: Option<Discovery<'_>>,
    mut tick: impl FnMut(&Recorder) -> bool,
) -> Result<RecordingSummary, RunError> {
    let mut inlets = services
        .iter()
        .map(|s| AnyInlet::open(bus, s))
        .collect::<Result<Vec<_>, _>>()?;
    let wait =
        (options.flush_interval / 2).clamp(Duration::from_millis(1), Duration::from_millis(250));
    let mut rec = Recorder::create(out_dir, services, options).inspect_err(|e| {
        tracing::error!("recorder: {e}");
    })?;
    tracing::info!(
        "recording {} services into {}",
        services.len(),
        rec.files()[0].display()
    );
    let stop = AtomicBool::new(false);
    let (tx, listings) = std::sync::mpsc::sync_channel(1);
    std::thread::scope(|scope| {
        let _stop = StopOnDrop(&stop);
        if let Some(d) = &discovery {
            let (interval, stop, tx) = (d.interval, &stop, tx);
            scope.spawn(move || list_streams_every(interval, stop, &tx));
        }
        let mut last_tick = Instant::now();
        'session: loop {
            let wakeables: Vec<&dyn Wakeable> = inlets.iter().map(AnyInlet::wakeable).collect();
            let found = loop {
                let wake = bus.wait(&wakeables, wait)?;
                let step = (|| -> Result<(), RunError> {
                    for (idx, inlet) in inlets.iter().enumerate() {
                        inlet.drain(idx, &mut rec)?;
                    }
                    rec.tick()?;
                    Ok(())
                })();
                if let Err(e) = step {
                    tracing::error!("recorder stopped: {e}");
                    return Err(e);
                }
                if wake == Wake::Terminate {
                    break 'session;
                }
                if last_tick.elapsed() >= wait {
                    last_tick = Instant::now();
                    if !tick(&rec) {
                        break 'session;
                    }
                }
                if let Some(d) = discovery.as_mut()
                    && let Ok(streams) = listings.try_recv()
                {
                    let found = d.find(&streams, rec.services());
                    if !found.is_empty() {
                        break found;
                    }
                }
            };
            drop(wakeables);
            for spec in found {
                let inlet = match AnyInlet::open(bus, &spec) {
                    Ok(i) => i,
                    Err(e) => {
                        tracing::warn!("recorder: cannot subscribe to {}: {e}", spec.service);
                        if let Some(d) = discovery.as_mut() {
                            d.unusable.push(spec.service);
                        }
                        continue;
                    }
                };
                tracing::info!("recording {} (appeared while running)", spec.service);
                let idx = rec.add_service(spec)?;
                debug_assert_eq!(idx, inlets.len());
                inlets.push(inlet);
            }
        }
        Ok::<(), RunError>(())
    })?;
    let summary = rec
        .finish()
        .inspect_err(|e| tracing::error!("recorder: {e}"))?;
    tracing::info!(
        "recorded {} messages into {} file(s)",
        summary.messages,
        summary.files.len()
    );
    Ok(summary)
}
