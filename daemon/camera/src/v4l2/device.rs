//! The device shell: a V4L2 capture device opened with the `v4l` crate,
//! its offers enumerated and the [`choose`]n mode set, frames streamed from
//! memory-mapped driver buffers and converted straight into the caller's
//! buffer. Every ioctl failure is a [`DeviceError`] naming the device and
//! the step; the caller closes the camera and opens it again.

use std::io;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::Duration;

use v4l::buffer::Type;
use v4l::capability::Flags as CapFlags;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Device, Format, FourCC, Fraction};

use super::{
    Encoding, FourCc, FrameError, Interval, IntervalOffer, MjpegDecoder, ModeOffer, Negotiated,
    NoUsableFormat, Request, SizeOffer, choose, yuyv_to_rgb8,
};

/// Driver buffers: four, as the v4l crate and most capture tools use; at
/// 30 fps that is 133 ms of frames the stage may fall behind by before the
/// driver drops (and the sequence shows it).
const BUFFERS: u32 = 4;

/// Why a device cannot be used (now).
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("{path}: cannot open: {source}")]
    Open { path: PathBuf, source: io::Error },
    #[error("{path}: {driver} ({card}) is not a streaming video capture device")]
    NotCapture {
        path: PathBuf,
        driver: String,
        card: String,
    },
    #[error("{path}: {what}: {source}")]
    Io {
        path: PathBuf,
        what: &'static str,
        source: io::Error,
    },
    #[error("{path}: {source}")]
    NoFormat {
        path: PathBuf,
        source: NoUsableFormat,
    },
    #[error("{path}: asked for {asked}, the driver set {got}, which the stage does not convert")]
    Unusable {
        path: PathBuf,
        asked: FourCc,
        got: FourCc,
    },
    #[error("{path}: the v4l crate failed on what the driver returned ({0})", path = .1.display())]
    Crate(String, PathBuf),
}

/// What the driver says it is (`VIDIOC_QUERYCAP`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    pub driver: String,
    pub card: String,
    pub bus: String,
}

/// One buffer's metadata, as the driver filled it in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferMeta {
    pub sequence: u32,
    pub flags: u32,
    pub sec: i64,
    pub usec: i64,
    pub bytesused: u32,
}

/// `V4L2_BUF_FLAG_ERROR`: the data may be corrupt.
const BUF_FLAG_ERROR: u32 = 0x0000_0040;

/// An open, configured capture device.
pub struct Camera {
    path: PathBuf,
    info: DeviceInfo,
    negotiated: Negotiated,
    encoding: Encoding,
    mjpeg: MjpegDecoder,
    // Before `device`: the buffers are unmapped and the stream stopped
    // before the file descriptor closes.
    stream: Option<Stream<'static>>,
    _device: Device,
}

/// A dequeued frame, still in the driver's buffer (given back at the next
/// [`Camera::capture`]).
pub struct Captured<'a> {
    pub bytes: &'a [u8],
    pub meta: BufferMeta,
    negotiated: Negotiated,
    encoding: Encoding,
    mjpeg: &'a mut MjpegDecoder,
}

impl Captured<'_> {
    /// Convert the frame to packed RGB8 into `out` (`negotiated.rgb8_len()`
    /// bytes: the bus loan).
    pub fn convert_into(self, out: &mut [u8]) -> Result<(), FrameError> {
        if self.meta.flags & BUF_FLAG_ERROR != 0 {
            return Err(FrameError::Flagged);
        }
        let n = self.negotiated;
        match self.encoding {
            Encoding::Yuyv => yuyv_to_rgb8(self.bytes, n.width, n.height, n.stride, out),
            Encoding::Mjpeg => self.mjpeg.decode(self.bytes, n.width, n.height, out),
        }
    }
}

fn crate_panic(path: &Path, p: Box<dyn std::any::Any + Send>) -> DeviceError {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into());
    DeviceError::Crate(msg, path.to_path_buf())
}

fn fourcc(f: FourCC) -> FourCc {
    FourCc(f.repr)
}

fn interval(f: Fraction) -> Interval {
    Interval {
        num: f.numerator,
        den: f.denominator,
    }
}

/// Everything the device offers in the formats the stage converts, each
/// stepwise size fitted to the asked one first (its intervals depend on the
/// exact size).
fn offers(dev: &Device, path: &Path, req: &Request) -> Result<Vec<ModeOffer>, DeviceError> {
    let io_err = |what, source| DeviceError::Io {
        path: path.to_path_buf(),
        what,
        source,
    };
    let mut out = Vec::new();
    let formats = dev
        .enum_formats()
        .map_err(|e| io_err("VIDIOC_ENUM_FMT", e))?;
    for f in formats {
        let code = fourcc(f.fourcc);
        if Encoding::of(code).is_none() {
            // Listed (for the error message) but not enumerated further.
            out.push(ModeOffer {
                fourcc: code,
                width: 0,
                height: 0,
                intervals: Vec::new(),
            });
            continue;
        }
        // A driver that does not enumerate sizes: the asked size, adjusted by S_FMT.
        let sizes = dev.enum_framesizes(f.fourcc).unwrap_or_default();
        let mut fitted: Vec<(u32, u32)> = sizes
            .into_iter()
            .map(|s| match s.size {
                FrameSizeEnum::Discrete(d) => SizeOffer::Discrete {
                    width: d.width,
                    height: d.height,
                },
                FrameSizeEnum::Stepwise(s) => SizeOffer::Stepwise {
                    min_width: s.min_width,
                    max_width: s.max_width,
                    step_width: s.step_width,
                    min_height: s.min_height,
                    max_height: s.max_height,
                    step_height: s.step_height,
                },
            })
            .map(|s| s.fit(req.width, req.height))
            .collect();
        if fitted.is_empty() {
            fitted.push((req.width, req.height));
        }
        fitted.dedup();
        for (width, height) in fitted {
            let intervals = dev
                .enum_frameintervals(f.fourcc, width, height)
                .unwrap_or_default()
                .into_iter()
                .map(|i| match i.interval {
                    FrameIntervalEnum::Discrete(d) => IntervalOffer::Discrete(interval(d)),
                    FrameIntervalEnum::Stepwise(s) => IntervalOffer::Stepwise {
                        min: interval(s.min),
                        max: interval(s.max),
                    },
                })
                .collect();
            out.push(ModeOffer {
                fourcc: code,
                width,
                height,
                intervals,
            });
        }
    }
    Ok(out)
}

/// Open `path`, choose and set a mode for `req`, and read back what the
/// driver set.
fn configure(
    path: &Path,
    req: &Request,
) -> Result<(Device, DeviceInfo, Negotiated, Encoding), DeviceError> {
    let dev = Device::with_path(path).map_err(|source| DeviceError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let io_err = |what, source| DeviceError::Io {
        path: path.to_path_buf(),
        what,
        source,
    };
    let caps = dev.query_caps().map_err(|e| io_err("VIDIOC_QUERYCAP", e))?;
    let info = DeviceInfo {
        driver: caps.driver.clone(),
        card: caps.card.clone(),
        bus: caps.bus.clone(),
    };
    if !caps
        .capabilities
        .contains(CapFlags::VIDEO_CAPTURE | CapFlags::STREAMING)
    {
        return Err(DeviceError::NotCapture {
            path: path.to_path_buf(),
            driver: info.driver,
            card: info.card,
        });
    }
    let choice =
        choose(&offers(&dev, path, req)?, req).map_err(|source| DeviceError::NoFormat {
            path: path.to_path_buf(),
            source,
        })?;
    // A fresh format (stride and size 0), not the current one with a new
    // size: drivers keep a stale bytesperline otherwise (vivid does).
    let set = Format::new(choice.width, choice.height, FourCC::new(&choice.fourcc.0));
    let got = dev
        .set_format(&set)
        .map_err(|e| io_err("VIDIOC_S_FMT", e))?;
    let got_code = fourcc(got.fourcc);
    let Some(encoding) = Encoding::of(got_code) else {
        return Err(DeviceError::Unusable {
            path: path.to_path_buf(),
            asked: choice.fourcc,
            got: got_code,
        });
    };
    let params = Parameters::new(Fraction::new(choice.interval.num, choice.interval.den));
    // Not every driver lets the rate be set (S_PARM may fail): what G_PARM
    // says is what it runs at.
    let params = dev
        .set_params(&params)
        .or_else(|_| dev.params())
        .map_err(|e| io_err("VIDIOC_G_PARM", e))?;
    let stride = if encoding == Encoding::Yuyv {
        got.stride.max(got.width * 2)
    } else {
        got.stride
    };
    let negotiated = Negotiated {
        fourcc: got_code,
        width: got.width,
        height: got.height,
        stride,
        size_image: got.size,
        interval: interval(params.interval),
    };
    if got.width == 0
        || got.height == 0
        || got.width > crate::MAX_SIDE
        || got.height > crate::MAX_SIDE
    {
        return Err(DeviceError::Io {
            path: path.to_path_buf(),
            what: "VIDIOC_S_FMT",
            source: io::Error::other(format!(
                "the driver set {}×{} pixels, outside 1..={} per side",
                got.width,
                got.height,
                crate::MAX_SIDE
            )),
        });
    }
    Ok((dev, info, negotiated, encoding))
}

/// The v4l crate panics on values it does not know (a new colourspace, a
/// field order): such a device is an error, not a crashed stage.
fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T, DeviceError>) -> Result<T, DeviceError> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|p| Err(crate_panic(path, p)))
}

/// What `path` would run at for `req`, without streaming (`teleopd check`).
pub fn probe(path: &Path, req: &Request) -> Result<(DeviceInfo, Negotiated), DeviceError> {
    guarded(path, || {
        configure(path, req).map(|(_, info, negotiated, _)| (info, negotiated))
    })
}

impl Camera {
    /// Open and configure `path` and map its buffers (streaming starts at
    /// the first [`Camera::capture`]).
    pub fn open(path: &Path, req: &Request) -> Result<Self, DeviceError> {
        guarded(path, || {
            let (device, info, negotiated, encoding) = configure(path, req)?;
            let stream =
                Stream::with_buffers(&device, Type::VideoCapture, BUFFERS).map_err(|source| {
                    DeviceError::Io {
                        path: path.to_path_buf(),
                        what: "VIDIOC_REQBUFS/mmap",
                        source,
                    }
                })?;
            Ok(Self {
                path: path.to_path_buf(),
                info,
                negotiated,
                encoding,
                mjpeg: MjpegDecoder::default(),
                stream: Some(stream),
                _device: device,
            })
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    pub fn negotiated(&self) -> Negotiated {
        self.negotiated
    }

    /// The next frame, waiting at most `timeout` (`Ok(None)`: none came).
    pub fn capture(&mut self, timeout: Duration) -> Result<Option<Captured<'_>>, DeviceError> {
        let Camera {
            path,
            negotiated,
            encoding,
            mjpeg,
            stream,
            ..
        } = self;
        let stream = stream.as_mut().expect("a stream until dropped");
        // poll(2) in milliseconds; 0 would not wait at all.
        stream.set_timeout(timeout.max(Duration::from_millis(1)));
        match stream.next() {
            Ok((bytes, meta)) => {
                let used = (meta.bytesused as usize).min(bytes.len());
                Ok(Some(Captured {
                    bytes: &bytes[..used],
                    meta: BufferMeta {
                        sequence: meta.sequence,
                        flags: meta.flags.bits(),
                        sec: meta.timestamp.sec,
                        usec: meta.timestamp.usec,
                        bytesused: meta.bytesused,
                    },
                    negotiated: *negotiated,
                    encoding: *encoding,
                    mjpeg,
                }))
            }
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(None),
            Err(source) => Err(DeviceError::Io {
                path: path.clone(),
                what: "capturing (VIDIOC_QBUF/DQBUF)",
                source,
            }),
        }
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        if let Some(mut stream) = self.stream.take() {
            // The v4l stream panics in its drop when VIDIOC_STREAMOFF fails
            // with anything but ENODEV; stop it here first, and on such a
            // failure leak its mappings (the kernel frees them with the
            // process) rather than crash the stage.
            match stream.stop() {
                Ok(()) => drop(stream),
                Err(e) if e.raw_os_error() == Some(19) => drop(stream),
                Err(e) => {
                    tracing_free_warn(&self.path, &e);
                    std::mem::forget(stream);
                }
            }
        }
    }
}

fn tracing_free_warn(path: &Path, e: &io::Error) {
    eprintln!(
        "{}: VIDIOC_STREAMOFF failed ({e}); its buffers stay mapped",
        path.display()
    );
}
