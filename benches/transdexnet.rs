//! Per-frame time of the TransDexNet inference stage's core against ONNX
//! Runtime's own Python API on the same tensors, in the same run.
//!
//! `cargo bench -p teleopd-benches --bench transdexnet -- [--models A.onnx,B.onnx] [--threads 1,2] [--json]`
//!
//! Ours: `teleopd_stages::InferCore::run` — the crop (`crop_into`, the
//! landmark stage's rotated rectangle resampled to 224 × 224) and the model
//! through `teleopd_transdexnet::JointModel` (the `ort` crate on the
//! libonnxruntime of `.venv`), exactly as the infer stage calls it per frame.
//! Theirs: `InferenceSession.run` of onnxruntime 1.31.1 in `.venv`
//! (benches/transdexnet_python.py --serve), the same model file, the same
//! session options (level ALL, N intra-op threads, no spinning), on the very
//! tensors the stage core handed its model (captured from `InferCore::run`
//! and written to a temporary .npy): so the Python side measures the model
//! alone, and ours / theirs is the stage's overhead over a bare runtime call.
//!
//! Crops: data/video/human_hand.mp4 decoded by FFmpeg to rgb24, MediaPipe's
//! full hand model tracking through it (as the landmark stage does), the
//! right hand's crop of frames `warmup..warmup+frames`; frames held in memory
//! before any timing. Per model × thread count: 3 untimed runs per side (ours
//! checked to feed the model the captured tensors), then `--rounds` rounds,
//! each timing both sides on the same crops, the order alternating (ours
//! first in even rounds) so load drift hits both; samples pooled, nearest-rank
//! percentiles. Crops per round: what `--budget-s` per side allows at the
//! warm-up's pace, at least `--min-frames`. Outputs of the first round are
//! compared (max |ours − theirs|). Per case the CPU other processes used
//! meanwhile (/proc/stat minus ours and the Python child's) is reported.
//!
//! Models: by default the shipped tiny model and every .onnx under
//! models/bench/ (scripts/bench-models.sh). Without `.venv` only ours runs.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::{Context, Result, bail};
use clap::Parser;
use nix::time::ClockId;
use serde_json::{Value, json};
use teleopd_benches::processes::{cpu_model, loadavg};
use teleopd_benches::video::{H, W, cpu_ns, decode_video};
use teleopd_benches::workspace_root;
use teleopd_hand_landmarker::{
    Execution, FrameHands, HandLandmarker, OnnxHandModels, PixelRect, RgbView, RuntimeSettings,
    Settings, find_onnxruntime,
};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::percentile::quantile_sorted;
use teleopd_ipc_schemas::{FrameHeader, Header, crop_source, pixel_format};
use teleopd_stages::{Crop, CropFrom, InferCore, JointRegressor, StageMetrics};
use teleopd_transdexnet::{INPUT, JointModel};

#[derive(Debug, Parser)]
#[command(name = "transdexnet")]
struct Cli {
    /// ONNX models (default: model/shipped/transdexnet-tiny.onnx and models/bench/*.onnx).
    #[arg(long, value_delimiter = ',')]
    models: Vec<PathBuf>,
    /// ONNX Runtime intra-op thread counts, one case each.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2])]
    threads: Vec<usize>,
    /// Rounds per case; each times both sides once (alternating who goes first).
    #[arg(long, default_value_t = 4)]
    rounds: usize,
    /// Crops captured (frames warmup..warmup+frames of the video with a right hand).
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Frames the landmark model tracks through before the first crop.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// Seconds of timed runs per side per case (all rounds), at the warm-up's pace.
    #[arg(long, default_value_t = 8.0)]
    budget_s: f64,
    /// Fewest crops per round, whatever the budget.
    #[arg(long, default_value_t = 5)]
    min_frames: usize,
    /// The Python with onnxruntime (default: the checkout's .venv).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Ours only.
    #[arg(long)]
    no_python: bool,
    /// Keep the captured crops (float32 [N, 3, 224, 224] .npy) at this path.
    #[arg(long)]
    keep_crops: Option<PathBuf>,
    /// One JSON object instead of the tables.
    #[arg(long)]
    json: bool,
    /// Also write the JSON object to this file.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Passed by `cargo bench`; without it (`cargo test --benches`) a short smoke run.
    #[arg(long, hide = true)]
    bench: bool,
}

/// Untimed model runs per side before a case's rounds (ORT's first runs
/// allocate and pick kernels).
const MODEL_WARMUP: usize = 3;

fn view(f: &[u8]) -> RgbView<'_> {
    RgbView::new(f, W, H, 3 * W).expect("frame size")
}

fn frame_header(i: usize) -> FrameHeader {
    FrameHeader {
        header: Header::new(1, i as u64, i as u64, i as u64),
        width: W as u32,
        height: H as u32,
        stride: (3 * W) as u32,
        pixel_format: pixel_format::RGB8,
        frame_index: i as u64,
        len: (W * H * 3) as u64,
    }
}

/// The right hand's crop of each frame after the warm-up, in pixels, as the
/// landmark stage publishes it (`HandImageLandmarks::crop`): MediaPipe's full
/// model tracking through the video in order.
fn landmark_crops(
    runtime: &Path,
    frames: &[Vec<u8>],
    warmup: usize,
) -> Result<Vec<(usize, PixelRect)>> {
    let dir = workspace_root().join("models/mediapipe");
    let mut models = OnnxHandModels::load(
        runtime,
        &dir.join("palm_detection_full.onnx"),
        &dir.join("hand_landmark_full.onnx"),
        RuntimeSettings::default(),
    )
    .context("models/mediapipe: run scripts/hand-models.sh")?;
    let mut landmarker = HandLandmarker::new(Settings {
        tracking: true,
        max_hands: 1,
        ..Settings::default()
    });
    let mut out = FrameHands::default();
    let mut crops = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        landmarker.process(&mut models, &view(f), &mut out)?;
        if i < warmup {
            continue;
        }
        // The unmirrored video of a right hand: the stage's side rule.
        if let Some(hand) = out.hands().iter().find(|h| !h.geometric_left()) {
            let c = hand.crop;
            crops.push((
                i,
                PixelRect {
                    cx: c.cx * W as f64,
                    cy: c.cy * H as f64,
                    w: c.w * W as f64,
                    h: c.h * H as f64,
                    rotation: c.rotation,
                },
            ));
        }
    }
    Ok(crops)
}

/// A stand-in model that keeps the tensor the stage core hands it.
struct Capture {
    outputs: usize,
    input: Vec<f32>,
}

impl JointRegressor for Capture {
    fn outputs(&self) -> usize {
        self.outputs
    }
    fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), String> {
        self.input.clear();
        self.input.extend_from_slice(input);
        out.fill(0.0);
        Ok(())
    }
}

/// The real model, its run timed on its own, its outputs kept; while
/// `check` names a captured crop, the input must equal it.
struct Timed<'a> {
    model: &'a mut JointModel,
    crops: &'a [Vec<f32>],
    check: Option<usize>,
    mismatch: Option<usize>,
    model_ns: u64,
    out: Vec<f64>,
}

impl JointRegressor for Timed<'_> {
    fn outputs(&self) -> usize {
        self.model.joints()
    }
    fn run(&mut self, input: &[f32], out: &mut [f64]) -> Result<(), String> {
        if let Some(i) = self.check
            && self.crops[i].as_slice() != input
        {
            self.mismatch = Some(i);
        }
        let t0 = teleopd_bus::monotonic_ns();
        JointRegressor::run(self.model, input, out)?;
        self.model_ns = teleopd_bus::monotonic_ns() - t0;
        self.out.clear();
        self.out.extend_from_slice(out);
        Ok(())
    }
}

/// float32 [n, 3, 224, 224] in NumPy's .npy format (version 1.0).
fn write_npy(path: &Path, crops: &[Vec<f32>]) -> Result<()> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 3, {INPUT}, {INPUT}), }}",
        crops.len()
    );
    // Magic (6) + version (2) + length (2) + header, padded to 64 with a final newline.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("create {}", path.display()))?,
    );
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    for c in crops {
        for v in c {
            f.write_all(&v.to_le_bytes())?;
        }
    }
    f.flush()?;
    Ok(())
}

/// ORT's Python side: benches/transdexnet_python.py --serve.
struct Python {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    ready: Value,
}

impl Python {
    fn start(python: &Path, crops: &Path) -> Result<Self> {
        let script = workspace_root().join("benches/transdexnet_python.py");
        let mut child = Command::new(python)
            .arg(&script)
            .arg("--serve")
            .arg("--crops")
            .arg(crops)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("{} {}", python.display(), script.display()))?;
        let stdin = child.stdin.take().context("stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().context("stdout")?);
        let ready = read_json(&mut stdout).context("benches/transdexnet_python.py --serve")?;
        Ok(Self {
            child,
            stdin,
            stdout,
            ready,
        })
    }

    fn ask(&mut self, cmd: Value) -> Result<Value> {
        writeln!(self.stdin, "{cmd}")?;
        self.stdin.flush()?;
        let v = read_json(&mut self.stdout)?;
        if let Some(e) = v.get("error") {
            bail!("transdexnet_python.py {cmd}: {e}");
        }
        Ok(v)
    }

    /// CPU time of the child so far (s), from /proc/<pid>/stat.
    fn cpu_s(&self, hz: f64) -> f64 {
        proc_cpu_ticks(self.child.id()) / hz
    }
}

impl Drop for Python {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn read_json(r: &mut impl BufRead) -> Result<Value> {
    let mut line = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            bail!("transdexnet_python.py ended early");
        }
        if line.trim_start().starts_with('{') {
            return Ok(serde_json::from_str(&line)?);
        }
    }
}

/// utime + stime of a process, in clock ticks.
fn proc_cpu_ticks(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(") ")?.1.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some(f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?)
        })
        .unwrap_or(0.0)
}

/// Busy time of all CPUs so far (s): /proc/stat's first line without idle and iowait.
fn machine_busy_s(hz: f64) -> f64 {
    std::fs::read_to_string("/proc/stat")
        .ok()
        .and_then(|s| {
            let line = s.lines().next()?;
            let v: Vec<f64> = line
                .split_whitespace()
                .skip(1)
                .take(8)
                .filter_map(|x| x.parse().ok())
                .collect();
            // user nice system idle iowait irq softirq steal (guest is in user)
            Some(v.iter().sum::<f64>() - v.get(3)? - v.get(4)?)
        })
        .unwrap_or(0.0)
        / hz
}

fn clock_ticks() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0)
}

/// Per-crop samples of one side of one case, pooled over rounds (ns).
#[derive(Default)]
struct Samples {
    wall: Vec<u64>,
    cpu: Vec<u64>,
    /// Ours: inside `JointModel::run`, and the stage's work around it.
    model: Vec<u64>,
    outside_model: Vec<u64>,
    outputs: Vec<Vec<f64>>,
    loads: Vec<String>,
}

fn quantiles_ms(v: &[u64]) -> Value {
    if v.is_empty() {
        return Value::Null;
    }
    let mut s = v.to_vec();
    s.sort_unstable();
    let q = |p: f64| round4(quantile_sorted(&s, p).unwrap_or(0) as f64 * 1e-6);
    json!({"median": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": q(1.0), "samples": s.len()})
}

fn median(v: &[u64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_unstable();
    quantile_sorted(&s, 0.5).map(|x| x as f64)
}

fn p90(v: &[u64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_unstable();
    quantile_sorted(&s, 0.9).map(|x| x as f64)
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

fn ratio(a: Option<f64>, b: Option<f64>) -> Value {
    match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => json!((a / b * 1000.0).round() / 1000.0),
        _ => Value::Null,
    }
}

/// Everything one case needs on our side.
struct Ours<'a> {
    core: &'a mut InferCore,
    frames: &'a [Vec<u8>],
    rects: &'a [(usize, PixelRect)],
}

impl Ours<'_> {
    /// Crops `0..count` through the stage core with the real model.
    fn run(
        &mut self,
        timed: &mut Timed<'_>,
        count: usize,
        check: bool,
        keep_outputs: bool,
        into: &mut Samples,
    ) -> Result<()> {
        let mut metrics = StageMetrics::new("infer-bench", 0);
        into.loads.push(loadavg());
        for (k, &(i, rect)) in self.rects[..count].iter().enumerate() {
            let header = frame_header(i);
            let image = view(&self.frames[i]);
            let crop = Crop {
                rect,
                source: crop_source::LANDMARKS,
            };
            timed.check = check.then_some(k);
            let (p0, t0) = (
                cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
                teleopd_bus::monotonic_ns(),
            );
            let p = self
                .core
                .run(&header, &image, crop, timed, &|| 0, &mut metrics);
            let (t1, p1) = (
                teleopd_bus::monotonic_ns(),
                cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
            );
            if p.is_none() {
                bail!("the model failed on crop {k} (frame {i})");
            }
            if let Some(m) = timed.mismatch {
                bail!("the stage core fed the model a tensor other than crop {m} it captured");
            }
            if check {
                continue;
            }
            into.wall.push(t1 - t0);
            into.cpu.push(p1 - p0);
            into.model.push(timed.model_ns);
            into.outside_model
                .push((t1 - t0).saturating_sub(timed.model_ns));
            if keep_outputs {
                into.outputs.push(timed.out.clone());
            }
        }
        timed.check = None;
        into.loads.push(loadavg());
        Ok(())
    }
}

/// The captured crops `0..count` straight into `JointModel::run`, back to
/// back (no crop between): the `ort` binding against Python's on equal terms.
fn bare_run(
    model: &mut JointModel,
    crops: &[Vec<f32>],
    count: usize,
    into: &mut Samples,
) -> Result<()> {
    let mut out = vec![0.0f64; model.joints()];
    into.loads.push(loadavg());
    for c in &crops[..count] {
        let (p0, t0) = (
            cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
            teleopd_bus::monotonic_ns(),
        );
        model.run(c, &mut out)?;
        let (t1, p1) = (
            teleopd_bus::monotonic_ns(),
            cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID),
        );
        into.wall.push(t1 - t0);
        into.cpu.push(p1 - p0);
    }
    into.loads.push(loadavg());
    Ok(())
}

fn python_run(py: &mut Python, count: usize, outputs: bool, into: &mut Samples) -> Result<()> {
    let v = py.ask(json!({"cmd": "run", "first": 0, "count": count, "outputs": outputs}))?;
    let ns = |key: &str| -> Result<Vec<u64>> {
        v[key]
            .as_array()
            .with_context(|| format!("no {key}"))?
            .iter()
            .map(|x| {
                x.as_f64()
                    .map(|ms| (ms * 1e6).round() as u64)
                    .context("sample")
            })
            .collect()
    };
    into.wall.extend(ns("wall_samples_ms")?);
    into.cpu.extend(ns("cpu_samples_ms")?);
    if outputs {
        for o in v["outputs"].as_array().context("no outputs")? {
            let row: Option<Vec<f64>> = o
                .as_array()
                .map(|r| r.iter().filter_map(Value::as_f64).collect());
            into.outputs.push(row.context("outputs row")?);
        }
    }
    into.loads
        .push(v["loadavg_before"].as_str().unwrap_or("").into());
    into.loads
        .push(v["loadavg_after"].as_str().unwrap_or("").into());
    Ok(())
}

fn default_models(root: &Path) -> Vec<PathBuf> {
    let mut models = vec![root.join("model/shipped/transdexnet-tiny.onnx")];
    if let Ok(dir) = std::fs::read_dir(root.join("models/bench")) {
        let mut more: Vec<PathBuf> = dir
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
            .collect();
        more.sort();
        models.extend(more);
    }
    models
}

fn label(model: &Path) -> String {
    model.file_stem().map_or_else(
        || model.display().to_string(),
        |s| s.to_string_lossy().into(),
    )
}

#[allow(clippy::too_many_lines)]
fn main() -> Result<()> {
    let mut cli = Cli::parse();
    let root = workspace_root();
    if cli.models.is_empty() {
        cli.models = default_models(&root);
    }
    if !cli.bench {
        // `cargo test --benches`: prove it runs, briefly, on the tiny model.
        cli.models = vec![root.join("model/shipped/transdexnet-tiny.onnx")];
        cli.threads = vec![1];
        cli.rounds = 2;
        cli.frames = 3;
        cli.warmup = 1;
        cli.min_frames = 1;
        cli.budget_s = 0.0;
    }
    if cli.rounds == 0 || cli.frames == 0 || cli.threads.contains(&0) {
        bail!("--rounds, --frames and --threads must be at least 1");
    }
    let hz = clock_ticks();
    let runtime = find_onnxruntime(None)
        .context("run scripts/python-env.sh: it installs ONNX Runtime into .venv")?;
    let spec = HandSpec::lookup("shadow_right")?;
    let joint_names: Vec<&str> = spec
        .dofs
        .iter()
        .filter(|d| d.locked.is_none())
        .map(|d| d.name.as_str())
        .collect();

    let frames = decode_video(
        &root.join("data/video/human_hand.mp4"),
        cli.warmup + cli.frames,
    )?;
    let rects = landmark_crops(&runtime, &frames, cli.warmup)?;
    if rects.is_empty() {
        bail!("no right hand found in frames {}..", cli.warmup);
    }
    // The tensors the stage core hands its model, captured.
    let mut core = InferCore::new(
        &spec,
        "video",
        CropFrom::Landmarks,
        false,
        joint_names.len(),
    )?;
    let mut capture = Capture {
        outputs: joint_names.len(),
        input: Vec::new(),
    };
    let mut crops = Vec::with_capacity(rects.len());
    let mut metrics = StageMetrics::new("infer-bench", 0);
    for &(i, rect) in &rects {
        let crop = Crop {
            rect,
            source: crop_source::LANDMARKS,
        };
        core.run(
            &frame_header(i),
            &view(&frames[i]),
            crop,
            &mut capture,
            &|| 0,
            &mut metrics,
        )
        .context("capture")?;
        crops.push(std::mem::take(&mut capture.input));
    }
    let npy = cli.keep_crops.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!(
            "teleopd-transdexnet-crops-{}.npy",
            std::process::id()
        ))
    });
    write_npy(&npy, &crops)?;

    let python = cli
        .python
        .clone()
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    let started = if cli.no_python {
        None
    } else if python.is_file() {
        Some(Python::start(&python, &npy))
    } else {
        eprintln!(
            "{} not found: the Python side (and the ratio) needs it; make it with scripts/python-env.sh",
            python.display()
        );
        None
    };
    let mut py = match started {
        Some(Ok(p)) => Some(p),
        Some(Err(e)) => {
            let _ = std::fs::remove_file(&npy);
            return Err(e);
        }
        None => None,
    };
    if cli.keep_crops.is_none() && py.is_some() {
        // The child has read it (it answered "ready").
        let _ = std::fs::remove_file(&npy);
    }

    let load_start = loadavg();
    let mut rows = Vec::new();
    for model_path in &cli.models {
        for &threads in &cli.threads {
            let settings = RuntimeSettings {
                intra_threads: threads,
                spinning: false,
                execution: Execution::Cpu,
            };
            let t_load = std::time::Instant::now();
            let mut model = JointModel::load(&runtime, model_path, &joint_names, settings)
                .with_context(|| format!("{}", model_path.display()))?;
            let load_s = t_load.elapsed().as_secs_f64();
            let py_load = match &mut py {
                Some(p) => Some(p.ask(json!({"cmd": "open",
                    "model": model_path.display().to_string(), "threads": threads}))?),
                None => None,
            };
            let mut timed = Timed {
                model: &mut model,
                crops: &crops,
                check: None,
                mismatch: None,
                model_ns: 0,
                out: Vec::new(),
            };
            let mut ours = Ours {
                core: &mut core,
                frames: &frames,
                rects: &rects,
            };
            // Warm-up: ours checked to feed the captured tensors; its pace sets the count.
            let warm = MODEL_WARMUP.min(crops.len());
            let mut w_ours = Samples::default();
            ours.run(&mut timed, warm, true, false, &mut w_ours)?;
            ours.run(&mut timed, warm, false, false, &mut w_ours)?;
            let mut w_py = Samples::default();
            if let Some(p) = &mut py {
                python_run(p, warm, false, &mut w_py)?;
            }
            let pace_ns = median(&w_ours.wall)
                .unwrap_or(1.0)
                .max(median(&w_py.wall).unwrap_or(0.0))
                .max(1.0);
            let per_round = ((cli.budget_s * 1e9 / cli.rounds as f64 / pace_ns) as usize)
                .max(cli.min_frames)
                .min(crops.len());

            let (busy0, own0, py0, t0) = (
                machine_busy_s(hz),
                cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID) as f64 * 1e-9,
                py.as_ref().map_or(0.0, |p| p.cpu_s(hz)),
                teleopd_bus::monotonic_ns(),
            );
            let mut s_ours = Samples::default();
            let mut s_py = Samples::default();
            let mut s_bare = Samples::default();
            for round in 0..cli.rounds {
                let first = round == 0;
                // Stage, bare model, Python; the next round the other way round.
                if round % 2 == 1
                    && let Some(p) = &mut py
                {
                    python_run(p, per_round, first, &mut s_py)?;
                    bare_run(timed.model, &crops, per_round, &mut s_bare)?;
                    ours.run(&mut timed, per_round, false, first, &mut s_ours)?;
                } else {
                    ours.run(&mut timed, per_round, false, first, &mut s_ours)?;
                    bare_run(timed.model, &crops, per_round, &mut s_bare)?;
                    if let Some(p) = &mut py {
                        python_run(p, per_round, first, &mut s_py)?;
                    }
                }
                if !cli.json {
                    eprintln!(
                        "{} threads {threads}: round {} of {} done ({per_round} crops, load {})",
                        label(model_path),
                        round + 1,
                        cli.rounds,
                        loadavg()
                    );
                }
            }
            let elapsed = (teleopd_bus::monotonic_ns() - t0) as f64 * 1e-9;
            let own = cpu_ns(ClockId::CLOCK_PROCESS_CPUTIME_ID) as f64 * 1e-9 - own0
                + py.as_ref().map_or(0.0, |p| p.cpu_s(hz))
                - py0;
            let foreign_cores = ((machine_busy_s(hz) - busy0 - own) / elapsed).max(0.0);
            let provider = timed.model.provider();
            drop(timed);
            drop(model);

            let max_diff = if s_py.outputs.is_empty() {
                None
            } else {
                let mut d = 0.0f64;
                for (a, b) in s_ours.outputs.iter().zip(&s_py.outputs) {
                    if a.len() != b.len() {
                        bail!(
                            "{}: ours {} joints, Python {}",
                            label(model_path),
                            a.len(),
                            b.len()
                        );
                    }
                    for (x, y) in a.iter().zip(b) {
                        d = d.max((x - y).abs());
                    }
                }
                Some(d)
            };
            let (o_med, p_med) = (median(&s_ours.wall), median(&s_py.wall));
            rows.push(json!({
                "model": label(model_path),
                "path": model_path.display().to_string(),
                "bytes": std::fs::metadata(model_path).map(|m| m.len()).unwrap_or(0),
                "threads": threads,
                "provider": provider,
                "crops_per_round": per_round,
                "load_s": {"ours": round4(load_s), "python": py_load.as_ref().map(|v| v["load_s"].clone())},
                "ours": {
                    "stage_ms": quantiles_ms(&s_ours.wall),
                    "cpu_ms": quantiles_ms(&s_ours.cpu),
                    "model_ms": quantiles_ms(&s_ours.model),
                    "outside_model_ms": quantiles_ms(&s_ours.outside_model),
                    "loadavg": s_ours.loads,
                },
                "bare": {
                    "run_ms": quantiles_ms(&s_bare.wall),
                    "cpu_ms": quantiles_ms(&s_bare.cpu),
                },
                "python": if s_py.wall.is_empty() { Value::Null } else { json!({
                    "run_ms": quantiles_ms(&s_py.wall),
                    "cpu_ms": quantiles_ms(&s_py.cpu),
                    "loadavg": s_py.loads,
                }) },
                "ratio": {
                    "stage_median": ratio(o_med, p_med),
                    "stage_p90": ratio(p90(&s_ours.wall), p90(&s_py.wall)),
                    "model_median": ratio(median(&s_ours.model), p_med),
                    "bare_median": ratio(median(&s_bare.wall), p_med),
                    "bare_p90": ratio(p90(&s_bare.wall), p90(&s_py.wall)),
                    "cpu_median": ratio(median(&s_ours.cpu), median(&s_py.cpu)),
                },
                "max_abs_diff": max_diff,
                "outputs_agree_1e-5": max_diff.map(|d| d <= 1e-5),
                "foreign_cores": (foreign_cores * 100.0).round() / 100.0,
                "elapsed_s": (elapsed * 10.0).round() / 10.0,
            }));
        }
    }
    let load_end = loadavg();
    let ready = py.as_ref().map(|p| p.ready.clone());
    drop(py);

    let report = json!({
        "rounds": cli.rounds,
        "crops": crops.len(),
        "frames": format!("{}..{} of data/video/human_hand.mp4 (right hand found in {})",
            cli.warmup, cli.warmup + cli.frames, rects.len()),
        "ort": {"spinning": false, "execution": "cpu", "library": runtime.display().to_string()},
        "python": ready,
        "nproc": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "cpu": cpu_model(),
        "loadavg_start": load_start,
        "loadavg_end": load_end,
        "cases": rows,
    });
    if let Some(path) = &cli.save {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("write {}", path.display()))?;
    }
    if cli.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_tables(&report);
    }
    Ok(())
}

fn print_tables(r: &Value) {
    let f = |v: &Value| {
        v.as_f64().map_or("–".to_string(), |x| {
            if x >= 100.0 {
                format!("{x:.1}")
            } else if x >= 10.0 {
                format!("{x:.2}")
            } else {
                format!("{x:.3}")
            }
        })
    };
    let py = &r["python"];
    println!(
        "TransDexNet per frame: stage core (crop + model, Rust/ort) vs onnxruntime {} Python {} on the same crops; {} round(s), {} crops",
        py["onnxruntime"].as_str().unwrap_or("(not run)"),
        py["python"].as_str().unwrap_or(""),
        r["rounds"],
        r["crops"],
    );
    println!(
        "frames {}; machine: nproc {}, {}; load average {} → {}",
        r["frames"].as_str().unwrap_or(""),
        r["nproc"],
        r["cpu"].as_str().unwrap_or(""),
        r["loadavg_start"].as_str().unwrap_or(""),
        r["loadavg_end"].as_str().unwrap_or("")
    );
    println!();
    println!(
        "| model | threads | crops × rounds | ours stage median / p90 ms | Python run median / p90 ms | CPU median ms ours / Python | ours / Python median · p90 · CPU | max abs diff | others' CPU (cores) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let rows = || r["cases"].as_array().into_iter().flatten();
    for c in rows() {
        let (o, p, q) = (&c["ours"], &c["python"], &c["ratio"]);
        let diff = c["max_abs_diff"]
            .as_f64()
            .map_or("–".into(), |d| format!("{d:.1e}"));
        println!(
            "| {} | {} | {} × {} | {} / {} | {} / {} | {} / {} | {} · {} · {} | {} | {} |",
            c["model"].as_str().unwrap_or(""),
            c["threads"],
            c["crops_per_round"],
            r["rounds"],
            f(&o["stage_ms"]["median"]),
            f(&o["stage_ms"]["p90"]),
            f(&p["run_ms"]["median"]),
            f(&p["run_ms"]["p90"]),
            f(&o["cpu_ms"]["median"]),
            f(&p["cpu_ms"]["median"]),
            f(&q["stage_median"]),
            f(&q["stage_p90"]),
            f(&q["cpu_median"]),
            diff,
            c["foreign_cores"],
        );
    }
    println!();
    println!(
        "| model | threads | in the stage: model · the rest (crop) median ms | JointModel::run back to back median / p90 ms | that / Python median · p90 | load s ours / Python |"
    );
    println!("|---|---|---|---|---|---|");
    for c in rows() {
        let (o, b, q) = (&c["ours"], &c["bare"], &c["ratio"]);
        println!(
            "| {} | {} | {} · {} | {} / {} | {} · {} | {} / {} |",
            c["model"].as_str().unwrap_or(""),
            c["threads"],
            f(&o["model_ms"]["median"]),
            f(&o["outside_model_ms"]["median"]),
            f(&b["run_ms"]["median"]),
            f(&b["run_ms"]["p90"]),
            f(&q["bare_median"]),
            f(&q["bare_p90"]),
            f(&c["load_s"]["ours"]),
            f(&c["load_s"]["python"]),
        );
    }
}
