//! The recorder stage loop the binary runs.

use std::path::Path;
use std::time::{Duration, Instant};

use teleopd_bus::{Bus, BusError, Inlet, Wake, Wakeable};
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

/// Record `services` from `bus` into `out_dir` until SIGTERM/SIGINT (seen by
/// [`Bus::wait`]) or until `tick` returns false.
///
/// Every service is subscribed at start (services that have no publisher yet
/// are created, so sources started later are recorded from their first
/// message; the supervisor starts the recorder before the sources). Services
/// not in `services` are not picked up later.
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
    mut tick: impl FnMut(&Recorder) -> bool,
) -> Result<RecordingSummary, RunError> {
    let inlets = services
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
    let wakeables: Vec<&dyn Wakeable> = inlets.iter().map(AnyInlet::wakeable).collect();
    let mut last_tick = Instant::now();
    loop {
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
            break;
        }
        if last_tick.elapsed() >= wait {
            last_tick = Instant::now();
            if !tick(&rec) {
                break;
            }
        }
    }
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
