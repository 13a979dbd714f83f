//! A hand stage: a thin loop around [`HandCore`] over the hand's driver (the
//! hand's config picks it; `driver = "sim"` is the simulator):
//! `teleop/<side>/<robot>/command` → the driver → `teleop/<side>/<robot>/state`
//! at a fixed rate.
//!
//! The loop sleeps to absolute deadlines and measures how late it wakes. It
//! also wakes the moment a command arrives, so command latency does not wait
//! for the next tick. Once the watchdog has parked the hand and no command
//! flows, state is published at 10 Hz instead of the full rate: an idle
//! daemon costs next to no CPU.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use teleopd_bus::{Bus, Wake, monotonic_ns};
use teleopd_hand_driver::{CommandCheck, HandDriver, Supervised, WatchdogTimes};
use teleopd_hand_sim::SimDriver;
use teleopd_ipc_schemas::{HandCommand, HandState, StageStatus, service, stage_state};
use teleopd_stages::HandCore;
pub use teleopd_stages::hand::counter;

pub use teleopd_stages::hand::{COUNTER_NAMES, GAUGES};

pub const DEF: StageDef = StageDef {
    kind: "hand",
    arg: Some("hand"),
    counter_names: &COUNTER_NAMES,
    gauges: &GAUGES,
    run: |loaded, topology, spec| run(loaded, topology, spec.unwrap_or_default()),
    view,
};

/// The command rate and latency, and the watchdog (upper case unless active).
fn view(s: &StageStatus, _: &[String]) -> StageView {
    let wd = watchdog_name(s);
    let shown = if wd == "active" {
        wd.to_string()
    } else {
        wd.to_uppercase()
    };
    StageView {
        line: format!(
            "{:.0}Hz cmd p99 {:.2}ms {shown}",
            s.rate_hz,
            s.latency.p99_ns as f64 / 1e6
        ),
        json: Some(("watchdog", serde_json::json!(wd))),
        state: Some(format!("watchdog {wd}")),
    }
}

fn watchdog_name(st: &StageStatus) -> &'static str {
    ["active", "hold", "safe"][st.counters[counter::WATCHDOG_STATE].min(2) as usize]
}

use crate::config::Loaded;
use crate::stage::metrics::StageMetrics;
use crate::supervisor;
use crate::topology::{ResolvedHand, StageDef, StageKind, StageView, Topology};

/// Parked and idle: state at 10 Hz.
const IDLE_PERIOD_NS: u64 = 100_000_000;

/// Longest an orphaned hand stage keeps running to park the hand: the
/// watchdog's hold plus its safe ramp take ~1.1 s with the shipped settings.
const PARK_TIMEOUT_NS: u64 = 10_000_000_000;

/// The drivers a `[[hand]]` can name.
pub const DRIVERS: [&str; 1] = ["sim"];

/// The hand's driver, under the one validation and watchdog. The watchdog
/// times and the clamp margin are the hand's `[hand.sim]` keys
/// (`hold_after_ms`, `safe_after_ms`, `clamp_margin_rad`).
pub fn open_driver(hand: &ResolvedHand, now_ns: u64) -> Result<Supervised<Box<dyn HandDriver>>> {
    let (hc, spec) = (&hand.config, &hand.spec);
    match hc.driver.as_str() {
        "sim" => {
            let sim = SimDriver::new(spec, &hc.sim, now_ns)
                .with_context(|| format!("simulated hand {}", spec.name))?;
            let cfg = sim.config();
            let check = CommandCheck::new(spec, cfg.clamp_margin);
            let times = WatchdogTimes {
                hold_after_ns: cfg.hold_after_ns,
                safe_after_ns: cfg.safe_after_ns,
            };
            Ok(Supervised::new(Box::new(sim), check, times))
        }
        other => bail!(
            "hand {}: unknown driver {other:?} (known: {})",
            spec.name,
            DRIVERS.join(", ")
        ),
    }
}

pub fn run(loaded: &Loaded, topology: &Topology, key: &str) -> Result<()> {
    let hand = topology.hand(key).with_context(|| {
        format!("no [[hand]] named {key:?} (its name, else its spec's) in the config")
    })?;
    let (hc, spec) = (&hand.config, &hand.spec);
    let name = StageKind::with(&DEF, hand.key()).name();
    let mut bus = Bus::new(&name)?;
    bus.set_busy_poll(loaded.config.daemon.busy_poll);
    let side = spec.side.as_str();
    let commands = bus.inlet::<HandCommand>(&service::command(side, hand.robot()))?;
    let state_out = bus.outlet::<HandState>(&service::state(side, hand.robot()))?;
    let status = bus.outlet::<StageStatus>(&service::stage_status(&name))?;
    let mut metrics = StageMetrics::new(&name);
    let mut lateness = StageMetrics::new(&name);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;
    let mut core = HandCore::new(open_driver(hand, monotonic_ns())?);
    crate::realtime::tight_timers(&name);
    if loaded.config.daemon.realtime {
        crate::realtime::request_fifo(&name);
    }
    let period_ns = (1e9 / hc.state_rate_hz) as u64;
    let mut next = monotonic_ns() + period_ns;
    // Set once the supervisor is gone: commands are ignored and the
    // watchdog takes the hand through hold and the safe ramp; then the stage
    // exits. A real hand is never left at whatever its last command was.
    let mut parking: Option<u64> = None;
    tracing::info!(hand = %spec.name, driver = %hc.driver, rate_hz = hc.state_rate_hz, "hand running");
    metrics.report(&status, stage_state::RUNNING, monotonic_ns())?;
    loop {
        let now = monotonic_ns();
        let wake = bus.wait(&[&commands], Duration::from_nanos(next.saturating_sub(now)))?;
        if parking.is_none() && (wake == Wake::Terminate || supervisor::orphaned()) {
            if !supervisor::orphaned() {
                break;
            }
            tracing::warn!(hand = %spec.name, "the supervisor is gone: parking the hand at its safe pose, then stopping");
            parking = Some(monotonic_ns() + PARK_TIMEOUT_NS);
        }
        if let Some(deadline) = parking {
            let parked = core.parked();
            if parked || monotonic_ns() >= deadline {
                tracing::info!(hand = %spec.name, parked, "stopping");
                break;
            }
            // Commands of orphaned stages, if any still run, are not obeyed.
            while commands.try_recv()?.is_some() {}
        }
        while let Some(cmd) = commands.try_recv()? {
            core.on_command(&cmd, monotonic_ns(), &mut metrics);
        }
        let now = monotonic_ns();
        if now < next {
            continue;
        }
        lateness.latency(now - next);
        let state = core.tick(now, now - next, &mut metrics);
        if state_out.send(&state).is_ok() {
            metrics.published += 1;
        } else {
            metrics.dropped += 1;
        }
        let step = if core.parked() {
            IDLE_PERIOD_NS
        } else {
            period_ns
        };
        // Absolute schedule; if we fell behind by more than a period, re-anchor.
        next += step;
        if next < now {
            next = now + step;
        }
        if metrics.due(interval_ns) {
            let l = lateness.summary();
            metrics.counters[counter::LATENESS_P50_NS] = l.p50_ns;
            metrics.counters[counter::LATENESS_P99_NS] = l.p99_ns;
            metrics.counters[counter::LATENESS_MAX_NS] = l.max_ns;
            metrics.report(&status, stage_state::RUNNING, monotonic_ns())?;
        }
    }
    metrics.stopping(&status);
    Ok(())
}
