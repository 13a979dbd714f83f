//! The V4L2 shell against a real driver: run inside the vivid VM
//! (`scripts/vivid-vm/run.sh`), where `/dev/video0` is vivid's virtual
//! webcam. For each mode asked it opens the device, reports what the driver
//! set, streams frames, converts them to RGB8 and checks what a camera
//! stage relies on: frames come, their sequence goes up, the driver's
//! timestamps are CLOCK_MONOTONIC and move forward, the converted picture
//! is not blank. Then the errors: a missing device, a format vivid does
//! not offer. Prints `vivid_check: PASS` and exits 0, or names the failure
//! and exits 1.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use teleopd_camera::v4l2::device::{Camera, DeviceError};
use teleopd_camera::v4l2::{FormatPreference, Request, SequenceTracker, capture_time_ns};

fn monotonic_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("clock");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

fn stream(device: &Path, req: Request, frames: usize) -> Result<(), String> {
    let mut cam = Camera::open(device, &req).map_err(|e| e.to_string())?;
    let n = cam.negotiated();
    println!(
        "vivid_check: asked {}x{} at {} fps ({:?}): {} ({}): {n}",
        req.width,
        req.height,
        req.rate_hz,
        req.format,
        cam.info().driver,
        cam.info().card
    );
    let mut out = vec![0u8; n.rgb8_len()];
    let mut seq = SequenceTracker::default();
    let (mut last_t, mut missed_total) = (0u64, 0u64);
    for i in 0..frames {
        let frame = cam
            .capture(Duration::from_secs(5))
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("no frame {i} within 5 s"))?;
        let m = frame.meta;
        let now = monotonic_ns();
        let t = capture_time_ns(m.flags, m.sec, m.usec, now).ok_or_else(|| {
            format!(
                "frame {i}: no monotonic driver timestamp (flags {:#x}, {}.{:06}, now {now} ns)",
                m.flags, m.sec, m.usec
            )
        })?;
        if t <= last_t {
            return Err(format!("frame {i}: timestamp {t} after {last_t}"));
        }
        // (How long ago is not checked: under TCG emulation the unoptimised
        // conversion falls behind and the driver's queue holds old frames.)
        if t > now {
            return Err(format!(
                "frame {i}: captured at {t}, after its dequeue at {now}"
            ));
        }
        last_t = t;
        let (_, missed) = seq.next(m.sequence);
        missed_total += missed;
        frame.convert_into(&mut out).map_err(|e| e.to_string())?;
    }
    // vivid's default pattern: 75 % colour bars, in this order; the middle
    // row is clear of its text overlay. YUYV → RGB8 must give them back.
    const BARS: [[u8; 3]; 8] = [
        [191, 191, 191],
        [191, 191, 0],
        [0, 191, 191],
        [0, 191, 0],
        [191, 0, 191],
        [191, 0, 0],
        [0, 0, 191],
        [0, 0, 0],
    ];
    let (w, h) = (n.width as usize, n.height as usize);
    let mut seen = Vec::new();
    for (k, want) in BARS.iter().enumerate() {
        let x = (2 * k + 1) * w / 16;
        let p = &out[((h / 2) * w + x) * 3..][..3];
        seen.push([p[0], p[1], p[2]]);
        if p.iter().zip(want).any(|(&a, &b)| a.abs_diff(b) > 4) {
            return Err(format!(
                "bar {k} at x {x}: {p:?}, not {want:?} (row: {seen:?})"
            ));
        }
    }
    println!("vivid_check: {frames} frames, {missed_total} dropped by the driver, bars {seen:?}");
    Ok(())
}

fn run(device: &Path) -> Result<(), String> {
    let req = |width, height, rate_hz, format| Request {
        width,
        height,
        rate_hz,
        format,
    };
    stream(device, req(640, 480, 30.0, FormatPreference::Auto), 30)?;
    stream(device, req(1280, 720, 30.0, FormatPreference::Yuyv), 10)?;
    // Reopened at once, a new stream (the stage's reopen after a fault).
    stream(device, req(640, 480, 25.0, FormatPreference::Auto), 5)?;

    match Camera::open(
        Path::new("/dev/video99"),
        &req(640, 480, 30.0, FormatPreference::Auto),
    ) {
        Err(DeviceError::Open { .. }) => {
            println!("vivid_check: /dev/video99: open error, as it should")
        }
        Err(e) => return Err(format!("/dev/video99: {e}")),
        Ok(_) => return Err("/dev/video99 opened".into()),
    }
    match Camera::open(device, &req(640, 480, 30.0, FormatPreference::Mjpeg)) {
        Err(e @ DeviceError::NoFormat { .. }) => println!("vivid_check: mjpeg: {e}"),
        Err(e) => return Err(format!("mjpeg: {e}")),
        Ok(c) => println!("vivid_check: mjpeg offered: {}", c.negotiated()),
    }
    Ok(())
}

fn main() -> ExitCode {
    let device = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "/dev/video0".into());
    match run(Path::new(&device)) {
        Ok(()) => {
            println!("vivid_check: PASS");
            ExitCode::SUCCESS
        }
        Err(e) => {
            println!("vivid_check: FAIL: {e}");
            ExitCode::FAILURE
        }
    }
}
