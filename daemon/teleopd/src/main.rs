//! `teleopd`: the teleoperation daemon and its tools.

mod cmd;
mod config;
mod hand_specs;
mod logging;
mod realtime;
mod stage;
mod supervisor;

use std::path::PathBuf;
use std::time::Duration;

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
    /// Run the daemon: start, watch and restart the stages (no --config: the embedded demo).
    Run {
        /// TOML config (see config/teleopd.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// No live status line on the terminal.
        #[arg(long)]
        quiet: bool,
    },
    /// Show each stage of the running daemon: up, restarts, rate, drops, latency.
    Status {
        #[arg(long)]
        json: bool,
        /// Read the status of a daemon started with this config (its status_file).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file and exit.
    Check { config: PathBuf },
    /// Channels, message counts, rates, duration, gaps and the recorded config of an MCAP session.
    Inspect {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Rewrite a damaged MCAP file (e.g. after SIGKILL) into a valid indexed one; report what was lost.
    Recover {
        file: PathBuf,
        /// Output file (default: FILE with `.recovered.mcap`).
        #[arg(long, short)]
        output: Option<PathBuf>,
    },
    /// Retarget a landmark file (JSON Lines) to joint commands (JSON Lines).
    Retarget(cmd::retarget::RetargetArgs),
    /// Publish a recorded MCAP session back onto the bus, or `--rerun retarget` and diff.
    Replay(cmd::replay::ReplayArgs),
    /// Draw one hand's joint targets against its joint states over time (PNG) from a recording.
    Plot(cmd::plot::PlotArgs),
    /// Fit the linear mode from a calibration recording.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Benchmarks: `bench pipeline` measures capture → simulated-hand latency.
    Bench(cmd::bench::BenchArgs),
    /// List the embedded hand specs.
    Specs,
    /// Run one stage process (used by the supervisor).
    #[command(hide = true)]
    Stage {
        #[arg(long)]
        config: PathBuf,
        #[command(subcommand)]
        stage: StageKind,
    },
}

#[derive(Debug, Subcommand)]
enum StageKind {
    Recorder,
    Ingest { source: String },
    Retarget,
    Hand { spec: String },
}

fn load_config(path: Option<&PathBuf>) -> Result<config::Loaded> {
    match path {
        Some(p) => config::Loaded::from_file(p),
        None => config::Loaded::embedded_default(),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            config,
            duration,
            quiet,
        } => {
            logging::init();
            let loaded = load_config(config.as_ref())?;
            supervisor::run(
                loaded,
                supervisor::RunOptions {
                    duration: duration.map(Duration::from_secs_f64),
                    status_line: !quiet,
                },
            )
        }
        Command::Status { json, config } => {
            let loaded = config
                .as_deref()
                .map(config::Loaded::from_file)
                .transpose()?;
            supervisor::print_status(&supervisor::status_path(loaded.as_ref()), json)
        }
        Command::Check { config } => {
            let loaded = config::Loaded::from_file(&config)?;
            let stages = supervisor::plan(&loaded)?;
            println!(
                "{}: ok ({} stages: {})",
                config.display(),
                stages.len(),
                stages
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            Ok(())
        }
        Command::Inspect { file, json } => {
            let i = teleopd_recorder::inspect(&file)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&i)?);
            } else {
                println!("{i}");
            }
            Ok(())
        }
        Command::Recover { file, output } => {
            let out = output.unwrap_or_else(|| file.with_extension("recovered.mcap"));
            let report = teleopd_recorder::recover(&file, &out)?;
            println!("{report}");
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Retarget(a) => cmd::retarget::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Bench(a) => cmd::bench::run(a),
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
        Command::Stage { config, stage } => {
            logging::init();
            let loaded = config::Loaded::from_file(&config)?;
            match stage {
                StageKind::Recorder => stage::recorder::run(&loaded),
                StageKind::Ingest { source } => stage::ingest::run(&loaded, &source),
                StageKind::Retarget => stage::retarget::run(&loaded),
                StageKind::Hand { spec } => stage::hand::run(&loaded, &spec),
            }
        }
    }
}
