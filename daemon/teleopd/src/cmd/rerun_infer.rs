//! `teleopd replay FILE --rerun infer`: run each `[[infer]]` stage's model
//! again on the recorded frames, with the crop it recorded for each, through
//! the stage's own core (`InferCore`), and compare the joints with the
//! recorded predictions bit for bit.
//!
//! Bit-identical needs the same pixels (frames recorded raw: a JPEG decodes
//! to other pixels than the camera gave), the same ONNX Runtime build, the
//! same execution provider and thread count, on the same kind of CPU
//! (docs/INFER.md). With JPEG frames the rerun reports the largest
//! difference instead of failing.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use teleopd_hand_landmarker::{PixelRect, RgbView};
use teleopd_ipc_schemas::{FrameHeader, Header, JointPrediction, PixelFormat, service};
use teleopd_recorder::{Session, for_each_image};
use teleopd_stages::{Crop, CropFrom, InferCore, StageMetrics};

use crate::config::Loaded;
use crate::stage::infer::load_model;

/// One `[[infer]]`'s tally.
#[derive(Debug, Default)]
struct Tally {
    recorded: u64,
    rerun: u64,
    identical: u64,
    differ: u64,
    /// Predictions whose frame is not in the recording.
    no_frame: u64,
    max_abs: f64,
    first: Option<String>,
    compressed: bool,
}

pub fn rerun_infer(
    file: &Path,
    rec: &Session,
    loaded: &Loaded,
    load_spec: &mut dyn FnMut(&str) -> Result<teleopd_hand_spec::HandSpec>,
) -> Result<()> {
    if loaded.config.infer.is_empty() {
        bail!("the config has no [[infer]] stage to re-run");
    }
    let mut failed = 0u64;
    for entry in &loaded.config.infer {
        let ic = entry.get_ref();
        let spec = load_spec(&ic.spec)?;
        let topic = service::predicted(spec.side.as_str(), &spec.family);
        // The recorded predictions with a hand, by the frame's capture time.
        let mut by_capture: HashMap<u64, JointPrediction> = HashMap::new();
        let mut t = Tally::default();
        if let Some(ch) = rec.channel(&topic) {
            for m in rec.messages.iter().filter(|m| m.channel == ch) {
                if let Some(p) = m.msg.get::<JointPrediction>()
                    && p.valid == 1
                {
                    t.recorded += 1;
                    by_capture.insert(p.header.capture_time_ns, *p);
                }
            }
        }
        if by_capture.is_empty() {
            bail!(
                "`{}`: no recorded prediction on {topic} (was the infer stage recorded?)",
                file.display()
            );
        }
        let mut model =
            load_model(ic, &spec).with_context(|| format!("[[infer]] of {}", spec.name))?;
        let crop = ic.region.map_or(CropFrom::Landmarks, CropFrom::Region);
        let mut core = InferCore::new(
            &spec,
            &ic.camera,
            crop,
            ic.mirrored_in(&loaded.config),
            model.joints(),
        )?;
        let mut metrics = StageMetrics::new("rerun-infer", 0);
        let n = spec.dofs.len();
        let names: Vec<&str> = spec.dofs.iter().map(|d| d.name.as_str()).collect();
        let mut rgb = Vec::new();
        let mut scratch = Vec::new();
        let mut error = None;
        let frames = service::camera_frames(&ic.camera);
        for_each_image(file, &frames, |f| {
            let capture = rec.time_base.to_monotonic(f.image.timestamp_ns);
            let Some(p) = by_capture.remove(&capture) else {
                return true;
            };
            let (width, height, stride, pixels) = if f.image.format.is_empty() {
                if f.image.encoding != "rgb8" {
                    error = Some(format!(
                        "frame {}: encoding {:?}: the infer stage reads rgb8",
                        p.frame_index, f.image.encoding
                    ));
                    return false;
                }
                (
                    f.image.width as usize,
                    f.image.height as usize,
                    f.image.step as usize,
                    f.image.data,
                )
            } else {
                t.compressed = true;
                match teleopd_camera::decode_rgb8(
                    Path::new(&format!("frame.{}", f.image.format)),
                    f.image.data,
                    &mut scratch,
                    &mut rgb,
                ) {
                    Ok(size) => (
                        size.width as usize,
                        size.height as usize,
                        3 * size.width as usize,
                        &rgb[..],
                    ),
                    Err(e) => {
                        error = Some(format!("frame {}: {e}", p.frame_index));
                        return false;
                    }
                }
            };
            let view = match RgbView::new(pixels, width, height, stride) {
                Ok(v) => v,
                Err(e) => {
                    error = Some(format!("frame {}: {e}", p.frame_index));
                    return false;
                }
            };
            let mut header = FrameHeader::packed(
                Header::new(p.header.source_id, p.frame_sequence, capture, 0),
                width as u32,
                height as u32,
                PixelFormat::Rgb8,
            );
            header.frame_index = p.frame_index;
            let [cx, cy, w, h, rotation] = p.crop;
            let crop = Crop {
                rect: PixelRect {
                    cx,
                    cy,
                    w,
                    h,
                    rotation,
                },
                source: p.crop_source,
            };
            let Some(out) = core.run(&header, &view, crop, &mut model, &|| 0, &mut metrics) else {
                error = Some(format!("frame {}: the model failed to run", p.frame_index));
                return false;
            };
            t.rerun += 1;
            let mut same = out.flipped == p.flipped;
            for i in 0..n {
                let (a, b) = (p.joints[i], out.joints[i]);
                if a.to_bits() != b.to_bits() {
                    same = false;
                    let d = (a - b).abs();
                    if d.is_finite() {
                        t.max_abs = t.max_abs.max(d);
                    }
                    if t.first.is_none() {
                        t.first = Some(format!(
                            "frame {} (sequence {}): {}: recorded {a} rerun {b}",
                            p.frame_index, p.frame_sequence, names[i]
                        ));
                    }
                }
            }
            if same {
                t.identical += 1;
            } else {
                t.differ += 1;
            }
            true
        })?;
        if let Some(e) = error {
            bail!("`{}`: {frames}: {e}", file.display());
        }
        t.no_frame = by_capture.len() as u64;
        println!(
            "rerun infer {} on {} ({}, {} provider): recorded {}  rerun {}  bit-identical {}  differ {}  without a recorded frame {}",
            spec.name,
            file.display(),
            ic.model.display(),
            model.provider(),
            t.recorded,
            t.rerun,
            t.identical,
            t.differ,
            t.no_frame
        );
        if let Some(d) = &t.first {
            println!(
                "  first difference: {d}; largest |difference| {:.3e} rad",
                t.max_abs
            );
        }
        if t.rerun == 0 {
            bail!(
                "`{}`: none of the {} predictions has its frame recorded on {frames} (recorder frames off?)",
                file.display(),
                t.recorded
            );
        }
        if t.compressed {
            println!(
                "  the frames were recorded as JPEG: the model saw decoded pixels, not the camera's; record with [recorder] frames = \"raw\" for a bit-exact rerun"
            );
        } else {
            failed += t.differ;
        }
    }
    if failed > 0 {
        bail!("rerun infer: {failed} predictions differ from the recording");
    }
    println!("result: every re-run prediction compared (bit-identical unless noted above)");
    Ok(())
}
