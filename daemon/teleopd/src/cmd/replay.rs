//! `teleopd replay`: publish a recorded MCAP session back onto the bus, or
//! re-run the retarget stage on its recorded inputs and diff the outputs.
//!
//! Only the `teleopd.*` JSON channels are read; the derived Foxglove / ROS 2
//! channels (`…/tf`, `…/scene`, `…/joint_state`) are ignored.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;
use teleopd_bus::{Bus, Wake, monotonic_ns};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{HandCommand, HandLandmarks, Header, JointPrediction, JointTargets};
use teleopd_recorder::{BusMessage, ReplayOutlet, Session, SessionMessage, encode};

use crate::config::Loaded;
use crate::recorded_specs::RecordedSpecs;
use crate::stage::metrics::StageMetrics;
use crate::topology::Topology;
use teleopd_stages::{InputKind, RetargetCore};

/// One recorded input of the retarget stage.
#[derive(Clone, Copy)]
enum RetargetInput<'a> {
    Landmarks(&'a HandLandmarks),
    Predicted(&'a JointPrediction),
}

impl RetargetInput<'_> {
    fn header(&self) -> &Header {
        match self {
            RetargetInput::Landmarks(l) => &l.header,
            RetargetInput::Predicted(p) => &p.header,
        }
    }
}

/// How long the publishers stay up after the last message.
const LINGER: Duration = Duration::from_millis(300);

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Playback speed factor (1 = recorded timing).
    #[arg(long, default_value_t = 1.0, conflicts_with = "max")]
    pub speed: f64,
    /// As fast as possible, no timing.
    #[arg(long)]
    pub max: bool,
    /// Start over at the end (until interrupted).
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Only these topics (comma-separated service names).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Instead of publishing: re-run this stage in-process on its recorded
    /// inputs and compare its outputs with the recorded ones, bit for bit.
    #[arg(long, value_enum, conflicts_with_all = ["max", "repeat", "topics", "speed"])]
    pub rerun: Option<Rerun>,
    /// With --rerun: use this config instead of the recorded one.
    #[arg(long, requires = "rerun")]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Rerun {
    Retarget,
    /// Each `[[infer]]` model on the recorded frames (docs/INFER.md).
    Infer,
}

fn load(path: &Path) -> Result<Session> {
    Ok(teleopd_recorder::read_session(path)?)
}

fn progress(len: u64) -> ProgressBar {
    if std::io::stderr().is_terminal() {
        let p = ProgressBar::new(len);
        p.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} msgs {per_sec} eta {eta}")
                .expect("valid template"),
        );
        p
    } else {
        ProgressBar::hidden()
    }
}

pub fn run(a: ReplayArgs) -> Result<()> {
    let rec = load(&a.file)?;
    match a.rerun {
        Some(Rerun::Retarget) => rerun_retarget(&a, &rec),
        Some(Rerun::Infer) => {
            let loaded = rerun_config(&a, &rec)?;
            let mut notes = Vec::new();
            let r = crate::cmd::rerun_infer::rerun_infer(
                &a.file,
                &rec,
                &loaded,
                &mut spec_loader(&rec, &mut notes),
            );
            for n in &notes {
                eprintln!("{n}");
            }
            r
        }
        None => publish_all(&a, &rec),
    }
}

/// `ns` of recorded time at `speed`, as a wait (saturating: a crafted file's
/// log times or a tiny speed cannot overflow it).
fn scaled(ns: u64, speed: f64) -> Duration {
    Duration::try_from_secs_f64(ns as f64 * 1e-9 / speed).unwrap_or(Duration::MAX)
}

fn publish_all(a: &ReplayArgs, rec: &Session) -> Result<()> {
    let speed_ok = a.speed.is_finite() && a.speed > 0.0;
    if !a.max && !speed_ok {
        bail!("--speed must be a positive number, got {}", a.speed);
    }
    for t in &a.topics {
        if !rec.channels.iter().any(|c| &c.topic == t) {
            let names: Vec<&str> = rec.channels.iter().map(|c| c.topic.as_str()).collect();
            bail!(
                "`{}` has no teleopd channel `{t}` (channels: {})",
                a.file.display(),
                names.join(", ")
            );
        }
    }
    let selected: Vec<bool> = rec
        .channels
        .iter()
        .map(|c| a.topics.is_empty() || a.topics.contains(&c.topic))
        .collect();
    let messages: Vec<&SessionMessage> = rec
        .messages
        .iter()
        .filter(|m| selected[m.channel])
        .collect();
    if rec.channels.is_empty() {
        bail!(
            "`{}`: no teleopd bus channels (schemas teleopd.*) to replay; is it a teleopd recording?",
            a.file.display()
        );
    }
    if messages.is_empty() {
        bail!("`{}`: no messages to replay", a.file.display());
    }
    let bus = Bus::new("replay")?;
    let mut outlets: Vec<Option<ReplayOutlet>> = Vec::new();
    for (c, on) in rec.channels.iter().zip(&selected) {
        outlets.push(if *on {
            Some(ReplayOutlet::open(&bus, c)?)
        } else {
            None
        });
    }
    let first = messages[0].log_time;
    let span_ns = messages[messages.len() - 1].log_time - first;
    let bar = progress(messages.len() as u64);
    let mut sent = 0u64;
    let mut passes = 0u64;
    'outer: loop {
        bar.set_position(0);
        let start = Instant::now();
        for (i, m) in messages.iter().enumerate() {
            if !a.max {
                let due = scaled(m.log_time - first, a.speed);
                loop {
                    let elapsed = start.elapsed();
                    if elapsed >= due {
                        break;
                    }
                    if bus.wait(&[], due - elapsed)? == Wake::Terminate {
                        break 'outer;
                    }
                }
            } else if i % 1024 == 0 && bus.wait(&[], Duration::ZERO)? == Wake::Terminate {
                break 'outer;
            }
            if let Some(o) = &outlets[m.channel]
                && o.send(&m.msg, monotonic_ns())?
            {
                sent += 1;
            }
            bar.inc(1);
        }
        passes += 1;
        if !a.repeat {
            break;
        }
        // Keep the recorded spacing across the loop boundary (one mean period).
        if !a.max && messages.len() > 1 {
            let gap = scaled(span_ns / (messages.len() as u64 - 1), a.speed);
            if bus.wait(&[], gap)? == Wake::Terminate {
                break;
            }
        }
    }
    bar.finish_and_clear();
    // A subscriber loses what it has not read yet once the publisher is gone
    // (iceoryx2 drops the connection), so keep the publishers a moment longer:
    // after `--max`, a slow subscriber would otherwise miss the whole tail.
    let _ = bus.wait(&[], LINGER);
    let topics = selected.iter().filter(|s| **s).count();
    println!(
        "replayed {sent} messages on {topics} topics from {} ({passes} pass{})",
        a.file.display(),
        if passes == 1 { "" } else { "es" }
    );
    Ok(())
}

/// The hand specs for a rerun: the one that would be loaded now, or the
/// attached text where it differs (with a warning).
fn spec_loader<'a>(
    rec: &'a Session,
    notes: &'a mut Vec<String>,
) -> impl FnMut(&str) -> Result<HandSpec> + 'a {
    let specs = RecordedSpecs::of(rec);
    move |name: &str| {
        let choice = specs.choose(name);
        notes.extend(choice.warning);
        choice.spec
    }
}

/// The first field where two JSON encodings differ: (path, a, b).
fn first_diff(a: &Value, b: &Value, path: &str) -> Option<(String, String, String)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_diff(va, vb, &p) {
                            return Some(d);
                        }
                    }
                    None => return Some((p, va.to_string(), "(missing)".into())),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| (format!("{path}.{k}"), "(missing)".into(), y[k].to_string()))
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                if let Some(d) = first_diff(va, vb, &format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            (x.len() != y.len()).then(|| {
                (
                    format!("{path}.length"),
                    x.len().to_string(),
                    y.len().to_string(),
                )
            })
        }
        // Leaves compared as printed: exact (shortest round trip, -0.0, NaN payloads).
        _ => {
            let (sa, sb) = (a.to_string(), b.to_string());
            (sa != sb).then(|| (path.to_string(), sa, sb))
        }
    }
}

#[derive(Default)]
struct ServiceDiff {
    rerun: u64,
    matched: u64,
    identical: u64,
    differ: u64,
    /// Rerun outputs with no recorded counterpart, followed by matched ones.
    unmatched: u64,
    /// Unmatched rerun outputs after the last matched one (recording ended).
    tail: u64,
    recorded: u64,
}

struct FirstDiff {
    service: String,
    source_id: u32,
    sequence: u64,
    field: String,
    recorded: String,
    rerun: String,
}

/// Normalised JSON of an output: publish time and timing fields zeroed.
fn normalised(msg: &BusMessage) -> Vec<u8> {
    if let Some(t) = msg.get::<JointTargets>() {
        let mut t = *t;
        t.header.publish_time_ns = 0;
        t.solve_ns = 0;
        encode(&t)
    } else if let Some(c) = msg.get::<HandCommand>() {
        let mut c = *c;
        c.header.publish_time_ns = 0;
        encode(&c)
    } else {
        Vec::new()
    }
}

/// The config of a rerun: `--config`, else the recorded one.
fn rerun_config(a: &ReplayArgs, rec: &Session) -> Result<Loaded> {
    Ok(match &a.config {
        Some(p) => Loaded::from_file(p)?,
        None => {
            let text = rec.config_text.clone().with_context(|| {
                format!(
                    "`{}` has no teleopd.toml attachment (the recorded config); pass --config",
                    a.file.display()
                )
            })?;
            Loaded::parse(text, Path::new("<recorded teleopd.toml>"))
                .context("the recorded config (attachment teleopd.toml)")?
        }
    })
}

fn rerun_retarget(a: &ReplayArgs, rec: &Session) -> Result<()> {
    let loaded = rerun_config(a, rec)?;
    let mut notes = Vec::new();
    let topology = Topology::resolve_with(&loaded, &mut spec_loader(rec, &mut notes))?;
    let mut core = RetargetCore::new(&topology.retarget_hands()?)?;
    for n in &notes {
        eprintln!("{n}");
    }
    let sides: Vec<(String, InputKind)> = core
        .inputs()
        .into_iter()
        .map(|(s, k)| (s.to_string(), k))
        .collect();
    let mut outputs: Vec<String> = Vec::new();
    for si in 0..sides.len() {
        for (t, c) in core.hand_services(si) {
            outputs.push(t.to_string());
            outputs.push(c.to_string());
        }
    }

    // SessionMessage outputs by (service, source id, sequence), in log order.
    let mut recorded: HashMap<(String, u32, u64), VecDeque<&BusMessage>> = HashMap::new();
    let mut stats: BTreeMap<String, ServiceDiff> = outputs
        .iter()
        .map(|s| (s.clone(), ServiceDiff::default()))
        .collect();
    for m in &rec.messages {
        let topic = &rec.channels[m.channel].topic;
        if let Some(st) = stats.get_mut(topic)
            && (m.msg.get::<JointTargets>().is_some() || m.msg.get::<HandCommand>().is_some())
        {
            let h = *m.msg.header();
            st.recorded += 1;
            recorded
                .entry((topic.clone(), h.source_id, h.sequence))
                .or_default()
                .push_back(&m.msg);
        }
    }
    // Inputs: each group's landmarks or predictions, from the first frame
    // the live stage answered (frames before it arrived before the stage was up).
    let mut inputs: Vec<(usize, RetargetInput)> = Vec::new();
    let mut skipped = 0u64;
    let mut started = vec![false; sides.len()];
    for m in &rec.messages {
        let Some(si) = sides
            .iter()
            .position(|(s, _)| *s == rec.channels[m.channel].topic)
        else {
            continue;
        };
        let l = match sides[si].1 {
            InputKind::Landmarks => match m.msg.get::<HandLandmarks>() {
                Some(l) => RetargetInput::Landmarks(l),
                None => continue,
            },
            InputKind::Predicted => match m.msg.get::<JointPrediction>() {
                Some(p) => RetargetInput::Predicted(p),
                None => continue,
            },
        };
        let h = l.header();
        if !started[si] {
            let answered = core.hand_services(si).iter().any(|(t, c)| {
                [t, c]
                    .iter()
                    .any(|s| recorded.contains_key(&(s.to_string(), h.source_id, h.sequence)))
            });
            if !answered {
                skipped += 1;
                continue;
            }
            started[si] = true;
        }
        inputs.push((si, l));
    }
    if inputs.is_empty() {
        bail!(
            "`{}`: no input messages answered by the recorded retarget stage (services {})",
            a.file.display(),
            sides
                .iter()
                .map(|(s, _)| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }

    let bar = progress(inputs.len() as u64);
    let mut metrics = StageMetrics::new("replay");
    let mut first: Option<FirstDiff> = None;
    for (si, l) in &inputs {
        let mut compare =
            |key: teleopd_stages::HandKey<'_>, targets: &JointTargets, command: &HandCommand| {
                for (service, out) in [
                    (key.targets_service, BusMessage::new(*targets)),
                    (key.command_service, BusMessage::new(*command)),
                ] {
                    let h = *out.header();
                    let st = stats
                        .get_mut(service)
                        .expect("every output service is counted");
                    st.rerun += 1;
                    let k = (service.to_string(), h.source_id, h.sequence);
                    let Some(rm) = recorded.get_mut(&k).and_then(|q| q.pop_front()) else {
                        st.tail += 1;
                        continue;
                    };
                    st.unmatched += st.tail;
                    st.tail = 0;
                    st.matched += 1;
                    let (ra, rb) = (normalised(rm), normalised(&out));
                    if ra == rb {
                        st.identical += 1;
                        continue;
                    }
                    st.differ += 1;
                    if first.is_none() {
                        let va: Value = serde_json::from_slice(&ra).unwrap_or(Value::Null);
                        let vb: Value = serde_json::from_slice(&rb).unwrap_or(Value::Null);
                        let (field, recorded, rerun) = first_diff(&va, &vb, "")
                            .unwrap_or_else(|| ("?".into(), "?".into(), "?".into()));
                        first = Some(FirstDiff {
                            service: service.to_string(),
                            source_id: h.source_id,
                            sequence: h.sequence,
                            field,
                            recorded,
                            rerun,
                        });
                    }
                }
                true
            };
        match l {
            RetargetInput::Landmarks(l) => {
                core.on_landmarks(*si, l, &monotonic_ns, &mut metrics, &mut compare)
            }
            RetargetInput::Predicted(p) => {
                core.on_prediction(*si, p, &monotonic_ns, &mut metrics, &mut compare)
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();

    println!(
        "rerun retarget on {}: {} input messages ({} before the live stage's first output skipped)",
        a.file.display(),
        inputs.len(),
        skipped
    );
    let mut failed = 0u64;
    for (service, st) in &stats {
        let missing = st.recorded - st.matched;
        println!(
            "  {service:<34} recorded {:>6}  rerun {:>6}  matched {:>6}  bit-identical {:>6}  differ {:>4}  rerun-only {:>3} (+{} after the recording ended)  recorded-only {:>3}",
            st.recorded,
            st.rerun,
            st.matched,
            st.identical,
            st.differ,
            st.unmatched,
            st.tail,
            missing
        );
        failed += st.differ + st.unmatched + missing;
    }
    let mut left: Vec<(&(String, u32, u64), usize)> = recorded
        .iter()
        .filter(|(_, q)| !q.is_empty())
        .map(|(k, q)| (k, q.len()))
        .collect();
    left.sort();
    if let Some(((service, src, seq), _)) = left.first() {
        println!(
            "first recorded output without a rerun counterpart: {service} sequence {seq} (source {src:#x}; its landmarks were not recorded)"
        );
    }
    if let Some(d) = &first {
        println!(
            "first difference: {} sequence {} (source {:#x}): field `{}`: recorded {} rerun {}",
            d.service, d.sequence, d.source_id, d.field, d.recorded, d.rerun
        );
    }
    if failed > 0 {
        bail!("rerun retarget: {failed} outputs differ from the recording");
    }
    let total: u64 = stats.values().map(|s| s.identical).sum();
    println!(
        "result: all {total} matched targets and commands bit-identical (publish_time_ns and solve_ns ignored)"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_saturate_instead_of_panicking() {
        assert_eq!(scaled(2_000_000_000, 2.0), Duration::from_secs(1));
        assert_eq!(scaled(u64::MAX, 1e-300), Duration::MAX);
        assert_eq!(scaled(0, 1e-300), Duration::ZERO);
    }
}
