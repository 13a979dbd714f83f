//! The shipped real video (data/video/human_hand.mp4) as the camera benches
//! read it: decoded once by FFmpeg into packed RGB8 frames, and the CPU clock
//! the benches time their sides with.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use nix::time::{ClockId, clock_gettime};

/// The shipped video's frame size.
pub const W: usize = 1280;
pub const H: usize = 720;

/// CPU time of `clock` (e.g. `ClockId::CLOCK_PROCESS_CPUTIME_ID`), ns.
pub fn cpu_ns(clock: ClockId) -> u64 {
    let t = clock_gettime(clock).expect("clock_gettime");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// The first `frames` frames of `path` ([`W`] × [`H`]) as packed RGB8.
pub fn decode_video(path: &Path, frames: usize) -> Result<Vec<Vec<u8>>> {
    let mut child = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(path)
        .args(["-frames:v", &frames.to_string()])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .context("ffmpeg (scripts/system-deps.sh installs it)")?;
    let mut out = child.stdout.take().context("ffmpeg stdout")?;
    let mut all = Vec::with_capacity(frames);
    loop {
        let mut frame = vec![0u8; W * H * 3];
        if out.read_exact(&mut frame).is_err() {
            break;
        }
        all.push(frame);
    }
    if !child.wait()?.success() {
        bail!("ffmpeg failed on {}", path.display());
    }
    if all.len() < frames {
        bail!(
            "{}: {frames} frames of {W}×{H} wanted, {} decoded",
            path.display(),
            all.len()
        );
    }
    Ok(all)
}
