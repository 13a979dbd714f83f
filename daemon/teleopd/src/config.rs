//! The daemon's TOML configuration (`config/teleopd.toml` documents every key).
//!
//! Parsing and validation happen once, in the supervisor, before any stage
//! starts; every error names the file, the line and the field. Stages receive
//! the validated file's path and parse it again (cheap, and it keeps each stage
//! process self-contained).

use std::collections::HashSet;
use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow};
use serde::Deserialize;
use teleopd_hand_spec::TomlLines;
use teleopd_tracker_protocol::{AllowList, AuthKey};
use toml::Spanned;

use crate::hand_specs;

/// The embedded default: the demo pipeline.
pub const DEFAULT_CONFIG: &str = include_str!("../../../config/teleopd.toml");

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub daemon: DaemonSection,
    #[serde(default, rename = "source")]
    pub sources: Vec<Spanned<SourceEntry>>,
    #[serde(default)]
    pub wrist: teleopd_wrist::WristMapConfig,
    #[serde(default, rename = "hand")]
    pub hands: Vec<Spanned<HandConfig>>,
    #[serde(default)]
    pub recorder: RecorderSection,
    #[serde(default, rename = "camera")]
    pub cameras: Vec<Spanned<CameraConfig>>,
    #[serde(default, rename = "landmarks")]
    pub landmarks: Vec<Spanned<LandmarksConfig>>,
    #[serde(default, rename = "infer")]
    pub infer: Vec<Spanned<InferConfig>>,
}

/// `[[infer]]`: the TransDexNet model on one camera's frames for one hand
/// spec, a stage of its own (`infer-<spec>`) publishing the model's joints
/// on `teleop/<side>/<robot>/predicted`; a `[[hand]]` of that spec with
/// `source = "infer"` is driven by them through the filter chain
/// (docs/TRANSDEXNET.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InferConfig {
    /// The `[[camera]]` whose frames it reads.
    pub camera: String,
    /// The hand spec the model predicts (its unlocked joints, in order).
    #[serde(default = "infer_spec_default")]
    pub spec: String,
    /// The exported model (`python -m transdexnet.export`).
    pub model: PathBuf,
    /// A fixed crop instead of the landmark stage's: left, top, width,
    /// height in pixels (for a set-up without a detector).
    pub region: Option<[f64; 4]>,
    /// The frames are mirror images (default: the camera's `[[landmarks]]`
    /// setting, else false).
    pub mirrored: Option<bool>,
    /// `libonnxruntime.so` (as for `[[landmarks]]`).
    pub onnxruntime: Option<PathBuf>,
    /// ONNX Runtime intra-op threads.
    #[serde(default = "one")]
    pub threads: usize,
    #[serde(default)]
    pub spinning: bool,
    /// `auto` (CUDA when this ONNX Runtime has it, else CPU), `cpu` or `cuda`.
    #[serde(default)]
    pub execution: Execution,
}

fn infer_spec_default() -> String {
    "shadow_right".into()
}

impl InferConfig {
    pub fn runtime_settings(&self) -> teleopd_hand_landmarker::RuntimeSettings {
        teleopd_hand_landmarker::RuntimeSettings {
            intra_threads: self.threads,
            spinning: self.spinning,
            execution: self.execution.runtime(),
        }
    }
}

/// `[[landmarks]]`: MediaPipe's hand models on one camera's frames, a stage
/// of its own (`landmarks-<camera>`) publishing `teleop/<side>/landmarks`
/// and `teleop/camera/<camera>/hands` (docs/LANDMARKS.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarksConfig {
    /// The `[[camera]]` whose frames it reads.
    pub camera: String,
    /// `full` (MediaPipe's model_complexity 1) or `lite` (0).
    #[serde(default)]
    pub model: LandmarkModel,
    /// 1 or 2. With 2 and one hand in view the palm detector runs on every
    /// frame (it looks for the second hand), about 3× the time of tracking.
    #[serde(default = "one")]
    pub max_hands: usize,
    /// The frames are mirror images (a selfie view): MediaPipe's handedness
    /// and the points' chirality are read accordingly.
    #[serde(default)]
    pub mirrored: bool,
    /// Carry each hand's crop to the next frame (MediaPipe's tracking); off
    /// runs the palm detector on every frame.
    #[serde(default = "yes")]
    pub tracking: bool,
    /// Palm detector score to accept a palm (MediaPipe's min_detection_confidence).
    #[serde(default = "half")]
    pub min_detection: f32,
    /// Hand presence to keep a hand (MediaPipe's min_tracking_confidence).
    #[serde(default = "half")]
    pub min_presence: f32,
    /// The directory `scripts/hand-models.sh` writes the ONNX models to.
    #[serde(default = "models_default")]
    pub models: PathBuf,
    /// `libonnxruntime.so` (default: TELEOPD_ONNXRUNTIME, ORT_DYLIB_PATH,
    /// or the `.venv` of the checkout).
    pub onnxruntime: Option<PathBuf>,
    /// ONNX Runtime intra-op threads (1: measured fastest on a shared 2-core box).
    #[serde(default = "one")]
    pub threads: usize,
    /// Let ONNX Runtime's threads spin between runs (off: spinning steals
    /// the core other stages need).
    #[serde(default)]
    pub spinning: bool,
    /// `auto` (CUDA when this ONNX Runtime has it, else CPU), `cpu` or `cuda`.
    #[serde(default)]
    pub execution: Execution,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LandmarkModel {
    #[default]
    Full,
    Lite,
}

impl LandmarkModel {
    pub fn as_str(self) -> &'static str {
        match self {
            LandmarkModel::Full => "full",
            LandmarkModel::Lite => "lite",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Execution {
    #[default]
    Auto,
    Cpu,
    Cuda,
}

impl Execution {
    pub fn runtime(self) -> teleopd_hand_landmarker::Execution {
        use teleopd_hand_landmarker::Execution as E;
        match self {
            Execution::Auto => E::Auto,
            Execution::Cpu => E::Cpu,
            Execution::Cuda => E::Cuda,
        }
    }
}

impl LandmarksConfig {
    /// The palm detector's and the landmark model's files.
    pub fn model_paths(&self) -> (PathBuf, PathBuf) {
        let m = self.model.as_str();
        (
            self.models.join(format!("palm_detection_{m}.onnx")),
            self.models.join(format!("hand_landmark_{m}.onnx")),
        )
    }

    pub fn pipeline_settings(&self) -> teleopd_hand_landmarker::Settings {
        teleopd_hand_landmarker::Settings {
            max_hands: self.max_hands,
            min_detection: self.min_detection,
            min_presence: self.min_presence,
            tracking: self.tracking,
        }
    }

    pub fn runtime_settings(&self) -> teleopd_hand_landmarker::RuntimeSettings {
        teleopd_hand_landmarker::RuntimeSettings {
            intra_threads: self.threads,
            spinning: self.spinning,
            execution: self.execution.runtime(),
        }
    }
}

fn one() -> usize {
    1
}

fn half() -> f32 {
    0.5
}

fn models_default() -> PathBuf {
    PathBuf::from("models/mediapipe")
}

/// `[[camera]]`: one camera source, a stage of its own publishing frames on
/// `teleop/camera/<name>/frames` (docs/CAMERA.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// The camera's name: its service and its stage (`camera-<name>`).
    pub name: String,
    pub kind: CameraKind,
    /// `folder`: the directory of PNG/JPEG images, played in file name
    /// order; `video`: a video file (anything Debian's FFmpeg decodes).
    /// Not for `v4l2`.
    #[serde(default)]
    pub path: PathBuf,
    /// `v4l2`: the capture device (`/dev/video0`).
    pub device: Option<PathBuf>,
    /// `v4l2`: the frame size asked of the driver (both or neither; default
    /// 640×480); the nearest it offers is used and reported.
    pub width: Option<u32>,
    pub height: Option<u32>,
    /// `v4l2`: `auto` (default), `mjpeg` or `yuyv`.
    pub format: Option<String>,
    /// `v4l2` and `video`: no frame for this long is a stalled camera (it
    /// is counted and reopened). Default: 1 s or 10 frame intervals,
    /// whichever is longer (docs/CAMERA.md).
    pub stall_ms: Option<u64>,
    /// Frames per second (default: a video's own rate; 30 for a folder and
    /// for a V4L2 device, which runs at the offered rate nearest it).
    pub rate_hz: Option<f64>,
    /// Play at `rate_hz` (false: as fast as the stage can, e.g. offline).
    #[serde(default = "yes")]
    pub pace: bool,
    /// Start over after the last frame (else the stage stops publishing and idles).
    #[serde(default = "yes")]
    pub r#loop: bool,
}

impl CameraConfig {
    /// The frame rate it plays at: `rate_hz`, else the video's own, else 30.
    pub fn rate(&self, video_fps: Option<f64>) -> f64 {
        self.rate_hz.or(video_fps).unwrap_or(30.0)
    }

    /// What a `v4l2` camera asks of its driver (`format` checked by validation).
    pub fn v4l2_request(&self) -> teleopd_camera::v4l2::Request {
        use teleopd_camera::v4l2::{DEFAULT_RATE_HZ, DEFAULT_SIZE, FormatPreference, Request};
        let (width, height) = match (self.width, self.height) {
            (Some(w), Some(h)) => (w, h),
            _ => DEFAULT_SIZE,
        };
        Request {
            width,
            height,
            rate_hz: self.rate_hz.unwrap_or(DEFAULT_RATE_HZ),
            format: match self.format.as_deref() {
                Some("mjpeg") => FormatPreference::Mjpeg,
                Some("yuyv") => FormatPreference::Yuyv,
                _ => FormatPreference::Auto,
            },
        }
    }

    /// The file or device the camera reads (for messages).
    pub fn source_path(&self) -> &Path {
        match (self.kind, &self.device) {
            (CameraKind::V4l2, Some(d)) => d,
            _ => &self.path,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraKind {
    Folder,
    Video,
    /// A V4L2 capture device (`device = "/dev/video0"`).
    V4l2,
}

/// `[recorder]`: taps every stream into MCAP (docs/RECORDING.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderSection {
    pub enabled: bool,
    /// Directory for `<start time>.mcap` files (relative to the working directory).
    pub dir: PathBuf,
    /// zstd | lz4 | none.
    pub compression: String,
    /// The compressor's level (0: its default; zstd 1 is the default here).
    pub compression_level: u32,
    /// Start a new file after this many MiB (0: never).
    pub rotate_mib: u64,
    /// Start a new file after this many seconds (0: never).
    pub rotate_s: u64,
    /// Keep the `.mcap` files in `dir` under this many MiB, deleting the
    /// oldest (0: no cap).
    pub max_total_mib: u64,
    /// Also write Foxglove-native channels (transforms, landmark scene, ROS 2
    /// JointState, `/robot_description`).
    pub foxglove: bool,
    /// Camera frames: `jpeg` (`foxglove.CompressedImage`) or `raw`
    /// (`foxglove.RawImage`, exact but ~2.7 MB per 720p frame).
    pub frames: String,
    /// JPEG quality of recorded camera frames (1..=100).
    pub jpeg_quality: u64,
}

impl Default for RecorderSection {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: PathBuf::from("sessions"),
            compression: "zstd".into(),
            // zstd 1 instead of 3: a fifth less CPU for the bus streams, the
            // same size within a few percent (docs/RECORDING.md).
            compression_level: 1,
            // A file per 512 MiB or per hour, whichever comes first; at most
            // 8 GiB of recordings kept (docs/RECORDING.md: hours of the demo,
            // tens of minutes of a flood).
            rotate_mib: 512,
            rotate_s: 3600,
            max_total_mib: 8192,
            foxglove: true,
            frames: "jpeg".into(),
            jpeg_quality: 80,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonSection {
    /// How often each stage publishes its status (ms).
    pub status_interval_ms: u64,
    /// Spin instead of blocking (lowest latency; costs a core per stage).
    pub busy_poll: bool,
    /// First restart delay after a crash (ms); doubles per consecutive crash.
    pub restart_backoff_ms: u64,
    pub restart_backoff_max_ms: u64,
    /// Restarts allowed per stage within `restart_window_s` before the daemon gives up.
    pub restart_budget: u32,
    pub restart_window_s: u64,
    /// Grace period for a stage to exit after SIGTERM before SIGKILL (ms).
    pub stop_timeout_ms: u64,
    /// Where `teleopd status` reads the live status (default: the runtime dir).
    pub status_file: Option<PathBuf>,
    /// Request SCHED_FIFO for the hand control loops (needs CAP_SYS_NICE).
    pub realtime: bool,
    /// File-mode creation mask of the daemon and its stages (recordings,
    /// status, config copies): 0o027 makes files 0640, directories 0750.
    pub umask: u32,
}

impl Default for DaemonSection {
    fn default() -> Self {
        Self {
            status_interval_ms: 500,
            busy_poll: false,
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5000,
            restart_budget: 10,
            restart_window_s: 60,
            stop_timeout_ms: 2000,
            status_file: None,
            realtime: false,
            umask: 0o027,
        }
    }
}

/// A hand's side (`side = "right"` / `"left"`).
pub use teleopd_hand_spec::Side;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    Synthetic,
    File,
    Udp,
}

/// A `[[source]]` table as written (flat, so errors keep their line numbers);
/// [`SourceEntry::resolve`] checks it against its `kind`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceEntry {
    pub kind: SourceKind,
    pub name: Option<String>,
    pub side: Option<Side>,
    pub rate_hz: Option<f64>,
    pub seed: Option<u64>,
    pub noise: Option<bool>,
    pub path: Option<PathBuf>,
    pub speed: Option<f64>,
    pub r#loop: Option<bool>,
    pub bind: Option<String>,
    pub allow: Option<Vec<String>>,
    pub key_file: Option<PathBuf>,
    pub handover_s: Option<f64>,
    pub recv_buffer_bytes: Option<u32>,
}

impl SourceEntry {
    /// The typed source, or (key, problem) for the first key that does not fit the kind.
    pub fn resolve(&self) -> Result<SourceConfig, (&'static str, String)> {
        let only = |allowed: &[&str]| -> Result<(), (&'static str, String)> {
            let given: [(&'static str, bool); 12] = [
                ("side", self.side.is_some()),
                ("rate_hz", self.rate_hz.is_some()),
                ("seed", self.seed.is_some()),
                ("noise", self.noise.is_some()),
                ("path", self.path.is_some()),
                ("speed", self.speed.is_some()),
                ("loop", self.r#loop.is_some()),
                ("bind", self.bind.is_some()),
                ("allow", self.allow.is_some()),
                ("key_file", self.key_file.is_some()),
                ("handover_s", self.handover_s.is_some()),
                ("recv_buffer_bytes", self.recv_buffer_bytes.is_some()),
            ];
            for (k, set) in given {
                if set && !allowed.contains(&k) {
                    return Err((
                        k,
                        format!(
                            "not a setting of a {:?} source (it takes: {})",
                            self.kind,
                            allowed.join(", ")
                        ),
                    ));
                }
            }
            Ok(())
        };
        Ok(match self.kind {
            SourceKind::Synthetic => {
                only(&["side", "rate_hz", "seed", "noise"])?;
                SourceConfig::Synthetic {
                    name: self.name.clone(),
                    side: self.side.ok_or((
                        "side",
                        "a synthetic source needs `side = \"right\"` or `\"left\"`".to_string(),
                    ))?,
                    rate_hz: self.rate_hz.unwrap_or_else(rate_default),
                    seed: self.seed.unwrap_or_else(seed_default),
                    noise: self.noise.unwrap_or(true),
                }
            }
            SourceKind::File => {
                only(&["path", "speed", "loop"])?;
                SourceConfig::File {
                    name: self.name.clone(),
                    path: self
                        .path
                        .clone()
                        .ok_or(("path", "a file source needs `path`".to_string()))?,
                    speed: self.speed.unwrap_or(1.0),
                    r#loop: self.r#loop.unwrap_or(false),
                }
            }
            SourceKind::Udp => {
                only(&[
                    "bind",
                    "rate_hz",
                    "allow",
                    "key_file",
                    "handover_s",
                    "recv_buffer_bytes",
                ])?;
                let allow = AllowList::parse(self.allow.as_deref().unwrap_or_default())
                    .map_err(|e| ("allow", e))?;
                let handover_s = self.handover_s.unwrap_or(handover_default());
                if !(handover_s.is_finite() && handover_s > 0.0 && handover_s <= 3600.0) {
                    return Err((
                        "handover_s",
                        format!("must be in (0, 3600] s, got {handover_s}"),
                    ));
                }
                if let Some(n) = self.recv_buffer_bytes
                    && !(1024..=1 << 30).contains(&n)
                {
                    return Err((
                        "recv_buffer_bytes",
                        format!("must be in [1024, 2^30] bytes, got {n}"),
                    ));
                }
                SourceConfig::Udp {
                    name: self.name.clone(),
                    bind: self.bind.clone().unwrap_or_else(bind_default),
                    rate_hz: self.rate_hz.unwrap_or_else(rate_default),
                    allow,
                    key_file: self.key_file.clone(),
                    handover_s,
                    recv_buffer_bytes: self.recv_buffer_bytes,
                }
            }
        })
    }
}

#[derive(Debug, Clone)]
pub enum SourceConfig {
    /// Built-in gesture generator: smooth gestures, sensor-like noise, dropped frames.
    Synthetic {
        name: Option<String>,
        side: Side,
        rate_hz: f64,
        seed: u64,
        noise: bool,
    },
    /// JSON Lines landmark file (the `teleopd retarget` input format).
    File {
        name: Option<String>,
        path: PathBuf,
        speed: f64,
        r#loop: bool,
    },
    /// VR tracker over UDP (docs/TRACKER_PROTOCOL.md, trust model included).
    Udp {
        name: Option<String>,
        bind: String,
        /// Control rate at which wrist poses are resampled and published (Hz).
        rate_hz: f64,
        /// Peers allowed to send (empty: any).
        allow: AllowList,
        /// Shared HMAC key (hex, mode 0600): only signed datagrams are used.
        key_file: Option<PathBuf>,
        /// Silence of the sender holding the hand before another may take over (s).
        handover_s: f64,
        /// SO_RCVBUF of the socket (bytes; the kernel doubles it); `None`: the system default.
        recv_buffer_bytes: Option<u32>,
    },
}

fn rate_default() -> f64 {
    90.0
}
fn seed_default() -> u64 {
    7
}
fn yes() -> bool {
    true
}
fn bind_default() -> String {
    format!("127.0.0.1:{}", teleopd_tracker_protocol::DEFAULT_PORT)
}
fn handover_default() -> f64 {
    teleopd_tracker_protocol::DEFAULT_HANDOVER_NS as f64 * 1e-9
}

/// Read a UDP source's `key_file`: a regular file that neither its group nor
/// others may access (the permission check is made on the opened file, so
/// what is read is what was checked), holding the key as hex text.
pub fn read_key_file(path: &Path) -> Result<AuthKey, String> {
    use std::io::Read;
    use std::os::unix::fs::PermissionsExt;
    let shown = path.display();
    let file =
        std::fs::File::open(path).map_err(|e| format!("cannot open key file {shown}: {e}"))?;
    let meta = file
        .metadata()
        .map_err(|e| format!("cannot stat key file {shown}: {e}"))?;
    if !meta.is_file() {
        return Err(format!("key file {shown} is not a regular file"));
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "key file {shown} has mode {mode:04o}: its group or others may read it; \
             refusing to use it (chmod 600 {shown})"
        ));
    }
    let mut text = String::new();
    file.take(4096)
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read key file {shown}: {e}"))?;
    AuthKey::from_hex(&text).map_err(|e| format!("key file {shown}: {e}"))
}

impl SourceConfig {
    pub fn name(&self, index: usize) -> String {
        let (n, kind) = match self {
            SourceConfig::Synthetic { name, .. } => (name, "synthetic"),
            SourceConfig::File { name, .. } => (name, "file"),
            SourceConfig::Udp { name, .. } => (name, "udp"),
        };
        n.clone().unwrap_or_else(|| format!("{kind}{index}"))
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandConfig {
    /// Hand-spec name or path.
    pub spec: String,
    /// This hand's name when a spec is configured more than once (two
    /// Shadow hands side by side): its stage is `hand-<name>` and its
    /// services `teleop/<side>/<name>/…` instead of the spec's name and
    /// family.
    #[serde(default)]
    pub name: Option<String>,
    /// vector | dexpilot | position | linear.
    #[serde(default = "mode_default")]
    pub mode: String,
    #[serde(default)]
    pub linear_model: Option<PathBuf>,
    #[serde(default)]
    pub free_wrist: bool,
    #[serde(default = "yes")]
    pub filter: bool,
    /// Drive from landmarks (default) or from another configured Shadow hand's
    /// targets through the TransDexNet Shadow → this-hand mapping.
    #[serde(default)]
    pub from_shadow: Option<String>,
    /// `landmarks` (solved from the landmarks of its side, by `mode`) or
    /// `infer` (the joints the `[[infer]]` stage of this spec predicts).
    #[serde(default)]
    pub source: HandSource,
    /// Run a hand stage for this spec.
    #[serde(default = "yes")]
    pub simulate: bool,
    /// The hand stage's driver: `sim` (the simulated hand).
    #[serde(default = "driver_default")]
    pub driver: String,
    /// Simulated-hand state publishing rate (Hz).
    #[serde(default = "state_rate_default")]
    pub state_rate_hz: f64,
    /// Inspire-style FORCE_SET for register commands (0..3000 g).
    #[serde(default = "force_default")]
    pub force: u16,
    /// Inspire-style SPEED_SET for register commands (0..1000).
    #[serde(default = "speed_default")]
    pub speed: u16,
    #[serde(default)]
    pub sim: teleopd_hand_sim::SimConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HandSource {
    #[default]
    Landmarks,
    Infer,
}

impl HandConfig {
    /// What tells this hand apart: its `name`, else its spec's name.
    pub fn key<'a>(&'a self, spec: &'a teleopd_hand_spec::HandSpec) -> &'a str {
        self.name.as_deref().unwrap_or(&spec.name)
    }

    /// The `<robot>` of its services: its `name`, else its spec's family.
    pub fn robot<'a>(&'a self, spec: &'a teleopd_hand_spec::HandSpec) -> &'a str {
        self.name.as_deref().unwrap_or(&spec.family)
    }

    /// Whether `what` (a `from_shadow` value) names this hand: its `name`,
    /// or, for a hand without one, its spec as written.
    pub fn is_named(&self, what: &str) -> bool {
        match &self.name {
            Some(n) => n == what,
            None => self.spec == what,
        }
    }
}

fn driver_default() -> String {
    "sim".into()
}

fn mode_default() -> String {
    "vector".into()
}
fn state_rate_default() -> f64 {
    500.0
}
fn force_default() -> u16 {
    1000
}
fn speed_default() -> u16 {
    1000
}

/// A parsed and validated configuration, with where it came from.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub config: Config,
    pub text: String,
}

struct Located<'a> {
    text: &'a str,
    path: &'a Path,
}

impl Located<'_> {
    fn line_of(&self, offset: usize) -> usize {
        TomlLines(self.text).line_of(offset)
    }

    fn line_in(&self, span: &Range<usize>, key: &str) -> usize {
        TomlLines(self.text).line_in(span, key)
    }

    /// The line of the first `key = …` assignment (comments do not count); 1
    /// when there is none (a default was wrong).
    fn key_line(&self, key: &str) -> usize {
        self.text
            .lines()
            .position(|l| {
                l.trim_start()
                    .strip_prefix(key)
                    .is_some_and(|rest| rest.trim_start().starts_with('='))
            })
            .map_or(1, |i| i + 1)
    }

    fn err(&self, line: usize, field: &str, msg: impl std::fmt::Display) -> anyhow::Error {
        anyhow!("{}:{line}: field `{field}`: {msg}", self.path.display())
    }
}

impl Loaded {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = teleopd_input_file::read_text(path, teleopd_input_file::limit::CONFIG, "config")
            .map_err(|e| anyhow!("cannot read config: {e}"))?;
        Self::parse(text, path)
    }

    pub fn embedded_default() -> Result<Self> {
        Self::parse(
            DEFAULT_CONFIG.to_string(),
            Path::new("<embedded config/teleopd.toml>"),
        )
    }

    pub fn parse(text: String, path: &Path) -> Result<Self> {
        let loc = Located { text: &text, path };
        let config: Config = toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| loc.line_of(s.start)).unwrap_or(1);
            let key = e
                .span()
                .and_then(|s| {
                    text[..s.start]
                        .rsplit('\n')
                        .next()
                        .and_then(|l| l.split('=').next())
                        .map(|k| k.trim().to_string())
                })
                .filter(|k| !k.is_empty() && !k.contains(' ') && !k.starts_with('['))
                .unwrap_or_default();
            if key.is_empty() {
                anyhow!("{}:{line}: {}", path.display(), e.message())
            } else {
                anyhow!("{}:{line}: field `{key}`: {}", path.display(), e.message())
            }
        })?;
        validate(&config, &loc)?;
        Ok(Self { config, text })
    }

    /// Source names, in config order.
    pub fn source_names(&self) -> Vec<String> {
        self.sources()
            .iter()
            .enumerate()
            .map(|(i, s)| s.name(i))
            .collect()
    }

    /// The typed sources (validated at load).
    pub fn sources(&self) -> Vec<SourceConfig> {
        self.config
            .sources
            .iter()
            .filter_map(|s| s.get_ref().resolve().ok())
            .collect()
    }
}

/// A `v4l2` camera's keys. The device itself is not opened here: a camera
/// may be plugged in later (the stage waits for it), and every stage
/// validates the config when it starts, while the camera stage may be
/// streaming from the device (`teleopd check` reports what it would run at).
fn validate_v4l2(
    cc: &CameraConfig,
    key_err: &dyn Fn(&str, &dyn std::fmt::Display) -> anyhow::Error,
) -> Result<()> {
    if !cc.path.as_os_str().is_empty() {
        return Err(key_err(
            "path",
            &"a v4l2 camera names its `device`, not a `path`",
        ));
    }
    match &cc.device {
        None => {
            return Err(key_err(
                "kind",
                &"a v4l2 camera needs `device = \"/dev/videoN\"`",
            ));
        }
        Some(d) if !d.is_absolute() => {
            return Err(key_err(
                "device",
                &format!("{} is not an absolute device path", d.display()),
            ));
        }
        Some(_) => {}
    }
    match (cc.width, cc.height) {
        (None, None) => {}
        (Some(w), Some(h)) => {
            let max = teleopd_camera::MAX_SIDE;
            for (key, v) in [("width", w), ("height", h)] {
                if !(1..=max).contains(&v) {
                    return Err(key_err(
                        key,
                        &format!("must be in 1..={max} pixels, got {v}"),
                    ));
                }
            }
        }
        (Some(_), None) => return Err(key_err("width", &"give `height` with `width`")),
        (None, Some(_)) => return Err(key_err("height", &"give `width` with `height`")),
    }
    if let Some(f) = &cc.format
        && !["auto", "mjpeg", "yuyv"].contains(&f.as_str())
    {
        return Err(key_err(
            "format",
            &format!("unknown format {f:?} (auto, mjpeg, yuyv)"),
        ));
    }
    for (key, set) in [("pace", !cc.pace), ("loop", !cc.r#loop)] {
        if set {
            return Err(key_err(key, &"a v4l2 camera runs at the camera's own pace"));
        }
    }
    Ok(())
}

/// The ONNX Runtime keys every model stage has.
fn validate_runtime(
    threads: usize,
    onnxruntime: Option<&Path>,
    err: &dyn Fn(&str, &dyn std::fmt::Display) -> anyhow::Error,
) -> Result<()> {
    if !(1..=16).contains(&threads) {
        return Err(err("threads", &format!("must be in 1..=16, got {threads}")));
    }
    if let Some(p) = onnxruntime
        && !p.is_file()
    {
        return Err(err(
            "onnxruntime",
            &format!("{}: no such file", p.display()),
        ));
    }
    Ok(())
}

fn validate_landmarks(c: &Config, loc: &Located) -> Result<()> {
    let mut seen = HashSet::new();
    for l in &c.landmarks {
        let span = l.span();
        let lc = l.get_ref();
        let err = |key: &str, e: &dyn std::fmt::Display| {
            loc.err(loc.line_in(&span, key), &format!("landmarks.{key}"), e)
        };
        if !c.cameras.iter().any(|cam| cam.get_ref().name == lc.camera) {
            let names: Vec<&str> = c
                .cameras
                .iter()
                .map(|c| c.get_ref().name.as_str())
                .collect();
            return Err(err(
                "camera",
                &format!(
                    "no [[camera]] named {:?} (configured: {names:?})",
                    lc.camera
                ),
            ));
        }
        // The stage is `landmarks-<camera>`, a bus `Name` (31 bytes).
        if lc.camera.len() > 21 {
            return Err(err(
                "camera",
                &format!(
                    "camera name {:?} is too long for a landmark stage (at most 21 bytes: the stage is `landmarks-<camera>`)",
                    lc.camera
                ),
            ));
        }
        if !seen.insert(lc.camera.clone()) {
            return Err(err(
                "camera",
                &format!("camera {:?} has two [[landmarks]] stages", lc.camera),
            ));
        }
        if !(1..=teleopd_hand_landmarker::MAX_HANDS).contains(&lc.max_hands) {
            return Err(err(
                "max_hands",
                &format!("must be 1 or 2, got {}", lc.max_hands),
            ));
        }
        for (key, v) in [
            ("min_detection", lc.min_detection),
            ("min_presence", lc.min_presence),
        ] {
            if !(v > 0.0 && v < 1.0) {
                return Err(err(key, &format!("must be in (0, 1), got {v}")));
            }
        }
        validate_runtime(lc.threads, lc.onnxruntime.as_deref(), &err)?;
        let (palm, landmark) = lc.model_paths();
        for p in [palm, landmark] {
            if !p.is_file() {
                return Err(err(
                    "models",
                    &format!(
                        "{} is missing: scripts/hand-models.sh makes MediaPipe's models there",
                        p.display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn validate_infer(c: &Config, loc: &Located) -> Result<()> {
    let mut seen = HashSet::new();
    for i in &c.infer {
        let span = i.span();
        let ic = i.get_ref();
        let err = |key: &str, e: &dyn std::fmt::Display| {
            loc.err(loc.line_in(&span, key), &format!("infer.{key}"), e)
        };
        if !c.cameras.iter().any(|cam| cam.get_ref().name == ic.camera) {
            return Err(err(
                "camera",
                &format!("no [[camera]] named {:?}", ic.camera),
            ));
        }
        let spec = hand_specs::load(&ic.spec).map_err(|e| err("spec", &format!("{e:#}")))?;
        // The stage is `infer-<spec>`, a bus `Name` (31 bytes).
        if spec.name.len() > 25 {
            return Err(err(
                "spec",
                &format!(
                    "spec name {:?} is too long for an infer stage (at most 25 bytes)",
                    spec.name
                ),
            ));
        }
        if !seen.insert(spec.name.clone()) {
            return Err(err(
                "spec",
                &format!("spec {:?} has two [[infer]] stages", spec.name),
            ));
        }
        let landmarks = c
            .landmarks
            .iter()
            .map(|l| l.get_ref())
            .find(|l| l.camera == ic.camera);
        match (ic.region, landmarks) {
            (None, None) => {
                return Err(err(
                    "camera",
                    &format!(
                        "camera {:?} has no [[landmarks]] to find the hand's crop: add one, or give `region = [left, top, width, height]`",
                        ic.camera
                    ),
                ));
            }
            (Some(r), _) if !(r.iter().all(|v| v.is_finite()) && r[2] >= 1.0 && r[3] >= 1.0) => {
                return Err(err(
                    "region",
                    &format!("{r:?} is not [left, top, width ≥ 1, height ≥ 1] in pixels"),
                ));
            }
            _ => {}
        }
        if let (Some(m), Some(l)) = (ic.mirrored, landmarks)
            && m != l.mirrored
        {
            return Err(err(
                "mirrored",
                &format!(
                    "{m} disagrees with the [[landmarks]] of camera {:?} (mirrored = {})",
                    ic.camera, l.mirrored
                ),
            ));
        }
        validate_runtime(ic.threads, ic.onnxruntime.as_deref(), &err)?;
        if !ic.model.is_file() {
            return Err(err(
                "model",
                &format!(
                    "{}: no such file (python -m transdexnet.export makes one; model/shipped/transdexnet-tiny.onnx ships)",
                    ic.model.display()
                ),
            ));
        }
    }
    Ok(())
}

impl InferConfig {
    /// Whether the frames are mirror images: its own setting, else the
    /// camera's `[[landmarks]]`.
    pub fn mirrored_in(&self, c: &Config) -> bool {
        self.mirrored.unwrap_or_else(|| {
            c.landmarks
                .iter()
                .map(|l| l.get_ref())
                .find(|l| l.camera == self.camera)
                .is_some_and(|l| l.mirrored)
        })
    }
}

fn validate(c: &Config, loc: &Located) -> Result<()> {
    // Bounds: every integer setting is turned into nanoseconds, bytes or a
    // loop count somewhere; these keep each far from overflow and from values
    // that make no sense for a teleoperation daemon.
    let d = &c.daemon;
    let bounded: [(&str, u64, u64, u64); 7] = [
        ("status_interval_ms", d.status_interval_ms, 10, 60_000),
        ("restart_backoff_ms", d.restart_backoff_ms, 1, 600_000),
        (
            "restart_backoff_max_ms",
            d.restart_backoff_max_ms,
            d.restart_backoff_ms,
            3_600_000,
        ),
        ("restart_budget", u64::from(d.restart_budget), 1, 100_000),
        ("restart_window_s", d.restart_window_s, 1, 86_400),
        ("stop_timeout_ms", d.stop_timeout_ms, 100, 600_000),
        ("umask", u64::from(d.umask), 0, 0o777),
    ];
    let rc = &c.recorder;
    let max_level = if rc.compression == "lz4" { 16 } else { 22 };
    let recorder_bounded: [(&str, u64, u64, u64); 5] = [
        ("jpeg_quality", rc.jpeg_quality, 1, 100),
        // 16 TiB / a year: far beyond a disk or a session, far below overflow in bytes or ns.
        ("rotate_mib", rc.rotate_mib, 0, 1 << 24),
        ("rotate_s", rc.rotate_s, 0, 31_536_000),
        ("max_total_mib", rc.max_total_mib, 0, 1 << 24),
        (
            "compression_level",
            u64::from(rc.compression_level),
            0,
            max_level,
        ),
    ];
    for (section, list) in [
        ("daemon", &bounded[..]),
        ("recorder", &recorder_bounded[..]),
    ] {
        for &(key, v, lo, hi) in list {
            if v < lo || v > hi {
                return Err(loc.err(
                    loc.key_line(key),
                    &format!("{section}.{key}"),
                    format!("{v} is outside {lo}..={hi}"),
                ));
            }
        }
    }
    if !matches!(rc.frames.as_str(), "jpeg" | "raw") {
        return Err(loc.err(
            loc.key_line("frames"),
            "recorder.frames",
            format!("unknown frame encoding {:?} (jpeg, raw)", rc.frames),
        ));
    }
    if !matches!(rc.compression.as_str(), "zstd" | "lz4" | "none") {
        return Err(loc.err(
            loc.key_line("compression"),
            "recorder.compression",
            format!("unknown compression {:?} (zstd, lz4, none)", rc.compression),
        ));
    }
    if rc.max_total_mib > 0 && rc.rotate_mib > 0 && rc.max_total_mib < 2 * rc.rotate_mib {
        return Err(loc.err(
            loc.key_line("max_total_mib"),
            "recorder.max_total_mib",
            format!(
                "{} MiB cannot hold two files of rotate_mib = {} MiB: the file being written \
                 would be deleted; raise it to at least {}",
                rc.max_total_mib,
                rc.rotate_mib,
                2 * rc.rotate_mib
            ),
        ));
    }
    if c.sources.is_empty() && c.landmarks.is_empty() && c.infer.is_empty() {
        return Err(anyhow!(
            "{}: no [[source]], [[landmarks]] or [[infer]]: nothing would drive the hands",
            loc.path.display()
        ));
    }
    let mut names = HashSet::new();
    for (i, s) in c.sources.iter().enumerate() {
        let span = s.span();
        let source = s.get_ref().resolve().map_err(|(key, msg)| {
            loc.err(loc.line_in(&span, key), &format!("source.{key}"), msg)
        })?;
        let name = source.name(i);
        if !names.insert(name.clone()) {
            return Err(loc.err(
                loc.line_in(&span, "name"),
                "source.name",
                format!("duplicate source name {name:?}"),
            ));
        }
        match &source {
            SourceConfig::Synthetic { rate_hz, .. } | SourceConfig::Udp { rate_hz, .. }
                if !(rate_hz.is_finite() && *rate_hz > 0.0 && *rate_hz <= 2000.0) =>
            {
                return Err(loc.err(
                    loc.line_in(&span, "rate_hz"),
                    "source.rate_hz",
                    format!("must be in (0, 2000] Hz, got {rate_hz}"),
                ));
            }
            SourceConfig::File { speed, .. } if !(speed.is_finite() && *speed > 0.0) => {
                return Err(loc.err(
                    loc.line_in(&span, "speed"),
                    "source.speed",
                    "must be a positive number",
                ));
            }
            SourceConfig::File { path, .. } if !path.exists() => {
                return Err(loc.err(
                    loc.line_in(&span, "path"),
                    "source.path",
                    format!("{} does not exist", path.display()),
                ));
            }
            SourceConfig::Udp { bind, .. } if bind.parse::<std::net::SocketAddr>().is_err() => {
                return Err(loc.err(
                    loc.line_in(&span, "bind"),
                    "source.bind",
                    format!("{bind:?} is not an address:port"),
                ));
            }
            SourceConfig::Udp {
                key_file: Some(path),
                ..
            } => {
                read_key_file(path)
                    .map_err(|e| loc.err(loc.line_in(&span, "key_file"), "source.key_file", e))?;
            }
            _ => {}
        }
    }
    let mut cameras = HashSet::new();
    for cam in &c.cameras {
        let span = cam.span();
        let cc = cam.get_ref();
        // The stage is `camera-<name>`, a bus `Name` (31 bytes) like every stage's.
        if cc.name.is_empty()
            || cc.name.len() > 24
            || !cc
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(loc.err(
                loc.line_in(&span, "name"),
                "camera.name",
                format!(
                    "{:?} is not a camera name (1 to 24 ASCII letters, digits, `_` or `-`)",
                    cc.name
                ),
            ));
        }
        if !cameras.insert(cc.name.clone()) {
            return Err(loc.err(
                loc.line_in(&span, "name"),
                "camera.name",
                format!("duplicate camera name {:?}", cc.name),
            ));
        }
        // 240 fps: the fastest USB and CSI cameras; beyond it is a typo.
        if let Some(r) = cc.rate_hz
            && !(r.is_finite() && r > 0.0 && r <= 240.0)
        {
            return Err(loc.err(
                loc.line_in(&span, "rate_hz"),
                "camera.rate_hz",
                format!("must be in (0, 240] frames per second, got {r}"),
            ));
        }
        let key_err = |key: &str, e: &dyn std::fmt::Display| {
            loc.err(loc.line_in(&span, key), &format!("camera.{key}"), e)
        };
        if let Some(ms) = cc.stall_ms
            && !(50..=60_000).contains(&ms)
        {
            return Err(key_err(
                "stall_ms",
                &format!("must be in [50, 60000] ms, got {ms}"),
            ));
        }
        if cc.kind == CameraKind::V4l2 {
            validate_v4l2(cc, &key_err)?;
            continue;
        }
        for (key, set) in [
            ("device", cc.device.is_some()),
            ("width", cc.width.is_some()),
            ("height", cc.height.is_some()),
            ("format", cc.format.is_some()),
            (
                "stall_ms",
                cc.kind == CameraKind::Folder && cc.stall_ms.is_some(),
            ),
        ] {
            if set {
                return Err(key_err(
                    key,
                    &format!("is for kind = \"v4l2\" cameras, not {:?}", cc.kind),
                ));
            }
        }
        if cc.path.as_os_str().is_empty() {
            return Err(loc.err(
                loc.line_in(&span, "kind"),
                "camera.path",
                "missing: the folder or video file to play",
            ));
        }
        let path_err =
            |e: &dyn std::fmt::Display| loc.err(loc.line_in(&span, "path"), "camera.path", e);
        match cc.kind {
            CameraKind::V4l2 => unreachable!("checked above"),
            CameraKind::Folder => {
                teleopd_camera::ImageFolder::open(&cc.path).map_err(|e| path_err(&e))?;
            }
            CameraKind::Video => {
                let info = teleopd_camera::video::probe(&cc.path).map_err(|e| path_err(&e))?;
                let rate = cc.rate(info.fps);
                if !(rate > 0.0 && rate <= 240.0) {
                    return Err(path_err(&format!(
                        "its frame rate {rate} is outside (0, 240]: set rate_hz"
                    )));
                }
            }
        }
    }
    validate_landmarks(c, loc)?;
    c.wrist
        .validate()
        .map_err(|e| anyhow!("{}: [wrist]: {e}", loc.path.display()))?;
    if c.hands.is_empty() {
        return Err(anyhow!(
            "{}: no [[hand]]: nothing to drive",
            loc.path.display()
        ));
    }
    let mut keys = HashSet::new();
    let mut robots = HashSet::new();
    for h in &c.hands {
        let span = h.span();
        let hc = h.get_ref();
        let spec = hand_specs::load(&hc.spec)
            .map_err(|e| loc.err(loc.line_in(&span, "spec"), "hand.spec", format!("{e:#}")))?;
        if let Some(n) = &hc.name
            && (!(1..=24).contains(&n.len())
                || !n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'))
        {
            return Err(loc.err(
                loc.line_in(&span, "name"),
                "hand.name",
                format!("{n:?} is not a hand name (1 to 24 ASCII letters, digits or `_`)"),
            ));
        }
        let key = hc.key(&spec);
        if !keys.insert(key.to_string()) {
            return Err(loc.err(
                loc.line_in(&span, "spec"),
                "hand.spec",
                match &hc.name {
                    None => format!(
                        "hand spec {:?} is configured twice: give each a `name`",
                        spec.name
                    ),
                    Some(n) => format!("two hands are named {n:?}"),
                },
            ));
        }
        if !robots.insert((spec.side.as_str(), hc.robot(&spec).to_string())) {
            return Err(loc.err(
                loc.line_in(&span, "name"),
                "hand.name",
                format!(
                    "services teleop/{}/{}/… are taken by another hand",
                    spec.side.as_str(),
                    hc.robot(&spec)
                ),
            ));
        }
        if teleopd_retarget::Mode::parse(&hc.mode).is_none() {
            return Err(loc.err(
                loc.line_in(&span, "mode"),
                "hand.mode",
                format!(
                    "unknown mode {:?} (vector, dexpilot, position, linear)",
                    hc.mode
                ),
            ));
        }
        if hc.mode == "linear" && hc.linear_model.is_none() {
            return Err(loc.err(
                loc.line_in(&span, "mode"),
                "hand.linear_model",
                "mode \"linear\" needs `linear_model = \"model.json\"`",
            ));
        }
        if !(hc.state_rate_hz.is_finite() && hc.state_rate_hz >= 1.0 && hc.state_rate_hz <= 5000.0)
        {
            return Err(loc.err(
                loc.line_in(&span, "state_rate_hz"),
                "hand.state_rate_hz",
                "must be in [1, 5000] Hz",
            ));
        }
        if hc.force > 3000 || hc.speed > 1000 {
            return Err(loc.err(
                loc.line_in(&span, "force"),
                "hand.force",
                "force must be ≤ 3000 and speed ≤ 1000",
            ));
        }
        if !crate::stage::hand::DRIVERS.contains(&hc.driver.as_str()) {
            return Err(loc.err(
                loc.line_in(&span, "driver"),
                "hand.driver",
                format!(
                    "unknown driver {:?} (known: {})",
                    hc.driver,
                    crate::stage::hand::DRIVERS.join(", ")
                ),
            ));
        }
        hc.sim
            .resolve(!spec.actuators.is_empty())
            .map_err(|e| loc.err(loc.line_in(&span, "sim"), "hand.sim", e))?;
    }
    validate_infer(c, loc)?;
    for h in &c.hands {
        let span = h.span();
        let hc = h.get_ref();
        if hc.source == HandSource::Infer {
            if hc.from_shadow.is_some() {
                return Err(loc.err(
                    loc.line_in(&span, "source"),
                    "hand.source",
                    "a hand maps `from_shadow` or is driven by `source = \"infer\"`, not both",
                ));
            }
            let spec_name = hand_specs::load(&hc.spec)
                .map(|s| s.name)
                .unwrap_or_default();
            let found = c
                .infer
                .iter()
                .any(|i| hand_specs::load(&i.get_ref().spec).is_ok_and(|s| s.name == spec_name));
            if !found {
                return Err(loc.err(
                    loc.line_in(&span, "source"),
                    "hand.source",
                    format!("no [[infer]] predicts spec {spec_name:?} for this hand"),
                ));
            }
        }
        if let Some(src) = &hc.from_shadow {
            let found = c
                .hands
                .iter()
                .filter(|o| o.get_ref().is_named(src) && o.get_ref().from_shadow.is_none())
                .count();
            if found > 1 {
                return Err(loc.err(
                    loc.line_in(&span, "from_shadow"),
                    "hand.from_shadow",
                    format!("{src:?} names more than one hand: use the hand's `name`"),
                ));
            }
            if found == 0 {
                return Err(loc.err(
                    loc.line_in(&span, "from_shadow"),
                    "hand.from_shadow",
                    format!("{src:?} is not a configured landmark-driven hand"),
                ));
            }
        }
    }
    Ok(())
}
