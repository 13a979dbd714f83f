//! Print a line per N hand-state messages: sequence, latency, a few joints.
//!
//! ```text
//! cargo run --release -p teleopd-client --example print_state -- right shadow --every 100
//! ```
//! Ctrl-C ends it.

use std::time::Duration;

use clap::Parser;
use teleopd_client::prelude::*;

#[derive(Parser)]
struct Args {
    /// Hand side: right or left.
    #[arg(default_value = "right")]
    side: String,
    /// Robot family: shadow or inspire.
    #[arg(default_value = "shadow")]
    robot: String,
    /// Print every N-th message.
    #[arg(long, default_value_t = 100)]
    every: u64,
    /// Stop after this many messages (default: until Ctrl-C).
    #[arg(long)]
    count: Option<u64>,
    /// Stop when no message arrives for this many seconds.
    #[arg(long)]
    timeout: Option<f64>,
}

fn main() -> Result<(), ClientError> {
    let a = Args::parse();
    let client = Client::new("print-state")?;
    let mut sub = client.subscribe_state(&a.side, &a.robot)?;
    sub.set_timeout(a.timeout.map(Duration::from_secs_f64));
    eprintln!("waiting on {} (Ctrl-C to stop)", sub.service());
    let mut names: Option<Vec<String>> = None;
    let mut n = 0u64;
    let end = sub.run_while(|s: &HandState| {
        n += 1;
        if n % a.every.max(1) == 1 || a.every == 1 {
            let names =
                names.get_or_insert_with(|| state_joint_names(s.spec_name()).unwrap_or_default());
            let latency_us = monotonic_ns().saturating_sub(s.header.capture_time_ns) as f64 / 1e3;
            let joints: Vec<String> = s
                .named(names)
                .iter()
                .take(6)
                .map(|(j, q)| format!("{j}={q:+.3}"))
                .collect();
            println!(
                "{} seq={} n={} watchdog={} latency={latency_us:.0}µs {}",
                s.spec_name(),
                s.header.sequence,
                s.joint_count(),
                s.watchdog,
                joints.join(" ")
            );
        }
        a.count.is_none_or(|c| n < c)
    });
    eprintln!("{n} messages; ended: {end:?}");
    Ok(())
}
