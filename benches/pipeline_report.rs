//! `pipeline_report`: end-to-end and per-hop latency of the stage pipeline,
//! measured with real OS processes running the daemon's own stage cores
//! (`teleopd-stages`).
//!
//! `cargo run --release -p teleopd-benches --bin pipeline_report -- [--rate 90|max] [--samples N] [--json]`
//!
//! The parent spawns itself three times (hidden `node`):
//!
//! * **source** — `IngestCore::synthetic`: the synthetic hand canonicalised
//!   and numbered exactly as the ingest stage does, published as
//!   `HandLandmarks` at `--rate` on absolute deadlines;
//! * **retarget** — `RetargetCore` for `--hand` (vector mode, filters on, as
//!   the default config) → `HandCommand`, exactly the retarget stage's work;
//! * **sink** — `HandCore` over the simulated hand under its watchdog (the
//!   hand stage's loop: 500 Hz absolute deadlines, woken early by commands),
//!   recording when each command arrives and how late each tick wakes.
//!
//! Two transports, run one after the other in the same invocation:
//!
//! * `iceoryx2`: teleopd-bus (`Outlet::send`, `Bus::wait` on a WaitSet — the
//!   production path; `--busy-poll` spins instead), under a private
//!   `TELEOPD_IPC_PREFIX` so a running daemon is not disturbed;
//! * `socket` (baseline): the same three processes over Unix stream sockets,
//!   each message serialised with serde_json behind a u32 length prefix — what
//!   Python teleop stacks typically do; the receivers block in read (the sink
//!   in `ppoll` with its tick deadline, then read).
//!
//! Each process writes its timestamps (CLOCK_MONOTONIC) to a file; the parent
//! joins them by sequence number. Receive times are taken once the message is
//! available as a typed struct (after `try_recv`, or after reading and
//! decoding the JSON), publish times before `send` (before serialising), so a
//! transport hop includes serialisation, the syscalls and the wake-up.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use teleopd_benches::processes::{
    Stats, Transport, cpu_model, loadavg, ready, round2, sleep_until,
};
use teleopd_bus::{Bus, PREFIX_ENV, Wake, monotonic_ns};
use teleopd_hand_sim::{HandSim, SimConfig, SimDriver};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, Header, JointTargets, MAX_ACTUATORS, MAX_JOINTS, Name, Registers,
    command_kind, landmark_format, service, source_id,
};
use teleopd_landmarks::synthetic::{GestureSequence, SequenceOptions};
use teleopd_retarget::Mode;
use teleopd_stages::{
    HandCore, IngestCore, IngestOutput, Numbering, RetargetCore, RetargetDrive, RetargetHand,
    StageMetrics,
};

/// End-to-end latency tracker capture → simulated hand, iceoryx2 vs. a
/// socket+JSON baseline, over the daemon's stage cores.
#[derive(Debug, Parser)]
#[command(name = "pipeline_report", args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    node: Option<NodeCommand>,
    #[command(flatten)]
    pipeline: PipelineArgs,
}

#[derive(Debug, Subcommand)]
enum NodeCommand {
    /// One process of the pipeline under test (spawned by the report).
    #[command(hide = true)]
    Node(NodeArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.node {
        Some(NodeCommand::Node(a)) => run_node(a),
        None => run_pipeline(cli.pipeline),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum TransportSel {
    Iceoryx2,
    Socket,
    Both,
}

#[derive(Debug, Clone, Args)]
struct PipelineArgs {
    /// Landmark rate in Hz, or `max`: step the rate up (250, 500, 1000, … Hz) until messages
    /// are lost, the source cannot keep the rate, the median doubles (queueing) or the p99
    /// passes --p99-limit-us; the last sustainable step is reported.
    #[arg(long, default_value = "90")]
    rate: String,
    /// Run for this many seconds per transport (overrides --samples: samples = rate × S).
    #[arg(long)]
    duration: Option<f64>,
    /// Measured messages per transport (per step with --rate max), after the warm-up.
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Messages sent first and not counted.
    #[arg(long, default_value_t = 100)]
    warmup: usize,
    /// One JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Which transports to measure (both: iceoryx2 and the socket baseline, interleaved).
    #[arg(long, value_enum, default_value_t = TransportSel::Both)]
    transport: TransportSel,
    /// Hand spec the retarget process drives.
    #[arg(long, default_value = "shadow_right")]
    hand: String,
    /// iceoryx2 processes spin instead of blocking in the WaitSet.
    #[arg(long)]
    busy_poll: bool,
    /// Run the three processes SCHED_FIFO 50 (as `realtime = true` does for the hand loop;
    /// needs CAP_SYS_NICE): shields the figures from other load on the machine.
    #[arg(long)]
    realtime: bool,
    /// Seconds of idle CPU measurement after the data (after a 3 s settle); 0 skips it.
    #[arg(long, default_value_t = 5.0)]
    idle: f64,
    /// Split each transport's samples into this many rounds, alternating transports.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// --rate max: a step whose end-to-end p99 exceeds this is not sustainable.
    #[arg(long, default_value_t = 5000.0)]
    p99_limit_us: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Source,
    Retarget,
    Sink,
}

#[derive(Debug, Clone, Args)]
struct NodeArgs {
    #[arg(value_enum)]
    role: Role,
    #[arg(long, value_enum)]
    transport: Transport,
    /// Folder for the socket files and the timestamp records.
    #[arg(long)]
    dir: PathBuf,
    #[arg(long, default_value_t = 90.0)]
    rate: f64,
    /// Messages the source sends (warm-up included).
    #[arg(long, default_value_t = 0)]
    count: usize,
    #[arg(long, default_value = "shadow_right")]
    hand: String,
    #[arg(long)]
    busy_poll: bool,
    #[arg(long)]
    realtime: bool,
}

// ----- messages on the socket baseline -----------------------------------------------------------

/// Marks the last message of a run (after the measured ones).
const END_SEQUENCE: u64 = u64::MAX;
/// The simulated hand's control rate (the default `state_rate_hz`).
const HAND_RATE_HZ: f64 = 500.0;
/// The hand stage's period once parked at its safe pose.
const IDLE_PERIOD_NS: u64 = 100_000_000;

#[derive(Serialize, Deserialize)]
struct JHeader {
    schema_version: u32,
    source_id: u32,
    sequence: u64,
    capture_time_ns: u64,
    publish_time_ns: u64,
}

impl From<&Header> for JHeader {
    fn from(h: &Header) -> Self {
        Self {
            schema_version: h.schema_version,
            source_id: h.source_id,
            sequence: h.sequence,
            capture_time_ns: h.capture_time_ns,
            publish_time_ns: h.publish_time_ns,
        }
    }
}

impl JHeader {
    fn to_header(&self) -> Header {
        Header {
            schema_version: self.schema_version,
            source_id: self.source_id,
            sequence: self.sequence,
            capture_time_ns: self.capture_time_ns,
            publish_time_ns: self.publish_time_ns,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct JLandmarks {
    header: JHeader,
    side: u8,
    format: u8,
    valid: u8,
    tracker_status: u32,
    confidence: f32,
    points: Vec<[f64; 3]>,
    wrist_position: [f64; 3],
    wrist_orientation: [f64; 4],
}

impl JLandmarks {
    fn from_msg(m: &HandLandmarks) -> Self {
        Self {
            header: (&m.header).into(),
            side: m.side,
            format: m.format,
            valid: m.valid,
            tracker_status: m.tracker_status,
            confidence: m.confidence,
            points: m.points.to_vec(),
            wrist_position: m.wrist_position,
            wrist_orientation: m.wrist_orientation,
        }
    }

    fn to_msg(&self) -> HandLandmarks {
        let mut points = [[0.0; 3]; 21];
        for (o, p) in points.iter_mut().zip(&self.points) {
            *o = *p;
        }
        HandLandmarks {
            header: self.header.to_header(),
            side: self.side,
            format: self.format,
            valid: self.valid,
            _pad: 0,
            tracker_status: self.tracker_status,
            confidence: self.confidence,
            _pad2: 0,
            points,
            wrist_position: self.wrist_position,
            wrist_orientation: self.wrist_orientation,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct JCommand {
    header: JHeader,
    hand_spec: String,
    kind: u8,
    count: u32,
    positions: Vec<f64>,
    angle: Vec<i16>,
    speed: Vec<u16>,
    force: Vec<u16>,
}

impl JCommand {
    fn from_msg(m: &HandCommand, dofs: usize) -> Self {
        let k = (m.count as usize).min(MAX_ACTUATORS);
        let regs = m.kind == command_kind::REGISTERS;
        Self {
            header: (&m.header).into(),
            hand_spec: m.hand_spec.as_str().to_string(),
            kind: m.kind,
            count: m.count,
            positions: m.positions[..dofs.min(MAX_JOINTS)].to_vec(),
            angle: if regs {
                m.registers.angle[..k].to_vec()
            } else {
                vec![]
            },
            speed: if regs {
                m.registers.speed[..k].to_vec()
            } else {
                vec![]
            },
            force: if regs {
                m.registers.force[..k].to_vec()
            } else {
                vec![]
            },
        }
    }

    fn to_msg(&self) -> HandCommand {
        let mut positions = [0.0; MAX_JOINTS];
        for (o, p) in positions.iter_mut().zip(&self.positions) {
            *o = *p;
        }
        let mut registers = Registers {
            angle: [-1; MAX_ACTUATORS],
            speed: [0; MAX_ACTUATORS],
            force: [0; MAX_ACTUATORS],
        };
        for (o, v) in registers.angle.iter_mut().zip(&self.angle) {
            *o = *v;
        }
        for (o, v) in registers.speed.iter_mut().zip(&self.speed) {
            *o = *v;
        }
        for (o, v) in registers.force.iter_mut().zip(&self.force) {
            *o = *v;
        }
        HandCommand {
            header: self.header.to_header(),
            hand_spec: Name::new(&self.hand_spec),
            kind: self.kind,
            _pad: [0; 3],
            count: self.count,
            positions,
            registers,
        }
    }
}

/// Serialise `msg` as JSON behind a u32 little-endian length, in one write.
fn send_json(s: &mut UnixStream, scratch: &mut Vec<u8>, msg: &impl Serialize) -> Result<()> {
    scratch.clear();
    scratch.extend_from_slice(&[0; 4]);
    serde_json::to_writer(&mut *scratch, msg)?;
    let len = (scratch.len() - 4) as u32;
    scratch[..4].copy_from_slice(&len.to_le_bytes());
    s.write_all(scratch)?;
    Ok(())
}

/// Length-prefixed frames out of a byte stream.
struct FrameReader {
    stream: UnixStream,
    buf: Vec<u8>,
    start: usize,
    chunk: Box<[u8]>,
}

impl FrameReader {
    fn new(stream: UnixStream) -> Self {
        Self {
            stream,
            buf: Vec::with_capacity(1 << 16),
            start: 0,
            chunk: vec![0; 1 << 16].into_boxed_slice(),
        }
    }

    /// The next complete frame already buffered, as a range of `buf`.
    fn take(&mut self) -> Option<std::ops::Range<usize>> {
        let avail = self.buf.len() - self.start;
        if avail < 4 {
            return None;
        }
        let mut len = [0u8; 4];
        len.copy_from_slice(&self.buf[self.start..self.start + 4]);
        let len = u32::from_le_bytes(len) as usize;
        if avail < 4 + len {
            return None;
        }
        let r = self.start + 4..self.start + 4 + len;
        self.start += 4 + len;
        Some(r)
    }

    fn has_frame(&self) -> bool {
        let avail = self.buf.len() - self.start;
        if avail < 4 {
            return false;
        }
        let mut len = [0u8; 4];
        len.copy_from_slice(&self.buf[self.start..self.start + 4]);
        avail >= 4 + u32::from_le_bytes(len) as usize
    }

    /// One blocking read; Ok(false) at end of stream.
    fn fill(&mut self) -> Result<bool> {
        if self.start > 0 && self.start == self.buf.len() {
            self.buf.clear();
            self.start = 0;
        } else if self.start > (1 << 20) {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        let n = self.stream.read(&mut self.chunk)?;
        self.buf.extend_from_slice(&self.chunk[..n]);
        Ok(n > 0)
    }

    /// Block until a whole frame is buffered; None at end of stream.
    fn next_blocking(&mut self) -> Result<Option<std::ops::Range<usize>>> {
        loop {
            if let Some(r) = self.take() {
                return Ok(Some(r));
            }
            if !self.fill()? {
                return Ok(None);
            }
        }
    }
}

// ----- the three processes -----------------------------------------------------------------------

fn run_node(a: NodeArgs) -> Result<()> {
    let spec = HandSpec::lookup(&a.hand)?;
    // As the hand stage does (both transports alike): 1 ns timer slack.
    let _ = nix::sys::prctl::set_timerslack(1);
    if a.realtime {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy,
            set_thread_priority_and_policy, thread_native_id,
        };
        let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
        let prio = ThreadPriority::Crossplatform(50u8.try_into().expect("valid priority"));
        set_thread_priority_and_policy(thread_native_id(), prio, policy)
            .map_err(|e| anyhow::anyhow!("SCHED_FIFO for the bench process: {e:?}"))?;
    }
    match a.role {
        Role::Source => node_source(&a, &spec),
        Role::Retarget => node_retarget(&a, &spec),
        Role::Sink => node_sink(&a, &spec),
    }
}

enum Tx {
    Ice(Box<teleopd_bus::Outlet<HandLandmarks>>, Box<Bus>),
    Sock(UnixStream, Vec<u8>),
}

fn node_source(a: &NodeArgs, spec: &HandSpec) -> Result<()> {
    let s = spec.side;
    let side_name = spec.side.as_str();
    let mut tx = match a.transport {
        Transport::Iceoryx2 => {
            let mut bus = Bus::new("bench-source")?;
            bus.set_busy_poll(a.busy_poll);
            Tx::Ice(
                Box::new(bus.outlet(&service::landmarks(side_name))?),
                Box::new(bus),
            )
        }
        Transport::Socket => {
            let st = UnixStream::connect(a.dir.join("retarget.sock"))
                .context("connecting to the retarget process")?;
            Tx::Sock(st, Vec::with_capacity(4096))
        }
    };
    let mut opts = SequenceOptions::sensor_like(7, s);
    opts.drop_probability = 0.0;
    opts.rate_hz = a.rate;
    let seq = GestureSequence::demo(opts);
    let mut core = IngestCore::new("bench-synthetic", Default::default(), Numbering::FromSource)?;
    let mut metrics = StageMetrics::new("bench-source", monotonic_ns());
    ready()?;
    let mut line = String::new();
    std::io::stdin().read_line(&mut line)?;

    let period_ns = (1e9 / a.rate) as u64;
    let start = monotonic_ns() + 1_000_000;
    let (mut first_ns, mut last_ns, mut late) = (0u64, 0u64, 0u64);
    let mut failed: Option<anyhow::Error> = None;
    for index in 0..a.count as u64 {
        let deadline = start + index * period_ns;
        sleep_until(deadline);
        let capture = monotonic_ns();
        if capture > deadline + period_ns {
            late += 1;
        }
        if index == 0 {
            first_ns = capture;
        }
        last_ns = capture;
        // The ingest stage's work, by its own core: generate, canonicalise,
        // number, fill the message (wrist poses are not part of the hop).
        core.synthetic(
            &seq,
            s,
            index,
            capture,
            &monotonic_ns,
            &mut metrics,
            &mut |o| match o {
                IngestOutput::Landmarks(msg) => {
                    if let Err(e) = send_landmarks(&mut tx, msg) {
                        failed.get_or_insert(e);
                    }
                    true
                }
                IngestOutput::Wrist(_) => true,
            },
        );
        if let Some(e) = failed.take() {
            return Err(e);
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    let now = monotonic_ns();
    let end = HandLandmarks {
        header: Header::new(source_id("bench-synthetic"), END_SEQUENCE, now, now),
        side: s.to_byte(),
        format: landmark_format::MEDIAPIPE_WORLD,
        valid: 0,
        _pad: 0,
        tracker_status: 0,
        confidence: 0.0,
        _pad2: 0,
        points: [[0.0; 3]; 21],
        wrist_position: [0.0; 3],
        wrist_orientation: [0.0, 0.0, 0.0, 1.0],
    };
    send_landmarks(&mut tx, &end)?;
    std::fs::write(
        a.dir.join("source.txt"),
        format!("{} {first_ns} {last_ns} {late}\n", a.count),
    )?;
    // Stay up, blocked, for the idle measurement, until SIGTERM.
    match &tx {
        Tx::Ice(_, bus) => while bus.wait(&[], Duration::from_secs(1))? != Wake::Terminate {},
        Tx::Sock(..) => loop {
            std::thread::sleep(Duration::from_secs(1));
        },
    }
    Ok(())
}

fn send_landmarks(tx: &mut Tx, msg: &HandLandmarks) -> Result<()> {
    match tx {
        Tx::Ice(o, _) => o.send(msg)?,
        Tx::Sock(s, scratch) => send_json(s, scratch, &JLandmarks::from_msg(msg))?,
    }
    Ok(())
}

/// The retarget stage's per-frame work, by its own core: solve, filter, the
/// command message.
struct Retarget {
    core: RetargetCore,
    metrics: StageMetrics,
    last: Option<HandCommand>,
}

impl Retarget {
    fn new(spec: &HandSpec) -> Result<Self> {
        let hand = RetargetHand {
            entry: 0,
            spec: spec.clone(),
            robot: spec.family.clone(),
            drive: RetargetDrive::Solve {
                mode: Mode::Vector,
                free_wrist: false,
                filter: true,
                linear: None,
            },
            speed: 1000,
            force: 1000,
        };
        Ok(Self {
            core: RetargetCore::new(&[hand])?,
            metrics: StageMetrics::new("bench-retarget", monotonic_ns()),
            last: None,
        })
    }

    fn command(&mut self, msg: &HandLandmarks) -> HandCommand {
        let last = &mut self.last;
        self.core.on_landmarks(
            0,
            msg,
            &monotonic_ns,
            &mut self.metrics,
            &mut |_, _: &JointTargets, c| {
                *last = Some(*c);
                true
            },
        );
        let mut cmd = self.last.expect("the core answers every landmark message");
        // The end marker is a lost frame: the core republishes the held
        // command under its sequence number.
        cmd.header.sequence = msg.header.sequence;
        cmd
    }
}

/// (sequence, source publish, retarget receive, retarget publish)
type RetargetRecord = (u64, u64, u64, u64);

fn write_retarget(dir: &Path, recs: &[RetargetRecord]) -> Result<()> {
    let mut s = String::with_capacity(recs.len() * 64);
    for r in recs {
        let _ = writeln!(s, "{} {} {} {}", r.0, r.1, r.2, r.3);
    }
    std::fs::write(dir.join("retarget.txt"), s)?;
    Ok(())
}

fn node_retarget(a: &NodeArgs, spec: &HandSpec) -> Result<()> {
    let mut rt = Retarget::new(spec)?;
    let mut recs: Vec<RetargetRecord> = Vec::with_capacity(a.count + 16);
    let side_name = spec.side.as_str();
    match a.transport {
        Transport::Iceoryx2 => {
            let mut bus = Bus::new("bench-retarget")?;
            bus.set_busy_poll(a.busy_poll);
            let inlet = bus.inlet::<HandLandmarks>(&service::landmarks(side_name))?;
            let outlet = bus.outlet::<HandCommand>(&service::command(side_name, &spec.family))?;
            ready()?;
            loop {
                if bus.wait(&[&inlet], Duration::from_millis(500))? == Wake::Terminate {
                    break;
                }
                while let Some(msg) = inlet.try_recv()? {
                    let recv = monotonic_ns();
                    let cmd = rt.command(&msg);
                    outlet.send(&cmd)?;
                    if msg.header.sequence == END_SEQUENCE {
                        write_retarget(&a.dir, &recs)?;
                    } else {
                        recs.push((
                            msg.header.sequence,
                            msg.header.publish_time_ns,
                            recv,
                            cmd.header.publish_time_ns,
                        ));
                    }
                }
            }
        }
        Transport::Socket => {
            let mut out = UnixStream::connect(a.dir.join("sink.sock"))
                .context("connecting to the sink process")?;
            let listener = UnixListener::bind(a.dir.join("retarget.sock"))?;
            ready()?;
            let (inp, _) = listener.accept()?;
            let mut reader = FrameReader::new(inp);
            let mut scratch = Vec::with_capacity(4096);
            let n = spec.dofs.len();
            while let Some(r) = reader.next_blocking()? {
                let msg = serde_json::from_slice::<JLandmarks>(&reader.buf[r])?.to_msg();
                let recv = monotonic_ns();
                let cmd = rt.command(&msg);
                send_json(&mut out, &mut scratch, &JCommand::from_msg(&cmd, n))?;
                if msg.header.sequence == END_SEQUENCE {
                    write_retarget(&a.dir, &recs)?;
                } else {
                    recs.push((
                        msg.header.sequence,
                        msg.header.publish_time_ns,
                        recv,
                        cmd.header.publish_time_ns,
                    ));
                }
            }
        }
    }
    Ok(())
}

/// The simulated hand: the hand stage's loop, recording arrivals and tick lateness.
struct Sink {
    hand: HandCore<SimDriver>,
    metrics: StageMetrics,
    period_ns: u64,
    next: u64,
    started: bool,
    done: bool,
    /// (sequence, capture, retarget publish, hand receive)
    recs: Vec<(u64, u64, u64, u64)>,
    lateness: Vec<u64>,
    dir: PathBuf,
}

impl Sink {
    fn new(spec: &HandSpec, a: &NodeArgs) -> Result<Self> {
        let now = monotonic_ns();
        let period_ns = (1e9 / HAND_RATE_HZ) as u64;
        let sim = HandSim::new(spec, &SimConfig::default(), now)?;
        Ok(Self {
            hand: HandCore::new(sim.into_supervised()),
            metrics: StageMetrics::new("bench-hand", now),
            period_ns,
            next: now + period_ns,
            started: false,
            done: false,
            recs: Vec::with_capacity(a.count + 16),
            lateness: Vec::with_capacity(1 << 16),
            dir: a.dir.clone(),
        })
    }

    fn on_command(&mut self, cmd: &HandCommand, now: u64) -> Result<()> {
        if cmd.header.sequence == END_SEQUENCE {
            if !self.done {
                self.done = true;
                let mut s = String::with_capacity(self.recs.len() * 64);
                for r in &self.recs {
                    let _ = writeln!(s, "{} {} {} {}", r.0, r.1, r.2, r.3);
                }
                std::fs::write(self.dir.join("sink.txt"), s)?;
                let mut s = String::with_capacity(self.lateness.len() * 8);
                for l in &self.lateness {
                    let _ = writeln!(s, "{l}");
                }
                std::fs::write(self.dir.join("lateness.txt"), s)?;
                let mut out = std::io::stdout().lock();
                writeln!(out, "done")?;
                out.flush()?;
            }
            return Ok(());
        }
        self.started = true;
        self.recs.push((
            cmd.header.sequence,
            cmd.header.capture_time_ns,
            cmd.header.publish_time_ns,
            now,
        ));
        self.hand.on_command(cmd, now, &mut self.metrics);
        Ok(())
    }

    /// The tick, if due (as the hand stage: absolute schedule, parked → 10 Hz).
    fn tick(&mut self) {
        let now = monotonic_ns();
        if now < self.next {
            return;
        }
        if self.started && !self.done {
            self.lateness.push(now - self.next);
        }
        let lateness = now - self.next;
        let _state = self.hand.tick(now, lateness, &mut self.metrics);
        let step = if self.hand.parked() {
            IDLE_PERIOD_NS
        } else {
            self.period_ns
        };
        self.next += step;
        if self.next < now {
            self.next = now + step;
        }
    }
}

fn node_sink(a: &NodeArgs, spec: &HandSpec) -> Result<()> {
    let side_name = spec.side.as_str();
    match a.transport {
        Transport::Iceoryx2 => {
            let mut bus = Bus::new("bench-hand")?;
            bus.set_busy_poll(a.busy_poll);
            let commands = bus.inlet::<HandCommand>(&service::command(side_name, &spec.family))?;
            let mut sink = Sink::new(spec, a)?;
            ready()?;
            loop {
                let now = monotonic_ns();
                let wake = bus.wait(
                    &[&commands],
                    Duration::from_nanos(sink.next.saturating_sub(now)),
                )?;
                if wake == Wake::Terminate {
                    break;
                }
                while let Some(cmd) = commands.try_recv()? {
                    let now = monotonic_ns();
                    sink.on_command(&cmd, now)?;
                }
                sink.tick();
            }
        }
        Transport::Socket => {
            use nix::poll::{PollFd, PollFlags, ppoll};
            use nix::sys::time::TimeSpec;
            let listener = UnixListener::bind(a.dir.join("sink.sock"))?;
            let mut sink = Sink::new(spec, a)?;
            ready()?;
            let (inp, _) = listener.accept()?;
            let mut reader = FrameReader::new(inp);
            loop {
                if !reader.has_frame() {
                    let now = monotonic_ns();
                    let timeout = TimeSpec::from_duration(Duration::from_nanos(
                        sink.next.saturating_sub(now),
                    ));
                    let readable = {
                        let mut fds = [PollFd::new(reader.stream.as_fd(), PollFlags::POLLIN)];
                        match ppoll(&mut fds, Some(timeout), None) {
                            Ok(n) => n > 0,
                            Err(nix::errno::Errno::EINTR) => false,
                            Err(e) => return Err(e.into()),
                        }
                    };
                    if readable && !reader.fill()? {
                        break;
                    }
                }
                while let Some(r) = reader.take() {
                    let cmd = serde_json::from_slice::<JCommand>(&reader.buf[r])?.to_msg();
                    let now = monotonic_ns();
                    sink.on_command(&cmd, now)?;
                }
                sink.tick();
            }
        }
    }
    Ok(())
}

// ----- the parent --------------------------------------------------------------------------------

const HOPS: [&str; 4] = [
    "source→retarget",
    "retarget compute",
    "retarget→hand",
    "source compute (capture→publish)",
];

#[derive(Debug, Clone)]
struct RunResult {
    transport: Transport,
    rate_hz: f64,
    end_to_end: Stats,
    hops: Vec<(&'static str, Stats)>,
    sent: usize,
    received: usize,
    achieved_rate_hz: f64,
    source_late: u64,
    lateness: Stats,
    active_cpu: Vec<(&'static str, f64)>,
    idle_cpu: Option<Vec<(&'static str, f64)>>,
    wall_s: f64,
    rounds: usize,
    raw: Raw,
}

/// Per-message durations (ns), kept to merge rounds.
#[derive(Debug, Clone, Default)]
struct Raw {
    e2e: Vec<u64>,
    hops: [Vec<u64>; 4],
    lateness: Vec<u64>,
}

impl Raw {
    fn stats(&self) -> (Stats, Vec<(&'static str, Stats)>, Stats) {
        (
            Stats::of(self.e2e.clone()),
            HOPS.iter()
                .zip(&self.hops)
                .map(|(n, v)| (*n, Stats::of(v.clone())))
                .collect(),
            Stats::of(self.lateness.clone()),
        )
    }
}

/// Rounds of one transport (run interleaved with the other's) as one result.
fn merge(parts: Vec<RunResult>) -> RunResult {
    let mut it = parts.into_iter();
    let mut m = it.next().expect("at least one round");
    let mut cpu_wall: Vec<f64> = m.active_cpu.iter().map(|(_, c)| c * m.wall_s).collect();
    let mut rate_wall = m.achieved_rate_hz * m.wall_s;
    for p in it {
        m.raw.e2e.extend_from_slice(&p.raw.e2e);
        for (o, v) in m.raw.hops.iter_mut().zip(&p.raw.hops) {
            o.extend_from_slice(v);
        }
        m.raw.lateness.extend_from_slice(&p.raw.lateness);
        m.sent += p.sent;
        m.received += p.received;
        m.source_late += p.source_late;
        for (o, (_, c)) in cpu_wall.iter_mut().zip(&p.active_cpu) {
            *o += c * p.wall_s;
        }
        rate_wall += p.achieved_rate_hz * p.wall_s;
        m.wall_s += p.wall_s;
        m.rounds += p.rounds;
        if p.idle_cpu.is_some() {
            m.idle_cpu = p.idle_cpu;
        }
    }
    for ((_, c), cw) in m.active_cpu.iter_mut().zip(&cpu_wall) {
        *c = cw / m.wall_s;
    }
    m.achieved_rate_hz = rate_wall / m.wall_s;
    let (e, h, l) = m.raw.stats();
    m.end_to_end = e;
    m.hops = h;
    m.lateness = l;
    m
}

impl RunResult {
    fn lost(&self) -> usize {
        self.sent.saturating_sub(self.received)
    }

    fn json(&self) -> Value {
        let mut hops = serde_json::Map::new();
        for (n, s) in &self.hops {
            hops.insert((*n).to_string(), s.json());
        }
        let cpu = |v: &[(&str, f64)]| {
            let mut m = serde_json::Map::new();
            for (n, c) in v {
                m.insert((*n).to_string(), json!(round2(*c)));
            }
            m.insert(
                "total".into(),
                json!(round2(v.iter().map(|(_, c)| c).sum::<f64>())),
            );
            Value::Object(m)
        };
        json!({
            "transport": self.transport.as_str(),
            "rate_hz": self.rate_hz,
            "end_to_end": self.end_to_end.json(),
            "hops": hops,
            "sent": self.sent,
            "received": self.received,
            "lost": self.lost(),
            "achieved_rate_hz": round2(self.achieved_rate_hz),
            "source_late_periods": self.source_late,
            "hand_loop_lateness": {
                "rate_hz": HAND_RATE_HZ,
                "p50_us": round2(self.lateness.p50_us),
                "p99_us": round2(self.lateness.p99_us),
                "max_us": round2(self.lateness.max_us),
                "samples": self.lateness.samples,
            },
            "active_cpu_percent": cpu(&self.active_cpu),
            "idle_cpu_percent": self.idle_cpu.as_deref().map(cpu),
            "wall_s": round2(self.wall_s),
            "rounds": self.rounds,
        })
    }
}

struct Node {
    name: &'static str,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
}

impl Node {
    fn expect(&self, what: &str, timeout: Duration) -> Result<()> {
        match self.lines.recv_timeout(timeout) {
            Ok(l) if l.trim() == what => Ok(()),
            Ok(l) => bail!("{}: expected {what:?}, got {l:?}", self.name),
            Err(_) => bail!("{}: no {what:?} within {timeout:?}", self.name),
        }
    }

    fn cpu_ticks(&self) -> u64 {
        cpu_ticks(self.child.id()).unwrap_or(0)
    }
}

/// utime + stime of a process, in clock ticks (USER_HZ = 100 on Linux).
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // After the comm: field 3 (state) is f[0]; utime is field 14, stime 15.
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}
const USER_HZ: f64 = 100.0;

#[allow(clippy::too_many_arguments)]
fn spawn_node(
    role: Role,
    name: &'static str,
    t: Transport,
    dir: &Path,
    prefix: &str,
    rate: f64,
    count: usize,
    a: &PipelineArgs,
) -> Result<Node> {
    let exe = std::env::current_exe()?;
    let role_s = match role {
        Role::Source => "source",
        Role::Retarget => "retarget",
        Role::Sink => "sink",
    };
    let mut cmd = Command::new(exe);
    cmd.args(["node", role_s, "--transport", t.as_str()])
        .arg("--dir")
        .arg(dir)
        .args(["--rate", &rate.to_string(), "--count", &count.to_string()])
        .args(["--hand", &a.hand])
        .env(PREFIX_ENV, prefix)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if a.busy_poll {
        cmd.arg("--busy-poll");
    }
    if a.realtime {
        cmd.arg("--realtime");
    }
    let mut child = cmd.spawn().with_context(|| format!("spawning {name}"))?;
    let stdout = child.stdout.take().context("child stdout")?;
    let stdin = child.stdin.take();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(l) = line else { break };
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let node = Node {
        name,
        child,
        stdin,
        lines: rx,
    };
    node.expect("ready", Duration::from_secs(20))?;
    Ok(node)
}

fn stop(nodes: &mut [Node]) {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    for n in nodes.iter_mut() {
        n.stdin.take();
        let _ = kill(Pid::from_raw(n.child.id() as i32), Signal::SIGTERM);
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    for n in nodes.iter_mut() {
        loop {
            match n.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                _ => {
                    let _ = n.child.kill();
                    let _ = n.child.wait();
                    break;
                }
            }
        }
    }
}

fn read_rows<const N: usize>(path: &Path) -> Result<Vec<[u64; N]>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut rows = Vec::new();
    for line in text.lines() {
        let mut row = [0u64; N];
        for (o, f) in row.iter_mut().zip(line.split_whitespace()) {
            *o = f.parse()?;
        }
        rows.push(row);
    }
    Ok(rows)
}

fn run_once(
    a: &PipelineArgs,
    t: Transport,
    rate: f64,
    samples: usize,
    idle_s: f64,
    tag: usize,
) -> Result<RunResult> {
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("teleopd-bench-{pid}-{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let prefix = format!("teleopd_bench_{pid}_{tag}_");
    let count = samples + a.warmup;
    let result = {
        let mut nodes = Vec::new();
        let mut drive = || -> Result<RunResult> {
            nodes.push(spawn_node(
                Role::Sink,
                "hand",
                t,
                &dir,
                &prefix,
                rate,
                count,
                a,
            )?);
            nodes.push(spawn_node(
                Role::Retarget,
                "retarget",
                t,
                &dir,
                &prefix,
                rate,
                count,
                a,
            )?);
            nodes.push(spawn_node(
                Role::Source,
                "source",
                t,
                &dir,
                &prefix,
                rate,
                count,
                a,
            )?);
            std::thread::sleep(Duration::from_millis(300));
            let cpu0: Vec<u64> = nodes.iter().map(Node::cpu_ticks).collect();
            let t0 = Instant::now();
            {
                let stdin = nodes[2].stdin.as_mut().context("source stdin")?;
                writeln!(stdin, "go")?;
                stdin.flush()?;
            }
            let expected = Duration::from_secs_f64(count as f64 / rate);
            nodes[0].expect("done", expected * 3 + Duration::from_secs(20))?;
            let wall = t0.elapsed().as_secs_f64();
            let cpu1: Vec<u64> = nodes.iter().map(Node::cpu_ticks).collect();
            let active_cpu = nodes
                .iter()
                .zip(cpu0.iter().zip(&cpu1))
                .map(|(n, (c0, c1))| (n.name, (c1 - c0) as f64 / USER_HZ / wall * 100.0))
                .collect();
            let idle_cpu = if idle_s > 0.0 {
                // Let the simulated hand's watchdog park it (Hold → SafeRamp → parked).
                std::thread::sleep(Duration::from_secs(3));
                let c0: Vec<u64> = nodes.iter().map(Node::cpu_ticks).collect();
                let t1 = Instant::now();
                std::thread::sleep(Duration::from_secs_f64(idle_s));
                let c1: Vec<u64> = nodes.iter().map(Node::cpu_ticks).collect();
                let el = t1.elapsed().as_secs_f64();
                Some(
                    nodes
                        .iter()
                        .zip(c0.iter().zip(&c1))
                        .map(|(n, (c0, c1))| (n.name, (c1 - c0) as f64 / USER_HZ / el * 100.0))
                        .collect(),
                )
            } else {
                None
            };
            analyse(&dir, t, rate, count, a.warmup, active_cpu, idle_cpu, wall)
        };
        let r = drive();
        stop(&mut nodes);
        r
    };
    // TELEOPD_BENCH_KEEP=1 keeps the raw timestamp files for inspection.
    if std::env::var_os("TELEOPD_BENCH_KEEP").is_some() {
        eprintln!("raw timestamps kept in {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

#[allow(clippy::too_many_arguments)]
fn analyse(
    dir: &Path,
    t: Transport,
    rate: f64,
    count: usize,
    warmup: usize,
    active_cpu: Vec<(&'static str, f64)>,
    idle_cpu: Option<Vec<(&'static str, f64)>>,
    wall_s: f64,
) -> Result<RunResult> {
    let src = std::fs::read_to_string(dir.join("source.txt"))?;
    let f: Vec<u64> = src
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0))
        .collect();
    let achieved = if f.len() >= 3 && f[2] > f[1] {
        (f[0].saturating_sub(1)) as f64 / ((f[2] - f[1]) as f64 * 1e-9)
    } else {
        0.0
    };
    let source_late = f.get(3).copied().unwrap_or(0);
    let ret: HashMap<u64, (u64, u64, u64)> = read_rows::<4>(&dir.join("retarget.txt"))?
        .into_iter()
        .map(|r| (r[0], (r[1], r[2], r[3])))
        .collect();
    let sink = read_rows::<4>(&dir.join("sink.txt"))?;
    let mut e2e = Vec::new();
    let mut hops: [Vec<u64>; 4] = Default::default();
    let mut received = 0;
    for [seq, cap, ret_pub, recv] in sink {
        if seq < warmup as u64 {
            continue;
        }
        received += 1;
        e2e.push(recv.saturating_sub(cap));
        if let Some(&(src_pub, ret_recv, ret_pub2)) = ret.get(&seq) {
            debug_assert_eq!(ret_pub, ret_pub2);
            hops[0].push(ret_recv.saturating_sub(src_pub));
            hops[1].push(ret_pub.saturating_sub(ret_recv));
            hops[2].push(recv.saturating_sub(ret_pub));
            hops[3].push(src_pub.saturating_sub(cap));
        }
    }
    let lateness: Vec<u64> = std::fs::read_to_string(dir.join("lateness.txt"))?
        .lines()
        .filter_map(|l| l.parse().ok())
        .collect();
    let raw = Raw {
        e2e,
        hops,
        lateness,
    };
    let (end_to_end, hops, lateness) = raw.stats();
    Ok(RunResult {
        transport: t,
        rate_hz: rate,
        end_to_end,
        hops,
        sent: count - warmup,
        received,
        achieved_rate_hz: achieved,
        source_late,
        lateness,
        active_cpu,
        idle_cpu,
        wall_s,
        rounds: 1,
        raw,
    })
}

fn machine_json(load_start: &str) -> Value {
    json!({
        "cpu_model": cpu_model(),
        "vcpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "loadavg_start": load_start,
        "loadavg_end": loadavg(),
    })
}

fn transports(sel: TransportSel) -> Vec<Transport> {
    match sel {
        TransportSel::Iceoryx2 => vec![Transport::Iceoryx2],
        TransportSel::Socket => vec![Transport::Socket],
        TransportSel::Both => vec![Transport::Iceoryx2, Transport::Socket],
    }
}

/// Sustainable: nothing lost, the source kept its rate, no queueing (the median
/// stays within 2× the lowest step's) and the p99 under the limit.
fn sustainable(r: &RunResult, base_p50_us: f64, limit_us: f64) -> bool {
    r.lost() == 0
        && r.achieved_rate_hz >= 0.95 * r.rate_hz
        && r.end_to_end.p50_us <= 2.0 * base_p50_us
        && r.end_to_end.p99_us <= limit_us
}

fn run_pipeline(a: PipelineArgs) -> Result<()> {
    HandSpec::lookup(&a.hand)?;
    if a.realtime && a.busy_poll {
        bail!("--realtime with --busy-poll would starve the machine");
    }
    let load_start = loadavg();
    let ts = transports(a.transport);
    let mut tag = 0;
    let samples_for = |rate: f64| match a.duration {
        Some(d) => ((rate * d) as usize).max(1),
        None => a.samples,
    };
    let (results, sweep): (Vec<RunResult>, Vec<(RunResult, bool)>) = if a.rate == "max" {
        const RATES: [f64; 10] = [
            250.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0, 6000.0, 8000.0, 12000.0, 16000.0,
        ];
        let mut best = Vec::new();
        let mut all = Vec::new();
        for &t in &ts {
            let mut last_ok: Option<RunResult> = None;
            let mut base_p50 = f64::INFINITY;
            for &rate in &RATES {
                tag += 1;
                let r = run_once(&a, t, rate, samples_for(rate), 0.0, tag)?;
                {
                    eprintln!(
                        "{:>8} {:>6} Hz: e2e p50 {:.1} p99 {:.1} max {:.1} µs, lost {}, achieved {:.0} Hz",
                        t.as_str(),
                        rate,
                        r.end_to_end.p50_us,
                        r.end_to_end.p99_us,
                        r.end_to_end.max_us,
                        r.lost(),
                        r.achieved_rate_hz
                    );
                }
                if base_p50.is_infinite() {
                    base_p50 = r.end_to_end.p50_us;
                }
                let ok = sustainable(&r, base_p50, a.p99_limit_us);
                all.push((r.clone(), ok));
                if !ok {
                    break;
                }
                last_ok = Some(r);
            }
            if let Some(r) = last_ok {
                best.push(r);
            }
        }
        (best, all)
    } else {
        let rate: f64 = a
            .rate
            .parse()
            .with_context(|| format!("--rate {:?}: a number of Hz or `max`", a.rate))?;
        if !(rate > 0.0 && rate <= 100_000.0) {
            bail!("--rate {rate}: out of range");
        }
        // Rounds alternate between the transports so both see the same
        // background load; the idle measurement follows each transport's last round.
        let total = samples_for(rate);
        let rounds = a.rounds.clamp(1, total.max(1));
        let mut parts: Vec<Vec<RunResult>> = vec![Vec::new(); ts.len()];
        for k in 0..rounds {
            let n = total / rounds + usize::from(k < total % rounds);
            for (i, &t) in ts.iter().enumerate() {
                tag += 1;
                let idle = if k + 1 == rounds { a.idle } else { 0.0 };
                parts[i].push(run_once(&a, t, rate, n, idle, tag)?);
            }
        }
        (parts.into_iter().map(merge).collect(), Vec::new())
    };
    let ice = results.iter().find(|r| r.transport == Transport::Iceoryx2);
    let sock = results.iter().find(|r| r.transport == Transport::Socket);
    let ratio = match (ice, sock) {
        (Some(i), Some(s)) if i.end_to_end.p99_us > 0.0 => {
            Some(s.end_to_end.p99_us / i.end_to_end.p99_us)
        }
        _ => None,
    };
    if a.json {
        let mut v = match ice.or(sock) {
            Some(p) => p.json(),
            None => json!({ "rate_hz": null, "note": "no step of the sweep was sustainable" }),
        };
        if let (Some(_), Some(s)) = (ice, sock) {
            let mut b = s.json();
            b["serialization"] = json!("serde_json, u32 length prefix, Unix SOCK_STREAM");
            v["baseline"] = b;
            v["p99_ratio_baseline_over_iceoryx2"] = json!(ratio.map(round2));
            v["transport"] = json!("iceoryx2");
        }
        v["mode"] = json!(if a.rate == "max" { "max" } else { "fixed" });
        v["hand"] = json!(a.hand);
        v["busy_poll"] = json!(a.busy_poll);
        v["realtime"] = json!(a.realtime);
        v["warmup"] = json!(a.warmup);
        if !sweep.is_empty() {
            v["sweep"] = Value::Array(
                sweep
                    .iter()
                    .map(|(r, ok)| {
                        json!({
                            "transport": r.transport.as_str(),
                            "rate_hz": r.rate_hz,
                            "achieved_rate_hz": round2(r.achieved_rate_hz),
                            "lost": r.lost(),
                            "end_to_end": r.end_to_end.json(),
                            "sustainable": ok,
                        })
                    })
                    .collect(),
            );
            v["p99_limit_us"] = json!(a.p99_limit_us);
        }
        v["machine"] = machine_json(&load_start);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    print_table(&a, &results, ratio, &load_start);
    Ok(())
}

fn print_table(a: &PipelineArgs, results: &[RunResult], ratio: Option<f64>, load_start: &str) {
    println!(
        "pipeline latency: {} (vector, filters on){}, {} — {} ({} vCPUs), load {} → {}",
        a.hand,
        if a.realtime { ", SCHED_FIFO" } else { "" },
        if a.rate == "max" {
            "highest sustainable rate".to_string()
        } else {
            format!("{} Hz", a.rate)
        },
        cpu_model(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        load_start,
        loadavg()
    );
    for r in results {
        println!(
            "\n[{}] {} Hz (achieved {:.1}), {} sent, {} lost, {:.1} s",
            match r.transport {
                Transport::Iceoryx2 => "iceoryx2 / teleopd-bus",
                Transport::Socket => "baseline: Unix socket + serde_json",
            },
            r.rate_hz,
            r.achieved_rate_hz,
            r.sent,
            r.lost(),
            r.wall_s
        );
        println!(
            "  {:<34} {:>9} {:>9} {:>9} {:>7}",
            "µs", "p50", "p99", "max", "n"
        );
        let row = |name: &str, s: &Stats| {
            println!(
                "  {:<34} {:>9.1} {:>9.1} {:>9.1} {:>7}",
                name, s.p50_us, s.p99_us, s.max_us, s.samples
            );
        };
        for (n, s) in &r.hops {
            row(n, s);
        }
        row("end_to_end (capture→hand)", &r.end_to_end);
        row("hand loop wake-up lateness", &r.lateness);
        let cpu = |v: &[(&str, f64)]| {
            v.iter()
                .map(|(n, c)| format!("{n} {c:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!("  CPU % while running: {}", cpu(&r.active_cpu));
        if let Some(i) = &r.idle_cpu {
            println!("  CPU % idle ({} s): {}", a.idle, cpu(i));
        }
    }
    if let Some(x) = ratio {
        println!("\nend-to-end p99 ratio baseline / iceoryx2: {x:.1}×");
    }
}
