//! `teleopd`: the teleoperation daemon and its tools.

/// `println!` that returns the error instead of panicking, so output to a
/// closed pipe (`teleopd status | head`) ends the command quietly.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*)
    }};
}

mod cmd;
mod config;
mod hand_specs;
mod logging;
mod realtime;
mod recorded_specs;
mod restart;
mod runtime_dir;
mod stage;
mod status;
mod supervisor;
mod topology;

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Shown under every command's `--help`.
const ENVIRONMENT: &str = "\
Environment:
  TELEOPD_IPC_PREFIX   iceoryx2 resource prefix: daemons, replays and clients with the
                       same prefix share one bus (default: iceoryx2's own)
  TELEOPD_IPC_ROOT     directory of iceoryx2's management files (default: /tmp/iceoryx2;
                       the systemd unit uses /run/teleopd/iceoryx2)
  TELEOPD_RUNTIME_DIR  where the status, the effective config and the lock live (default:
                       $RUNTIME_DIRECTORY, $XDG_RUNTIME_DIR/teleopd or /tmp/teleopd-<uid>)
  TELEOPD_HAND_SPECS   a directory of hand-spec files that override the embedded specs by name
  RUST_LOG             log filter (default: info)";

#[derive(Debug, Parser)]
#[command(
    name = "teleopd",
    version,
    about = "Human hand → dexterous robot hand joint commands",
    after_help = ENVIRONMENT,
    after_long_help = ENVIRONMENT,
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
        /// The whole status as JSON.
        #[arg(long)]
        json: bool,
        /// Read the status of a daemon started with this config (its status_file).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file and exit.
    Check {
        /// The TOML config to check.
        config: PathBuf,
    },
    /// Channels, message counts, rates, duration, gaps and the recorded config of an MCAP session.
    Inspect {
        /// An MCAP recording (sessions/<start>.mcap).
        file: PathBuf,
        /// The report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Rewrite a damaged MCAP file (e.g. after SIGKILL) into a valid indexed one; report what was lost.
    Recover {
        /// The damaged MCAP recording.
        file: PathBuf,
        /// Output file (default: FILE with `.recovered.mcap`).
        #[arg(long, short)]
        output: Option<PathBuf>,
    },
    /// Hand landmarks from a video, an image folder or a camera (JSON Lines for `retarget`), with an overlay.
    Landmarks(cmd::landmarks::LandmarksArgs),
    /// TransDexNet joint angles from a video, an image folder or a camera (JSON Lines).
    Infer(cmd::infer::InferArgs),
    /// Retarget a landmark file (JSON Lines) to joint commands (JSON Lines).
    Retarget(cmd::retarget::RetargetArgs),
    /// Publish a recorded MCAP session back onto the bus, or `--rerun retarget` and diff.
    Replay(cmd::replay::ReplayArgs),
    /// Draw one hand's joint targets against its joint states over time (PNG) from a recording.
    Plot(cmd::plot::PlotArgs),
    /// Fit the linear mode from a calibration recording.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// List the embedded hand specs.
    Specs,
    /// Run one stage process (used by the supervisor).
    #[command(hide = true)]
    Stage {
        /// The validated config the supervisor wrote.
        #[arg(long)]
        config: PathBuf,
        /// The stage: its kind and its argument (`recorder`, `ingest <source>`,
        /// `retarget`, `hand <hand>`).
        #[arg(required = true, num_args = 1..=2)]
        stage: Vec<String>,
    },
}

fn load_config(path: Option<&PathBuf>) -> Result<config::Loaded> {
    match path {
        Some(p) => config::Loaded::from_file(p),
        None => config::Loaded::embedded_default(),
    }
}

/// The command line, with the environment listed under every command's help.
fn parse_cli() -> Cli {
    use clap::{CommandFactory, FromArgMatches};
    let cmd = Cli::command().mut_subcommands(|c| {
        c.after_help(ENVIRONMENT)
            .after_long_help(ENVIRONMENT)
            .mut_subcommands(|c| c.after_help(ENVIRONMENT).after_long_help(ENVIRONMENT))
    });
    Cli::from_arg_matches(&cmd.get_matches()).unwrap_or_else(|e| e.exit())
}

fn main() -> ExitCode {
    match run(parse_cli()) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`teleopd status | head`): done.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}`: the error and its causes on one line, never a backtrace
            // (RUST_BACKTRACE is for panics, not for a user's mistakes).
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn run(cli: Cli) -> Result<()> {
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
            status::print_status(&status::find_status(loaded.as_ref()), json)
        }
        Command::Check { config } => cmd::check::run(&config),
        Command::Inspect { file, json } => cmd::recording::inspect(&file, json),
        Command::Recover { file, output } => cmd::recording::recover(&file, output),
        Command::Landmarks(a) => cmd::landmarks::run(a),
        Command::Infer(a) => cmd::infer::run(a),
        Command::Retarget(a) => cmd::retarget::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Specs => cmd::specs::run(),
        Command::Stage { config, stage } => {
            logging::init();
            supervisor::bind_to_supervisor()?;
            let loaded = config::Loaded::from_file(&config)?;
            let topology = topology::Topology::resolve(&loaded)?;
            topology::StageKind::parse(&stage)?.run(&loaded, &topology)
        }
    }
}
