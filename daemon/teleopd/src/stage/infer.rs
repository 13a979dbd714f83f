//! The inference stage: TransDexNet on one camera's frames for one hand
//! spec. A thin loop — hold the newest frames in place (shared memory, no
//! copy), take the landmark stage's crop of the hand (or the config's fixed
//! region), let the core (`teleopd_stages::InferCore`) decide which frame to
//! run (the newest decided one: latest wins) and run the model on it, and
//! publish the raw joints on `teleop/<side>/<robot>/predicted`, which the
//! retarget stage filters for a `[[hand]]` with `source = "infer"`.

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::{Context, Result};
use teleopd_bus::{Bus, Frame, FrameInlet, Inlet, Outlet, Wake, Wakeable, monotonic_ns};
use teleopd_hand_landmarker::find_onnxruntime;
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{HandImageLandmarks, JointPrediction, StageStatus, service, stage_state};
use teleopd_stages::infer::counter;
use teleopd_stages::{CropFrom, Decision, InferCore};
use teleopd_transdexnet::JointModel;

pub use teleopd_stages::infer::COUNTER_NAMES;

use crate::config::{InferConfig, Loaded};
use crate::hand_specs;
use crate::stage::metrics::StageMetrics;
use crate::topology::{StageDef, StageView};

pub const DEF: StageDef = StageDef {
    kind: "infer",
    arg: Some("spec"),
    counter_names: &COUNTER_NAMES,
    gauges: &[],
    run: |loaded, _, spec| run(loaded, spec.unwrap_or_default()),
    view,
};

fn view(s: &StageStatus, _: &[String]) -> StageView {
    StageView {
        line: format!(
            "{:.0}Hz p50 {:.1}ms p99 {:.1}ms",
            s.rate_hz,
            s.latency.p50_ns as f64 / 1e6,
            s.latency.p99_ns as f64 / 1e6
        ),
        json: None,
        state: None,
    }
}

/// Frames held in place at once: the bus's `max_borrowed` (the frame being
/// run and the next).
const HELD: usize = teleopd_bus::FRAME_QOS.max_borrowed;

/// The `[[infer]]` entry of spec `spec` (its loaded name) and the spec.
pub fn config_of<'a>(loaded: &'a Loaded, spec: &str) -> Result<(&'a InferConfig, HandSpec)> {
    for i in &loaded.config.infer {
        let ic = i.get_ref();
        let s = hand_specs::load(&ic.spec)?;
        if s.name == spec {
            return Ok((ic, s));
        }
    }
    anyhow::bail!("no [[infer]] for hand spec {spec:?} in the config")
}

/// The joints a model for `spec` must output: its unlocked DoFs, in order.
pub fn driven_joints(spec: &HandSpec) -> Vec<&str> {
    spec.dofs
        .iter()
        .filter(|d| d.locked.is_none())
        .map(|d| d.name.as_str())
        .collect()
}

/// Loads the runtime and checks the model of `ic` against `spec`.
pub fn load_model(ic: &InferConfig, spec: &HandSpec) -> Result<JointModel> {
    let runtime = find_onnxruntime(ic.onnxruntime.as_deref())?;
    let model = JointModel::load(
        &runtime,
        &ic.model,
        &driven_joints(spec),
        ic.runtime_settings(),
    )?;
    Ok(model)
}

pub fn run(loaded: &Loaded, spec_name: &str) -> Result<()> {
    let (ic, spec) = config_of(loaded, spec_name)?;
    let ic = ic.clone();
    let camera = ic.camera.as_str();
    let stage = format!("{}-{}", DEF.kind, spec.name);
    let mut bus = Bus::new(&stage)?;
    bus.set_busy_poll(loaded.config.daemon.busy_poll);
    let status = bus.outlet(&service::stage_status(&stage))?;
    let mut metrics = StageMetrics::new(&stage);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;

    let mut model = load_model(&ic, &spec).with_context(|| format!("[[infer]] of {spec_name}"))?;
    let crop = ic.region.map_or(CropFrom::Landmarks, CropFrom::Region);
    let mirrored = ic.mirrored_in(&loaded.config);
    let mut core = InferCore::new(&spec, camera, crop, mirrored, model.joints())?;
    let frames = FrameInlet::new(&bus, &service::camera_frames(camera))?;
    let hands: Option<Inlet<HandImageLandmarks>> = if core.needs_hands() {
        Some(bus.inlet(&service::camera_hands(camera))?)
    } else {
        None
    };
    let out: Outlet<JointPrediction> =
        bus.outlet(&service::predicted(spec.side.as_str(), &spec.family))?;
    tracing::info!(
        camera,
        spec = %spec.name,
        model = %ic.model.display(),
        provider = model.provider(),
        threads = ic.threads,
        mirrored,
        crop = if core.needs_hands() { "landmarks" } else { "region" },
        "infer stage running"
    );
    metrics.report(&status, stage_state::RUNNING, monotonic_ns())?;

    let mut held: VecDeque<Frame> = VecDeque::with_capacity(HELD);
    let mut waits: Vec<&dyn Wakeable> = vec![&frames];
    if let Some(h) = &hands {
        waits.push(h);
    }
    loop {
        if bus.wait(&waits, Duration::from_nanos(interval_ns))? == Wake::Terminate {
            metrics.stopping(&status);
            return Ok(());
        }
        match &hands {
            None => {
                // A fixed region: the newest frame only, older ones released.
                let mut newest = None;
                while let Some(f) = frames.recv()? {
                    if newest.is_some() {
                        metrics.counters[counter::SKIPPED_FRAMES] += 1;
                    }
                    newest = Some(f);
                }
                if let Some(f) = newest {
                    core.on_frame(f.header(), &mut metrics);
                    held.clear();
                    held.push_back(f);
                }
            }
            Some(inlet) => {
                // Frames arrive before their crops: hold the newest in place.
                while held.len() < HELD
                    && let Some(f) = frames.recv()?
                {
                    held.push_back(f);
                }
                while let Some(msg) = inlet.try_recv()? {
                    core.on_hands(&msg, monotonic_ns(), &mut metrics);
                }
            }
        }
        if let Some(decision) = core.take() {
            act(
                decision,
                &mut held,
                &frames,
                &mut core,
                &mut model,
                &out,
                &mut metrics,
            )?;
        }
        metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
    }
}

/// Where a frame stands to the one wanted (by capture time, then
/// sequence: a restarted camera numbers afresh, its clock goes on).
fn order(f: &Frame, capture_ns: u64, seq: u64) -> std::cmp::Ordering {
    let h = f.header().header;
    (h.capture_time_ns, h.sequence).cmp(&(capture_ns, seq))
}

/// The frame of this capture time and sequence: from those held, else from
/// the inlet. Older frames are released on the way; a newer one stays held.
fn frame_of(
    capture_ns: u64,
    seq: u64,
    held: &mut VecDeque<Frame>,
    frames: &FrameInlet,
) -> Result<Option<Frame>> {
    use std::cmp::Ordering::{Equal, Greater, Less};
    held.retain(|f| order(f, capture_ns, seq) != Less);
    if let Some(i) = held.iter().position(|f| order(f, capture_ns, seq) == Equal) {
        return Ok(held.remove(i));
    }
    if !held.is_empty() {
        return Ok(None); // only newer frames: that one is gone
    }
    while let Some(f) = frames.recv()? {
        match order(&f, capture_ns, seq) {
            Equal => return Ok(Some(f)),
            Greater => {
                held.push_back(f);
                return Ok(None);
            }
            Less => {}
        }
    }
    Ok(None)
}

fn act(
    decision: Decision,
    held: &mut VecDeque<Frame>,
    frames: &FrameInlet,
    core: &mut InferCore,
    model: &mut JointModel,
    out: &Outlet<JointPrediction>,
    metrics: &mut StageMetrics,
) -> Result<()> {
    let prediction = match decision {
        Decision::NoHand {
            frame_sequence,
            frame_index,
            capture_ns,
        } => {
            held.retain(|f| f.header().header.capture_time_ns > capture_ns);
            metrics.counters[counter::NO_HAND] += 1;
            core.no_hand(frame_sequence, frame_index, capture_ns, &monotonic_ns)
        }
        Decision::Run {
            frame_sequence,
            capture_ns,
            crop,
        } => {
            let Some(frame) = frame_of(capture_ns, frame_sequence, held, frames)? else {
                // Overwritten before its crop arrived (the bus keeps two).
                metrics.counters[counter::SKIPPED_FRAMES] += 1;
                return Ok(());
            };
            let header = *frame.header();
            let view = crate::stage::landmarks::rgb8_view(&frame);
            let view = match view {
                Ok(v) => v,
                Err(e) => {
                    metrics.counters[counter::BAD_FRAMES] += 1;
                    metrics.rejected += 1;
                    tracing::warn!(frame = header.frame_index, "frame skipped: {e}");
                    return Ok(());
                }
            };
            match core.run(&header, &view, crop, model, &monotonic_ns, metrics) {
                Some(p) => p,
                None => return Ok(()),
            }
        }
    };
    let now = prediction.header.publish_time_ns;
    if out.send(&prediction).is_ok() {
        metrics.published += 1;
        if prediction.valid == 1 {
            metrics.latency_since(&prediction.header, now);
        }
    } else {
        metrics.dropped += 1;
    }
    Ok(())
}
