//! Per-frame hand-landmark time: teleopd's pipeline (daemon/hand-landmarker,
//! Rust + ONNX Runtime) against MediaPipe 0.10.21's own Python pipeline
//! (`mediapipe.solutions.hands`, benches/mediapipe_python.py) on the same
//! frames, in the same run.
//!
//! `cargo bench -p teleopd-benches --bench landmarks -- [--rounds 2] [--json]`
//!
//! Frames: data/video/human_hand.mp4 decoded by FFmpeg to rgb24 (as the
//! camera stage and the Python script decode it), all held in memory before
//! any timing. Cases (one hand, detection / presence threshold 0.5):
//!
//! * `static_lite`, `static_full`: palm detector + landmark model on every
//!   frame (MediaPipe's `static_image_mode=True`), frames 10..110;
//! * `tracking_lite`, `tracking_full`: tracking (the detector runs only while
//!   no hand is tracked), frames 10..310 in order.
//!
//! Each case first runs frames 0..10 untimed (tracking goes on from them),
//! then times every frame: wall (CLOCK_MONOTONIC), the calling thread's CPU
//! (CLOCK_THREAD_CPUTIME_ID: ORT with one intra-op thread runs on it) and the
//! process's CPU (for MediaPipe, `time.process_time`: all of its threads).
//! Rounds alternate the two sides per case (ours, MediaPipe; next round
//! MediaPipe first) so load drift hits both; samples of all rounds are pooled
//! and the ratio is ours / MediaPipe. Also timed: the same pipeline with the
//! two models replaced by their recorded outputs (letterbox, rotated crop,
//! palm decoding, projection, next crop: the Rust pre/post work alone), and
//! the share of each frame spent inside the two model runs.
//!
//! MediaPipe needs `.venv-mediapipe` (scripts/landmark-reference/README.md);
//! without it only our side is measured and the command to make it is printed.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::{Context, Result, bail};
use clap::Parser;
use nix::time::ClockId;
use serde_json::{Value, json};
use teleopd_benches::processes::{Stats, cpu_model, loadavg};
use teleopd_benches::video::{H, W, cpu_ns, decode_video};
use teleopd_benches::workspace_root;
use teleopd_hand_landmarker::{
    FrameHands, HandLandmarker, HandModels, LandmarkTensors, ModelError, OnnxHandModels, RgbView,
    RuntimeSettings, Settings, find_onnxruntime,
};

const CASES: [&str; 4] = [
    "static_lite",
    "static_full",
    "tracking_lite",
    "tracking_full",
];

#[derive(Debug, Parser)]
#[command(name = "landmarks")]
struct Cli {
    /// Rounds per case; each round runs both sides once (alternating who goes first).
    #[arg(long, default_value_t = 2)]
    rounds: usize,
    /// Cases to run (default: all four).
    #[arg(long, value_delimiter = ',', value_parser = clap::builder::PossibleValuesParser::new(CASES))]
    cases: Vec<String>,
    #[arg(long, default_value_t = 100)]
    static_frames: usize,
    #[arg(long, default_value_t = 300)]
    tracking_frames: usize,
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// ONNX Runtime intra-op threads (the landmark stage's default is 1).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Let ORT's intra-op threads spin (the stage's default is off).
    #[arg(long)]
    spinning: bool,
    /// Our side only.
    #[arg(long)]
    no_mediapipe: bool,
    /// The folder of the four ONNX models (default: the checkout's models/mediapipe),
    /// e.g. to time a differently converted model.
    #[arg(long)]
    models: Option<PathBuf>,
    /// The Python with mediapipe 0.10.21 (default: the checkout's .venv-mediapipe).
    #[arg(long)]
    python: Option<PathBuf>,
    /// One JSON object instead of the tables.
    #[arg(long)]
    json: bool,
    /// Passed by `cargo bench`; without it (`cargo test --benches`) a short smoke run.
    #[arg(long, hide = true)]
    bench: bool,
}

/// What the models gave on one frame, in call order (replayed later).
#[derive(Default, Clone)]
struct Recorded {
    palms: Vec<(Vec<f32>, Vec<f32>)>,
    landmarks: Vec<LandmarkTensors>,
}

/// The real models, timed per call, their outputs recorded.
struct Timed<'a> {
    models: &'a mut OnnxHandModels,
    model_ns: u64,
    record: Option<Recorded>,
}

impl HandModels for Timed<'_> {
    type Error = ModelError;
    fn detect_palms(
        &mut self,
        input: &[f32],
        boxes: &mut [f32],
        logits: &mut [f32],
    ) -> Result<(), ModelError> {
        let t0 = teleopd_bus::monotonic_ns();
        self.models.detect_palms(input, boxes, logits)?;
        self.model_ns += teleopd_bus::monotonic_ns() - t0;
        if let Some(r) = &mut self.record {
            r.palms.push((boxes.to_vec(), logits.to_vec()));
        }
        Ok(())
    }
    fn landmarks(&mut self, input: &[f32], out: &mut LandmarkTensors) -> Result<(), ModelError> {
        let t0 = teleopd_bus::monotonic_ns();
        self.models.landmarks(input, out)?;
        self.model_ns += teleopd_bus::monotonic_ns() - t0;
        if let Some(r) = &mut self.record {
            r.landmarks.push(*out);
        }
        Ok(())
    }
}

/// The models' recorded outputs for one frame, handed back in order: the
/// pipeline's own work runs exactly as it did, without inference.
struct Replay<'a> {
    frame: &'a Recorded,
    palm: usize,
    landmark: usize,
}

#[derive(Debug, thiserror::Error)]
#[error("replay ran past the recorded model outputs")]
struct ReplayExhausted;

impl HandModels for Replay<'_> {
    type Error = ReplayExhausted;
    fn detect_palms(
        &mut self,
        _input: &[f32],
        boxes: &mut [f32],
        logits: &mut [f32],
    ) -> Result<(), ReplayExhausted> {
        let (b, l) = self.frame.palms.get(self.palm).ok_or(ReplayExhausted)?;
        boxes.copy_from_slice(b);
        logits.copy_from_slice(l);
        self.palm += 1;
        Ok(())
    }
    fn landmarks(
        &mut self,
        _input: &[f32],
        out: &mut LandmarkTensors,
    ) -> Result<(), ReplayExhausted> {
        *out = *self
            .frame
            .landmarks
            .get(self.landmark)
            .ok_or(ReplayExhausted)?;
        self.landmark += 1;
        Ok(())
    }
}

/// Per-frame samples of one side of one case (ns), pooled over rounds.
#[derive(Default)]
struct Samples {
    wall: Vec<u64>,
    thread_cpu: Vec<u64>,
    process_cpu: Vec<u64>,
    found: usize,
    frames: usize,
    /// Ours only: time inside the two model runs, and the pipeline replayed without them.
    model: Vec<u64>,
    rust_only: Vec<u64>,
    parts: Parts,
    detector_frames: usize,
    loads: Vec<String>,
}

fn ms(s: &Stats) -> (f64, f64, f64) {
    (s.p50_us * 1e-3, s.p99_us * 1e-3, s.max_us * 1e-3)
}

fn stats_json(v: &[u64]) -> Value {
    if v.is_empty() {
        return Value::Null;
    }
    let s = Stats::of(v.to_vec());
    let (p50, p99, max) = ms(&s);
    json!({"median": round3(p50), "p99": round3(p99), "max": round3(max), "samples": s.samples})
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn case_shape(case: &str) -> (bool, &'static str) {
    let tracking = case.starts_with("tracking");
    let model = if case.ends_with("lite") {
        "lite"
    } else {
        "full"
    };
    (tracking, model)
}

fn view(f: &[u8]) -> RgbView<'_> {
    RgbView::new(f, W, H, 3 * W).expect("frame size")
}

/// Our pipeline on one case: the warm-up frames, then the timed ones.
fn run_ours(
    models: &mut OnnxHandModels,
    frames: &[Vec<u8>],
    tracking: bool,
    warmup: usize,
    count: usize,
    into: &mut Samples,
) -> Result<()> {
    into.loads.push(loadavg());
    let mut landmarker = HandLandmarker::new(Settings {
        tracking,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    let mut timed = Timed {
        models,
        model_ns: 0,
        record: None,
    };
    for f in &frames[..warmup] {
        landmarker.process(&mut timed, &view(f), &mut out)?;
    }
    for f in &frames[warmup..warmup + count] {
        timed.model_ns = 0;
        let (c0, p0, t0) = (
            cpu_ns(ClockId::CLOCK_THREAD_CPUTIME_ID),
            cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
            teleopd_bus::monotonic_ns(),
        );
        landmarker.process(&mut timed, &view(f), &mut out)?;
        let (t1, p1, c1) = (
            teleopd_bus::monotonic_ns(),
            cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
            cpu_ns(ClockId::CLOCK_THREAD_CPUTIME_ID),
        );
        into.wall.push(t1 - t0);
        into.thread_cpu.push(c1 - c0);
        into.process_cpu.push(p1 - p0);
        into.model.push(timed.model_ns);
        into.found += usize::from(out.count > 0);
        into.detector_frames += usize::from(out.detector_ran);
        into.frames += 1;
    }
    into.loads.push(loadavg());
    Ok(())
}

/// One untimed pass over frames 0..warmup+count that keeps every model
/// output and every frame's result, for [`run_rust_only`].
fn record(
    models: &mut OnnxHandModels,
    frames: &[Vec<u8>],
    tracking: bool,
) -> Result<Vec<(Recorded, FrameHands)>> {
    let mut landmarker = HandLandmarker::new(Settings {
        tracking,
        ..Settings::default()
    });
    let mut timed = Timed {
        models,
        model_ns: 0,
        record: None,
    };
    let mut all = Vec::with_capacity(frames.len());
    for f in frames {
        let mut out = FrameHands::default();
        timed.record = Some(Recorded::default());
        landmarker.process(&mut timed, &view(f), &mut out)?;
        all.push((timed.record.take().unwrap_or_default(), out));
    }
    Ok(all)
}

/// The pipeline with the models' recorded outputs copied in where it would
/// run them: letterbox, rotated crop, palm decoding, projection and the next
/// crop, exactly as in the real run (checked: each frame's result must be
/// the recorded one). Times the frames after the warm-up.
fn run_rust_only(
    recorded: &[(Recorded, FrameHands)],
    frames: &[Vec<u8>],
    tracking: bool,
    warmup: usize,
    into: &mut Samples,
) -> Result<()> {
    let mut landmarker = HandLandmarker::new(Settings {
        tracking,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    for (i, (f, (rec, expected))) in frames.iter().zip(recorded).enumerate() {
        let mut replay = Replay {
            frame: rec,
            palm: 0,
            landmark: 0,
        };
        let t0 = teleopd_bus::monotonic_ns();
        landmarker.process(&mut replay, &view(f), &mut out)?;
        let t1 = teleopd_bus::monotonic_ns();
        if out != *expected {
            bail!("replay of frame {i} differs from the real run");
        }
        if i >= warmup {
            into.rust_only.push(t1 - t0);
        }
    }
    Ok(())
}

/// The Rust work of a frame split by part, on the recorded run's inputs:
/// the palm detector's letterbox and its decoding (frames where it ran),
/// each hand's rotated crop, and projection + next crop from the landmarks.
#[derive(Default)]
struct Parts {
    letterbox: Vec<u64>,
    palm_decode: Vec<u64>,
    crop: Vec<u64>,
    project: Vec<u64>,
}

fn time_parts(recorded: &[(Recorded, FrameHands)], frames: &[Vec<u8>], into: &mut Parts) {
    use teleopd_hand_landmarker::{
        Border, LANDMARK_INPUT, PALM_INPUT, PalmDecoder, PalmDetection, PixelRect, crop, landmark,
        rect,
    };
    let mut decoder = PalmDecoder::new();
    let mut palm_input = vec![0.0f32; 3 * PALM_INPUT * PALM_INPUT];
    let mut crop_input = vec![0.0f32; 3 * LANDMARK_INPUT * LANDMARK_INPUT];
    let mut palms = [PalmDetection::default(); 1];
    let mut sink = 0.0f64;
    for (f, (rec, hands)) in frames.iter().zip(recorded) {
        let image = view(f);
        let (width, height) = (W as f64, H as f64);
        for (boxes, logits) in &rec.palms {
            let t0 = teleopd_bus::monotonic_ns();
            let pad = crop::letterbox_into(&image, PALM_INPUT, &mut palm_input);
            let t1 = teleopd_bus::monotonic_ns();
            let n = decoder.decode(boxes, logits, 0.5, pad, &mut palms);
            let t2 = teleopd_bus::monotonic_ns();
            into.letterbox.push(t1 - t0);
            into.palm_decode.push(t2 - t1);
            sink += n as f64 + f64::from(palm_input[0]);
        }
        for (hand, t) in hands.hands().iter().zip(&rec.landmarks) {
            let r = hand.crop;
            let px = PixelRect {
                cx: r.cx * width,
                cy: r.cy * height,
                w: r.w * width,
                h: r.h * height,
                rotation: r.rotation,
            };
            let t0 = teleopd_bus::monotonic_ns();
            crop::warp_into(
                &image,
                px,
                LANDMARK_INPUT,
                Border::Replicate,
                &mut crop_input,
            );
            let t1 = teleopd_bus::monotonic_ns();
            let (points, _world) = landmark::project(t, &r);
            let next = rect::landmarks_to_rect(&points, width, height);
            let t2 = teleopd_bus::monotonic_ns();
            into.crop.push(t1 - t0);
            into.project.push(t2 - t1);
            sink += next.cx + f64::from(crop_input[0]);
        }
    }
    std::hint::black_box(sink);
}

/// MediaPipe's side: benches/mediapipe_python.py --serve in its venv.
struct MediaPipe {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    version: String,
}

impl MediaPipe {
    fn start(python: &Path, cli: &Cli) -> Result<Self> {
        let script = workspace_root().join("benches/mediapipe_python.py");
        let mut child = Command::new(python)
            .arg(&script)
            .arg("--serve")
            .args(["--static-frames", &cli.static_frames.to_string()])
            .args(["--tracking-frames", &cli.tracking_frames.to_string()])
            .args(["--warmup", &cli.warmup.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("{} {}", python.display(), script.display()))?;
        let stdin = child.stdin.take().context("stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().context("stdout")?);
        let ready = read_json(&mut stdout).context("benches/mediapipe_python.py --serve")?;
        let version = ready["mediapipe"].as_str().unwrap_or("?").to_string();
        Ok(Self {
            child,
            stdin,
            stdout,
            version,
        })
    }

    fn run(&mut self, case: &str, into: &mut Samples) -> Result<()> {
        writeln!(self.stdin, "{case}")?;
        self.stdin.flush()?;
        let v = read_json(&mut self.stdout)?;
        if let Some(e) = v.get("error") {
            bail!("mediapipe_python.py {case}: {e}");
        }
        let ns = |key: &str| -> Result<Vec<u64>> {
            v[key]
                .as_array()
                .with_context(|| format!("{case}: no {key}"))?
                .iter()
                .map(|x| {
                    x.as_f64()
                        .map(|ms| (ms * 1e6).round() as u64)
                        .context("sample")
                })
                .collect()
        };
        into.wall.extend(ns("wall_samples_ms")?);
        into.process_cpu.extend(ns("cpu_samples_ms")?);
        into.found += v["found"].as_u64().unwrap_or(0) as usize;
        into.frames += v["frames"].as_u64().unwrap_or(0) as usize;
        into.loads
            .push(v["loadavg_before"].as_str().unwrap_or("").into());
        into.loads
            .push(v["loadavg_after"].as_str().unwrap_or("").into());
        Ok(())
    }
}

impl Drop for MediaPipe {
    fn drop(&mut self) {
        // End of input ends the script.
        let _ = self.stdin.flush();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn read_json(r: &mut impl BufRead) -> Result<Value> {
    let mut line = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            bail!("mediapipe_python.py ended early");
        }
        if line.trim_start().starts_with('{') {
            return Ok(serde_json::from_str(&line)?);
        }
    }
}

fn main() -> Result<()> {
    let mut cli = Cli::parse();
    if cli.cases.is_empty() {
        cli.cases = CASES.iter().map(|s| s.to_string()).collect();
    }
    if !cli.bench {
        // `cargo test --benches`: prove it runs, briefly, our side only.
        cli.rounds = 1;
        cli.static_frames = 3;
        cli.tracking_frames = 3;
        cli.warmup = 1;
        cli.no_mediapipe = true;
    }
    let root = workspace_root();
    let runtime = find_onnxruntime(None)
        .context("run scripts/python-env.sh: it installs ONNX Runtime into .venv")?;
    let settings = RuntimeSettings {
        intra_threads: cli.threads,
        spinning: cli.spinning,
        execution: teleopd_hand_landmarker::Execution::Cpu,
    };
    let load = |m: &str| -> Result<OnnxHandModels> {
        let dir = cli
            .models
            .clone()
            .unwrap_or_else(|| root.join("models/mediapipe"));
        OnnxHandModels::load(
            &runtime,
            &dir.join(format!("palm_detection_{m}.onnx")),
            &dir.join(format!("hand_landmark_{m}.onnx")),
            settings,
        )
        .context("models/mediapipe: run scripts/hand-models.sh")
    };
    let mut lite = load("lite")?;
    let mut full = load("full")?;
    let needed = cli.warmup + cli.static_frames.max(cli.tracking_frames);
    let frames = decode_video(&root.join("data/video/human_hand.mp4"), needed)?;

    let python = cli
        .python
        .clone()
        .unwrap_or_else(|| root.join(".venv-mediapipe/bin/python"));
    let mut mediapipe = if cli.no_mediapipe {
        None
    } else if python.is_file() {
        Some(MediaPipe::start(&python, &cli)?)
    } else {
        eprintln!(
            "{} not found: MediaPipe's side (and the ratio) needs it; make it with\n  \
             python3.11 -m venv .venv-mediapipe && .venv-mediapipe/bin/pip install -r scripts/landmark-reference/requirements.txt",
            python.display()
        );
        None
    };

    // Model outputs for the replay, recorded once per case before any timing.
    let mut recordings = Vec::new();
    for case in &cli.cases {
        let (tracking, model) = case_shape(case);
        let count = if tracking {
            cli.tracking_frames
        } else {
            cli.static_frames
        };
        let models = if model == "lite" {
            &mut lite
        } else {
            &mut full
        };
        recordings.push(record(models, &frames[..cli.warmup + count], tracking)?);
    }

    let load_start = loadavg();
    let mut ours: Vec<Samples> = cli.cases.iter().map(|_| Samples::default()).collect();
    let mut theirs: Vec<Samples> = cli.cases.iter().map(|_| Samples::default()).collect();
    for round in 0..cli.rounds {
        for (i, case) in cli.cases.iter().enumerate() {
            let (tracking, model) = case_shape(case);
            let count = if tracking {
                cli.tracking_frames
            } else {
                cli.static_frames
            };
            let models = if model == "lite" {
                &mut lite
            } else {
                &mut full
            };
            let mut run_ours_case = |s: &mut Samples| -> Result<()> {
                run_ours(models, &frames, tracking, cli.warmup, count, s)
            };
            match &mut mediapipe {
                Some(mp) if round % 2 == 1 => {
                    mp.run(case, &mut theirs[i])?;
                    run_ours_case(&mut ours[i])?;
                }
                Some(mp) => {
                    run_ours_case(&mut ours[i])?;
                    mp.run(case, &mut theirs[i])?;
                }
                None => run_ours_case(&mut ours[i])?,
            }
            run_rust_only(
                &recordings[i],
                &frames[..cli.warmup + count],
                tracking,
                cli.warmup,
                &mut ours[i],
            )?;
            time_parts(
                &recordings[i][cli.warmup..],
                &frames[cli.warmup..cli.warmup + count],
                &mut ours[i].parts,
            );
            if !cli.json {
                eprintln!("round {} {case}: done (load {})", round + 1, loadavg());
            }
        }
    }
    let load_end = loadavg();
    let mp_version = mediapipe.as_ref().map(|m| m.version.clone());
    drop(mediapipe);

    let nproc = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mut rows = Vec::new();
    for (i, case) in cli.cases.iter().enumerate() {
        let (o, t) = (&ours[i], &theirs[i]);
        let has_theirs = !t.wall.is_empty();
        let ratio = |a: &[u64], b: &[u64], q: fn(&Stats) -> f64| -> Value {
            if b.is_empty() {
                return Value::Null;
            }
            let (sa, sb) = (Stats::of(a.to_vec()), Stats::of(b.to_vec()));
            json!(round3(q(&sa) / q(&sb)))
        };
        rows.push(json!({
            "case": case,
            "frames": o.frames,
            "ours": {
                "wall_ms": stats_json(&o.wall),
                "thread_cpu_ms": stats_json(&o.thread_cpu),
                "process_cpu_ms": stats_json(&o.process_cpu),
                "models_ms": stats_json(&o.model),
                "rust_only_ms": stats_json(&o.rust_only),
                "rust_parts_ms": {
                    "letterbox": stats_json(&o.parts.letterbox),
                    "palm_decode": stats_json(&o.parts.palm_decode),
                    "crop": stats_json(&o.parts.crop),
                    "project_and_next_crop": stats_json(&o.parts.project),
                },
                "found": o.found,
                "detector_frames": o.detector_frames,
                "loadavg": o.loads,
            },
            "mediapipe": if has_theirs { json!({
                "wall_ms": stats_json(&t.wall),
                "process_cpu_ms": stats_json(&t.process_cpu),
                "found": t.found,
                "frames": t.frames,
                "loadavg": t.loads,
            }) } else { Value::Null },
            "ratio": {
                "wall_median": ratio(&o.wall, &t.wall, |s| s.p50_us),
                "wall_p99": ratio(&o.wall, &t.wall, |s| s.p99_us),
                "cpu_median": ratio(&o.process_cpu, &t.process_cpu, |s| s.p50_us),
            },
        }));
    }
    let report = json!({
        "rounds": cli.rounds,
        "warmup": cli.warmup,
        "models": cli.models.as_ref().map_or("models/mediapipe".into(), |p| p.display().to_string()),
        "ort": {"intra_threads": cli.threads, "spinning": cli.spinning, "execution": "cpu",
                "library": runtime.display().to_string()},
        "mediapipe": mp_version,
        "nproc": nproc,
        "cpu": cpu_model(),
        "loadavg_start": load_start,
        "loadavg_end": load_end,
        "cases": rows,
    });
    if cli.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_tables(&report);
    Ok(())
}

fn print_tables(r: &Value) {
    let f = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.2}"));
    let f3 = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.3}"));
    println!(
        "hand landmarks per frame, 1280×720, {} round(s), ORT {} intra-op thread(s), spinning {}; MediaPipe {}",
        r["rounds"],
        r["ort"]["intra_threads"],
        r["ort"]["spinning"],
        r["mediapipe"].as_str().unwrap_or("not run"),
    );
    println!("models: {}", r["models"].as_str().unwrap_or(""));
    println!(
        "machine: nproc {}, {}; load average {} → {}",
        r["nproc"],
        r["cpu"].as_str().unwrap_or(""),
        r["loadavg_start"].as_str().unwrap_or(""),
        r["loadavg_end"].as_str().unwrap_or("")
    );
    println!();
    println!(
        "| case | frames | ours wall median / p99 ms | ours CPU median ms (thread / process) | MediaPipe wall median / p99 ms | MediaPipe CPU median ms | ours / MediaPipe wall median · p99 · CPU |"
    );
    println!("|---|---|---|---|---|---|---|");
    for c in r["cases"].as_array().into_iter().flatten() {
        let o = &c["ours"];
        let t = &c["mediapipe"];
        println!(
            "| {} | {} | {} / {} | {} / {} | {} / {} | {} | {} · {} · {} |",
            c["case"].as_str().unwrap_or(""),
            c["frames"],
            f(&o["wall_ms"]["median"]),
            f(&o["wall_ms"]["p99"]),
            f(&o["thread_cpu_ms"]["median"]),
            f(&o["process_cpu_ms"]["median"]),
            f(&t["wall_ms"]["median"]),
            f(&t["wall_ms"]["p99"]),
            f(&t["process_cpu_ms"]["median"]),
            f(&c["ratio"]["wall_median"]),
            f(&c["ratio"]["wall_p99"]),
            f(&c["ratio"]["cpu_median"]),
        );
    }
    println!();
    println!(
        "| case | models (ORT) median ms | Rust alone (models replayed) median / p99 ms | letterbox · palm decode · crop · project median ms | detector frames | found ours / MediaPipe |"
    );
    println!("|---|---|---|---|---|---|");
    for c in r["cases"].as_array().into_iter().flatten() {
        let o = &c["ours"];
        println!(
            "| {} | {} | {} / {} | {} · {} · {} · {} | {} | {} / {} |",
            c["case"].as_str().unwrap_or(""),
            f(&o["models_ms"]["median"]),
            f(&o["rust_only_ms"]["median"]),
            f(&o["rust_only_ms"]["p99"]),
            f3(&o["rust_parts_ms"]["letterbox"]["median"]),
            f3(&o["rust_parts_ms"]["palm_decode"]["median"]),
            f3(&o["rust_parts_ms"]["crop"]["median"]),
            f3(&o["rust_parts_ms"]["project_and_next_crop"]["median"]),
            o["detector_frames"],
            o["found"],
            c["mediapipe"]["found"]
        );
    }
}
