//! Video files, decoded by Debian's FFmpeg in a child process: `ffprobe`
//! tells the size and rate, `ffmpeg … -f rawvideo -pix_fmt rgb24 -` writes
//! packed RGB8 frames to a pipe that [`VideoReader::next_frame`] reads
//! straight into the caller's buffer (the camera stage: the shared-memory
//! loan). Any container and codec FFmpeg decodes works; FFmpeg runs as its
//! own process, so a crafted file can crash it but not the stage.
//!
//! The binaries are `ffmpeg` / `ffprobe` from `PATH`, or
//! `$TELEOPD_FFMPEG` / `$TELEOPD_FFPROBE`.

use std::io::Read;
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use crate::{ImageSize, MAX_SIDE};

/// Why a video cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error(
        "{path}: cannot run {tool} ({source}); video files need Debian's ffmpeg package \
         (or ${env} naming the binary)"
    )]
    Tool {
        path: PathBuf,
        tool: String,
        env: &'static str,
        source: std::io::Error,
    },
    #[error("{path}: {tool}: {message}")]
    Failed {
        path: PathBuf,
        tool: &'static str,
        message: String,
    },
    #[error("{path}: not a regular file; give the path of a video file")]
    NotAFile { path: PathBuf },
    #[error("{path}: {source}")]
    Unreadable {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no video stream ({found:?})")]
    NoVideo { path: PathBuf, found: String },
    #[error("{path}: {width}×{height} pixels is outside 1..={MAX_SIDE} per side")]
    BadSize {
        path: PathBuf,
        width: u32,
        height: u32,
    },
    #[error("{path}: the decoder stopped inside a frame ({got} of {want} bytes)")]
    Truncated {
        path: PathBuf,
        got: usize,
        want: usize,
    },
    #[error(
        "{path}: the decoder produced nothing for {waited_ms} ms (stalled after {frames} frames)"
    )]
    Stalled {
        path: PathBuf,
        waited_ms: u64,
        frames: u64,
    },
    #[error("{path}: reading the decoder's output: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A video's first video stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoInfo {
    pub size: ImageSize,
    /// Its average frame rate (frames per second), if the container says.
    pub fps: Option<f64>,
}

fn tool(name: &str, env: &'static str) -> String {
    std::env::var(env).unwrap_or_else(|_| name.to_string())
}

/// `path` must be a regular file: FFmpeg would wait for ever on a FIFO
/// nobody writes or read a device without end. (`stat`, not `open`: opening
/// a FIFO blocks until a writer comes.)
fn regular(path: &Path) -> Result<(), VideoError> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(VideoError::NotAFile {
            path: path.to_path_buf(),
        }),
        Err(source) => Err(VideoError::Unreadable {
            path: path.to_path_buf(),
            source,
        }),
    }
}

/// The size and rate of `path`'s first video stream.
pub fn probe(path: &Path) -> Result<VideoInfo, VideoError> {
    regular(path)?;
    let ffprobe = tool("ffprobe", "TELEOPD_FFPROBE");
    let out = Command::new(&ffprobe)
        .args(["-v", "error", "-select_streams", "v:0"])
        // The display rotation too: FFmpeg turns such frames upright when it
        // decodes them (phones record portrait video as rotated landscape).
        .args([
            "-show_entries",
            "stream=width,height,avg_frame_rate:stream_side_data=rotation",
        ])
        .args(["-of", "default=noprint_wrappers=1"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|source| VideoError::Tool {
            path: path.to_path_buf(),
            tool: ffprobe,
            env: "TELEOPD_FFPROBE",
            source,
        })?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(VideoError::Failed {
            path: path.to_path_buf(),
            tool: "ffprobe",
            message: first_line(&String::from_utf8_lossy(&out.stderr)),
        });
    }
    parse_probe(path, text.trim())
}

/// `key=value` lines of ffprobe (`width`, `height`, `avg_frame_rate`, and
/// `rotation` when the stream has a display matrix). A rotation of ±90° or
/// ±270° swaps the size: FFmpeg decodes such frames upright (its default
/// autorotation), so the frames it writes are `height × width`.
fn parse_probe(path: &Path, text: &str) -> Result<VideoInfo, VideoError> {
    let no_video = || VideoError::NoVideo {
        path: path.to_path_buf(),
        found: text.lines().next().unwrap_or("").to_string(),
    };
    let value = |key: &str| {
        text.lines()
            .filter_map(|l| l.trim().split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v.trim())
    };
    let num = |key: &str| value(key).and_then(|v| v.parse::<u32>().ok());
    let (mut width, mut height) = (
        num("width").ok_or_else(no_video)?,
        num("height").ok_or_else(no_video)?,
    );
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(VideoError::BadSize {
            path: path.to_path_buf(),
            width,
            height,
        });
    }
    let rotation = value("rotation")
        .and_then(|r| r.parse::<f64>().ok())
        .filter(|r| r.is_finite())
        .unwrap_or(0.0);
    if (rotation.round() as i64).rem_euclid(180) == 90 {
        std::mem::swap(&mut width, &mut height);
    }
    let fps = value("avg_frame_rate")
        .and_then(|r| {
            let (n, d) = r.split_once('/')?;
            Some(n.parse::<f64>().ok()? / d.parse::<f64>().ok()?)
        })
        .filter(|r| r.is_finite() && *r > 0.0);
    Ok(VideoInfo {
        size: ImageSize { width, height },
        fps,
    })
}

fn first_line(s: &str) -> String {
    let line = s.lines().find(|l| !l.trim().is_empty()).unwrap_or("failed");
    line.chars().take(300).collect()
}

/// One pass over a video: FFmpeg decoding it, frame by frame.
pub struct VideoReader {
    path: PathBuf,
    info: VideoInfo,
    child: Child,
    stdout: ChildStdout,
    frames: u64,
    stall_after: Option<Duration>,
}

impl VideoReader {
    /// Start decoding `path` (whose [`probe`] is `info`) from its first frame.
    pub fn open(path: &Path, info: VideoInfo) -> Result<Self, VideoError> {
        regular(path)?;
        let ffmpeg = tool("ffmpeg", "TELEOPD_FFMPEG");
        let mut child = Command::new(&ffmpeg)
            .args(["-nostdin", "-v", "error", "-i"])
            .arg(path)
            .args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            // FFmpeg's own messages go to the stage's log.
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| VideoError::Tool {
                path: path.to_path_buf(),
                tool: ffmpeg,
                env: "TELEOPD_FFMPEG",
                source,
            })?;
        let stdout = child.stdout.take().expect("piped stdout");
        Ok(Self {
            path: path.to_path_buf(),
            info,
            child,
            stdout,
            frames: 0,
            stall_after: None,
        })
    }

    pub fn info(&self) -> VideoInfo {
        self.info
    }

    /// A frame that takes longer than `after` to arrive from the decoder is
    /// [`VideoError::Stalled`] (a decoder that hangs on a crafted file or a
    /// stopped child); `None` waits for ever.
    pub fn set_stall_timeout(&mut self, after: Option<Duration>) {
        self.stall_after = after;
    }

    /// Wait until the pipe has bytes (or its end), at most until `deadline`.
    fn wait_readable(&self, deadline: Instant) -> Result<(), VideoError> {
        use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(VideoError::Stalled {
                    path: self.path.clone(),
                    waited_ms: self.stall_after.unwrap_or_default().as_millis() as u64,
                    frames: self.frames,
                });
            }
            let ms = PollTimeout::try_from(left.as_millis().clamp(1, 60_000) as u32)
                .unwrap_or(PollTimeout::MAX);
            let mut fds = [PollFd::new(self.stdout.as_fd(), PollFlags::POLLIN)];
            match poll(&mut fds, ms) {
                Ok(0) | Err(nix::errno::Errno::EINTR) => {}
                // Readable, or hung up / failed: the read says which.
                Ok(_) => return Ok(()),
                Err(e) => {
                    return Err(VideoError::Read {
                        path: self.path.clone(),
                        source: e.into(),
                    });
                }
            }
        }
    }

    /// The decoder child's process id.
    pub fn decoder_pid(&self) -> u32 {
        self.child.id()
    }

    /// Frames read so far in this pass.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Read the next frame into `out` (exactly `info.size.rgb8_len()` bytes).
    /// `Ok(false)` at the end of the video; an error when the decoder stopped
    /// inside a frame or failed.
    pub fn next_frame(&mut self, out: &mut [u8]) -> Result<bool, VideoError> {
        let want = self.info.size.rgb8_len();
        assert_eq!(out.len(), want, "a frame buffer of the video's frame size");
        let mut got = 0;
        let deadline = self.stall_after.map(|d| Instant::now() + d);
        while got < want {
            if let Some(deadline) = deadline {
                self.wait_readable(deadline)?;
            }
            match self.stdout.read(&mut out[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(VideoError::Read {
                        path: self.path.clone(),
                        source,
                    });
                }
            }
        }
        if got == want {
            self.frames += 1;
            return Ok(true);
        }
        let status = self.child.wait().map_err(|source| VideoError::Read {
            path: self.path.clone(),
            source,
        })?;
        if !status.success() {
            return Err(VideoError::Failed {
                path: self.path.clone(),
                tool: "ffmpeg",
                message: format!("exited with {status} after {} frames", self.frames),
            });
        }
        if got > 0 {
            return Err(VideoError::Truncated {
                path: self.path.clone(),
                got,
                want,
            });
        }
        Ok(false)
    }
}

impl Drop for VideoReader {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probe_lines_are_parsed_or_named() {
        let p = Path::new("v.mp4");
        let i = parse_probe(p, "width=64\nheight=48\navg_frame_rate=30000/1001").unwrap();
        assert_eq!(
            i.size,
            ImageSize {
                width: 64,
                height: 48
            }
        );
        assert!((i.fps.unwrap() - 29.97).abs() < 0.01);
        assert_eq!(
            parse_probe(p, "width=64\nheight=48\navg_frame_rate=0/0")
                .unwrap()
                .fps,
            None
        );
        let e = parse_probe(p, "").unwrap_err();
        assert!(e.to_string().starts_with("v.mp4: no video stream"), "{e}");
        let e = parse_probe(p, "width=100000\nheight=48\navg_frame_rate=30/1").unwrap_err();
        assert!(e.to_string().contains("outside 1..=8192"), "{e}");
    }

    /// Was a defect: a phone's portrait video (landscape frames with a 90°
    /// display rotation) was read as landscape while FFmpeg wrote upright
    /// portrait frames of the same byte count: every frame garbled, silently.
    #[test]
    fn a_rotated_stream_is_decoded_upright_with_its_size_swapped() {
        let p = Path::new("v.mp4");
        for (rotation, size) in [
            ("90", (48, 64)),
            ("-90", (48, 64)),
            ("270", (48, 64)),
            ("180", (64, 48)),
            ("0", (64, 48)),
        ] {
            let text = format!("width=64\nheight=48\navg_frame_rate=30/1\nrotation={rotation}");
            let i = parse_probe(p, &text).unwrap();
            assert_eq!((i.size.width, i.size.height), size, "rotation {rotation}");
        }
    }
}
