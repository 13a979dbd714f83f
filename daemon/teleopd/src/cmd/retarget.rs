//! `teleopd retarget`: landmark JSON Lines in, joint JSON Lines out.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use glam::DVec3;
use indicatif::{ProgressBar, ProgressStyle};
use teleopd_filters::TimeBreak;
use teleopd_hand_spec::HandSpec;
use teleopd_input_file::{BoundedLines, limit};
use teleopd_landmarks::{CanonicalizeOptions, LandmarkFrame};
use teleopd_retarget::{HandPipeline, LinearModel, Mode, RetargetConfig};

use crate::hand_specs;

#[derive(Debug, Args)]
pub struct RetargetArgs {
    /// Hand spec name (shadow_right, inspire_left, ...) or path to a spec file.
    #[arg(long)]
    pub hand: String,
    /// vector | dexpilot | position | linear.
    #[arg(long, default_value = "vector", value_parser = parse_mode)]
    pub mode: Mode,
    /// Landmark JSON Lines ("-" for standard input).
    #[arg(long)]
    pub input: PathBuf,
    /// Joint JSON Lines ("-" for standard output).
    #[arg(long)]
    pub output: PathBuf,
    /// Free the joints the spec locks by default (the Shadow wrist WRJ1/WRJ2).
    #[arg(long)]
    pub free_wrist: bool,
    /// Skip the filter stages (clamp, synergies, low-pass, rate limit).
    #[arg(long)]
    pub no_filter: bool,
    /// Count and skip bad lines instead of stopping at the first.
    #[arg(long)]
    pub skip_bad: bool,
    /// The landmarks are a mirror image (e.g. MediaPipe on a mirrored selfie view).
    #[arg(long)]
    pub mirror: bool,
    /// Estimate the wrist frame from the palm even when the tracker gives orientations.
    #[arg(long)]
    pub palm_frame: bool,
    /// Calibrated model for `--mode linear` (from `teleopd calibrate`).
    #[arg(long)]
    pub linear_model: Option<PathBuf>,
    /// Override the spec's smoothness weight β.
    #[arg(long)]
    pub smoothness: Option<f64>,
    /// Fail (exit 1) when the filter held more than this many frames.
    #[arg(long, default_value_t = 5)]
    pub max_held: usize,
}

pub fn parse_mode(s: &str) -> Result<Mode, String> {
    Mode::parse(s).ok_or_else(|| format!("unknown mode {s:?} (vector, dexpilot, position, linear)"))
}

/// Lines of a JSON Lines file (a regular file, a FIFO or standard input;
/// each line bounded), with a progress bar on a terminal.
pub struct LandmarkLines {
    lines: BoundedLines<Box<dyn BufRead>>,
    progress: ProgressBar,
    frames: u64,
    started: Instant,
}

impl LandmarkLines {
    pub fn open(path: &Path) -> Result<Self> {
        let (reader, len): (Box<dyn BufRead>, u64) = if path.as_os_str() == "-" {
            (Box::new(BufReader::new(std::io::stdin())), 0)
        } else {
            let f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
            let meta = f
                .metadata()
                .with_context(|| format!("reading {}", path.display()))?;
            use std::os::unix::fs::FileTypeExt;
            if !(meta.is_file() || meta.file_type().is_fifo()) {
                bail!(
                    "{}: not a regular file or a pipe; give a landmark JSON Lines file",
                    path.display()
                );
            }
            (Box::new(BufReader::new(f)), meta.len())
        };
        let progress = if std::io::stderr().is_terminal() && len > 256 * 1024 {
            let p = ProgressBar::new(len);
            p.set_style(
                ProgressStyle::with_template("{bar:40} {percent:>3}% {msg} eta {eta}")
                    .expect("valid template"),
            );
            p
        } else {
            ProgressBar::hidden()
        };
        Ok(Self {
            lines: BoundedLines::new(reader, path, limit::LANDMARK_LINE, "landmark file"),
            progress,
            frames: 0,
            started: Instant::now(),
        })
    }

    /// The next non-empty line and its 1-based number, or None at the end.
    pub fn next_line(&mut self) -> Result<Option<(usize, &str)>> {
        loop {
            let Some((no, text, bytes)) = self.lines.next_line()? else {
                self.progress.finish_and_clear();
                return Ok(None);
            };
            self.progress.inc(bytes as u64);
            if !text.trim().is_empty() {
                self.frames += 1;
                if self.frames.is_multiple_of(64) {
                    let fps = self.frames as f64 / self.started.elapsed().as_secs_f64();
                    self.progress
                        .set_message(format!("{} frames, {fps:.0} frames/s", self.frames));
                }
                // Re-borrow: the line lives in the reader's buffer.
                return Ok(Some((no, self.lines.last_line())));
            }
        }
    }
}

/// Parse and canonicalise one line for `spec`.
pub fn read_hand(
    line: &str,
    spec: &HandSpec,
    opts: &CanonicalizeOptions,
) -> Result<(f64, [DVec3; 21])> {
    let frame = LandmarkFrame::from_json_line(line)?;
    if frame.side != spec.side {
        bail!(
            "a {} hand cannot drive `{}` (a {} hand)",
            frame.side,
            spec.name,
            spec.side.as_str()
        );
    }
    let hand = frame.canonicalize(opts)?;
    Ok((frame.t, hand.points))
}

/// `path` for writing, buffered; `-` is standard output.
pub(crate) fn open_output(path: &Path) -> Result<Box<dyn Write>> {
    Ok(if path.as_os_str() == "-" {
        Box::new(BufWriter::new(std::io::stdout()))
    } else {
        Box::new(BufWriter::new(
            File::create(path).with_context(|| format!("creating {}", path.display()))?,
        ))
    })
}

fn push_joints(out: &mut String, names: &[String], q: &[f64]) {
    out.push('{');
    for (i, (n, v)) in names.iter().zip(q).enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_key(out, n);
        push_number(out, *v, None);
    }
    out.push('}');
}

/// `"name":`, escaped. Spec names are identifiers (the spec builder refuses
/// others), so this only matters for a spec built in code: the line stays
/// JSON whatever the name.
fn push_key(out: &mut String, name: &str) {
    if name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        let _ = write!(out, "\"{name}\":");
    } else {
        let _ = write!(out, "{}:", serde_json::Value::from(name));
    }
}

/// `v` (with `decimals` when given), or `null`: JSON has no NaN or infinity.
fn push_number(out: &mut String, v: f64, decimals: Option<usize>) {
    match decimals {
        _ if !v.is_finite() => out.push_str("null"),
        Some(d) => {
            let _ = write!(out, "{v:.d$}");
        }
        None => {
            let _ = write!(out, "{v}");
        }
    }
}

pub fn run(args: RetargetArgs) -> Result<()> {
    let spec = hand_specs::load(&args.hand)?;
    let linear = match (&args.linear_model, args.mode) {
        (Some(p), _) => Some(LinearModel::load(p)?),
        (None, Mode::Linear) => {
            bail!("--mode linear needs --linear-model FILE (make one with `teleopd calibrate`)")
        }
        (None, _) => None,
    };
    let mut config = RetargetConfig::new(args.mode);
    config.free_locked = args.free_wrist;
    config.smoothness = args.smoothness;
    let mut pipeline = HandPipeline::new(&spec, config, linear, !args.no_filter)
        .with_context(|| format!("setting up `{}`", spec.name))?;
    let names: Vec<String> = spec.dofs.iter().map(|d| d.name.clone()).collect();
    let opts = CanonicalizeOptions {
        mirror: args.mirror,
        prefer_tracker_orientation: !args.palm_frame,
    };
    let mut lines = LandmarkLines::open(&args.input)?;
    let mut out = open_output(&args.output)?;
    let mut text = String::with_capacity(2048);
    let (mut frames, mut bad, mut held) = (0usize, 0usize, 0usize);
    let mut breaks = TimeBreaks::default();
    let mut solve_us: Vec<f64> = Vec::new();
    let mut residuals: Vec<f64> = Vec::new();
    while let Some((line_no, line)) = lines.next_line()? {
        let (t, points) = match read_hand(line, &spec, &opts) {
            Ok(v) => v,
            Err(e) if args.skip_bad => {
                bad += 1;
                eprintln!("{}:{line_no}: skipped: {e:#}", args.input.display());
                continue;
            }
            Err(e) => return Err(e.context(format!("{}:{line_no}", args.input.display()))),
        };
        let start = Instant::now();
        let frame = pipeline
            .process(&points, t)
            .with_context(|| format!("{}:{line_no}", args.input.display()))?;
        let us = start.elapsed().as_secs_f64() * 1e6;
        if frame.outcome.is_rejected() {
            held += 1;
        }
        if let Some(b) = frame.time_break {
            breaks.note(b, line_no);
        }
        text.clear();
        text.push_str("{\"t\":");
        push_number(&mut text, t, None);
        text.push_str(",\"joints\":");
        push_joints(&mut text, &names, frame.command);
        text.push_str(",\"joints_raw\":");
        push_joints(&mut text, &names, frame.raw);
        if !spec.actuators.is_empty() {
            text.push_str(",\"registers\":{");
            for (i, a) in spec.actuators.iter().enumerate() {
                if i > 0 {
                    text.push(',');
                }
                push_key(&mut text, &a.name);
                let _ = write!(text, "{}", a.register(frame.command[a.dof]));
            }
            text.push('}');
        }
        let _ = write!(text, ",\"solve_us\":{us:.1},\"residual_mm\":");
        push_number(&mut text, frame.residual_mm, Some(4));
        let _ = write!(text, ",\"iterations\":{}", frame.iterations);
        if let teleopd_filters::StepOutcome::Rejected(reason) = frame.outcome {
            let _ = write!(text, ",\"held\":\"{reason}\"");
        }
        if let Some(b) = frame.time_break {
            let _ = write!(text, ",\"resumed\":\"{b}\"");
        }
        text.push_str("}\n");
        out.write_all(text.as_bytes()).context("writing output")?;
        solve_us.push(us);
        residuals.push(frame.residual_mm);
        frames += 1;
    }
    out.flush().context("writing output")?;
    if frames == 0 {
        bail!(
            "{}: no frames ({})",
            args.input.display(),
            if bad > 0 {
                format!("{bad} bad lines skipped")
            } else {
                "the file is empty".into()
            }
        );
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    eprintln!(
        "{frames} frames ({bad} bad lines skipped, {held} held by the filter, {} resumed after a break in time); \
         solve median {:.1} µs; residual median {:.2} mm",
        breaks.count,
        med(&mut solve_us),
        med(&mut residuals)
    );
    breaks.report(frames)?;
    if held > args.max_held {
        bail!(
            "the filter held {held} frames (more than --max-held {}): their inputs were rejected \
             (see the \"held\" field of those output lines)",
            args.max_held
        );
    }
    Ok(())
}

/// Breaks in the input's time: after each the filter resumed from its last
/// command under the rate limits, so the output is safe but lags the input.
#[derive(Default)]
struct TimeBreaks {
    count: usize,
    gaps: usize,
    first: Vec<(usize, TimeBreak)>,
}

impl TimeBreaks {
    fn note(&mut self, b: TimeBreak, line_no: usize) {
        self.count += 1;
        self.gaps += usize::from(matches!(b, TimeBreak::Gap(_)));
        if self.first.len() < 3 {
            self.first.push((line_no, b));
        }
    }

    /// Tell about the breaks; most steps breaking means the time is not
    /// seconds (e.g. milliseconds), and the output would crawl: an error.
    fn report(&self, frames: usize) -> Result<()> {
        for (line, b) in &self.first {
            eprintln!("line {line}: {b}: the filter resumed from the last command");
        }
        if self.count > 3 {
            eprintln!("... {} more breaks in time", self.count - 3);
        }
        if frames >= 10 && self.count * 2 > frames {
            bail!(
                "{} of {frames} frames broke the time base ({} gaps): is `t` in seconds? \
                 (milliseconds or microseconds make every step a gap)",
                self.count,
                self.gaps
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_lines_stay_json_whatever_the_names_and_numbers() {
        let mut out = String::new();
        let names = ["RFJ4".to_string(), "a\"b\\c\u{0}".to_string()];
        push_joints(&mut out, &names, &[0.25, f64::NAN]);
        out.push(',');
        push_number(&mut out, f64::INFINITY, Some(4));
        let v: serde_json::Value = serde_json::from_str(&format!("[{out}]")).expect("JSON");
        assert_eq!(v[0]["RFJ4"], 0.25);
        assert!(v[0]["a\"b\\c\u{0}"].is_null());
        assert!(v[1].is_null());
        // Finite numbers are written as before (the format is unchanged).
        let mut out = String::new();
        push_number(&mut out, 1.23456789, Some(4));
        push_number(&mut out, -0.5, None);
        assert_eq!(out, "1.2346-0.5");
    }
}
