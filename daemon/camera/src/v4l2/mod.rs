//! V4L2 cameras (`kind = "v4l2"`): the functional core here, the device
//! shell in [`device`].
//!
//! Pure and tested without a device: which of the formats, sizes and frame
//! intervals a driver offers is chosen for a config ([`choose`]), YUYV
//! (BT.601, limited range) and MJPEG frames to packed RGB8 in the caller's
//! buffer ([`yuyv_to_rgb8`], [`MjpegDecoder`]), the driver's buffer
//! timestamp to the project's time base ([`capture_time_ns`]) and its
//! 32-bit sequence to a frame index with the frames the driver dropped
//! ([`SequenceTracker`]).

use std::fmt;

pub mod device;

/// A V4L2 pixel format code (`v4l2_fourcc`: four ASCII bytes, little-endian).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    pub const YUYV: FourCc = FourCc(*b"YUYV");
    pub const MJPG: FourCc = FourCc(*b"MJPG");
    /// Some UVC cameras name their MJPEG stream `JPEG`; the bytes are the same.
    pub const JPEG: FourCc = FourCc(*b"JPEG");
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for &b in &self.0 {
            let c = if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            };
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

/// The encodings the stage converts to RGB8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Yuyv,
    Mjpeg,
}

impl Encoding {
    pub fn of(code: FourCc) -> Option<Self> {
        match code {
            FourCc::YUYV => Some(Encoding::Yuyv),
            FourCc::MJPG | FourCc::JPEG => Some(Encoding::Mjpeg),
            _ => None,
        }
    }
}

/// `format` in the config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FormatPreference {
    /// Whichever reaches the asked size and rate; YUYV on a tie (no JPEG
    /// decode, no compression artefacts).
    #[default]
    Auto,
    Mjpeg,
    Yuyv,
}

impl FormatPreference {
    fn allows(self, e: Encoding) -> bool {
        match self {
            FormatPreference::Auto => true,
            FormatPreference::Mjpeg => e == Encoding::Mjpeg,
            FormatPreference::Yuyv => e == Encoding::Yuyv,
        }
    }
}

/// What the config asks of a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    pub width: u32,
    pub height: u32,
    pub rate_hz: f64,
    pub format: FormatPreference,
}

/// 640×480 at 30 fps: every UVC webcam offers it in YUYV (147 Mbit/s, within
/// USB 2.0), and the hand models see a 192×192 image and a 224×224 crop,
/// so more pixels buy little for landmarks.
pub const DEFAULT_SIZE: (u32, u32) = (640, 480);
pub const DEFAULT_RATE_HZ: f64 = 30.0;

/// A frame interval: seconds per frame as a fraction (V4L2's `v4l2_fract`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interval {
    pub num: u32,
    pub den: u32,
}

impl Interval {
    /// Frames per second (0 for a degenerate fraction).
    pub fn fps(self) -> f64 {
        if self.num == 0 {
            0.0
        } else {
            f64::from(self.den) / f64::from(self.num)
        }
    }

    /// The interval of `rate_hz` frames per second, to a millihertz
    /// (29.97 → 100/2997), reduced.
    pub fn of_rate(rate_hz: f64) -> Self {
        let den = (rate_hz * 1000.0).round().clamp(1.0, u32::MAX as f64) as u32;
        reduced(1000, den)
    }

    /// Nanoseconds per frame (0 for a degenerate fraction).
    pub fn ns(self) -> u64 {
        if self.den == 0 {
            0
        } else {
            (u64::from(self.num) * 1_000_000_000) / u64::from(self.den)
        }
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{} s ({:.2} fps)", self.num, self.den, self.fps())
    }
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 { a } else { gcd(b, a % b) }
}

fn reduced(num: u32, den: u32) -> Interval {
    let g = gcd(num, den).max(1);
    Interval {
        num: num / g,
        den: den / g,
    }
}

/// Frame sizes a driver offers for one format (`VIDIOC_ENUM_FRAMESIZES`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SizeOffer {
    Discrete {
        width: u32,
        height: u32,
    },
    /// `CONTINUOUS` is stepwise with steps of 1.
    Stepwise {
        min_width: u32,
        max_width: u32,
        step_width: u32,
        min_height: u32,
        max_height: u32,
        step_height: u32,
    },
}

fn fit_axis(target: u32, min: u32, max: u32, step: u32) -> u32 {
    let step = step.max(1);
    let t = target.clamp(min, max.max(min));
    let k = (t - min + step / 2) / step;
    (min + k * step).min(max.max(min))
}

impl SizeOffer {
    /// The offered size nearest `(width, height)`.
    pub fn fit(self, width: u32, height: u32) -> (u32, u32) {
        match self {
            SizeOffer::Discrete { width, height } => (width, height),
            SizeOffer::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => (
                fit_axis(width, min_width, max_width, step_width),
                fit_axis(height, min_height, max_height, step_height),
            ),
        }
    }
}

/// Frame intervals a driver offers for one format and size
/// (`VIDIOC_ENUM_FRAMEINTERVALS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalOffer {
    Discrete(Interval),
    /// Any interval from `min` to `max` (the shortest interval is the fastest rate).
    Stepwise {
        min: Interval,
        max: Interval,
    },
}

/// One format at one size, with the intervals it offers there (empty: the
/// driver does not enumerate them; the asked rate is set and read back).
#[derive(Debug, Clone, PartialEq)]
pub struct ModeOffer {
    pub fourcc: FourCc,
    pub width: u32,
    pub height: u32,
    pub intervals: Vec<IntervalOffer>,
}

/// What [`choose`] picked: to be set with `VIDIOC_S_FMT` and `VIDIOC_S_PARM`
/// (the driver may still adjust it; what it set is what is reported).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Choice {
    pub fourcc: FourCc,
    pub encoding: Encoding,
    pub width: u32,
    pub height: u32,
    pub interval: Interval,
}

/// No offered mode can be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "offers no {wanted} format (it offers: {}); the stage converts YUYV and MJPEG",
    offered_list(.offered)
)]
pub struct NoUsableFormat {
    pub wanted: &'static str,
    pub offered: Vec<FourCc>,
}

fn offered_list(v: &[FourCc]) -> String {
    if v.is_empty() {
        return "nothing".into();
    }
    v.iter()
        .map(|f| f.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The offered interval whose rate is nearest `rate_hz` (on a tie, the faster).
fn best_interval(offers: &[IntervalOffer], rate_hz: f64) -> Interval {
    let wanted = Interval::of_rate(rate_hz);
    let mut best: Option<(f64, Interval)> = None;
    for o in offers {
        let candidate = match *o {
            IntervalOffer::Discrete(i) => i,
            IntervalOffer::Stepwise { min, max } => {
                let (fast, slow) = (min.fps(), max.fps());
                let r = rate_hz.clamp(slow.min(fast), fast.max(slow));
                if r >= fast {
                    min
                } else if r <= slow {
                    max
                } else {
                    wanted
                }
            }
        };
        if candidate.num == 0 || candidate.den == 0 {
            continue;
        }
        let miss = (candidate.fps() - rate_hz).abs();
        let better = match best {
            None => true,
            Some((m, b)) => miss < m - 1e-9 || (miss <= m + 1e-9 && candidate.fps() > b.fps()),
        };
        if better {
            best = Some((miss, candidate));
        }
    }
    best.map_or(wanted, |(_, i)| i)
}

/// Choose a format, size and interval for `req` among `offers`, in this
/// order: the size nearest the asked one (|Δwidth| + |Δheight|), then the
/// rate nearest the asked one, then YUYV before MJPEG. Size first: the
/// config's size is what the hand models were set up for; a camera that
/// cannot reach the rate at that size still runs, at the rate it reports.
pub fn choose(offers: &[ModeOffer], req: &Request) -> Result<Choice, NoUsableFormat> {
    let mut best: Option<((u64, u64, u8), Choice)> = None;
    for o in offers {
        let Some(encoding) = Encoding::of(o.fourcc) else {
            continue;
        };
        if !req.format.allows(encoding) {
            continue;
        }
        let interval = best_interval(&o.intervals, req.rate_hz);
        let size_miss =
            u64::from(o.width.abs_diff(req.width)) + u64::from(o.height.abs_diff(req.height));
        // Enumerated rates: how far from the asked one, in millihertz. None
        // enumerated: unknown until set, ranked after any that match.
        let rate_miss = if o.intervals.is_empty() {
            u64::MAX / 2
        } else {
            ((interval.fps() - req.rate_hz).abs() * 1000.0).round() as u64
        };
        let rank = match encoding {
            Encoding::Yuyv => 0,
            Encoding::Mjpeg => 1,
        };
        let key = (size_miss, rate_miss, rank);
        let choice = Choice {
            fourcc: o.fourcc,
            encoding,
            width: o.width,
            height: o.height,
            interval,
        };
        if best.as_ref().is_none_or(|(k, _)| key < *k) {
            best = Some((key, choice));
        }
    }
    best.map(|(_, c)| c).ok_or_else(|| {
        let mut offered: Vec<FourCc> = Vec::new();
        for o in offers {
            if !offered.contains(&o.fourcc) {
                offered.push(o.fourcc);
            }
        }
        NoUsableFormat {
            wanted: match req.format {
                FormatPreference::Auto => "YUYV or MJPEG",
                FormatPreference::Mjpeg => "MJPEG",
                FormatPreference::Yuyv => "YUYV",
            },
            offered,
        }
    })
}

/// What the driver set (`VIDIOC_G_FMT`, `VIDIOC_G_PARM` after setting):
/// reported in the log and by `teleopd check`, and what frames are read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Negotiated {
    pub fourcc: FourCc,
    pub width: u32,
    pub height: u32,
    /// Bytes per row of a YUYV frame (0 or unused for MJPEG).
    pub stride: u32,
    /// The largest buffer a frame takes (`sizeimage`).
    pub size_image: u32,
    pub interval: Interval,
}

impl Negotiated {
    /// Packed RGB8 bytes of one converted frame.
    pub fn rgb8_len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

impl fmt::Display for Negotiated {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}×{} stride {} ({} bytes a frame), interval {}",
            self.fourcc, self.width, self.height, self.stride, self.size_image, self.interval
        )
    }
}

/// Why a captured frame could not be converted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("the driver flagged the buffer as corrupt (V4L2_BUF_FLAG_ERROR)")]
    Flagged,
    #[error("YUYV frame of {got} bytes, {want} needed for {width}×{height} at stride {stride}")]
    ShortYuyv {
        got: usize,
        want: usize,
        width: u32,
        height: u32,
        stride: u32,
    },
    #[error(
        "YUYV needs an even width and a stride of at least 2 × width ({width}, stride {stride})"
    )]
    BadYuyvLayout { width: u32, stride: u32 },
    #[error("corrupt MJPEG frame: {0}")]
    CorruptJpeg(String),
    #[error("MJPEG frame is {got_width}×{got_height}, the stream was set to {width}×{height}")]
    JpegSize {
        got_width: u32,
        got_height: u32,
        width: u32,
        height: u32,
    },
}

fn clip(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// One YUV sample (BT.601, limited range: Y in 16..=235, Cb/Cr in
/// 16..=240 centred at 128) to RGB8. Fixed point at 8 bits; the
/// coefficients are BT.601's (1.164, 1.596, 0.392, 0.813, 2.017) × 256.
#[inline]
pub fn bt601_limited_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = 298 * (i32::from(y) - 16);
    let d = i32::from(u) - 128;
    let e = i32::from(v) - 128;
    [
        clip((c + 409 * e + 128) >> 8),
        clip((c - 100 * d - 208 * e + 128) >> 8),
        clip((c + 516 * d + 128) >> 8),
    ]
}

/// Convert a YUYV (YUY2: `Y0 U Y1 V` per two pixels) frame of `width` ×
/// `height` with `stride` bytes per row into `out`, packed RGB8
/// (`width × height × 3` bytes). BT.601 limited range: the encoding and
/// quantization V4L2 defines as the default for YUYV in the sRGB and
/// SMPTE 170M colourspaces UVC webcams and vivid report.
pub fn yuyv_to_rgb8(
    src: &[u8],
    width: u32,
    height: u32,
    stride: u32,
    out: &mut [u8],
) -> Result<(), FrameError> {
    if !width.is_multiple_of(2) || stride < width * 2 {
        return Err(FrameError::BadYuyvLayout { width, stride });
    }
    let (w, h, s) = (width as usize, height as usize, stride as usize);
    let want = if h == 0 { 0 } else { s * (h - 1) + w * 2 };
    if src.len() < want {
        return Err(FrameError::ShortYuyv {
            got: src.len(),
            want,
            width,
            height,
            stride,
        });
    }
    assert_eq!(out.len(), w * h * 3, "an RGB8 buffer of the frame's size");
    for (row, dst) in out.chunks_exact_mut(w * 3).enumerate() {
        let line = &src[row * s..row * s + w * 2];
        for (quad, px) in line.chunks_exact(4).zip(dst.chunks_exact_mut(6)) {
            let (y0, u, y1, v) = (quad[0], quad[1], quad[2], quad[3]);
            px[..3].copy_from_slice(&bt601_limited_rgb(y0, u, v));
            px[3..].copy_from_slice(&bt601_limited_rgb(y1, u, v));
        }
    }
    Ok(())
}

/// MJPEG frames to RGB8 (zune-jpeg, strict: a frame it cannot decode in
/// full is an error, not a half-grey picture). Many UVC cameras send MJPEG
/// without Huffman tables (the "AVI1" convention: the decoder uses the
/// standard tables of JPEG Annex K.3); a frame without a DHT segment is
/// decoded with an `AVI1` APP0 marker put after its SOI, which makes
/// zune-jpeg fill in exactly those tables. The copy it takes is kept, so
/// only the first such frame allocates.
#[derive(Debug, Default)]
pub struct MjpegDecoder {
    patched: Vec<u8>,
}

/// The APP0 segment that tells a decoder "MJPEG: standard Huffman tables".
const AVI1_APP0: [u8; 9] = [0xFF, 0xE0, 0x00, 0x07, b'A', b'V', b'I', b'1', 0x00];

/// Whether the JPEG in `bytes` has a DHT segment before its first scan
/// (walks the marker segments' lengths; `None` if they do not parse).
pub fn has_huffman_tables(bytes: &[u8]) -> Option<bool> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let mut i = 2;
    loop {
        // Markers may be padded with 0xFF fill bytes.
        while bytes.get(i) == Some(&0xFF) && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        if bytes.get(i) != Some(&0xFF) {
            return None;
        }
        let marker = *bytes.get(i + 1)?;
        match marker {
            0xC4 => return Some(true),
            0xDA | 0xD9 => return Some(false),
            0x01 | 0xD0..=0xD7 => i += 2,
            _ => {
                let len = u16::from_be_bytes([*bytes.get(i + 2)?, *bytes.get(i + 3)?]) as usize;
                if len < 2 {
                    return None;
                }
                i += 2 + len;
            }
        }
    }
}

impl MjpegDecoder {
    /// Decode `bytes` into `out` (`width × height × 3`), which must be the
    /// size the stream was set to.
    pub fn decode(
        &mut self,
        bytes: &[u8],
        width: u32,
        height: u32,
        out: &mut [u8],
    ) -> Result<(), FrameError> {
        let corrupt = |e: &dyn fmt::Display| FrameError::CorruptJpeg(e.to_string());
        let input: &[u8] = match has_huffman_tables(bytes) {
            None => return Err(corrupt(&"no JPEG marker structure")),
            Some(true) => bytes,
            Some(false) => {
                self.patched.clear();
                self.patched.extend_from_slice(&bytes[..2]);
                self.patched.extend_from_slice(&AVI1_APP0);
                self.patched.extend_from_slice(&bytes[2..]);
                &self.patched
            }
        };
        let options = zune_jpeg::zune_core::options::DecoderOptions::default()
            .set_strict_mode(true)
            .set_max_width(crate::MAX_SIDE as usize)
            .set_max_height(crate::MAX_SIDE as usize)
            .jpeg_set_out_colorspace(zune_jpeg::zune_core::colorspace::ColorSpace::RGB);
        let mut d = zune_jpeg::JpegDecoder::new_with_options(input, options);
        d.decode_headers().map_err(|e| corrupt(&e))?;
        let (got_width, got_height) = d
            .dimensions()
            .map(|(w, h)| (w as u32, h as u32))
            .ok_or_else(|| corrupt(&"no frame header"))?;
        if (got_width, got_height) != (width, height) {
            return Err(FrameError::JpegSize {
                got_width,
                got_height,
                width,
                height,
            });
        }
        if d.output_buffer_size() != Some(out.len()) {
            return Err(corrupt(&"not decodable to RGB"));
        }
        d.decode_into(out).map_err(|e| corrupt(&e))
    }
}

/// No frame for this long and a camera is stalled (the stage reopens it):
/// `stall_ms` from the config, else 1 s or 10 frame intervals, whichever
/// is longer. A second is 30 missed frames at 30 fps — far beyond a USB
/// hiccup — yet short enough that a hand is parked by the input-loss path
/// only once; 10 intervals keeps a 5 fps low-light camera from counting as
/// stalled.
pub fn stall_after_ms(configured_ms: Option<u64>, interval: Interval) -> u64 {
    configured_ms.unwrap_or_else(|| (interval.ns() / 1_000_000 * 10).max(1000))
}

/// `V4L2_BUF_FLAG_TIMESTAMP_MASK` and the monotonic type in it.
pub const TIMESTAMP_MASK: u32 = 0x0000_e000;
pub const TIMESTAMP_MONOTONIC: u32 = 0x0000_2000;

/// The capture time of a buffer in the project's time base (CLOCK_MONOTONIC
/// ns, `Header::capture_time_ns`). V4L2 stamps buffers with
/// CLOCK_MONOTONIC (`ktime_get_ns`, as a `timeval`) when its flags say
/// `TIMESTAMP_MONOTONIC` (every capture driver since Linux 3.10; UVC takes
/// it at the first USB packet of the frame) — the same clock, so this is
/// `sec × 10⁹ + µs × 10³`. A stamp a little after `now_ns` (the time the
/// buffer was dequeued) is `now_ns`: drivers that stamp the end of the
/// frame's exposure ahead of time (vivid stamps start + one frame period)
/// must not put capture after publication. Any other stamp (unknown or
/// copied: not a clock we can place), a zero stamp, or one more than
/// [`MAX_AHEAD_NS`] ahead gives `None`: the caller uses `now_ns`.
pub fn capture_time_ns(flags: u32, sec: i64, usec: i64, now_ns: u64) -> Option<u64> {
    if flags & TIMESTAMP_MASK != TIMESTAMP_MONOTONIC || sec < 0 || !(0..1_000_000).contains(&usec) {
        return None;
    }
    let ns = (sec as u64)
        .checked_mul(1_000_000_000)?
        .checked_add(usec as u64 * 1000)?;
    (ns > 0 && ns <= now_ns.saturating_add(MAX_AHEAD_NS)).then_some(ns.min(now_ns))
}

/// The furthest ahead of its dequeue a driver's stamp is taken (clamped):
/// a frame period at the slowest rate a camera runs (1 fps).
pub const MAX_AHEAD_NS: u64 = 1_000_000_000;

/// The driver's 32-bit frame sequence as a 64-bit frame index that keeps
/// counting over the wrap, and the frames the driver dropped between two
/// buffers (a jump in the sequence: the stage was slower than the camera).
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    last: Option<u32>,
    seen: bool,
    index: u64,
}

impl SequenceTracker {
    /// A new stream (after opening the device): the next buffer starts it.
    pub fn restart(&mut self) {
        self.last = None;
    }

    /// The buffer with driver sequence `seq`: its frame index (counting on
    /// across reopens) and how many frames were missed before it.
    pub fn next(&mut self, seq: u32) -> (u64, u64) {
        let missed = match self.last {
            None => 0,
            Some(last) => u64::from(seq.wrapping_sub(last).wrapping_sub(1)),
        };
        // A sequence that goes back (a driver that restarted it) is not
        // four billion lost frames.
        let missed = if missed >= 1 << 31 { 0 } else { missed };
        if self.seen {
            self.index += 1 + missed;
        }
        self.seen = true;
        self.last = Some(seq);
        (self.index, missed)
    }
}

#[cfg(test)]
mod tests;
