//! `teleopd landmarks`: a video, an image folder or a V4L2 camera → hand
//! landmarks (the JSON Lines `teleopd retarget` reads), offline, with the
//! same pipeline as the landmark stage; optionally the pixel landmarks and
//! crops (`--hands`) and the frames with the hand drawn on them (`--overlay`).

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use teleopd_camera::v4l2::{self, device::Camera};
use teleopd_camera::video::{self, VideoReader};
use teleopd_camera::{ImageFolder, ImageReader};
use teleopd_hand_landmarker::overlay::Canvas;
use teleopd_hand_landmarker::{
    Execution, FrameHands, HandLandmarker, OnnxHandModels, PixelRect, RgbView, RuntimeSettings,
    Settings, find_onnxruntime,
};
use teleopd_landmarks::{LandmarkFormat, LandmarkFrame, Side};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Model {
    Full,
    Lite,
}

/// Where `teleopd landmarks` and `teleopd infer` take frames from, and how
/// they run the hand models on them.
#[derive(Debug, Args)]
pub struct FrameInput {
    /// A video file, a folder of PNG/JPEG images (file name order), or a
    /// V4L2 camera (/dev/videoN).
    #[arg(long)]
    pub input: PathBuf,
    /// The frames are mirror images (a selfie view).
    #[arg(long)]
    pub mirrored: bool,
    /// Frame rate of an image folder (for the `t` of each line).
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Stop after this many frames (a camera runs until Ctrl-C otherwise).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Where scripts/hand-models.sh put MediaPipe's models.
    #[arg(long, default_value = "models/mediapipe")]
    pub models: PathBuf,
    /// libonnxruntime.so (default: TELEOPD_ONNXRUNTIME, ORT_DYLIB_PATH, the checkout's .venv).
    #[arg(long)]
    pub onnxruntime: Option<PathBuf>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

#[derive(Debug, Args)]
pub struct LandmarksArgs {
    #[command(flatten)]
    pub source: FrameInput,
    /// Landmark JSON Lines, one hand per line ("-" for standard output).
    #[arg(long)]
    pub output: PathBuf,
    /// Also write the frames with the hands drawn on them: a video (.mp4,
    /// .mkv, .webm, .avi; encoded by FFmpeg) or a folder of PNGs.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Also write each hand's pixel landmarks, crop, presence and
    /// handedness per frame (JSON Lines).
    #[arg(long)]
    pub hands: Option<PathBuf>,
    /// MediaPipe's model_complexity: full (1) or lite (0).
    #[arg(long, value_enum, default_value = "full")]
    pub model: Model,
    /// Hands to find per frame (1 or 2).
    #[arg(long, default_value_t = 1)]
    pub max_hands: usize,
    /// Run the palm detector on every frame (MediaPipe's static_image_mode).
    #[arg(long)]
    pub no_tracking: bool,
}

/// Where frames come from (also `teleopd infer`'s input).
pub(crate) enum Frames {
    Video(VideoReader, f64),
    Folder {
        folder: ImageFolder,
        reader: ImageReader,
        next: usize,
        rate: f64,
    },
    Camera(Box<Camera>, Option<u64>),
}

impl Frames {
    pub(crate) fn open(input: &Path, rate: f64) -> Result<Self> {
        let meta = std::fs::metadata(input).with_context(|| format!("{}", input.display()))?;
        if meta.is_dir() {
            if !(rate.is_finite() && rate > 0.0 && rate <= 240.0) {
                bail!("--rate must be in (0, 240] frames per second, got {rate}");
            }
            return Ok(Frames::Folder {
                folder: ImageFolder::open(input)?,
                reader: ImageReader::default(),
                next: 0,
                rate,
            });
        }
        if std::os::unix::fs::FileTypeExt::is_char_device(&meta.file_type()) {
            let req = v4l2::Request {
                width: v4l2::DEFAULT_SIZE.0,
                height: v4l2::DEFAULT_SIZE.1,
                rate_hz: v4l2::DEFAULT_RATE_HZ,
                format: v4l2::FormatPreference::Auto,
            };
            let camera = Camera::open(input, &req)?;
            eprintln!("{}: {}", input.display(), camera.negotiated());
            return Ok(Frames::Camera(Box::new(camera), None));
        }
        let info = video::probe(input)?;
        let fps = info.fps.unwrap_or(30.0);
        Ok(Frames::Video(VideoReader::open(input, info)?, fps))
    }

    /// The next frame into `buf` (resized to fit): (index, time s, width,
    /// height), or None at the end. An unreadable image is skipped, named.
    pub(crate) fn next(&mut self, buf: &mut Vec<u8>) -> Result<Option<(u64, f64, usize, usize)>> {
        match self {
            Frames::Video(reader, fps) => {
                let size = reader.info().size;
                buf.resize(size.rgb8_len(), 0);
                if !reader.next_frame(buf)? {
                    return Ok(None);
                }
                let index = reader.frames() - 1;
                Ok(Some((
                    index,
                    index as f64 / *fps,
                    size.width as usize,
                    size.height as usize,
                )))
            }
            Frames::Folder {
                folder,
                reader,
                next,
                rate,
            } => loop {
                let Some(path) = folder.files().get(*next) else {
                    return Ok(None);
                };
                let index = *next as u64;
                *next += 1;
                match reader.read_rgb8(path, buf) {
                    Ok(size) => {
                        return Ok(Some((
                            index,
                            index as f64 / *rate,
                            size.width as usize,
                            size.height as usize,
                        )));
                    }
                    Err(e) => eprintln!("{e}; skipped"),
                }
            },
            Frames::Camera(camera, first_ns) => loop {
                let n = camera.negotiated();
                buf.resize(n.rgb8_len(), 0);
                let Some(captured) = camera.capture(Duration::from_secs(2))? else {
                    bail!("{}: no frame for 2 s (stalled)", camera.path().display());
                };
                let meta = captured.meta;
                let now = teleopd_bus::monotonic_ns();
                let t_ns =
                    v4l2::capture_time_ns(meta.flags, meta.sec, meta.usec, now).unwrap_or(now);
                match captured.convert_into(buf) {
                    Ok(()) => {
                        let first = *first_ns.get_or_insert(t_ns);
                        return Ok(Some((
                            u64::from(meta.sequence),
                            t_ns.saturating_sub(first) as f64 / 1e9,
                            n.width as usize,
                            n.height as usize,
                        )));
                    }
                    Err(e) => eprintln!("frame {}: {e}; skipped", meta.sequence),
                }
            },
        }
    }
}

/// Where the drawn frames go.
enum Overlay {
    Encoder {
        child: Child,
        stdin: ChildStdin,
        path: PathBuf,
    },
    Pngs(PathBuf),
}

fn is_video_name(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
        ["mp4", "mkv", "webm", "avi", "mov"].contains(&e.to_ascii_lowercase().as_str())
    })
}

impl Overlay {
    fn open(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self> {
        if is_video_name(path) {
            let ffmpeg = std::env::var("TELEOPD_FFMPEG").unwrap_or_else(|_| "ffmpeg".into());
            let mut child = Command::new(&ffmpeg)
                .args([
                    "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s",
                ])
                .arg(format!("{width}x{height}"))
                .arg("-r")
                .arg(format!("{fps}"))
                .args(["-i", "-", "-pix_fmt", "yuv420p"])
                .arg(path)
                .stdin(Stdio::piped())
                .spawn()
                .with_context(|| format!("starting {ffmpeg} to encode {}", path.display()))?;
            let stdin = child.stdin.take().context("ffmpeg's stdin")?;
            return Ok(Overlay::Encoder {
                child,
                stdin,
                path: path.to_path_buf(),
            });
        }
        std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Overlay::Pngs(path.to_path_buf()))
    }

    fn write(&mut self, index: u64, pixels: &[u8], width: usize, height: usize) -> Result<()> {
        match self {
            Overlay::Encoder { stdin, path, .. } => stdin
                .write_all(pixels)
                .with_context(|| format!("encoding {}", path.display())),
            Overlay::Pngs(dir) => {
                let path = dir.join(format!("{index:06}.png"));
                let file = BufWriter::new(
                    File::create(&path).with_context(|| format!("creating {}", path.display()))?,
                );
                let mut enc = png::Encoder::new(file, width as u32, height as u32);
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
                let mut w = enc.write_header()?;
                w.write_image_data(pixels)
                    .with_context(|| format!("writing {}", path.display()))?;
                Ok(())
            }
        }
    }

    fn finish(self) -> Result<()> {
        if let Overlay::Encoder {
            mut child,
            stdin,
            path,
        } = self
        {
            drop(stdin);
            let status = child.wait()?;
            if !status.success() {
                bail!("ffmpeg failed to encode {} ({status})", path.display());
            }
        }
        Ok(())
    }
}

/// Right hands red-orange, left hands blue.
fn color(side: Side) -> [u8; 3] {
    match side {
        Side::Right => [255, 80, 40],
        Side::Left => [40, 140, 255],
    }
}

pub fn run(args: LandmarksArgs) -> Result<()> {
    if !(1..=teleopd_hand_landmarker::MAX_HANDS).contains(&args.max_hands) {
        bail!("--max-hands must be 1 or 2, got {}", args.max_hands);
    }
    let runtime = find_onnxruntime(args.source.onnxruntime.as_deref())?;
    let m = match args.model {
        Model::Full => "full",
        Model::Lite => "lite",
    };
    let mut models = OnnxHandModels::load(
        &runtime,
        &args.source.models.join(format!("palm_detection_{m}.onnx")),
        &args.source.models.join(format!("hand_landmark_{m}.onnx")),
        RuntimeSettings {
            intra_threads: args.source.threads.max(1),
            spinning: false,
            execution: Execution::Auto,
        },
    )?;
    let mut frames = Frames::open(&args.source.input, args.source.rate)?;
    let mut pipeline = HandLandmarker::new(Settings {
        max_hands: args.max_hands,
        tracking: !args.no_tracking,
        ..Settings::default()
    });
    let core = teleopd_stages::CameraHands::new("landmarks", "offline", args.source.mirrored);

    let mut out = crate::cmd::retarget::open_output(&args.output)?;
    let mut hands_out = match &args.hands {
        Some(p) => Some(BufWriter::new(
            File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut overlay: Option<Overlay> = None;
    let progress = if std::io::stderr().is_terminal() {
        let pb = ProgressBar::new_spinner();
        pb.set_style(ProgressStyle::with_template(
            "{spinner} {pos} frames {per_sec} {msg}",
        )?);
        pb
    } else {
        ProgressBar::hidden()
    };

    let mut buf = Vec::new();
    let mut result = FrameHands::default();
    let (mut n_frames, mut n_hands, mut detector_runs) = (0u64, 0u64, 0u64);
    let limit = args.source.frames.unwrap_or(u64::MAX);
    while n_frames < limit {
        let Some((index, t, width, height)) = frames.next(&mut buf)? else {
            break;
        };
        let view = RgbView::new(&buf, width, height, 3 * width)?;
        pipeline.process(&mut models, &view, &mut result)?;
        n_frames += 1;
        detector_runs += u64::from(result.detector_ran);
        for (i, hand) in result.hands().iter().enumerate() {
            let (side, confidence) = core.side_of(hand);
            // A mirrored frame shows the mirror image of the hand: undo it, so
            // the file holds the operator's real hand (as `side` says).
            let sign = if args.source.mirrored { -1.0 } else { 1.0 };
            let points = hand
                .world
                .iter()
                .map(|p| [sign * p[0], p[1], p[2]])
                .collect();
            let frame = LandmarkFrame {
                t,
                format: LandmarkFormat::MediapipeWorld,
                side,
                points,
                orientations: None,
            };
            writeln!(out, "{}", frame.rounded(6).to_json_line())?;
            n_hands += 1;
            if let Some(h) = hands_out.as_mut() {
                let (w, hh) = (width as f64, height as f64);
                let image: Vec<[f64; 3]> = hand
                    .image
                    .iter()
                    .map(|p| {
                        let r = |v: f64| (v * 1e3).round() / 1e3;
                        [r(p[0] * w), r(p[1] * hh), r(p[2] * w)]
                    })
                    .collect();
                let c = hand.crop;
                let line = serde_json::json!({
                    "frame": index,
                    "t": t,
                    "hand": i,
                    "side": if side == Side::Left { "left" } else { "right" },
                    "handedness": confidence,
                    "presence": hand.presence,
                    "detected": hand.detected,
                    "landmarks_px": image,
                    "crop_px": [c.cx * w, c.cy * hh, c.w * w, c.h * hh, c.rotation],
                });
                writeln!(h, "{line}")?;
            }
        }
        if let Some(path) = &args.overlay {
            if overlay.is_none() {
                let fps = match &frames {
                    Frames::Video(_, fps) => *fps,
                    Frames::Folder { rate, .. } => *rate,
                    Frames::Camera(c, _) => c.negotiated().interval.fps(),
                };
                overlay = Some(Overlay::open(path, width, height, fps)?);
            }
            let mut canvas = Canvas {
                pixels: &mut buf,
                width,
                height,
                stride: 3 * width,
            };
            for hand in result.hands() {
                let (side, _) = core.side_of(hand);
                let (w, h) = (width as f64, height as f64);
                let points = hand.image.map(|p| [p[0] * w, p[1] * h, p[2]]);
                let c = hand.crop;
                canvas.rect(
                    &PixelRect {
                        cx: c.cx * w,
                        cy: c.cy * h,
                        w: c.w * w,
                        h: c.h * h,
                        rotation: c.rotation,
                    },
                    [255, 255, 0],
                );
                canvas.hand(&points, color(side));
            }
            if let Some(o) = overlay.as_mut() {
                o.write(index, &buf, width, height)?;
            }
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    out.flush()?;
    if let Some(mut h) = hands_out {
        h.flush()?;
    }
    if let Some(o) = overlay {
        o.finish()?;
    }
    eprintln!(
        "{n_frames} frames, {n_hands} hands, palm detector on {detector_runs} frames ({} provider)",
        models.provider()
    );
    Ok(())
}
