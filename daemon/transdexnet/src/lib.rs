//! The TransDexNet model as teleopd runs it: the human branch exported by
//! `model/` (`python -m transdexnet.export`) — a 224×224 RGB hand crop in
//! [0, 1] (NCHW, normalisation inside the graph) → the Shadow hand's joint
//! angles (rad) in the hand spec's order.
//!
//! [`JointModel::load`] checks the model's contract before it is used: one
//! input `image` f32 [B, 3, 224, 224], one output `joints` f32 [B, N], and the
//! metadata `transdexnet.joint_names` (and `transdexnet.units = rad`) equal
//! to the joints the caller's hand spec drives, in order; anything else is
//! refused naming what was expected and what was found. [`crop_into`] cuts
//! the crop the same way the landmark model's is cut (the landmark stage's
//! crop rectangle), so the model sees the hand as the dataset builder did.

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};
use teleopd_hand_landmarker::{
    Border, ModelError, PixelRect, RgbView, RuntimeSettings, Sessions, crop, describe_ports,
};

/// The model's input side (pixels).
pub const INPUT: usize = 224;
/// Most joints a model may output (the message's capacity is larger; no
/// hand spec here has more).
pub const MAX_JOINTS: usize = 32;

const WHAT: &str = "TransDexNet";

/// A loaded, checked TransDexNet model.
pub struct JointModel {
    session: Session,
    joints: usize,
    provider: &'static str,
    path: PathBuf,
}

impl std::fmt::Debug for JointModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JointModel")
            .field("path", &self.path)
            .field("joints", &self.joints)
            .field("provider", &self.provider)
            .finish_non_exhaustive()
    }
}

fn mismatch(path: &Path, expected: String, found: String) -> ModelError {
    ModelError::Mismatch {
        what: WHAT,
        path: path.to_path_buf(),
        expected,
        found,
    }
}

fn tensor_shape(o: &ort::value::Outlet) -> Option<(TensorElementType, Vec<i64>)> {
    match o.dtype() {
        ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
        _ => None,
    }
}

/// A dimension matches when equal, or dynamic (−1) for the batch.
fn dims_match(found: &[i64], want: &[i64]) -> bool {
    found.len() == want.len()
        && found
            .iter()
            .zip(want)
            .enumerate()
            .all(|(i, (&f, &w))| f == w || (i == 0 && f == -1))
}

impl JointModel {
    /// Loads `model` with the runtime at `runtime`, and checks it drives
    /// exactly `joint_names`, in that order.
    pub fn load(
        runtime: &Path,
        model: &Path,
        joint_names: &[&str],
        settings: RuntimeSettings,
    ) -> Result<Self, ModelError> {
        if joint_names.is_empty() || joint_names.len() > MAX_JOINTS {
            return Err(mismatch(
                model,
                format!("1..={MAX_JOINTS} joints"),
                format!("a hand spec with {} driven joints", joint_names.len()),
            ));
        }
        let sessions = Sessions::new(runtime, settings)?;
        let session = sessions.open(WHAT, model)?;
        let n = joint_names.len() as i64;
        let want_in = [1, 3, INPUT as i64, INPUT as i64];
        let ports_ok = session.inputs().len() == 1
            && session.outputs().len() == 1
            && session.inputs()[0].name() == "image"
            && session.outputs()[0].name() == "joints"
            && tensor_shape(&session.inputs()[0])
                .is_some_and(|(t, s)| t == TensorElementType::Float32 && dims_match(&s, &want_in))
            && tensor_shape(&session.outputs()[0])
                .is_some_and(|(t, s)| t == TensorElementType::Float32 && dims_match(&s, &[1, n]));
        if !ports_ok {
            return Err(mismatch(
                model,
                format!("inputs `image` f32 {want_in:?}; outputs `joints` f32 [1, {n}]"),
                format!(
                    "inputs {}; outputs {}",
                    describe_ports(session.inputs()),
                    describe_ports(session.outputs())
                ),
            ));
        }
        let meta = session.metadata().map_err(|e| ModelError::Load {
            what: WHAT,
            path: model.to_path_buf(),
            reason: format!("its metadata: {e}"),
        })?;
        let want = joint_names.join(",");
        match meta.custom("transdexnet.joint_names") {
            Some(found) if found == want => {}
            Some(found) => {
                return Err(mismatch(
                    model,
                    format!("transdexnet.joint_names = {want}"),
                    format!("transdexnet.joint_names = {found}"),
                ));
            }
            None => {
                return Err(mismatch(
                    model,
                    format!("metadata transdexnet.joint_names = {want}"),
                    "no transdexnet.joint_names (not exported by transdexnet.export?)".into(),
                ));
            }
        }
        match meta.custom("transdexnet.units").as_deref() {
            Some("rad") => {}
            other => {
                return Err(mismatch(
                    model,
                    "transdexnet.units = rad".into(),
                    format!("transdexnet.units = {}", other.unwrap_or("(none)")),
                ));
            }
        }
        drop(meta);
        Ok(Self {
            session,
            joints: joint_names.len(),
            provider: sessions.provider(),
            path: model.to_path_buf(),
        })
    }

    /// Joints the model outputs.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// "CPU" or "CUDA".
    pub fn provider(&self) -> &'static str {
        self.provider
    }

    /// Runs the model on one crop (3 × 224 × 224, from [`crop_into`]) into
    /// `out[..joints]`. The values are the model's, unchecked: the caller
    /// treats non-finite or out-of-limit values as bad input (the retarget
    /// filter chain clamps and holds).
    pub fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), ModelError> {
        let run = |e: ort::Error| ModelError::Run {
            what: WHAT,
            reason: e.to_string(),
        };
        assert_eq!(input.len(), 3 * INPUT * INPUT, "crop buffer size");
        let tensor = TensorRef::from_array_view(([1usize, 3, INPUT, INPUT], input)).map_err(run)?;
        let outputs = self.session.run(ort::inputs![tensor]).map_err(run)?;
        let (_, data) = outputs["joints"].try_extract_tensor::<f32>().map_err(run)?;
        if data.len() != self.joints || out.len() < self.joints {
            return Err(ModelError::Run {
                what: WHAT,
                reason: format!(
                    "`joints` has {} values, expected {}",
                    data.len(),
                    self.joints
                ),
            });
        }
        for (o, v) in out.iter_mut().zip(data) {
            *o = f64::from(*v);
        }
        Ok(())
    }
}

/// The model input for the hand in `rect` (pixels; the landmark stage's
/// crop): resampled to 224 × 224 exactly as the landmark model's crop is.
pub fn crop_into(image: &RgbView<'_>, rect: PixelRect, out: &mut [f32]) {
    crop::warp_into(image, rect, INPUT, Border::Replicate, out);
}
