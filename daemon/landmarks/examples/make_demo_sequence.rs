//! Write the demo landmark recording to stdout as JSON Lines:
//! ~10 s at 30 Hz of a right hand cycling through the gesture library,
//! MediaPipe world format, sensor-like noise and a few dropped frames.
//!
//! ```sh
//! cargo run -p teleopd-landmarks --example make_demo_sequence > tests/data/demo_landmarks.jsonl
//! ```
//! Optional arguments: `[seed] [format] [seconds]`, e.g. `7 openxr26 5`.

use std::io::{self, BufWriter, Write};

use teleopd_landmarks::LandmarkFormat;
use teleopd_landmarks::Side;
use teleopd_landmarks::synthetic::{GestureSequence, SequenceOptions};

/// Seed of the committed demo file; change it and the file changes.
const DEMO_SEED: u64 = 7;
const DEMO_SECONDS: f64 = 10.0;
/// 6 decimals = 1 µm: far below sensor noise, keeps the file small.
const DECIMALS: i32 = 6;

fn main() -> io::Result<()> {
    let mut args = std::env::args().skip(1);
    let seed = match args.next() {
        Some(s) => s.parse().map_err(|e| invalid(format!("seed: {e}")))?,
        None => DEMO_SEED,
    };
    let format = match args.next() {
        Some(s) => s
            .parse::<LandmarkFormat>()
            .map_err(|e| invalid(e.to_string()))?,
        None => LandmarkFormat::MediapipeWorld,
    };
    let seconds: f64 = match args.next() {
        Some(s) => s.parse().map_err(|e| invalid(format!("seconds: {e}")))?,
        None => DEMO_SECONDS,
    };

    let options = SequenceOptions::sensor_like(seed, Side::Right);
    let sequence = GestureSequence::demo(options);
    let count = (seconds * options.rate_hz).round() as u64;

    let mut out = BufWriter::new(io::stdout().lock());
    for frame in sequence.frames(count, format) {
        writeln!(
            out,
            "{}",
            frame.to_landmark_frame().rounded(DECIMALS).to_json_line()
        )?;
    }
    out.flush()
}

fn invalid(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, message)
}
