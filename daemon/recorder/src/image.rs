//! Camera frames as `foxglove.RawImage` (protobuf), so Foxglove's Image panel
//! shows them without plugins.
//!
//! The schema is a `google.protobuf.FileDescriptorSet` of `foxglove/RawImage.proto`
//! and the `google/protobuf/timestamp.proto` it imports, written here field by
//! field (no protobuf compiler or runtime needed); the Python reader test
//! decodes recorded frames with `mcap-protobuf-support` against it.

/// What describes one uncompressed camera frame (its pixels travel apart).
#[derive(Debug, Clone, Copy)]
pub struct ImageInfo<'a> {
    /// The source's frame counter (the MCAP message sequence).
    pub sequence: u64,
    /// Exposure time, CLOCK_MONOTONIC ns (the RawImage timestamp and the
    /// MCAP publish time, as for every other channel).
    pub capture_time_ns: u64,
    /// The camera's optical frame.
    pub frame_id: &'a str,
    pub width: u32,
    pub height: u32,
    /// Foxglove's encoding names: `rgb8`, `bgr8`, `mono8`, `yuyv`, ...
    pub encoding: &'a str,
    /// Bytes per row.
    pub step: u32,
}

/// Room for the protobuf fields in front of the pixels in an [`ImageBuffer`]
/// (frame id and encoding are capped so the header always fits).
pub const IMAGE_HEADROOM: usize = 192;
const MAX_NAME: usize = 64;

/// Pixels with free room in front, so the recorder can put the RawImage
/// header there and hand the whole message to the file without copying the
/// pixels (the one copy left is the kernel's).
#[derive(Debug, Clone)]
pub struct ImageBuffer {
    bytes: Vec<u8>,
}

impl ImageBuffer {
    pub fn new(pixel_bytes: usize) -> Self {
        Self {
            bytes: vec![0; IMAGE_HEADROOM + pixel_bytes],
        }
    }
    pub fn pixels(&self) -> &[u8] {
        &self.bytes[IMAGE_HEADROOM..]
    }
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.bytes[IMAGE_HEADROOM..]
    }
    /// The whole `foxglove.RawImage` message: the header written right in
    /// front of the pixels.
    pub(crate) fn message(&mut self, info: &ImageInfo<'_>) -> &[u8] {
        let mut header = Vec::with_capacity(IMAGE_HEADROOM);
        raw_image_header(info, self.bytes.len() - IMAGE_HEADROOM, &mut header);
        let start = IMAGE_HEADROOM - header.len();
        self.bytes[start..IMAGE_HEADROOM].copy_from_slice(&header);
        &self.bytes[start..]
    }
}

/// The MCAP schema name.
pub const RAW_IMAGE_SCHEMA_NAME: &str = "foxglove.RawImage";
/// The MCAP schema name of compressed frames.
pub const COMPRESSED_IMAGE_SCHEMA_NAME: &str = "foxglove.CompressedImage";

/// `foxglove.CompressedImage` bytes of an encoded frame (`format`: `jpeg`,
/// `png`) into `out` (cleared first). The data goes last, as in RawImage.
pub fn compressed_image(info: &ImageInfo<'_>, format: &str, data: &[u8], out: &mut Vec<u8>) {
    out.clear();
    let mut pb = Pb(out);
    let ns = info.capture_time_ns;
    pb.message(1, |t| {
        t.uint(1, ns / 1_000_000_000);
        t.uint(2, ns % 1_000_000_000);
    });
    pb.bytes(4, capped(info.frame_id).as_bytes());
    pb.bytes(3, capped(format).as_bytes());
    pb.bytes(2, data);
}

/// Protobuf wire format, the few pieces the recorder needs.
struct Pb<'a>(&'a mut Vec<u8>);

impl Pb<'_> {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }
    fn tag(&mut self, field: u32, wire_type: u8) {
        self.varint(u64::from(field) << 3 | u64::from(wire_type));
    }
    fn uint(&mut self, field: u32, v: u64) {
        self.tag(field, 0);
        self.varint(v);
    }
    fn fixed32(&mut self, field: u32, v: u32) {
        self.tag(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn bytes(&mut self, field: u32, b: &[u8]) {
        self.tag(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
    }
    /// A nested message, written by `f` into a scratch buffer first (only
    /// small ones: the descriptor and the timestamp).
    fn message(&mut self, field: u32, f: impl FnOnce(&mut Pb<'_>)) {
        let mut inner = Vec::new();
        f(&mut Pb(&mut inner));
        self.bytes(field, &inner);
    }
}

/// Cut at a character boundary to at most [`MAX_NAME`] bytes.
fn capped(s: &str) -> &str {
    let mut n = s.len().min(MAX_NAME);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    &s[..n]
}

/// Every field but the pixels, then the pixels' tag and length (field order
/// is free in protobuf: the data goes last so it can follow in place).
fn raw_image_header(info: &ImageInfo<'_>, data_len: usize, out: &mut Vec<u8>) {
    out.clear();
    let mut pb = Pb(out);
    let ns = info.capture_time_ns;
    pb.message(1, |t| {
        t.uint(1, ns / 1_000_000_000);
        t.uint(2, ns % 1_000_000_000);
    });
    pb.bytes(7, capped(info.frame_id).as_bytes());
    pb.fixed32(2, info.width);
    pb.fixed32(3, info.height);
    pb.bytes(4, capped(info.encoding).as_bytes());
    pb.fixed32(5, info.step);
    pb.tag(6, 2);
    pb.varint(data_len as u64);
}

/// `foxglove.RawImage` bytes of a frame into `out` (cleared first).
pub fn raw_image(info: &ImageInfo<'_>, data: &[u8], out: &mut Vec<u8>) {
    raw_image_header(info, data.len(), out);
    out.extend_from_slice(data);
}

// descriptor.proto numbers.
const LABEL_OPTIONAL: u64 = 1;
const TYPE_INT64: u64 = 3;
const TYPE_INT32: u64 = 5;
const TYPE_FIXED32: u64 = 7;
const TYPE_STRING: u64 = 9;
const TYPE_MESSAGE: u64 = 11;
const TYPE_BYTES: u64 = 12;

/// A `FieldDescriptorProto`: name, number, type, type name, JSON name.
fn field(pb: &mut Pb<'_>, name: &str, number: u64, ty: u64, type_name: Option<&str>, json: &str) {
    pb.message(2, |f| {
        f.bytes(1, name.as_bytes());
        f.uint(3, number);
        f.uint(4, LABEL_OPTIONAL);
        f.uint(5, ty);
        if let Some(t) = type_name {
            f.bytes(6, t.as_bytes());
        }
        f.bytes(10, json.as_bytes());
    });
}

/// `google/protobuf/timestamp.proto`, the file both image schemas import.
fn timestamp_file(set: &mut Pb<'_>) {
    set.message(1, |file| {
        file.bytes(1, b"google/protobuf/timestamp.proto");
        file.bytes(2, b"google.protobuf");
        file.message(4, |m| {
            m.bytes(1, b"Timestamp");
            field(m, "seconds", 1, TYPE_INT64, None, "seconds");
            field(m, "nanos", 2, TYPE_INT32, None, "nanos");
        });
        file.bytes(12, b"proto3");
    });
}

/// A `foxglove/<message>.proto` file with one message of `fields`
/// (name, number, type, JSON name; a message-typed field is a Timestamp).
fn foxglove_file(set: &mut Pb<'_>, message: &str, fields: &[(&str, u64, u64, &str)]) {
    set.message(1, |file| {
        file.bytes(1, format!("foxglove/{message}.proto").as_bytes());
        file.bytes(2, b"foxglove");
        file.bytes(3, b"google/protobuf/timestamp.proto");
        file.message(4, |m| {
            m.bytes(1, message.as_bytes());
            for &(name, number, ty, json) in fields {
                let type_name = (ty == TYPE_MESSAGE).then_some(".google.protobuf.Timestamp");
                field(m, name, number, ty, type_name, json);
            }
        });
        file.bytes(12, b"proto3");
    });
}

/// The schema data of `message` (a serialized `FileDescriptorSet`: the
/// message's file and the timestamp file it imports).
fn descriptor(message: &str, fields: &[(&str, u64, u64, &str)]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut set = Pb(&mut out);
    timestamp_file(&mut set);
    foxglove_file(&mut set, message, fields);
    out
}

/// The schema data of compressed frames.
pub fn compressed_image_descriptor() -> Vec<u8> {
    descriptor(
        "CompressedImage",
        &[
            ("timestamp", 1, TYPE_MESSAGE, "timestamp"),
            ("frame_id", 4, TYPE_STRING, "frameId"),
            ("data", 2, TYPE_BYTES, "data"),
            ("format", 3, TYPE_STRING, "format"),
        ],
    )
}

/// The schema data of raw frames.
pub fn raw_image_descriptor() -> Vec<u8> {
    descriptor(
        "RawImage",
        &[
            ("timestamp", 1, TYPE_MESSAGE, "timestamp"),
            ("frame_id", 7, TYPE_STRING, "frameId"),
            ("width", 2, TYPE_FIXED32, "width"),
            ("height", 3, TYPE_FIXED32, "height"),
            ("encoding", 4, TYPE_STRING, "encoding"),
            ("step", 5, TYPE_FIXED32, "step"),
            ("data", 6, TYPE_BYTES, "data"),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_format_by_hand() {
        let data = [1u8, 2, 3, 4, 5, 6];
        let info = ImageInfo {
            sequence: 0,
            capture_time_ns: 3_000_000_007,
            frame_id: "cam",
            width: 2,
            height: 1,
            encoding: "rgb8",
            step: 6,
        };
        let mut out = vec![0xff; 3];
        raw_image(&info, &data, &mut out);
        let expected: Vec<u8> = [
            &[0x0a, 4, 0x08, 3, 0x10, 7][..],
            &[0x3a, 3],
            b"cam",
            &[0x15, 2, 0, 0, 0],
            &[0x1d, 1, 0, 0, 0],
            &[0x22, 4],
            b"rgb8",
            &[0x2d, 6, 0, 0, 0],
            &[0x32, 6, 1, 2, 3, 4, 5, 6],
        ]
        .concat();
        assert_eq!(out, expected);
        // In place: the same message, the header written before the pixels.
        let mut buf = ImageBuffer::new(data.len());
        buf.pixels_mut().copy_from_slice(&data);
        assert_eq!(buf.message(&info), &expected[..]);
    }

    #[test]
    fn the_header_always_fits_the_headroom() {
        let long = "é".repeat(200);
        let info = ImageInfo {
            sequence: u64::MAX,
            capture_time_ns: u64::MAX,
            frame_id: &long,
            width: u32::MAX,
            height: u32::MAX,
            encoding: &long,
            step: u32::MAX,
        };
        let mut buf = ImageBuffer::new(1 << 20);
        let n = buf.message(&info).len();
        assert!(n > 1 << 20 && n <= IMAGE_HEADROOM + (1 << 20));
    }

    #[test]
    fn long_lengths_are_varints() {
        let data = vec![7u8; 640 * 480 * 3];
        let info = ImageInfo {
            sequence: 0,
            capture_time_ns: 0,
            frame_id: "",
            width: 640,
            height: 480,
            encoding: "rgb8",
            step: 1920,
        };
        let mut out = Vec::new();
        raw_image(&info, &data, &mut out);
        let at = out.len() - data.len() - 4;
        // 921600 = 0x0e1000 → varint 0x80 0xa0 0x38.
        assert_eq!(&out[at..at + 4], &[0x32, 0x80, 0xa0, 0x38]);
    }

    #[test]
    fn compressed_wire_format_by_hand() {
        let info = ImageInfo {
            sequence: 0,
            capture_time_ns: 3_000_000_007,
            frame_id: "cam",
            width: 2,
            height: 1,
            encoding: "rgb8",
            step: 6,
        };
        let mut out = vec![0xff; 3];
        compressed_image(&info, "jpeg", &[0xff, 0xd8, 0xff], &mut out);
        let expected: Vec<u8> = [
            &[0x0a, 4, 0x08, 3, 0x10, 7][..],
            &[0x22, 3],
            b"cam",
            &[0x1a, 4],
            b"jpeg",
            &[0x12, 3, 0xff, 0xd8, 0xff],
        ]
        .concat();
        assert_eq!(out, expected);
        let d = compressed_image_descriptor();
        let text = String::from_utf8_lossy(&d);
        for s in [
            "foxglove/CompressedImage.proto",
            "CompressedImage",
            "format",
        ] {
            assert!(text.contains(s), "{s}");
        }
    }

    #[test]
    fn descriptor_names_both_files() {
        let d = raw_image_descriptor();
        let text = String::from_utf8_lossy(&d);
        for s in [
            "google/protobuf/timestamp.proto",
            "foxglove/RawImage.proto",
            ".google.protobuf.Timestamp",
            "RawImage",
            "frame_id",
        ] {
            assert!(text.contains(s), "{s}");
        }
    }
}

/// A camera frame read back from a recording (`foxglove.RawImage` or
/// `foxglove.CompressedImage`), borrowing the file's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordedImage<'a> {
    /// The message's timestamp, on the file's clock.
    pub timestamp_ns: u64,
    /// RawImage: width, height, row bytes and encoding (`rgb8`, …); zero and
    /// empty for a compressed frame (the sizes are in its data).
    pub width: u32,
    pub height: u32,
    pub step: u32,
    pub encoding: &'a str,
    /// CompressedImage: `jpeg`, `png`; empty for a raw frame.
    pub format: &'a str,
    pub data: &'a [u8],
}

/// Why recorded image bytes could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImageReadError {
    #[error("truncated protobuf at byte {0}")]
    Truncated(usize),
    #[error("protobuf wire type {wire} of field {field} is not one this message uses")]
    WireType { field: u64, wire: u64 },
    #[error("field {0} is not UTF-8")]
    NotUtf8(u64),
    #[error("a raw {width}×{height} frame of step {step} needs {needed} bytes, has {len}")]
    Size {
        width: u32,
        height: u32,
        step: u32,
        needed: u64,
        len: usize,
    },
}

struct PbReader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> PbReader<'a> {
    fn varint(&mut self) -> Result<u64, ImageReadError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self
                .b
                .get(self.pos)
                .ok_or(ImageReadError::Truncated(self.pos))?;
            self.pos += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(ImageReadError::Truncated(self.pos))
    }
    fn take(&mut self, n: u64) -> Result<&'a [u8], ImageReadError> {
        let end = usize::try_from(n)
            .ok()
            .and_then(|n| self.pos.checked_add(n))
            .filter(|&e| e <= self.b.len())
            .ok_or(ImageReadError::Truncated(self.pos))?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    /// The next field: number, wire type, and its value (a varint or fixed32
    /// as a number, a length-delimited field as bytes).
    fn field(&mut self) -> Result<Option<(u64, PbValue<'a>)>, ImageReadError> {
        if self.pos >= self.b.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let (field, wire) = (key >> 3, key & 7);
        let v = match wire {
            0 => PbValue::Int(self.varint()?),
            2 => {
                let n = self.varint()?;
                PbValue::Bytes(self.take(n)?)
            }
            5 => {
                let b = self.take(4)?;
                PbValue::Int(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            }
            1 => {
                let b = self.take(8)?;
                PbValue::Int(u64::from_le_bytes(b.try_into().expect("8 bytes")))
            }
            _ => return Err(ImageReadError::WireType { field, wire }),
        };
        Ok(Some((field, v)))
    }
}

enum PbValue<'a> {
    Int(u64),
    Bytes(&'a [u8]),
}

fn text(field: u64, b: &[u8]) -> Result<&str, ImageReadError> {
    std::str::from_utf8(b).map_err(|_| ImageReadError::NotUtf8(field))
}

fn timestamp(b: &[u8]) -> Result<u64, ImageReadError> {
    let mut r = PbReader { b, pos: 0 };
    let (mut sec, mut nsec) = (0u64, 0u64);
    while let Some((f, v)) = r.field()? {
        match (f, v) {
            (1, PbValue::Int(s)) => sec = s,
            (2, PbValue::Int(n)) => nsec = n,
            _ => {}
        }
    }
    Ok(sec.saturating_mul(1_000_000_000).saturating_add(nsec))
}

/// Reads a recorded frame message; `compressed` for a
/// `foxglove.CompressedImage` channel, else `foxglove.RawImage`. Every
/// length is checked; a raw frame's data must hold `height × step` bytes.
pub fn read_image(bytes: &[u8], compressed: bool) -> Result<RecordedImage<'_>, ImageReadError> {
    let mut r = PbReader { b: bytes, pos: 0 };
    let mut img = RecordedImage {
        timestamp_ns: 0,
        width: 0,
        height: 0,
        step: 0,
        encoding: "",
        format: "",
        data: &[],
    };
    while let Some((f, v)) = r.field()? {
        match (compressed, f, v) {
            (_, 1, PbValue::Bytes(b)) => img.timestamp_ns = timestamp(b)?,
            (false, 2, PbValue::Int(v)) => img.width = v as u32,
            (false, 3, PbValue::Int(v)) => img.height = v as u32,
            (false, 4, PbValue::Bytes(b)) => img.encoding = text(f, b)?,
            (false, 5, PbValue::Int(v)) => img.step = v as u32,
            (false, 6, PbValue::Bytes(b)) | (true, 2, PbValue::Bytes(b)) => img.data = b,
            (true, 3, PbValue::Bytes(b)) => img.format = text(f, b)?,
            _ => {}
        }
    }
    if !compressed {
        let needed = u64::from(img.height) * u64::from(img.step);
        if (img.data.len() as u64) < needed {
            return Err(ImageReadError::Size {
                width: img.width,
                height: img.height,
                step: img.step,
                needed,
                len: img.data.len(),
            });
        }
    }
    Ok(img)
}

#[cfg(test)]
mod read_tests {
    use super::*;

    fn info() -> ImageInfo<'static> {
        ImageInfo {
            sequence: 3,
            capture_time_ns: 5_000_000_123,
            frame_id: "cam",
            width: 2,
            height: 2,
            encoding: "rgb8",
            step: 6,
        }
    }

    #[test]
    fn recorded_frames_read_back_as_written() {
        let px: Vec<u8> = (0..12).collect();
        let mut buf = Vec::new();
        raw_image(&info(), &px, &mut buf);
        let img = read_image(&buf, false).unwrap();
        assert_eq!(
            (
                img.timestamp_ns,
                img.width,
                img.height,
                img.step,
                img.encoding
            ),
            (5_000_000_123, 2, 2, 6, "rgb8")
        );
        assert_eq!(img.data, &px[..]);
        compressed_image(&info(), "jpeg", b"\xff\xd8\xffdata", &mut buf);
        let img = read_image(&buf, true).unwrap();
        assert_eq!((img.format, img.data), ("jpeg", &b"\xff\xd8\xffdata"[..]));
        assert_eq!(img.timestamp_ns, 5_000_000_123);
    }

    #[test]
    fn crafted_frames_are_refused_with_the_reason() {
        let px: Vec<u8> = (0..12).collect();
        let mut buf = Vec::new();
        raw_image(&info(), &px, &mut buf);
        for cut in [1, buf.len() / 2, buf.len() - 1] {
            assert!(read_image(&buf[..cut], false).is_err(), "cut at {cut}");
        }
        // Fewer pixels than the size says.
        raw_image(&info(), &px[..8], &mut buf);
        assert!(matches!(
            read_image(&buf, false),
            Err(ImageReadError::Size {
                needed: 12,
                len: 8,
                ..
            })
        ));
        // A length beyond the end, and an unknown wire type.
        assert!(read_image(&[0x0a, 0xff, 0xff, 0x03], false).is_err());
        assert!(matches!(
            read_image(&[0x0b], false),
            Err(ImageReadError::WireType { .. })
        ));
    }
}
