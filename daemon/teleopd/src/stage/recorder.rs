//! The recorder stage: subscribes to every stream the configured pipeline
//! publishes and writes them to MCAP with `teleopd_recorder`. It is started
//! before the sources (so it sees every message) and stopped last.

use std::time::Duration;

use anyhow::Result;
use teleopd_bus::{Bus, monotonic_ns};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{StageStatus, service, stage_state};
use teleopd_recorder::{
    Compression, Discovery, FrameEncoding, GRAM_FORCE_N, MessageKind, RecorderOptions,
    RobotDescription, ServiceSpec, UtcTime, run_recorder,
};

use crate::config::{Loaded, Side, SourceConfig};
use crate::hand_specs;
use crate::recorded_specs::attachment_name;
use crate::stage::metrics::StageMetrics;
use crate::topology::{StageDef, StageView, Topology};

pub const STAGE: &str = "recorder";

pub const DEF: StageDef = StageDef {
    kind: STAGE,
    arg: None,
    counter_names: &COUNTER_NAMES,
    gauges: &GAUGES,
    run: |loaded, _, _| run(loaded),
    view,
};

/// The message rate and the gaps, or that recording stopped.
fn view(s: &teleopd_ipc_schemas::StageStatus, _: &[String]) -> StageView {
    let c = &s.counters;
    StageView {
        line: if c[counter::FAILED] > 0 {
            "FAILED (see log)".into()
        } else {
            format!("{:.0}msg/s gaps {}", s.rate_hz, c[counter::GAPS])
        },
        json: None,
        state: (c[counter::FAILED] > 0).then(|| "recording FAILED".into()),
    }
}

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    pub const MESSAGES: usize = 0;
    /// Missing sequence numbers in what was written, whatever lost them
    /// (`dropped` included).
    pub const GAPS: usize = 1;
    pub const FILES: usize = 2;
    pub const SEQUENCE_RESETS: usize = 3;
    /// 1 once recording has stopped on an error (disk full, unwritable path).
    pub const FAILED: usize = 4;
    /// Messages taken off the bus but not written: the writer's queue was full.
    pub const DROPPED: usize = 5;
    /// Messages waiting for the writer now, and the most so far.
    pub const QUEUED: usize = 6;
    pub const QUEUED_MAX: usize = 7;
    /// Old recordings deleted to keep the directory under `max_total_mib`.
    pub const FILES_DELETED: usize = 8;
    pub const BYTES_DELETED: usize = 9;
    /// Camera frames written (`foxglove.RawImage`), and frames dropped.
    pub const FRAMES: usize = 10;
    pub const FRAMES_DROPPED: usize = 11;
}

/// Slots that hold a current value, not a running total.
pub const GAUGES: [usize; 3] = [counter::FAILED, counter::QUEUED, counter::QUEUED_MAX];

/// Names of the counter slots, for `teleopd status`.
pub const COUNTER_NAMES: [&str; 12] = [
    "messages",
    "gaps",
    "files",
    "sequence_resets",
    "failed",
    "dropped",
    "queued",
    "queued_max",
    "files_deleted",
    "bytes_deleted",
    "frames",
    "frames_dropped",
];

/// The joint names of a spec's `sensor_msgs/JointState`: the state joints
/// (what `HandState` carries, in state order) by their ROS names.
fn ros_joint_names(spec: &HandSpec) -> Vec<String> {
    spec.state_joint_names()
        .map(|j| spec.ros_joint_name(j))
        .collect()
}

/// What `HandState::effort` is multiplied by for the JointState (SI units):
/// register-driven hands (Inspire) report their FORCE_ACT in grams-force, the
/// others N·m (docs/HAND_SIM.md).
fn effort_scale(spec: &HandSpec) -> f64 {
    if spec.actuators.is_empty() {
        1.0
    } else {
        GRAM_FORCE_N
    }
}

/// The sides whose landmarks and wrist poses the configured sources can
/// publish: a synthetic source its own side, a UDP tracker or a landmark file
/// either.
fn source_sides(loaded: &Loaded) -> Vec<&'static str> {
    let mut sides = Vec::new();
    for s in loaded.sources() {
        let these: &[&'static str] = match s {
            SourceConfig::Synthetic { side, .. } => match side {
                Side::Right => &["right"],
                Side::Left => &["left"],
            },
            SourceConfig::File { .. } | SourceConfig::Udp { .. } => &["right", "left"],
        };
        for side in these {
            if !sides.contains(side) {
                sides.push(*side);
            }
        }
    }
    sides
}

/// Every service the configured pipeline publishes, with its message type:
/// these are subscribed from the start. A file gets a channel for a service
/// only once a message arrives on it, and streams that appear later are
/// found by discovery.
pub fn services(loaded: &Loaded) -> Result<Vec<ServiceSpec>> {
    let mut out = Vec::new();
    for h in &loaded.config.hands {
        let spec = hand_specs::load(&h.get_ref().spec)?;
        let side = spec.side.as_str();
        let robot = h.get_ref().robot(&spec).to_string();
        let dofs: Vec<String> = spec.dofs.iter().map(|d| d.name.clone()).collect();
        let joints = ros_joint_names(&spec);
        out.push(
            ServiceSpec::new(service::targets(side, &robot), MessageKind::JointTargets)
                .with_joint_names(dofs.clone()),
        );
        out.push(
            ServiceSpec::new(service::command(side, &robot), MessageKind::HandCommand)
                .with_joint_names(dofs),
        );
        if h.get_ref().simulate {
            out.push(
                ServiceSpec::new(service::state(side, &robot), MessageKind::HandState)
                    .with_joint_names(joints)
                    .with_effort_scale(effort_scale(&spec)),
            );
        }
    }
    let sides = source_sides(loaded);
    for side in &sides {
        out.push(ServiceSpec::new(
            service::landmarks(side),
            MessageKind::HandLandmarks,
        ));
        out.push(ServiceSpec::new(
            service::wrist_pose(side),
            MessageKind::WristPose,
        ));
    }
    // A landmark stage publishes either hand's landmarks (no wrist pose: its
    // landmarks carry the wrist) and its camera's image landmarks, from its
    // first frame on.
    for l in &loaded.config.landmarks {
        out.push(ServiceSpec::new(
            service::camera_hands(&l.get_ref().camera),
            MessageKind::HandImageLandmarks,
        ));
    }
    // An infer stage's raw model output (what `replay --rerun` checks).
    for i in &loaded.config.infer {
        let spec = hand_specs::load(&i.get_ref().spec)?;
        out.push(
            ServiceSpec::new(
                service::predicted(spec.side.as_str(), &spec.family),
                MessageKind::JointPrediction,
            )
            .with_joint_names(spec.dofs.iter().map(|d| d.name.clone()).collect()),
        );
    }
    if !loaded.config.landmarks.is_empty() {
        for side in ["right", "left"] {
            if !sides.contains(&side) {
                out.push(ServiceSpec::new(
                    service::landmarks(side),
                    MessageKind::HandLandmarks,
                ));
            }
        }
    }
    for s in Topology::resolve(loaded)?.stages {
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
    let joint_kind = [
        MessageKind::JointTargets,
        MessageKind::HandCommand,
        MessageKind::HandState,
    ]
    .contains(&kind);
    let names = match parts.as_slice() {
        ["teleop", side, robot, _] if joint_kind => {
            hand_specs::load(&format!("{robot}_{side}")).ok().map(|h| {
                if kind == MessageKind::HandState {
                    (ros_joint_names(&h), effort_scale(&h))
                } else {
                    (h.dofs.iter().map(|d| d.name.clone()).collect(), 1.0)
                }
            })
        }
        _ => None,
    };
    Some(match names {
        Some((n, scale)) => spec.with_joint_names(n).with_effort_scale(scale),
        None => spec,
    })
}

/// The URDF of every configured hand, generated from its spec: attached as
/// `urdf/<spec>.urdf` and published once per file on `/<spec>/robot_description`,
/// the first hand's also on `/robot_description` (the topic Foxglove's URDF
/// layer reads by default).
fn robot_descriptions(loaded: &Loaded) -> Result<Vec<RobotDescription>> {
    let mut out = Vec::new();
    for (i, h) in loaded.config.hands.iter().enumerate() {
        let spec = hand_specs::load(&h.get_ref().spec)?;
        let urdf = teleopd_hand_spec::to_urdf(&spec);
        let attachment = format!("urdf/{}.urdf", spec.name);
        if i == 0 {
            out.push(RobotDescription {
                topic: "/robot_description".into(),
                attachment: attachment.clone(),
                urdf: urdf.clone(),
            });
        }
        out.push(RobotDescription {
            topic: format!("/{}/robot_description", spec.name),
            attachment,
            urdf,
        });
    }
    Ok(out)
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
        attachments.push((attachment_name(&spec.name), text.into_bytes()));
    }
    let options = RecorderOptions {
        base_name: UtcTime::now().file_stamp(),
        compression: match rc.compression.as_str() {
            "lz4" => Compression::Lz4,
            "none" => Compression::None,
            _ => Compression::Zstd,
        },
        compression_level: rc.compression_level,
        rotate_bytes: (rc.rotate_mib > 0).then_some(rc.rotate_mib << 20),
        rotate_duration: (rc.rotate_s > 0).then(|| Duration::from_secs(rc.rotate_s)),
        max_total_bytes: (rc.max_total_mib > 0).then_some(rc.max_total_mib << 20),
        foxglove_channels: rc.foxglove,
        config: Some(("teleopd.toml".into(), loaded.text.clone().into_bytes())),
        attachments,
        robot_descriptions: if rc.foxglove {
            robot_descriptions(loaded)?
        } else {
            Vec::new()
        },
        frame_encoding: match rc.frames.as_str() {
            "raw" => FrameEncoding::Raw,
            _ => FrameEncoding::Jpeg {
                quality: rc.jpeg_quality as u8,
            },
        },
        frame_services: loaded
            .config
            .cameras
            .iter()
            .map(|c| service::camera_frames(&c.get_ref().name))
            .collect(),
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
        let gaps: u64 = rec.gaps.iter().map(|g| g.gaps).sum();
        let resets: u64 = rec.gaps.iter().map(|g| g.resets).sum();
        metrics.received = rec.messages + rec.dropped;
        metrics.published = rec.messages;
        metrics.dropped = gaps;
        metrics.counters[counter::MESSAGES] = rec.messages;
        metrics.counters[counter::GAPS] = gaps;
        metrics.counters[counter::FILES] = rec.files.len() as u64;
        metrics.counters[counter::SEQUENCE_RESETS] = resets;
        metrics.counters[counter::DROPPED] = rec.dropped;
        metrics.counters[counter::QUEUED] = rec.queued as u64;
        metrics.counters[counter::QUEUED_MAX] = rec.queued_max as u64;
        metrics.counters[counter::FILES_DELETED] = rec.deleted.files;
        metrics.counters[counter::BYTES_DELETED] = rec.deleted.bytes;
        metrics.counters[counter::FRAMES] = rec.frames;
        metrics.counters[counter::FRAMES_DROPPED] = rec.frames_dropped;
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

    fn loaded(text: &str) -> Loaded {
        Loaded::parse(text.to_string(), std::path::Path::new("t.toml")).unwrap()
    }

    #[test]
    fn landmark_streams_only_for_the_sides_of_the_sources() {
        // A left synthetic source driving a right hand: left landmarks, no right ones.
        let l = loaded(
            "[[source]]\nkind = \"synthetic\"\nside = \"left\"\n\n[[hand]]\nspec = \"shadow_right\"\n",
        );
        let names: Vec<String> = services(&l)
            .unwrap()
            .into_iter()
            .map(|s| s.service)
            .collect();
        assert!(
            names.contains(&"teleop/left/landmarks".to_string()),
            "{names:?}"
        );
        assert!(
            names.contains(&"teleop/left/wrist_pose".to_string()),
            "{names:?}"
        );
        assert!(
            !names
                .iter()
                .any(|n| n.starts_with("teleop/right/landmarks")),
            "{names:?}"
        );
        assert!(names.contains(&"teleop/right/shadow/state".to_string()));
        // A UDP tracker can send either hand.
        let l = loaded("[[source]]\nkind = \"udp\"\n\n[[hand]]\nspec = \"inspire_left\"\n");
        let names: Vec<String> = services(&l)
            .unwrap()
            .into_iter()
            .map(|s| s.service)
            .collect();
        for side in ["left", "right"] {
            assert!(
                names.contains(&format!("teleop/{side}/landmarks")),
                "{names:?}"
            );
        }
    }

    #[test]
    fn a_landmark_stage_is_recorded_from_its_first_frame() {
        // The config check wants the model files to be there (any bytes).
        let models = std::env::temp_dir().join(format!("recorder-models-{}", std::process::id()));
        std::fs::create_dir_all(&models).unwrap();
        for f in ["palm_detection_full.onnx", "hand_landmark_full.onnx"] {
            std::fs::write(models.join(f), b"").unwrap();
        }
        let l = loaded(&format!(
            "[[camera]]\nname = \"front\"\nkind = \"v4l2\"\ndevice = \"/dev/video0\"\n\n[[landmarks]]\ncamera = \"front\"\nmodels = {:?}\n\n[[source]]\nkind = \"synthetic\"\nside = \"right\"\n\n[[hand]]\nspec = \"shadow_right\"\n",
            models.display().to_string()
        ));
        let _ = std::fs::remove_dir_all(&models);
        let s = services(&l).unwrap();
        let kinds: Vec<(&str, MessageKind)> =
            s.iter().map(|s| (s.service.as_str(), s.kind)).collect();
        for (t, k) in [
            ("teleop/camera/front/hands", MessageKind::HandImageLandmarks),
            ("teleop/right/landmarks", MessageKind::HandLandmarks),
            ("teleop/left/landmarks", MessageKind::HandLandmarks),
        ] {
            assert_eq!(
                kinds.iter().filter(|(name, _)| *name == t).count(),
                1,
                "{t} once: {kinds:?}"
            );
            assert!(kinds.contains(&(t, k)), "{t}: {kinds:?}");
        }
        // The synthetic source's wrist pose; none for the side only the
        // landmark stage drives.
        assert!(kinds.iter().any(|(t, _)| *t == "teleop/right/wrist_pose"));
        assert!(!kinds.iter().any(|(t, _)| *t == "teleop/left/wrist_pose"));
    }

    #[test]
    fn joint_states_carry_ros_names_and_si_efforts() {
        let l = loaded(
            "[[source]]\nkind = \"synthetic\"\nside = \"right\"\n\n[[hand]]\nspec = \"shadow_right\"\n\n[[hand]]\nspec = \"inspire_right\"\n",
        );
        let s = services(&l).unwrap();
        let state = |t: &str| s.iter().find(|s| s.service == t).unwrap().clone();
        let shadow = state("teleop/right/shadow/state");
        assert_eq!(shadow.joint_names.len(), 24);
        assert_eq!(shadow.joint_names[2], "rh_FFJ4");
        assert_eq!(shadow.effort_scale, 1.0);
        let inspire = state("teleop/right/inspire/state");
        assert_eq!(inspire.joint_names.len(), 12);
        assert!(
            inspire.joint_names.iter().all(|n| n.ends_with("_joint")),
            "{:?}",
            inspire.joint_names
        );
        assert_eq!(inspire.effort_scale, GRAM_FORCE_N);
        let d = robot_descriptions(&l).unwrap();
        let topics: Vec<&str> = d.iter().map(|d| d.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                "/robot_description",
                "/shadow_right/robot_description",
                "/inspire_right/robot_description"
            ]
        );
        assert_eq!(d[0].urdf, d[1].urdf);
        assert!(d[2].urdf.contains("<joint name=\"index_proximal_joint\""));
    }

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
