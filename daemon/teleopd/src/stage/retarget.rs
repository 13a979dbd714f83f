//! The retarget stage: a thin loop around [`RetargetCore`]:
//! `teleop/<side>/landmarks` (and, for model-driven hands,
//! `teleop/<side>/<robot>/predicted`) in, `teleop/<side>/<robot>/{targets,command}` out.

use std::time::Duration;

use anyhow::Result;
use serde_json::json;
use teleopd_bus::{Bus, Inlet, Outlet, Wake, Wakeable, monotonic_ns};
use teleopd_ipc_schemas::StageStatus;
use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, JointPrediction, JointTargets, service, stage_state,
};
use teleopd_stages::retarget::{COUNTER_NAMES, GAUGES, STAGE, counter};
use teleopd_stages::{HandKey, InputKind, RetargetCore};

use crate::config::Loaded;
use crate::stage::metrics::StageMetrics;
use crate::topology::{StageDef, StageView, Topology};

pub const DEF: StageDef = StageDef {
    kind: STAGE,
    arg: None,
    counter_names: &COUNTER_NAMES,
    gauges: &GAUGES,
    run: |loaded, topology, _| run(loaded, topology),
    view,
};

/// The rate, and the hands it is holding at their last command (and why).
fn view(s: &StageStatus, hand_names: &[String]) -> StageView {
    let held = held_hands(s, hand_names);
    let state = (!held.is_empty()).then(|| holding_text(&held));
    StageView {
        line: match &state {
            None => format!("{:.0}Hz", s.rate_hz),
            Some(text) => format!("{:.0}Hz {text}", s.rate_hz),
        },
        json: Some(("holding", json!(held))),
        state,
    }
}

/// The hands retarget is holding at their last command, and why.
fn held_hands(st: &StageStatus, hand_names: &[String]) -> Vec<serde_json::Value> {
    let bits = |slot: usize| st.counters[slot];
    hand_names
        .iter()
        .enumerate()
        .filter_map(|(i, name)| {
            let bit = 1u64.checked_shl(i as u32).unwrap_or(0);
            let why = if bits(counter::HELD_HANDS) & bit != 0 {
                "input rejected by the filter"
            } else if bits(counter::NO_INPUT_HANDS) & bit != 0 {
                "no hand tracked"
            } else {
                return None;
            };
            Some(json!({"hand": name, "why": why}))
        })
        .collect()
}

/// "HOLDING shadow_right (no hand tracked), …" from [`held_hands`]' list.
fn holding_text(held: &[serde_json::Value]) -> String {
    let list: Vec<String> = held
        .iter()
        .map(|h| {
            format!(
                "{} ({})",
                h["hand"].as_str().unwrap_or("?"),
                h["why"].as_str().unwrap_or("?")
            )
        })
        .collect();
    format!("HOLDING {}", list.join(", "))
}

/// One input stream: a side's landmarks or a spec's predicted joints.
enum Input {
    Landmarks(Inlet<HandLandmarks>),
    Predicted(Inlet<JointPrediction>),
}

pub fn run(loaded: &Loaded, topology: &Topology) -> Result<()> {
    let mut bus = Bus::new(STAGE)?;
    bus.set_busy_poll(loaded.config.daemon.busy_poll);
    let status = bus.outlet(&service::stage_status(STAGE))?;
    let mut metrics = StageMetrics::new(STAGE);
    let interval_ns = loaded.config.daemon.status_interval_ms * 1_000_000;

    let mut core = RetargetCore::new(&topology.retarget_hands()?)?;
    let mut inlets: Vec<Input> = Vec::new();
    let mut outlets: Vec<Vec<(Outlet<JointTargets>, Outlet<HandCommand>)>> = Vec::new();
    for (si, (input, kind)) in core.inputs().into_iter().enumerate() {
        inlets.push(match kind {
            InputKind::Landmarks => Input::Landmarks(bus.inlet(input)?),
            InputKind::Predicted => Input::Predicted(bus.inlet(input)?),
        });
        let mut side = Vec::new();
        for (targets, command) in core.hand_services(si) {
            side.push((bus.outlet(targets)?, bus.outlet(command)?));
        }
        outlets.push(side);
    }
    tracing::info!(hands = core.hand_count(), "retarget stage running");
    metrics.report(&status, stage_state::RUNNING, monotonic_ns())?;

    let waits: Vec<&dyn Wakeable> = inlets
        .iter()
        .map(|i| match i {
            Input::Landmarks(i) => i as &dyn Wakeable,
            Input::Predicted(i) => i as &dyn Wakeable,
        })
        .collect();
    loop {
        let wake = bus.wait(&waits, Duration::from_nanos(interval_ns))?;
        // On SIGTERM the sources have already stopped: answer the frames they
        // sent before stopping, then stop.
        for (si, inlet) in inlets.iter().enumerate() {
            let mut send = |key: HandKey<'_>, t: &JointTargets, c: &HandCommand| {
                let (to, co) = &outlets[key.side][key.hand];
                to.send(t).is_ok() & co.send(c).is_ok()
            };
            match inlet {
                Input::Landmarks(inlet) => {
                    while let Some(msg) = inlet.try_recv()? {
                        core.on_landmarks(si, &msg, &monotonic_ns, &mut metrics, &mut send);
                    }
                }
                Input::Predicted(inlet) => {
                    while let Some(msg) = inlet.try_recv()? {
                        core.on_prediction(si, &msg, &monotonic_ns, &mut metrics, &mut send);
                    }
                }
            }
        }
        if wake == Wake::Terminate {
            break;
        }
        metrics.report_if_due(&status, interval_ns, stage_state::RUNNING)?;
    }
    metrics.stopping(&status);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleopd_ipc_schemas::STAGE_COUNTERS;

    fn status_with(held: u64, no_input: u64) -> StageStatus {
        let mut s = StageStatus {
            rate_hz: 90.0,
            counters: [0; STAGE_COUNTERS],
            ..Default::default()
        };
        s.counters[counter::HELD_HANDS] = held;
        s.counters[counter::NO_INPUT_HANDS] = no_input;
        s
    }

    #[test]
    fn held_hands_are_named_with_the_reason() {
        let names = vec!["shadow_right".to_string(), "inspire_right".to_string()];
        assert!(held_hands(&status_with(0, 0), &names).is_empty());
        let held = held_hands(&status_with(0b10, 0b01), &names);
        assert_eq!(held.len(), 2);
        assert_eq!(held[0]["hand"], "shadow_right");
        assert_eq!(held[0]["why"], "no hand tracked");
        assert_eq!(held[1]["hand"], "inspire_right");
        assert_eq!(held[1]["why"], "input rejected by the filter");
        // Both bits: the filter's refusal is the one to act on.
        let held = held_hands(&status_with(0b01, 0b01), &names);
        assert_eq!(held[0]["why"], "input rejected by the filter");
    }

    #[test]
    fn the_view_shows_held_hands_on_the_line_and_in_the_state() {
        let names = vec!["shadow_right".to_string()];
        let v = view(&status_with(0, 0), &names);
        assert_eq!((v.line.as_str(), v.state), ("90Hz", None));
        let v = view(&status_with(0, 1), &names);
        assert_eq!(v.line, "90Hz HOLDING shadow_right (no hand tracked)");
        assert_eq!(
            v.state.as_deref(),
            Some("HOLDING shadow_right (no hand tracked)")
        );
    }
}
