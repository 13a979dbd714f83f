//! Benchmark support for `benches/retarget.rs` (criterion) and `benches/retarget_report.rs`
//! (per-frame table and the dex-retargeting comparison): loading the real MediaPipe sequence,
//! building one [`Retargeter`] per hand × mode, running passes over a sequence the way the
//! pipeline does (in order, warm-started, `reset()` at the start of each pass), and statistics.
//!
//! Nothing here reads `/work/shared` or `/work/scratch`: reference files come in as arguments.

pub mod processes;
pub mod video;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use glam::{DMat3, DVec3};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::percentile::quantile_sorted;
use teleopd_kinematics::{Frames, Kinematics, rpy_matrix};
use teleopd_landmarks::{CanonicalizeOptions, LandmarkFrame};
use teleopd_retarget::{LANDMARKS, LinearModel, Mode, RetargetConfig, Retargeter, TIPS, WRIST};

/// A canonical 21-point hand (MediaPipe order, metres, canonical wrist frame).
pub type Hand = [DVec3; LANDMARKS];

/// Ridge weight for the linear-mode fit (the `teleopd calibrate` default).
pub const LINEAR_RIDGE: f64 = 1e-3;

/// The workspace root (parent of `benches/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("benches/ has a parent")
        .to_path_buf()
}

/// The real right-hand MediaPipe sequence (621 frames, dex-retargeting's example video).
pub fn real_sequence_path() -> PathBuf {
    workspace_root().join("benches/data/human_hand_video.mediapipe.jsonl")
}

/// A landmark sequence, canonicalised once.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub t: Vec<f64>,
    pub hands: Vec<Hand>,
}

impl Sequence {
    /// Parse a teleopd landmark JSON Lines file and canonicalise every frame
    /// (`CanonicalizeOptions::default()`, the daemon's default).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let opts = CanonicalizeOptions::default();
        let (mut t, mut hands) = (Vec::new(), Vec::new());
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let frame = LandmarkFrame::from_json_line(line)
                .with_context(|| format!("{}:{}", path.display(), i + 1))?;
            let hand = frame
                .canonicalize(&opts)
                .with_context(|| format!("{}:{}: canonicalise", path.display(), i + 1))?;
            t.push(frame.t);
            hands.push(hand.points);
        }
        if hands.is_empty() {
            bail!("{}: no frames", path.display());
        }
        Ok(Self { t, hands })
    }

    /// The first `n` frames.
    pub fn truncated(&self, n: usize) -> Self {
        let n = n.min(self.hands.len());
        Self {
            t: self.t[..n].to_vec(),
            hands: self.hands[..n].to_vec(),
        }
    }

    pub fn len(&self) -> usize {
        self.hands.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hands.is_empty()
    }
}

/// One robot hand configuration under test.
#[derive(Debug, Clone)]
pub struct Case {
    /// Row label, e.g. `shadow_right` or `shadow_right+wrist`.
    pub label: String,
    pub spec: HandSpec,
    /// `RetargetConfig::free_locked` (frees the Shadow wrist).
    pub free_locked: bool,
}

impl Case {
    /// A spec by name or path ([`HandSpec::lookup_in`]: the shipped specs by
    /// name, whatever `$TELEOPD_HAND_SPECS` says, so the figures are theirs).
    pub fn load(label: &str, spec: &str, free_locked: bool) -> Result<Self> {
        let spec = HandSpec::lookup_in(spec, None).with_context(|| format!("loading {spec}"))?;
        Ok(Self {
            label: label.into(),
            spec,
            free_locked,
        })
    }

    /// The three shipped right-hand configurations: Shadow (wrist locked), Shadow with the
    /// wrist free, Inspire.
    pub fn shipped() -> Result<Vec<Self>> {
        Ok(vec![
            Self::load("shadow_right", "shadow_right", false)?,
            Self::load("shadow_right+wrist", "shadow_right", true)?,
            Self::load("inspire_right", "inspire_right", false)?,
        ])
    }

    pub fn config(&self, mode: Mode) -> RetargetConfig {
        RetargetConfig {
            free_locked: self.free_locked,
            ..RetargetConfig::new(mode)
        }
    }

    /// Linear model fitted (ridge [`LINEAR_RIDGE`]) to vector-mode labels of the first half of
    /// `hands`, solved in order with warm starts as `teleopd calibrate` does.
    pub fn fit_linear(&self, hands: &[Hand]) -> Result<LinearModel> {
        let mut teacher = Retargeter::new(&self.spec, self.config(Mode::Vector), None)?;
        let half = &hands[..hands.len() / 2];
        let mut labels = Vec::with_capacity(half.len());
        for h in half {
            labels.push(teacher.solve(h)?.q.to_vec());
        }
        Ok(LinearModel::fit(
            &self.spec,
            half,
            &labels,
            "vector",
            LINEAR_RIDGE,
        )?)
    }

    /// A retargeter for `mode`; for [`Mode::Linear`] the model is fitted on `hands` first.
    pub fn retargeter(&self, mode: Mode, hands: &[Hand]) -> Result<Retargeter> {
        let linear = if mode == Mode::Linear {
            Some(self.fit_linear(hands)?)
        } else {
            None
        };
        Ok(Retargeter::new(&self.spec, self.config(mode), linear)?)
    }
}

/// Every mode, in table order.
pub const MODES: [Mode; 4] = [Mode::Vector, Mode::DexPilot, Mode::Position, Mode::Linear];

/// dex-retargeting's task-space error for any q: mean over a vector set of
/// ‖(p_task(q) − p_origin(q)) − scaling · R · (h_b − h_a)‖ in mm, unprojected.
/// Makes modes comparable with one metric (for vector mode it equals `residual_mm`).
#[derive(Debug, Clone)]
pub struct VectorError {
    kin: Kinematics,
    frames: Frames,
    /// (origin link, task link, human pair).
    vectors: Vec<(usize, usize, [usize; 2])>,
    scaling: f64,
    rot: DMat3,
}

impl VectorError {
    /// The spec's vector-mode set (dex-retargeting's vector config).
    pub fn vector_set(spec: &HandSpec) -> Self {
        let vectors = spec
            .retarget
            .vector
            .iter()
            .map(|p| (p.origin, p.task, p.human))
            .collect();
        Self::new(spec, vectors, spec.retarget.scaling)
    }

    /// DexPilot's set: thumb-first fingertip pairs, then palm → tips, at the DexPilot scaling
    /// (dex-retargeting's DexPilot `err_mm`, against the unprojected human vectors).
    pub fn dexpilot_set(spec: &HandSpec) -> Self {
        let tips = &spec.named.tips;
        let mut vectors = Vec::new();
        for i in 0..tips.len() {
            for j in i + 1..tips.len() {
                vectors.push((tips[i], tips[j], [TIPS[i], TIPS[j]]));
            }
        }
        for (k, &tip) in tips.iter().enumerate() {
            vectors.push((spec.named.palm, tip, [WRIST, TIPS[k]]));
        }
        Self::new(spec, vectors, spec.retarget.dexpilot.scaling)
    }

    fn new(spec: &HandSpec, vectors: Vec<(usize, usize, [usize; 2])>, scaling: f64) -> Self {
        let kin = Kinematics::new(spec);
        let frames = kin.frames();
        Self {
            kin,
            frames,
            vectors,
            scaling,
            rot: rpy_matrix(spec.human_frame_rpy),
        }
    }

    pub fn eval_mm(&mut self, q: &[f64], hand: &Hand) -> f64 {
        self.kin.forward(q, &mut self.frames);
        let mut sum = 0.0;
        for &(o, t, [a, b]) in &self.vectors {
            let robot = self.frames.pos[t] - self.frames.pos[o];
            let human = self.scaling * (self.rot * (hand[b] - hand[a]));
            sum += (robot - human).length();
        }
        1000.0 * sum / self.vectors.len().max(1) as f64
    }
}

/// One solved frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRecord {
    pub solve_us: f64,
    pub iterations: usize,
    pub converged: bool,
    /// `Solution::residual_mm` (the mode's own target error).
    pub residual_mm: f64,
    /// [`VectorError::vector_set`] at the solution.
    pub vector_err_mm: f64,
    /// [`VectorError::dexpilot_set`] at the solution.
    pub dexpilot_err_mm: f64,
}

/// All passes of one hand × mode over a sequence.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Per frame, the solve time of every pass (pass-major: `[pass * frames + frame]`).
    pub solve_us: Vec<f64>,
    /// Per frame, from the last pass (passes are identical: each starts with `reset()`).
    pub frames: Vec<FrameRecord>,
}

/// Solve `hands` in order `passes` times, `reset()` before each pass, timing `solve()` alone.
/// Errors are evaluated outside the timed region.
pub fn run_passes(
    retargeter: &mut Retargeter,
    spec: &HandSpec,
    hands: &[Hand],
    passes: usize,
) -> Result<RunResult> {
    let mut vec_err = VectorError::vector_set(spec);
    let mut dp_err = VectorError::dexpilot_set(spec);
    let mut solve_us = Vec::with_capacity(passes * hands.len());
    let mut frames = Vec::with_capacity(hands.len());
    for pass in 0..passes.max(1) {
        retargeter.reset();
        let last = pass + 1 == passes.max(1);
        for hand in hands {
            let tic = Instant::now();
            let sol = retargeter.solve(hand)?;
            let us = tic.elapsed().as_secs_f64() * 1e6;
            solve_us.push(us);
            if last {
                frames.push(FrameRecord {
                    solve_us: us,
                    iterations: sol.iterations,
                    converged: sol.converged,
                    residual_mm: sol.residual_mm,
                    vector_err_mm: vec_err.eval_mm(sol.q, hand),
                    dexpilot_err_mm: dp_err.eval_mm(sol.q, hand),
                });
            }
        }
    }
    Ok(RunResult { solve_us, frames })
}

/// Summary statistics. Percentiles are teleopd's one definition, the nearest
/// rank ([`teleopd_ipc_schemas::percentile`]), as the daemon's status and
/// `teleopd bench` report them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    pub median: f64,
    pub mean: f64,
    pub p95: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Self {
                median: f64::NAN,
                mean: f64::NAN,
                p95: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        v.sort_by(f64::total_cmp);
        let at = |q| quantile_sorted(&v, q).unwrap_or(f64::NAN);
        Self {
            median: at(0.5),
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p95: at(0.95),
            min: v[0],
            max: v[v.len() - 1],
        }
    }

    pub fn to_json(self) -> serde_json::Value {
        serde_json::json!({
            "median": self.median, "mean": self.mean, "p95": self.p95,
            "min": self.min, "max": self.max,
        })
    }
}

/// dex-retargeting's MANO wrist-frame keypoints (`joint_pos_mano`) in teleopd's canonical frame:
/// canonical = (y_mano, −x_mano, z_mano). With `human_frame_rpy = [0, 0, π/2]` the robot-frame
/// targets are then exactly dex-retargeting's.
pub fn mano_to_canonical(p: [f64; 3]) -> DVec3 {
    DVec3::new(p[1], -p[0], p[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        // Ranks ⌈0.5 · 4⌉ = 2 and ⌈0.95 · 4⌉ = 4; non-finite values are left out.
        let s = Stats::of(&[4.0, 1.0, f64::NAN, 3.0, 2.0]);
        assert_eq!(s.median, 2.0);
        assert_eq!(s.p95, 4.0);
        assert_eq!((s.min, s.max, s.mean), (1.0, 4.0, 2.5));
        assert!(Stats::of(&[f64::INFINITY]).median.is_nan());
    }

    #[test]
    fn vector_error_equals_residual_in_vector_mode() {
        let case = Case::load("shadow_right", "shadow_right", false).unwrap();
        let seq = Sequence::load(&real_sequence_path()).unwrap().truncated(20);
        let mut r = case.retargeter(Mode::Vector, &seq.hands).unwrap();
        let run = run_passes(&mut r, &case.spec, &seq.hands, 1).unwrap();
        for f in &run.frames {
            assert!((f.residual_mm - f.vector_err_mm).abs() < 1e-9, "{f:?}");
        }
    }
}
