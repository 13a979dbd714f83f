//! Write hand-state joint positions to CSV: `time_ns,sequence,<joint>...`.
//!
//! ```text
//! cargo run --release -p teleopd-client --example joints_csv -- right inspire out.csv --count 1000
//! ```
//! `time_ns` is the header's capture time (CLOCK_MONOTONIC ns).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use teleopd_client::prelude::*;

#[derive(Parser)]
struct Args {
    side: String,
    robot: String,
    output: PathBuf,
    /// Rows to write (default: until Ctrl-C).
    #[arg(long)]
    count: Option<u64>,
    /// Give up when no message arrives for this many seconds.
    #[arg(long, default_value_t = 10.0)]
    timeout: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let client = Client::new("joints-csv")?;
    let sub = client
        .subscribe_state(&a.side, &a.robot)?
        .with_timeout(Duration::from_secs_f64(a.timeout));
    let mut out = BufWriter::new(File::create(&a.output)?);
    let mut rows = 0u64;
    let mut io_error = None;
    let end = sub.run_while(|s: &HandState| {
        let mut write = || -> std::io::Result<()> {
            if rows == 0 {
                let names = state_joint_names(s.spec_name())
                    .unwrap_or_else(|_| (0..s.joint_count()).map(|i| format!("j{i}")).collect());
                writeln!(out, "time_ns,sequence,{}", names.join(","))?;
            }
            write!(out, "{},{}", s.header.capture_time_ns, s.header.sequence)?;
            for q in s.positions() {
                write!(out, ",{q}")?;
            }
            writeln!(out)
        };
        if let Err(e) = write() {
            io_error = Some(e);
            return false;
        }
        rows += 1;
        a.count.is_none_or(|c| rows < c)
    });
    if let Some(e) = io_error {
        return Err(e.into());
    }
    out.flush()?;
    eprintln!("{rows} rows → {} ({end:?})", a.output.display());
    if rows == 0 {
        return Err(format!("no messages on {} ({end:?})", sub.service()).into());
    }
    Ok(())
}
