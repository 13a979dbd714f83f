//! Camera sources without the bus: what the camera stage does between
//! reading a source and publishing a frame.
//!
//! [`ImageFolder`] is the image-folder source (PNG and JPEG files, in file
//! name order); [`decode_rgb8`] turns one image file's bytes into packed
//! RGB8 rows in a buffer the caller keeps, so a loop over frames allocates
//! nothing once the buffer has grown to the largest frame. The format is
//! told by the file's magic bytes, not its name; every size is bounded
//! ([`MAX_SIDE`], `teleopd_input_file::limit::IMAGE`) before anything is
//! allocated, and every failure names the file and the reason, so a corrupt
//! frame is counted and skipped, never a crash. [`video`] is the one part
//! with I/O beyond reading files: it runs FFmpeg as a child process.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use teleopd_input_file::{InputFileError, limit, read_bytes_into};

pub mod v4l2;
pub mod video;

/// Widest and tallest image accepted (pixels): 8K is beyond any camera a
/// hand is tracked with; the bound keeps a crafted header from asking for
/// gigabytes.
pub const MAX_SIDE: u32 = 8192;

/// Why an image could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error(transparent)]
    File(#[from] InputFileError),
    #[error("{path}: not a PNG or JPEG image (its first bytes are neither)")]
    UnknownFormat { path: PathBuf },
    #[error("{path}: corrupt {format}: {reason}")]
    Corrupt {
        path: PathBuf,
        format: &'static str,
        reason: String,
    },
    #[error("{path}: {width}×{height} pixels is outside 1..={MAX_SIDE} per side")]
    BadSize {
        path: PathBuf,
        width: u32,
        height: u32,
    },
}

/// Why a folder cannot be a camera source.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error("image folder {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("image folder {path}: no PNG or JPEG files (*.png, *.jpg, *.jpeg)")]
    Empty { path: PathBuf },
}

/// A decoded image's size (its pixels are packed RGB8 rows: stride = 3 × width).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageSize {
    pub width: u32,
    pub height: u32,
}

impl ImageSize {
    pub fn rgb8_len(self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

/// The image files of a folder, in file name order (the order frames were
/// numbered in when they were written out).
#[derive(Debug, Clone)]
pub struct ImageFolder {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl ImageFolder {
    /// List `dir`'s `*.png`, `*.jpg` and `*.jpeg` files (any case).
    pub fn open(dir: &Path) -> Result<Self, FolderError> {
        let read = |source| FolderError::Read {
            path: dir.to_path_buf(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(read)? {
            let path = entry.map_err(read)?.path();
            let image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str()));
            if image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(FolderError::Empty {
                path: dir.to_path_buf(),
            });
        }
        files.sort();
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    pub fn len(&self) -> usize {
        self.files.len()
    }

    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

/// Reads and decodes frames, reusing its buffers.
#[derive(Debug, Default)]
pub struct ImageReader {
    bytes: Vec<u8>,
    scratch: Vec<u8>,
}

impl ImageReader {
    /// Read `path` and decode it into `out` as packed RGB8 (cleared first).
    pub fn read_rgb8(&mut self, path: &Path, out: &mut Vec<u8>) -> Result<ImageSize, ImageError> {
        read_bytes_into(path, limit::IMAGE, "camera image", &mut self.bytes)?;
        decode_rgb8(path, &self.bytes, &mut self.scratch, out)
    }

    /// The size `path` would decode to, from its header alone.
    pub fn probe(&mut self, path: &Path) -> Result<ImageSize, ImageError> {
        read_bytes_into(path, limit::IMAGE, "camera image", &mut self.bytes)?;
        probe(path, &self.bytes)
    }
}

fn corrupt(path: &Path, format: &'static str, reason: impl ToString) -> ImageError {
    ImageError::Corrupt {
        path: path.to_path_buf(),
        format,
        reason: reason.to_string(),
    }
}

fn checked(path: &Path, width: u32, height: u32) -> Result<ImageSize, ImageError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(ImageError::BadSize {
            path: path.to_path_buf(),
            width,
            height,
        });
    }
    Ok(ImageSize { width, height })
}

enum Format {
    Png,
    Jpeg,
}

fn format_of(path: &Path, bytes: &[u8]) -> Result<Format, ImageError> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        Ok(Format::Png)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Ok(Format::Jpeg)
    } else {
        Err(ImageError::UnknownFormat {
            path: path.to_path_buf(),
        })
    }
}

/// The size of the image in `bytes` (`path` names it in errors).
pub fn probe(path: &Path, bytes: &[u8]) -> Result<ImageSize, ImageError> {
    match format_of(path, bytes)? {
        Format::Png => {
            let reader = png_reader(path, bytes)?;
            let info = reader.info();
            checked(path, info.width, info.height)
        }
        Format::Jpeg => {
            let mut d = zune_jpeg::JpegDecoder::new(bytes);
            d.decode_headers().map_err(|e| corrupt(path, "JPEG", e))?;
            let info = d
                .info()
                .ok_or_else(|| corrupt(path, "JPEG", "no frame header"))?;
            let size = checked(path, u32::from(info.width), u32::from(info.height))?;
            Ok(oriented_size(size, jpeg_orientation(bytes)))
        }
    }
}

fn png_reader<'a>(
    path: &Path,
    bytes: &'a [u8],
) -> Result<png::Reader<Cursor<&'a [u8]>>, ImageError> {
    let mut d = png::Decoder::new_with_limits(
        Cursor::new(bytes),
        png::Limits {
            // RGBA16 at the largest size accepted.
            bytes: MAX_SIDE as usize * MAX_SIDE as usize * 8,
        },
    );
    // Palette and low bit depths to 8-bit samples, 16-bit to 8.
    d.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let reader = d.read_info().map_err(|e| corrupt(path, "PNG", e))?;
    let info = reader.info();
    checked(path, info.width, info.height)?;
    Ok(reader)
}

/// Decode the PNG or JPEG image in `bytes` into `out` as packed RGB8 rows
/// (`out` is cleared and resized; `scratch` holds a PNG's other layouts on
/// the way). `path` names the image in errors.
pub fn decode_rgb8(
    path: &Path,
    bytes: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Vec<u8>,
) -> Result<ImageSize, ImageError> {
    match format_of(path, bytes)? {
        Format::Png => {
            let mut reader = png_reader(path, bytes)?;
            let size = {
                let info = reader.info();
                checked(path, info.width, info.height)?
            };
            let (color, _) = reader.output_color_type();
            let n = reader
                .output_buffer_size()
                .ok_or_else(|| corrupt(path, "PNG", "image too large"))?;
            let target = if color == png::ColorType::Rgb {
                &mut *out
            } else {
                &mut *scratch
            };
            target.clear();
            target.resize(n, 0);
            let frame = reader
                .next_frame(target)
                .map_err(|e| corrupt(path, "PNG", e))?;
            let px = size.width as usize * size.height as usize;
            match color {
                png::ColorType::Rgb => out.truncate(frame.buffer_size()),
                png::ColorType::Rgba => {
                    out.clear();
                    out.extend(
                        scratch[..px * 4]
                            .chunks_exact(4)
                            .flat_map(|p| [p[0], p[1], p[2]]),
                    );
                }
                png::ColorType::Grayscale => {
                    out.clear();
                    out.extend(scratch[..px].iter().flat_map(|&g| [g, g, g]));
                }
                png::ColorType::GrayscaleAlpha => {
                    out.clear();
                    out.extend(
                        scratch[..px * 2]
                            .chunks_exact(2)
                            .flat_map(|p| [p[0], p[0], p[0]]),
                    );
                }
                png::ColorType::Indexed => {
                    return Err(corrupt(path, "PNG", "palette not expanded"));
                }
            }
            if out.len() != size.rgb8_len() {
                return Err(corrupt(path, "PNG", "fewer pixels than its size"));
            }
            Ok(size)
        }
        Format::Jpeg => {
            let options = zune_jpeg::zune_core::options::DecoderOptions::default()
                .set_max_width(MAX_SIDE as usize)
                .set_max_height(MAX_SIDE as usize)
                .jpeg_set_out_colorspace(zune_jpeg::zune_core::colorspace::ColorSpace::RGB);
            let mut d = zune_jpeg::JpegDecoder::new_with_options(bytes, options);
            d.decode_headers().map_err(|e| corrupt(path, "JPEG", e))?;
            let info = d
                .info()
                .ok_or_else(|| corrupt(path, "JPEG", "no frame header"))?;
            let size = checked(path, u32::from(info.width), u32::from(info.height))?;
            let n = d
                .output_buffer_size()
                .ok_or_else(|| corrupt(path, "JPEG", "image too large"))?;
            if n != size.rgb8_len() {
                return Err(corrupt(path, "JPEG", "not decodable to RGB"));
            }
            let orientation = jpeg_orientation(bytes);
            if orientation <= 1 {
                out.clear();
                out.resize(n, 0);
                d.decode_into(out).map_err(|e| corrupt(path, "JPEG", e))?;
                return Ok(size);
            }
            scratch.clear();
            scratch.resize(n, 0);
            d.decode_into(scratch)
                .map_err(|e| corrupt(path, "JPEG", e))?;
            Ok(orient(scratch, size, orientation, out))
        }
    }
}

/// The EXIF orientation (1–8; 1 when absent or unreadable) of a JPEG: phone
/// cameras store the sensor's rows and say in APP1 how to turn them, and
/// viewers (and OpenCV's `imread`, which MediaPipe's users read with) show
/// the image turned. Bounded parsing: a crafted segment gives 1.
pub fn jpeg_orientation(bytes: &[u8]) -> u8 {
    let be16 = |b: &[u8], i: usize| b.get(i..i + 2).map(|v| u16::from_be_bytes([v[0], v[1]]));
    let mut i = 2; // after SOI
    while let (Some(&0xff), Some(&marker)) = (bytes.get(i), bytes.get(i + 1)) {
        // Start of scan or of a frame: the metadata segments are over.
        if marker == 0xda || (0xc0..=0xcf).contains(&marker) && marker != 0xc4 && marker != 0xcc {
            return 1;
        }
        let Some(len) = be16(bytes, i + 2).map(usize::from) else {
            return 1;
        };
        let body = i + 4;
        let Some(segment) = bytes.get(body..(i + 2 + len).max(body)) else {
            return 1;
        };
        if marker == 0xe1 && segment.starts_with(b"Exif\0\0") {
            return exif_orientation(&segment[6..]).unwrap_or(1);
        }
        i += 2 + len;
    }
    1
}

/// The orientation tag (0x0112) of IFD0 in a TIFF block.
fn exif_orientation(tiff: &[u8]) -> Option<u8> {
    let little = match tiff.get(0..2)? {
        b"II" => true,
        b"MM" => false,
        _ => return None,
    };
    let u16_at = |i: usize| {
        let b = tiff.get(i..i + 2)?;
        Some(if little {
            u16::from_le_bytes([b[0], b[1]])
        } else {
            u16::from_be_bytes([b[0], b[1]])
        })
    };
    let u32_at = |i: usize| {
        let b = tiff.get(i..i + 4)?;
        let a = [b[0], b[1], b[2], b[3]];
        Some(if little {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    };
    if u16_at(2)? != 42 {
        return None;
    }
    let ifd = u32_at(4)? as usize;
    let entries = usize::from(u16_at(ifd)?);
    for k in 0..entries.min(512) {
        let e = ifd + 2 + 12 * k;
        if u16_at(e)? == 0x0112 {
            let v = u16_at(e + 8)?;
            return (1..=8).contains(&v).then_some(v as u8);
        }
    }
    None
}

/// The size an image of `size` has once turned by EXIF `orientation`.
pub fn oriented_size(size: ImageSize, orientation: u8) -> ImageSize {
    if (5..=8).contains(&orientation) {
        ImageSize {
            width: size.height,
            height: size.width,
        }
    } else {
        size
    }
}

/// `src` (packed RGB8 of `size`) turned by EXIF `orientation` into `out`.
fn orient(src: &[u8], size: ImageSize, orientation: u8, out: &mut Vec<u8>) -> ImageSize {
    let (w, h) = (size.width as usize, size.height as usize);
    let turned = oriented_size(size, orientation);
    let ow = turned.width as usize;
    out.clear();
    out.resize(src.len(), 0);
    for y in 0..turned.height as usize {
        for x in 0..ow {
            // The source pixel shown at (x, y).
            let (sx, sy) = match orientation {
                2 => (w - 1 - x, y),
                3 => (w - 1 - x, h - 1 - y),
                4 => (x, h - 1 - y),
                5 => (y, x),
                6 => (y, h - 1 - x),
                7 => (w - 1 - y, h - 1 - x),
                8 => (w - 1 - y, x),
                _ => (x, y),
            };
            let (d, s) = ((y * ow + x) * 3, (sy * w + sx) * 3);
            out[d..d + 3].copy_from_slice(&src[s..s + 3]);
        }
    }
    turned
}

#[cfg(test)]
mod tests;
