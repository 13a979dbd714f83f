//! The retarget stage's core: `teleop/<side>/landmarks` → per configured
//! hand: solve, filter, map Shadow → Inspire, and the `teleop/<side>/<robot>/
//! targets` and `.../command` messages. Its output depends only on the
//! landmark messages it is fed (and the time it is given to stamp them), so
//! `teleopd replay --rerun retarget` reproduces a recording bit for bit.

use std::time::Instant;

use glam::DVec3;
use teleopd_filters::{FilterChain, InputRejection, StepOutcome, TimeBreak};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, Header, JointPrediction, JointTargets, MAX_ACTUATORS, MAX_JOINTS,
    Name, Registers, SequenceStep, command_kind, filter_outcome, joint_count, sequence_step,
    service,
};
use teleopd_retarget::cross_hand::ShadowMapping;
use teleopd_retarget::pipeline::filter_chain;
use teleopd_retarget::{HandPipeline, LinearModel, Mode, RetargetConfig};

use crate::metrics::StageMetrics;
use crate::{Clock, StageError};

/// The stage's name (its iceoryx2 node and status service).
pub const STAGE: &str = "retarget";

/// How one configured hand is driven.
#[derive(Debug, Clone)]
pub enum RetargetDrive {
    /// Solved from the landmarks of its side.
    Solve {
        mode: Mode,
        free_wrist: bool,
        filter: bool,
        linear: Option<Box<LinearModel>>,
    },
    /// Mapped from the Shadow hand `shadow` of the same side by the
    /// TransDexNet Shadow → this-hand mapping.
    FromShadow {
        shadow: Box<HandSpec>,
        /// The `[[hand]]` entry of that Shadow hand.
        source_entry: usize,
    },
    /// The joints the inference stage predicts for this spec
    /// (`teleop/<side>/<robot>/predicted`), through the filter chain.
    Predicted,
}

/// One `[[hand]]` as the retarget core needs it (specs and models loaded).
#[derive(Debug, Clone)]
pub struct RetargetHand {
    /// Index of its `[[hand]]` entry (the bit of the held-hand gauges).
    pub entry: usize,
    pub spec: HandSpec,
    /// The `<robot>` of its `teleop/<side>/<robot>/…` services (the spec's
    /// family, or the hand's own name).
    pub robot: String,
    pub drive: RetargetDrive,
    /// SPEED_SET / FORCE_SET of register commands.
    pub speed: u16,
    pub force: u16,
}

/// Counter slots in this stage's `StageStatus::counters`.
pub mod counter {
    pub const SOLVE_ERRORS: usize = 0;
    pub const FILTER_HELD: usize = 1;
    pub const SEQUENCE_GAPS: usize = 2;
    pub const NOT_CONVERGED: usize = 3;
    /// Frames after a gap in the input's time (the filter resumed from the last command).
    pub const TIME_GAPS: usize = 4;
    /// Frames whose time went backwards or was not finite (resumed likewise).
    pub const TIME_BACKWARDS: usize = 5;
    /// Gauge: bit `i` set while the hand of `[[hand]]` entry `i` is held
    /// because the filter refuses its input (non-finite, out of range).
    pub const HELD_HANDS: usize = 6;
    /// Gauge: bit `i` set while the hand of `[[hand]]` entry `i` is held
    /// because the source reports no hand (tracking lost).
    pub const NO_INPUT_HANDS: usize = 7;
    /// Sequence numbering restarts seen on the landmark streams.
    pub const SEQUENCE_RESETS: usize = 8;
}

/// Slots holding a current value (which hands are held), not a total.
pub const GAUGES: [usize; 2] = [counter::HELD_HANDS, counter::NO_INPUT_HANDS];

/// Names of the counter slots, in slot order (`teleopd status`).
pub const COUNTER_NAMES: [&str; 9] = [
    "solve_errors",
    "filter_held",
    "sequence_gaps",
    "not_converged",
    "time_gaps",
    "time_backwards",
    "held_hands",
    "no_input_hands",
    "sequence_resets",
];

enum Drive {
    Landmarks(Box<HandPipeline>),
    /// The inference stage's joints for this spec, filtered.
    Predicted(Box<FilterChain>),
    /// Mapped from the Shadow hand at index `source` of the same side.
    FromShadow {
        source: usize,
        mapping: ShadowMapping,
        chain: Box<FilterChain>,
    },
}

struct Hand {
    spec: HandSpec,
    /// Index of its `[[hand]]` entry in the config (bit of the held gauges).
    entry: usize,
    drive: Drive,
    targets_service: String,
    command_service: String,
    speed: u16,
    force: u16,
    q: [f64; MAX_JOINTS],
    raw: [f64; MAX_JOINTS],
    /// A command has gone out (so there is one to hold).
    published: bool,
    held_log: LogLimit,
    break_log: LogLimit,
}

/// At most one warning per [`LogLimit::INTERVAL_NS`] per hand and kind, so a
/// stream of bad frames cannot flood the log (the counters have every one).
struct LogLimit {
    last_ns: Option<u64>,
}

impl LogLimit {
    const INTERVAL_NS: u64 = 5_000_000_000;

    fn allow(&mut self, now: u64) -> bool {
        match self.last_ns {
            Some(t) if now.saturating_sub(t) < Self::INTERVAL_NS => false,
            _ => {
                self.last_ns = Some(now);
                true
            }
        }
    }
}

/// Set or clear bit `entry` of a gauge counter (hands beyond 64 are not shown).
fn set_bit(metrics: &mut StageMetrics, slot: usize, entry: usize, on: bool) {
    if entry < 64 {
        let bit = 1u64 << entry;
        if on {
            metrics.counters[slot] |= bit;
        } else {
            metrics.counters[slot] &= !bit;
        }
    }
}

/// What drives a group of hands: one input stream and the hands it feeds
/// (a landmark stream feeds every landmark-driven hand of its side; a
/// prediction stream its one hand; mapped hands join their source's group).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// `teleop/<side>/landmarks` ([`HandLandmarks`]).
    Landmarks,
    /// `teleop/<side>/<robot>/predicted` ([`JointPrediction`]).
    Predicted,
}

struct SideHands {
    kind: InputKind,
    input_service: String,
    hands: Vec<Hand>,
    last_sequence: Option<(u32, u64)>,
}

impl SideHands {
    /// One input message received: its sequence checked against the last
    /// from the same source (gaps and restarts counted).
    fn count_received(&mut self, h: &Header, metrics: &mut StageMetrics) {
        metrics.received += 1;
        let previous = self
            .last_sequence
            .filter(|(src, _)| *src == h.source_id)
            .map(|(_, seq)| seq);
        match sequence_step(previous, h.sequence) {
            SequenceStep::Gap(n) => metrics.counters[counter::SEQUENCE_GAPS] += n,
            SequenceStep::Reset => metrics.counters[counter::SEQUENCE_RESETS] += 1,
            SequenceStep::First | SequenceStep::Next => {}
        }
        self.last_sequence = Some((h.source_id, h.sequence));
    }
}

/// Where one output of [`RetargetCore::on_landmarks`] goes.
#[derive(Debug, Clone, Copy)]
pub struct HandKey<'a> {
    /// Index of the input group in [`RetargetCore::inputs`].
    pub side: usize,
    /// Index of the hand within its side ([`RetargetCore::hand_services`]).
    pub hand: usize,
    pub targets_service: &'a str,
    pub command_service: &'a str,
}

/// The retarget stage without the bus: every configured hand's solver, filter
/// and Shadow → Inspire mapping, fed landmark messages and producing the
/// targets and commands the stage publishes. The live stage and
/// `teleopd replay --rerun retarget` both drive it.
pub struct RetargetCore {
    sides: Vec<SideHands>,
}

fn outcome_byte(o: StepOutcome) -> u8 {
    match o {
        StepOutcome::Accepted => filter_outcome::ACCEPTED,
        StepOutcome::Rejected(InputRejection::NonFinite) => filter_outcome::REJECTED_NON_FINITE,
        StepOutcome::Rejected(InputRejection::OutOfRange) => filter_outcome::REJECTED_OUT_OF_RANGE,
        StepOutcome::Rejected(InputRejection::BadTimeStep) => {
            filter_outcome::REJECTED_BAD_TIME_STEP
        }
        StepOutcome::Rejected(InputRejection::WrongLength) => filter_outcome::REJECTED_WRONG_LENGTH,
    }
}

impl RetargetCore {
    /// The core for `hands` (each `[[hand]]` of the config, resolved).
    pub fn new(hands: &[RetargetHand]) -> Result<Self, StageError> {
        let mut sides: Vec<SideHands> = Vec::new();
        // Landmark-driven hands first, so mapped hands can refer to them.
        let mut configured: Vec<&RetargetHand> = hands.iter().collect();
        configured.sort_by_key(|h| matches!(h.drive, RetargetDrive::FromShadow { .. }));
        for hc in configured {
            let spec = hc.spec.clone();
            let err = |message: String| StageError::Hand {
                hand: spec.name.clone(),
                message,
            };
            let side_name = spec.side.as_str();
            let robot = hc.robot.clone();
            let (kind, input) = match &hc.drive {
                // The infer stage of the spec publishes under the spec's family.
                RetargetDrive::Predicted => (
                    InputKind::Predicted,
                    service::predicted(side_name, &spec.family),
                ),
                RetargetDrive::FromShadow {
                    shadow,
                    source_entry,
                } => {
                    // The group of the hand it maps from, whatever drives that.
                    let group = sides
                        .iter()
                        .find(|g| g.hands.iter().any(|h| h.entry == *source_entry))
                        .ok_or_else(|| {
                            err(format!(
                                "maps from {}, which is not a configured hand driven by landmarks or a model",
                                shadow.name
                            ))
                        })?;
                    (group.kind, group.input_service.clone())
                }
                RetargetDrive::Solve { .. } => {
                    (InputKind::Landmarks, service::landmarks(side_name))
                }
            };
            let si = match sides
                .iter()
                .position(|s| s.input_service == input && s.kind == kind)
            {
                Some(i) => i,
                None => {
                    sides.push(SideHands {
                        kind,
                        input_service: input,
                        hands: Vec::new(),
                        last_sequence: None,
                    });
                    sides.len() - 1
                }
            };
            let drive = match &hc.drive {
                RetargetDrive::Solve {
                    mode,
                    free_wrist,
                    filter,
                    linear,
                } => {
                    let mut rc = RetargetConfig::new(*mode);
                    rc.free_locked = *free_wrist;
                    Drive::Landmarks(Box::new(
                        HandPipeline::new(&spec, rc, linear.as_deref().cloned(), *filter)
                            .map_err(|e| err(e.to_string()))?,
                    ))
                }
                RetargetDrive::Predicted => {
                    let chain =
                        filter_chain(&spec, &spec.rest_pose()).map_err(|e| err(e.to_string()))?;
                    Drive::Predicted(Box::new(chain))
                }
                RetargetDrive::FromShadow {
                    shadow,
                    source_entry,
                } => {
                    let source = sides[si]
                        .hands
                        .iter()
                        .position(|h| h.entry == *source_entry)
                        .ok_or_else(|| {
                            err(format!(
                                "maps from {}, which is not a driven hand on the same side",
                                shadow.name
                            ))
                        })?;
                    let mapping =
                        ShadowMapping::new(shadow, &spec).map_err(|e| err(e.to_string()))?;
                    let chain =
                        filter_chain(&spec, &spec.rest_pose()).map_err(|e| err(e.to_string()))?;
                    Drive::FromShadow {
                        source,
                        mapping,
                        chain: Box::new(chain),
                    }
                }
            };
            let hand = Hand {
                targets_service: service::targets(side_name, &robot),
                command_service: service::command(side_name, &robot),
                entry: hc.entry,
                spec,
                drive,
                speed: hc.speed,
                force: hc.force,
                q: [0.0; MAX_JOINTS],
                raw: [0.0; MAX_JOINTS],
                published: false,
                held_log: LogLimit { last_ns: None },
                break_log: LogLimit { last_ns: None },
            };
            sides[si].hands.push(hand);
        }
        Ok(Self { sides })
    }

    /// The input streams the core consumes and what each carries, one per
    /// group of hands (the index is the `side` of [`RetargetCore::on_landmarks`]
    /// and [`RetargetCore::on_prediction`]).
    pub fn inputs(&self) -> Vec<(&str, InputKind)> {
        self.sides
            .iter()
            .map(|s| (s.input_service.as_str(), s.kind))
            .collect()
    }

    /// `(targets, command)` services of each hand of group `side`.
    pub fn hand_services(&self, side: usize) -> Vec<(&str, &str)> {
        self.sides[side]
            .hands
            .iter()
            .map(|h| (h.targets_service.as_str(), h.command_service.as_str()))
            .collect()
    }

    /// Number of configured hands.
    pub fn hand_count(&self) -> usize {
        self.sides.iter().map(|s| s.hands.len()).sum()
    }

    /// One landmark message of side `side`: solve and filter every hand of
    /// that side (or, for `valid == 0`, hold each hand's last command) and
    /// hand each output to `emit`, which returns whether it was delivered.
    /// Each output is stamped with `clock()` (monotonic ns) when it is made;
    /// counts go into `metrics`.
    pub fn on_landmarks(
        &mut self,
        side: usize,
        msg: &HandLandmarks,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut dyn FnMut(HandKey<'_>, &JointTargets, &HandCommand) -> bool,
    ) {
        let s = &mut self.sides[side];
        s.count_received(&msg.header, metrics);
        if msg.valid == 0 {
            hold(side, s, &msg.header, clock, metrics, emit);
        } else {
            let mut points = [DVec3::ZERO; 21];
            for (p, m) in points.iter_mut().zip(msg.points.iter()) {
                *p = DVec3::from_array(*m);
            }
            process(
                side,
                s,
                Input::Points(&points),
                &msg.header,
                clock,
                metrics,
                emit,
            );
        }
    }

    /// One message of a prediction stream (group `side`, an
    /// [`InputKind::Predicted`] input): filter the predicted hand's joints
    /// (and map the hands that follow it), or hold them for `valid == 0`.
    pub fn on_prediction(
        &mut self,
        side: usize,
        msg: &JointPrediction,
        clock: Clock<'_>,
        metrics: &mut StageMetrics,
        emit: &mut dyn FnMut(HandKey<'_>, &JointTargets, &HandCommand) -> bool,
    ) {
        let s = &mut self.sides[side];
        s.count_received(&msg.header, metrics);
        if msg.valid == 0 {
            hold(side, s, &msg.header, clock, metrics, emit);
        } else {
            // A wrong count reaches the filter as a wrong length: held, counted.
            let n = joint_count(msg.count).unwrap_or(0).min(MAX_JOINTS);
            process(
                side,
                s,
                Input::Joints(&msg.joints[..n]),
                &msg.header,
                clock,
                metrics,
                emit,
            );
        }
    }
}

/// One group's input for one frame.
#[derive(Clone, Copy)]
enum Input<'a> {
    Points(&'a [DVec3; 21]),
    Joints(&'a [f64]),
}

/// The source lost this frame: republish each hand's last command under the
/// frame's sequence number (no solve, filter state untouched).
type Emit<'e> = dyn FnMut(HandKey<'_>, &JointTargets, &HandCommand) -> bool + 'e;

fn hold(
    si: usize,
    side: &SideHands,
    msg: &Header,
    clock: Clock<'_>,
    metrics: &mut StageMetrics,
    emit: &mut Emit<'_>,
) {
    for (hi, hand) in side.hands.iter().enumerate() {
        set_bit(metrics, counter::NO_INPUT_HANDS, hand.entry, true);
        if hand.published {
            publish(
                (si, hi),
                hand,
                msg,
                filter_outcome::HELD_NO_INPUT,
                f64::NAN,
                0,
                true,
                0,
                clock(),
                metrics,
                emit,
            );
        }
    }
}

fn process(
    si: usize,
    side: &mut SideHands,
    input: Input<'_>,
    msg: &Header,
    clock: Clock<'_>,
    metrics: &mut StageMetrics,
    emit: &mut Emit<'_>,
) {
    let t = msg.capture_time_ns as f64 * 1e-9;
    for i in 0..side.hands.len() {
        let start = Instant::now();
        let (hands_before, rest) = side.hands.split_at_mut(i);
        let hand = &mut rest[0];
        let n = hand.spec.dofs.len();
        let (outcome, time_break, residual_mm, iterations, converged) =
            match (&mut hand.drive, input) {
                (Drive::Landmarks(p), Input::Points(points)) => match p.process(points, t) {
                    Ok(out) => {
                        hand.q[..n].copy_from_slice(out.command);
                        hand.raw[..n].copy_from_slice(out.raw);
                        (
                            out.outcome,
                            out.time_break,
                            out.residual_mm,
                            out.iterations as u32,
                            out.converged,
                        )
                    }
                    Err(e) => {
                        metrics.counters[counter::SOLVE_ERRORS] += 1;
                        metrics.rejected += 1;
                        tracing::warn!(hand = %hand.spec.name, "retarget failed: {e}");
                        continue;
                    }
                },
                (Drive::Predicted(chain), Input::Joints(joints)) => {
                    // The model's joints are the raw values; the chain refuses a
                    // wrong count, a non-finite or a far out-of-limit value (held).
                    let m = joints.len().min(n);
                    hand.raw[..n].fill(f64::NAN);
                    hand.raw[..m].copy_from_slice(&joints[..m]);
                    let s = chain.step_at(joints, t, &mut hand.q[..n]);
                    (s.outcome, s.time_break, f64::NAN, 0, true)
                }
                (
                    Drive::FromShadow {
                        source,
                        mapping,
                        chain,
                    },
                    _,
                ) => {
                    let src = &hands_before[*source];
                    let sn = src.spec.dofs.len();
                    if mapping.map(&src.raw[..sn], &mut hand.raw[..n]).is_err() {
                        metrics.counters[counter::SOLVE_ERRORS] += 1;
                        continue;
                    }
                    let s = chain.step_at(&hand.raw[..n], t, &mut hand.q[..n]);
                    (s.outcome, s.time_break, f64::NAN, 0, true)
                }
                // Groups hold one kind of input (built so in `new`).
                (Drive::Landmarks(_), Input::Joints(_))
                | (Drive::Predicted(_), Input::Points(_)) => {
                    continue;
                }
            };
        set_bit(metrics, counter::NO_INPUT_HANDS, hand.entry, false);
        set_bit(
            metrics,
            counter::HELD_HANDS,
            hand.entry,
            outcome.is_rejected(),
        );
        if let StepOutcome::Rejected(reason) = outcome {
            metrics.counters[counter::FILTER_HELD] += 1;
            if hand.held_log.allow(clock()) {
                tracing::warn!(hand = %hand.spec.name, "holding the last command: {reason}");
            }
        }
        let mut filter = outcome_byte(outcome);
        // A refused input did not resume anything: its refusal is the news.
        if let Some(b) = time_break.filter(|_| !outcome.is_rejected()) {
            filter = filter_outcome::RESUMED_AFTER_TIME_BREAK;
            let slot = match b {
                TimeBreak::Gap(_) => counter::TIME_GAPS,
                TimeBreak::Backwards(_) | TimeBreak::NotFinite => counter::TIME_BACKWARDS,
            };
            metrics.counters[slot] += 1;
            // Tracking hiccups under a second are routine (counted only); a
            // longer pause or time running backwards is worth a line.
            let routine = matches!(b, TimeBreak::Gap(dt) if dt < teleopd_filters::MAX_DT);
            if !routine && hand.break_log.allow(clock()) {
                tracing::warn!(
                    hand = %hand.spec.name,
                    "{b}: resuming from the last command under the rate limits"
                );
            }
        }
        if !converged {
            metrics.counters[counter::NOT_CONVERGED] += 1;
        }
        let solve_ns = start.elapsed().as_nanos() as u64;
        publish(
            (si, i),
            hand,
            msg,
            filter,
            residual_mm,
            iterations,
            converged,
            solve_ns,
            clock(),
            metrics,
            emit,
        );
        hand.published = true;
    }
}

#[allow(clippy::too_many_arguments)]
fn publish(
    (side, hand_index): (usize, usize),
    hand: &Hand,
    msg: &Header,
    filter: u8,
    residual_mm: f64,
    iterations: u32,
    converged: bool,
    solve_ns: u64,
    now: u64,
    metrics: &mut StageMetrics,
    emit: &mut Emit<'_>,
) {
    let n = hand.spec.dofs.len();
    let header = msg.forwarded(now);
    let name = Name::new(&hand.spec.name);
    let targets = JointTargets {
        header,
        hand_spec: name,
        count: n as u32,
        filter,
        converged: u8::from(converged),
        _pad: 0,
        positions: hand.q,
        raw: hand.raw,
        residual_mm,
        solve_ns,
        iterations,
        _pad2: 0,
    };
    let mut registers = Registers {
        angle: [-1; MAX_ACTUATORS],
        speed: [0; MAX_ACTUATORS],
        force: [0; MAX_ACTUATORS],
    };
    for (k, a) in hand.spec.actuators.iter().enumerate().take(MAX_ACTUATORS) {
        registers.angle[k] = a.register(hand.q[a.dof]) as i16;
        registers.speed[k] = hand.speed;
        registers.force[k] = hand.force;
    }
    let command = HandCommand {
        header,
        hand_spec: name,
        kind: if hand.spec.actuators.is_empty() {
            command_kind::POSITIONS
        } else {
            command_kind::REGISTERS
        },
        _pad: [0; 3],
        count: if hand.spec.actuators.is_empty() {
            n as u32
        } else {
            hand.spec.actuators.len() as u32
        },
        positions: hand.q,
        registers,
    };
    let key = HandKey {
        side,
        hand: hand_index,
        targets_service: &hand.targets_service,
        command_service: &hand.command_service,
    };
    let ok = emit(key, &targets, &command);
    if ok {
        metrics.published += 1;
        metrics.latency_since(msg, now);
    } else {
        metrics.dropped += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(name: &str) -> HandSpec {
        HandSpec::lookup_in(name, None).unwrap()
    }

    /// A model-driven Shadow hand and an Inspire hand mapped from it.
    fn core() -> RetargetCore {
        let shadow = spec("shadow_right");
        RetargetCore::new(&[
            RetargetHand {
                entry: 0,
                spec: shadow.clone(),
                robot: "shadow".into(),
                drive: RetargetDrive::Predicted,
                speed: 1000,
                force: 1000,
            },
            RetargetHand {
                entry: 1,
                spec: spec("inspire_right"),
                robot: "inspire".into(),
                drive: RetargetDrive::FromShadow {
                    shadow: Box::new(shadow),
                    source_entry: 0,
                },
                speed: 1000,
                force: 1000,
            },
        ])
        .unwrap()
    }

    fn prediction(seq: u64, joints: &[f64]) -> JointPrediction {
        let mut p = JointPrediction {
            header: Header::new(3, seq, 1_000_000_000 + seq * 33_000_000, 0),
            valid: 1,
            count: joints.len() as u32,
            ..JointPrediction::default()
        };
        p.joints[..joints.len()].copy_from_slice(joints);
        p
    }

    type Out = Vec<(String, JointTargets, HandCommand)>;

    fn feed(core: &mut RetargetCore, msg: &JointPrediction, m: &mut StageMetrics) -> Out {
        let mut out = Vec::new();
        core.on_prediction(0, msg, &|| 7, m, &mut |k, t, c| {
            out.push((k.targets_service.to_string(), *t, *c));
            true
        });
        out
    }

    #[test]
    fn a_prediction_stream_is_its_own_input_and_feeds_the_mapped_hand() {
        let c = core();
        assert_eq!(
            c.inputs(),
            [("teleop/right/shadow/predicted", InputKind::Predicted)]
        );
        assert_eq!(c.hand_services(0).len(), 2);
    }

    #[test]
    fn predicted_joints_are_filtered_and_bad_ones_held_and_counted() {
        let mut c = core();
        let mut m = StageMetrics::new(STAGE, 0);
        let shadow = spec("shadow_right");
        let inspire = spec("inspire_right");
        let mid: Vec<f64> = shadow
            .dofs
            .iter()
            .map(|d| 0.5 * (d.lower + d.upper))
            .collect();
        for seq in 0..5 {
            let out = feed(&mut c, &prediction(seq, &mid), &mut m);
            assert_eq!(out.len(), 2, "Shadow and the Inspire mapped from it");
            let (service, t, _) = &out[0];
            assert_eq!(service, "teleop/right/shadow/targets");
            assert_eq!(&t.raw[..mid.len()], &mid[..], "raw = the model's joints");
            assert_eq!(t.filter, filter_outcome::ACCEPTED);
            assert_eq!(t.header.sequence, seq);
            let (_, _, ic) = &out[1];
            for k in 0..inspire.actuators.len() {
                assert!((0..=1000).contains(&ic.registers.angle[k]));
            }
        }
        let held = feed(&mut c, &prediction(5, &mid), &mut m)[0].2.positions;
        // NaN: held at the last command, counted.
        let mut nan = mid.clone();
        nan[3] = f64::NAN;
        let out = feed(&mut c, &prediction(6, &nan), &mut m);
        assert_eq!(out[0].1.filter, filter_outcome::REJECTED_NON_FINITE);
        assert_eq!(out[0].2.positions, held);
        // The mapped hand gets nothing new (the mapping refuses a NaN source).
        assert!(
            out.len() == 1 || out[1].1.filter != filter_outcome::ACCEPTED,
            "the mapped hand does not follow a refused input"
        );
        assert!(
            out.iter()
                .all(|(_, _, c)| c.positions.iter().all(|v| v.is_finite()))
        );
        // Far outside a limit, and a wrong joint count: held.
        let mut far = mid.clone();
        far[0] = 50.0;
        let out = feed(&mut c, &prediction(7, &far), &mut m);
        assert_eq!(out[0].1.filter, filter_outcome::REJECTED_OUT_OF_RANGE);
        assert_eq!(out[0].2.positions, held);
        let out = feed(&mut c, &prediction(8, &mid[..20]), &mut m);
        assert_eq!(out[0].1.filter, filter_outcome::REJECTED_WRONG_LENGTH);
        assert_eq!(out[0].2.positions, held);
        assert!(m.counters[counter::FILTER_HELD] >= 3);
        assert_eq!(
            m.counters[counter::HELD_HANDS] & 1,
            1,
            "Shadow's bit is set"
        );
        // No hand in the frame: held, no-input bit set.
        let mut none = prediction(9, &mid);
        none.valid = 0;
        let out = feed(&mut c, &none, &mut m);
        assert!(
            out.iter()
                .all(|(_, t, _)| t.filter == filter_outcome::HELD_NO_INPUT)
        );
        assert_eq!(out[0].2.positions, held);
        assert_eq!(m.counters[counter::NO_INPUT_HANDS] & 0b11, 0b11);
        // A gap in the frames' sequence is counted.
        feed(&mut c, &prediction(12, &mid), &mut m);
        assert_eq!(m.counters[counter::SEQUENCE_GAPS], 2);
    }
}
