//! `teleopd`: the teleoperation daemon's command line.

mod cmd;
mod hand_specs;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "teleopd",
    version,
    about = "Human hand → dexterous robot hand joint commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Retarget a landmark file (JSON Lines) to joint commands (JSON Lines).
    Retarget(cmd::retarget::RetargetArgs),
    /// Fit the linear mode from a calibration recording.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// List the embedded hand specs.
    Specs,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Retarget(a) => cmd::retarget::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Specs => {
            for (name, _) in hand_specs::BUILTIN {
                let s = hand_specs::load(name)?;
                println!(
                    "{name}: {} DoFs ({}), {}",
                    s.dofs.len(),
                    s.dof_names().collect::<Vec<_>>().join(" "),
                    s.description
                );
            }
            Ok(())
        }
    }
}
