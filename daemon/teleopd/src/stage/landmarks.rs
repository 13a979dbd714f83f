//! The landmark stage: MediaPipe's hand models on one camera's frames. A thin
//! loop — take the newest frame in place from shared memory, run the
//! pipeline (`teleopd-hand-landmarker`), hand the result to the core
//! (`teleopd_stages::CameraHands`), publish `teleop/<side>/landmarks` into
//! the retarget path and `teleop/camera/<camera>/hands` for viewers.

use std::time::Duration;

use anyhow::{Context, Result};
use teleopd_bus::{Bus, Frame, FrameInlet, Outlet, Wake, Wakeable, monotonic_ns};
use teleopd_hand_landmarker::{FrameHands, HandLandmarker, OnnxHandModels, RgbView};
use teleopd_ipc_schemas::{
    HandImageLandmarks, HandLandmarks, PixelFormat, StageStatus, service, stage_state,
};
use teleopd_stages::landmarks::counter;
use teleopd_stages::{CameraHands, CameraHandsOutput};

pub use teleopd_stages::landmarks::COUNTER_NAMES;

use crate::config::{LandmarksConfig, Loaded};
use crate::stage::metrics::StageMetrics;
use crate::topology::{StageDef, StageView};

pub const DEF: StageDef = StageDef {
    kind: "landmarks",
    arg: Some("camera"),
    counter_names: &COUNTER_NAMES,
    gauges: &[],
    run: |loaded, _, camera| run(loaded, camera.unwrap_or_default()),
    view,
};

fn view(s: &StageStatus, _: &[String]) -> StageView {
    let frames = s.counters[counter::FRAMES].max(1);
    let detected = 100.0 * s.counters[counter::DETECTOR_RUNS] as f64 / frames as f64;
    StageView {
        line: format!(
            "{:.0}Hz p50 {:.1}ms detector {detected:.0}%",
            s.rate_hz,
            s.latency.p50_ns as f64 / 1e6
        ),
        json: None,
        state: None,
    }
}

/// Frames further apart than this in capture time are not one motion: the
/// last frame's crop no longer says where the hand is (a hand crosses a
/// crop in about a quarter second), so the palm detector looks afresh.
const TRACKING_GAP_NS: u64 = 250_000_000;

/// The `[[landmarks]]` entry of `camera`.
pub fn config_of<'a>(loaded: &'a Loaded, camera: &str) -> Result<&'a LandmarksConfig> {
    loaded
        .config
        .landmarks
        .iter()
        .map(|l| l.get_ref())
        .find(|l| l.camera == camera)
        .with_context(|| format!("no [[landmarks]] for camera {camera:?} in the config"))
}

/// Loads the runtime and the models of `lc`.
pub fn load_models(lc: &LandmarksConfig) -> Result<OnnxHandModels> {
    let runtime = teleopd_hand_landmarker::find_onnxruntime(lc.onnxruntime.as_deref())?;
    let (palm, landmark) = lc.model_paths();
    let models = OnnxHandModels::load(&runtime, &palm, &landmark, lc.runtime_settings())?;
    Ok(models)
}

/// A camera frame's pixels as the models read them (RGB8), or why not: a
/// header that does not describe its pixels, another pixel format.
pub fn rgb8_view(frame: &Frame) -> Result<RgbView<'_>, String> {
    let header = frame.header();
    match header.check(frame.pixels().len()) {
        Ok(PixelFormat::Rgb8) => RgbView::new(
            frame.pixels(),
            header.width as usize,
            header.height as usize,
            header.stride as usize,
        )
        .map_err(|e| e.to_string()),
        Ok(other) => Err(format!("pixel format {other:?}: the models read RGB8")),
        Err(e) => Err(e.to_string()),
    }
}

pub fn run(loaded: &Loaded, camera: &str) -> Result<()> {
    let lc = config_of(loaded, camera)?.clone();
    let stage = format!("{}-{camera}", DEF.kind);
    let mut bus = Bus::new(&stage)?;
    bus.set_busy_poll(loaded.config.daemon.busy_poll);
    let status = bus.outlet(&service::stage_status(&stage))?;
    let mut metrics = StageMetrics::new(&stage);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;

    let mut models =
        load_models(&lc).with_context(|| format!("[[landmarks]] of camera {camera}"))?;
    let frames = FrameInlet::new(&bus, &service::camera_frames(camera))?;
    let landmarks: [Outlet<HandLandmarks>; 2] = [
        bus.outlet(&service::landmarks("right"))?,
        bus.outlet(&service::landmarks("left"))?,
    ];
    let image: Outlet<HandImageLandmarks> = bus.outlet(&service::camera_hands(camera))?;
    let mut pipeline = HandLandmarker::new(lc.pipeline_settings());
    let mut core = CameraHands::new(&stage, camera, lc.mirrored);
    let mut hands = FrameHands::default();
    tracing::info!(
        camera,
        model = lc.model.as_str(),
        provider = models.provider(),
        threads = lc.threads,
        max_hands = lc.max_hands,
        mirrored = lc.mirrored,
        "landmark stage running"
    );
    metrics.report(&status, stage_state::RUNNING, monotonic_ns())?;

    let mut last: Option<(u64, u64)> = None; // (frame index, capture time) of the last frame run
    loop {
        if bus.wait(
            &[&frames as &dyn Wakeable],
            Duration::from_nanos(interval_ns),
        )? == Wake::Terminate
        {
            metrics.stopping(&status);
            return Ok(());
        }
        // The newest frame only: older ones waiting are skipped (released
        // as the next is taken), so a slow frame never builds a queue.
        let mut newest = None;
        while let Some(f) = frames.recv()? {
            if newest.is_some() {
                metrics.counters[counter::SKIPPED_FRAMES] += 1;
            }
            newest = Some(f);
        }
        let Some(frame) = newest else {
            metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
            continue;
        };
        let header = *frame.header();
        let view = match rgb8_view(&frame) {
            Ok(v) => v,
            Err(e) => {
                metrics.counters[counter::BAD_FRAMES] += 1;
                tracing::warn!(camera, frame = header.frame_index, "frame skipped: {e}");
                continue;
            }
        };
        let capture = header.header.capture_time_ns;
        if let Some((index, time)) = last
            && (header.frame_index <= index || capture.saturating_sub(time) > TRACKING_GAP_NS)
            && !pipeline.tracked().is_empty()
        {
            pipeline.reset();
            metrics.counters[counter::TRACKING_RESETS] += 1;
        }
        last = Some((header.frame_index, capture));
        pipeline
            .process(&mut models, &view, &mut hands)
            .with_context(|| format!("camera {camera}, frame {}", header.frame_index))?;
        drop(frame);
        core.frame(
            &header,
            &hands,
            &monotonic_ns,
            &mut metrics,
            &mut |o| match o {
                CameraHandsOutput::Landmarks(m) => landmarks
                    [usize::from(m.side == teleopd_ipc_schemas::side::LEFT)]
                .send(m)
                .is_ok(),
                CameraHandsOutput::Image(m) => image.send(m).is_ok(),
            },
        );
        metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
    }
}
