//! The recorder stage: subscribes to every stream the configured pipeline
//! publishes and writes them to MCAP with `teleopd_recorder`. It is started
//! before the sources (so it sees every message) and stopped last.

use std::time::Duration;

use anyhow::Result;
use teleopd_bus::{Bus, monotonic_ns};
use teleopd_hand_spec::JointKind;
use teleopd_ipc_schemas::{StageStatus, service, stage_state};
use teleopd_recorder::{
    Compression, Discovery, MessageKind, RecorderOptions, ServiceSpec, UtcTime, run_recorder,
};

use crate::config::Loaded;
use crate::hand_specs;
use crate::stage::metrics::StageMetrics;
use crate::supervisor;

pub const STAGE: &str = "recorder";

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    pub const MESSAGES: usize = 0;
    pub const GAPS: usize = 1;
    pub const FILES: usize = 2;
    pub const SEQUENCE_RESETS: usize = 3;
    /// 1 once recording has stopped on an error (disk full, unwritable path).
    pub const FAILED: usize = 4;
}

/// Names of the counter slots, for `teleopd status`.
pub const COUNTER_NAMES: [&str; 5] = ["messages", "gaps", "files", "sequence_resets", "failed"];

/// Every service the configured pipeline publishes, with its message type.
pub fn services(loaded: &Loaded) -> Result<Vec<ServiceSpec>> {
    let mut out = Vec::new();
    let mut sides = Vec::new();
    for h in &loaded.config.hands {
        let spec = hand_specs::load(&h.get_ref().spec)?;
        let side = spec.side.as_str();
        if !sides.contains(&side) {
            sides.push(side);
        }
        let dofs: Vec<String> = spec.dofs.iter().map(|d| d.name.clone()).collect();
        let joints: Vec<String> = spec
            .joints
            .iter()
            .filter(|j| j.kind == JointKind::Revolute)
            .map(|j| j.name.clone())
            .collect();
        out.push(
            ServiceSpec::new(
                service::targets(side, &spec.family),
                MessageKind::JointTargets,
            )
            .with_joint_names(dofs.clone()),
        );
        out.push(
            ServiceSpec::new(
                service::command(side, &spec.family),
                MessageKind::HandCommand,
            )
            .with_joint_names(dofs),
        );
        if h.get_ref().simulate {
            out.push(
                ServiceSpec::new(service::state(side, &spec.family), MessageKind::HandState)
                    .with_joint_names(joints),
            );
        }
    }
    for side in sides {
        out.push(ServiceSpec::new(
            service::landmarks(side),
            MessageKind::HandLandmarks,
        ));
        out.push(ServiceSpec::new(
            service::wrist_pose(side),
            MessageKind::WristPose,
        ));
    }
    for s in supervisor::plan(loaded)? {
        if s.name != STAGE {
            out.push(ServiceSpec::new(
                service::stage_status(&s.name),
                MessageKind::StageStatus,
            ));
        }
    }
    Ok(out)
}

/// How to record a stream that appeared while running (a plug-in's, a second
/// daemon's, a replay's): every `teleop/…` stream of a known type but this
/// stage's own status; joint names from the spec named `<robot>_<side>`
/// when the name is `teleop/<side>/<robot>/…` and one exists.
fn discovered(service: &str, kind: MessageKind) -> Option<ServiceSpec> {
    if !service.starts_with("teleop/") || service == service::stage_status(STAGE) {
        return None;
    }
    let spec = ServiceSpec::new(service, kind);
    let parts: Vec<&str> = service.split('/').collect();
    let names = match (kind, parts.as_slice()) {
        (
            MessageKind::JointTargets | MessageKind::HandCommand | MessageKind::HandState,
            ["teleop", side, robot, _],
        ) => hand_specs::load(&format!("{robot}_{side}")).ok().map(|h| {
            if kind == MessageKind::HandState {
                h.joints
                    .iter()
                    .filter(|j| j.kind == JointKind::Revolute)
                    .map(|j| j.name.clone())
                    .collect()
            } else {
                h.dofs.iter().map(|d| d.name.clone()).collect()
            }
        }),
        _ => None,
    };
    Some(match names {
        Some(n) => spec.with_joint_names(n),
        None => spec,
    })
}

pub fn run(loaded: &Loaded) -> Result<()> {
    let rc = &loaded.config.recorder;
    let bus = Bus::new(STAGE)?;
    let status = bus.outlet::<StageStatus>(&service::stage_status(STAGE))?;
    let mut metrics = StageMetrics::new(STAGE);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;
    let services = services(loaded)?;
    let mut attachments = Vec::new();
    for h in &loaded.config.hands {
        let spec = hand_specs::load(&h.get_ref().spec)?;
        let text = hand_specs::text(&h.get_ref().spec)?;
        attachments.push((format!("hand-specs/{}.toml", spec.name), text.into_bytes()));
    }
    let options = RecorderOptions {
        base_name: UtcTime::now().file_stamp(),
        compression: match rc.compression.as_str() {
            "lz4" => Compression::Lz4,
            "none" => Compression::None,
            _ => Compression::Zstd,
        },
        rotate_bytes: (rc.rotate_mib > 0).then_some(rc.rotate_mib << 20),
        rotate_duration: (rc.rotate_s > 0).then(|| Duration::from_secs(rc.rotate_s)),
        foxglove_channels: rc.foxglove,
        config: Some(("teleopd.toml".into(), loaded.text.clone().into_bytes())),
        attachments,
        ..RecorderOptions::default()
    };
    if let Err(e) = std::fs::create_dir_all(&rc.dir) {
        let e = anyhow::Error::new(e)
            .context(format!("creating recording directory {}", rc.dir.display()));
        return stay_up_without_recording(&bus, &status, &mut metrics, interval_ns, &e);
    }
    // RUNNING is first reported from inside the loop, once every inlet is open:
    // the supervisor starts the sources only then.
    let mut reported = false;
    let discovery = Discovery::new(Duration::from_secs(1), |info, kind| {
        discovered(&info.service, kind)
    });
    let result = run_recorder(&bus, &services, &rc.dir, options, Some(discovery), |rec| {
        let gaps: u64 = rec.gaps().iter().map(|g| g.gaps).sum();
        let resets: u64 = rec.gaps().iter().map(|g| g.resets).sum();
        metrics.received = rec.messages();
        metrics.published = rec.messages();
        metrics.dropped = gaps;
        metrics.counters[counter::MESSAGES] = rec.messages();
        metrics.counters[counter::GAPS] = gaps;
        metrics.counters[counter::FILES] = rec.files().len() as u64;
        metrics.counters[counter::SEQUENCE_RESETS] = resets;
        if reported {
            let _ = metrics.report_if_due(&status, interval_ns, stage_state::RUNNING);
        } else {
            reported = metrics
                .report(&status, stage_state::RUNNING, monotonic_ns())
                .is_ok();
        }
        true
    });
    match result {
        Ok(summary) => {
            tracing::info!(files = ?summary.files, messages = summary.messages, "recording closed");
            metrics.stopping(&status);
            Ok(())
        }
        Err(e) => stay_up_without_recording(&bus, &status, &mut metrics, interval_ns, &e.into()),
    }
}

/// Disk full or an unwritable path: recording stops with a clear error, the
/// pipeline keeps running. The stage stays up, idle, reporting RUNNING with
/// the `failed` counter set, so the supervisor neither waits for it nor
/// restarts it in a loop; what was flushed stays readable (`teleopd recover`).
fn stay_up_without_recording(
    bus: &Bus,
    status: &teleopd_bus::Outlet<StageStatus>,
    metrics: &mut StageMetrics,
    interval_ns: u64,
    e: &anyhow::Error,
) -> Result<()> {
    tracing::error!("recording stopped: {e:#}");
    metrics.counters[counter::FAILED] = 1;
    let _ = metrics.report(status, stage_state::RUNNING, monotonic_ns());
    loop {
        if bus.wait(&[], Duration::from_millis(500))? == teleopd_bus::Wake::Terminate {
            metrics.stopping(status);
            return Ok(());
        }
        let _ = metrics.report_if_due(status, interval_ns, stage_state::RUNNING);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovered_streams() {
        let s = discovered("teleop/left/shadow/state", MessageKind::HandState).unwrap();
        assert_eq!(s.joint_names.len(), 24);
        let t = discovered("teleop/right/inspire/targets", MessageKind::JointTargets).unwrap();
        assert_eq!(t.joint_names.len(), 6);
        let u = discovered("teleop/right/mystery/state", MessageKind::HandState).unwrap();
        assert!(u.joint_names.is_empty());
        assert!(discovered("teleop/stage/recorder/status", MessageKind::StageStatus).is_none());
        assert!(discovered("other/right/shadow/state", MessageKind::HandState).is_none());
    }

    #[test]
    fn utc_stamps() {
        let stamp = |s| UtcTime::from_unix_seconds(s).file_stamp();
        assert_eq!(stamp(0), "1970-01-01T00-00-00Z");
        assert_eq!(stamp(1_797_262_496), "2026-12-14T15-34-56Z");
        assert_eq!(stamp(951_782_400), "2000-02-29T00-00-00Z");
        assert_eq!(stamp(-1), "1969-12-31T23-59-59Z");
    }
}
