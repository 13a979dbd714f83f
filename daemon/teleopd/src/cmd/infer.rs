//! `teleopd infer`: a video, an image folder or a camera → TransDexNet's
//! joint angles per frame (JSON Lines), offline: the landmark pipeline finds
//! the hand and its crop, the model maps the crop to the hand spec's joints.
//! The output is the model's own (unfiltered, unclamped: what evaluation
//! wants); the daemon's stage sends it through the filter chain.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use teleopd_hand_landmarker::{
    Execution, FrameHands, HandLandmarker, OnnxHandModels, PixelRect, RgbView, RuntimeSettings,
    Settings, find_onnxruntime,
};
use teleopd_ipc_schemas::{FrameHeader, Header, PixelFormat, crop_source};
use teleopd_landmarks::Side;
use teleopd_stages::{Crop, CropFrom, InferCore, StageMetrics};
use teleopd_transdexnet::JointModel;

use crate::cmd::landmarks::{FrameInput, Frames};
use crate::hand_specs;

#[derive(Debug, Args)]
pub struct InferArgs {
    /// The exported model (python -m transdexnet.export).
    #[arg(long)]
    pub model: PathBuf,
    #[command(flatten)]
    pub source: FrameInput,
    /// Joint JSON Lines, one frame with a hand per line ("-" for standard output).
    #[arg(long)]
    pub output: PathBuf,
    /// The hand spec whose joints the model drives (its unlocked joints, in order).
    #[arg(long, default_value = "shadow_right")]
    pub hand: String,
}

pub fn run(args: InferArgs) -> Result<()> {
    let spec =
        hand_specs::load(&args.hand).with_context(|| format!("hand spec {:?}", args.hand))?;
    let names = crate::stage::infer::driven_joints(&spec);
    let want_side = if spec.side.as_str() == "left" {
        Side::Left
    } else {
        Side::Right
    };
    let runtime = find_onnxruntime(args.source.onnxruntime.as_deref())?;
    let settings = RuntimeSettings {
        intra_threads: args.source.threads.max(1),
        spinning: false,
        execution: Execution::Auto,
    };
    let mut model = JointModel::load(&runtime, &args.model, &names, settings)?;
    let mut hands_models = OnnxHandModels::load(
        &runtime,
        &args.source.models.join("palm_detection_full.onnx"),
        &args.source.models.join("hand_landmark_full.onnx"),
        settings,
    )?;
    let mut frames = Frames::open(&args.source.input, args.source.rate)?;
    // Two hands, so the spec's side is found when both are in view.
    let mut pipeline = HandLandmarker::new(Settings {
        max_hands: 2,
        ..Settings::default()
    });
    let core = teleopd_stages::CameraHands::new("infer", "offline", args.source.mirrored);
    let mut out = crate::cmd::retarget::open_output(&args.output)?;
    let source = args
        .source
        .input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The stage's own core: the same crop, flip and joint order as live.
    let mut infer = InferCore::new(
        &spec,
        "offline",
        CropFrom::Landmarks,
        args.source.mirrored,
        model.joints(),
    )?;
    let mut metrics = StageMetrics::new("infer", 0);
    let driven: Vec<usize> = (0..spec.dofs.len())
        .filter(|&i| spec.dofs[i].locked.is_none())
        .collect();
    let mut buf = Vec::new();
    let mut hands = FrameHands::default();
    let (mut n_frames, mut n_out, mut non_finite) = (0u64, 0u64, 0u64);
    let limit = args.source.frames.unwrap_or(u64::MAX);
    while n_frames < limit {
        let Some((index, t, width, height)) = frames.next(&mut buf)? else {
            break;
        };
        n_frames += 1;
        let view = RgbView::new(&buf, width, height, 3 * width)?;
        pipeline.process(&mut hands_models, &view, &mut hands)?;
        let Some(hand) = hands
            .hands()
            .iter()
            .find(|h| core.side_of(h).0 == want_side)
        else {
            continue;
        };
        let c = hand.crop;
        let (w, h) = (width as f64, height as f64);
        let rect = PixelRect {
            cx: c.cx * w,
            cy: c.cy * h,
            w: c.w * w,
            h: c.h * h,
            rotation: c.rotation,
        };
        let header = FrameHeader::packed(
            Header::new(0, index, (t.max(0.0) * 1e9) as u64, 0),
            width as u32,
            height as u32,
            PixelFormat::Rgb8,
        );
        let crop = Crop {
            rect,
            source: crop_source::LANDMARKS,
        };
        let Some(p) = infer.run(&header, &view, crop, &mut model, &|| 0, &mut metrics) else {
            bail!("frame {index}: the model failed to run");
        };
        let joints: Vec<f64> = driven.iter().map(|&i| p.joints[i]).collect();
        let finite = joints.iter().all(|v| v.is_finite());
        if !finite {
            non_finite += 1;
        }
        let line = serde_json::json!({
            "frame": index,
            "t": t,
            "source": source,
            "joint_names": names,
            "joints": if finite { serde_json::json!(joints.iter().map(|v| (v * 1e6).round() / 1e6).collect::<Vec<_>>()) } else { serde_json::Value::Null },
        });
        writeln!(out, "{line}")?;
        n_out += 1;
    }
    out.flush()?;
    if n_frames == 0 {
        bail!("{}: no frames", args.source.input.display());
    }
    eprintln!(
        "{n_frames} frames, {n_out} with a {} hand, {non_finite} non-finite model outputs ({} provider)",
        if want_side == Side::Left {
            "left"
        } else {
            "right"
        },
        model.provider()
    );
    Ok(())
}
