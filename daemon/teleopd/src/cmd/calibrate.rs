//! `teleopd calibrate`: fit the linear mode's (W, b) from a calibration recording.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use teleopd_landmarks::CanonicalizeOptions;
use teleopd_retarget::{LinearModel, Mode, RetargetConfig, Retargeter};

use crate::cmd::retarget::{LandmarkLines, parse_mode, read_hand};
use crate::hand_specs;

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Hand spec name or path.
    #[arg(long)]
    pub hand: String,
    /// Calibration landmark JSON Lines: a short recording sweeping open, fist, pinches, spreads.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write the model (JSON).
    #[arg(long)]
    pub output: PathBuf,
    /// Optimisation mode that labels the calibration frames.
    #[arg(long, default_value = "vector", value_parser = parse_mode)]
    pub teacher: Mode,
    /// Ridge weight (relative to the frame count) on standardised features.
    #[arg(long, default_value_t = 1e-3)]
    pub ridge: f64,
    #[arg(long)]
    pub mirror: bool,
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    if args.teacher == Mode::Linear {
        bail!("--teacher must be an optimisation mode (vector, dexpilot or position)");
    }
    let spec = hand_specs::load(&args.hand)?;
    let mut teacher = Retargeter::new(&spec, RetargetConfig::new(args.teacher), None)?;
    let opts = CanonicalizeOptions {
        mirror: args.mirror,
        ..CanonicalizeOptions::default()
    };
    let mut lines = LandmarkLines::open(&args.input)?;
    let (mut hands, mut labels) = (Vec::new(), Vec::new());
    while let Some((line_no, line)) = lines.next_line()? {
        let (_, points) = read_hand(line, &spec, &opts)
            .with_context(|| format!("{}:{line_no}", args.input.display()))?;
        labels.push(teacher.solve(&points)?.q.to_vec());
        hands.push(points);
    }
    let model = LinearModel::fit(&spec, &hands, &labels, args.teacher.as_str(), args.ridge)?;
    model.save(&args.output)?;
    eprintln!(
        "fitted {} joints on {} frames; fit RMSE {:.4} rad; wrote {}",
        model.dofs.len(),
        model.fit.frames,
        model.fit.rmse_rad,
        args.output.display()
    );
    Ok(())
}
