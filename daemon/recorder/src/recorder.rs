//! The MCAP writer.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};
use teleopd_ipc_schemas::{
    HandImageLandmarks, HandLandmarks, HandState, SequenceStep, WristPose, sequence_step,
};

use crate::foxglove;
use crate::image::{self, ImageBuffer, ImageInfo, RAW_IMAGE_SCHEMA_NAME, raw_image_descriptor};
use crate::image_annotations::{self, FrameHands};
use crate::kind::{BusMessage, Payload};
use crate::time_base::{self, TimeBase};
use crate::{Message, MessageKind, ServiceSpec};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Compression {
    None,
    Lz4,
    Zstd,
}

/// How to record.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Files are `<out_dir>/<base_name>-<n>.mcap`, n = 0, 1, ... per rotation.
    pub base_name: String,
    pub compression: Compression,
    /// The compressor's level (zstd 1..=19, lz4 0..=12; 0: the library's
    /// default, zstd 3).
    pub compression_level: u32,
    /// Uncompressed chunk size that closes a chunk (bytes).
    pub chunk_size: u64,
    /// The longest time data stays in an open chunk ([`Recorder::tick`] flushes).
    pub flush_interval: Duration,
    /// Start the next file when this one reaches this many bytes.
    pub rotate_bytes: Option<u64>,
    /// Start the next file after this long.
    pub rotate_duration: Option<Duration>,
    /// Also write the Foxglove channels (transforms, landmark scene, JointState).
    pub foxglove_channels: bool,
    /// The daemon config, attached as `(name, text)` with media type
    /// `application/x-teleopd-config`.
    pub config: Option<(String, Vec<u8>)>,
    /// Further attachments (hand specs), `(name, bytes)`, media type `text/plain`.
    pub attachments: Vec<(String, Vec<u8>)>,
    /// URDFs written once at the start of every file as `std_msgs/msg/String`
    /// (CDR) on their topic (`/robot_description`, ...) and attached
    /// (`application/xml`), `(topic, attachment name, URDF text)`.
    pub robot_descriptions: Vec<RobotDescription>,
    /// [`crate::run_recorder`]: messages taken off the bus that may wait for
    /// the writer; beyond that the newest are dropped and counted
    /// ([`ChannelGaps::dropped`]). 16 384 is 0.8 s of ten times the demo's
    /// load (20 000 messages/s), about 15 MB at most (≤ 900 bytes each).
    pub queue_messages: usize,
    /// Keep the `.mcap` files in the output directory (every session's)
    /// under this many bytes: when a file is opened, and at every flush, the
    /// oldest are deleted (never the open one), counted in
    /// [`Recorder::deleted`].
    pub max_total_bytes: Option<u64>,
    /// Camera frame streams (`teleop/camera/<name>/frames`) to record, on
    /// the same topic, as [`Self::frame_encoding`] says.
    pub frame_services: Vec<String>,
    /// How camera frames are written: JPEG (`foxglove.CompressedImage`) or
    /// as they are (`foxglove.RawImage`).
    pub frame_encoding: FrameEncoding,
    /// [`crate::run_recorder`]: frames that may wait for the writer; beyond
    /// that the newest are dropped and counted. 24 is 0.8 s of a 30 fps
    /// camera (66 MB at 720p RGB, 150 MB at 1080p): the writer runs at nice
    /// 10, and a busy machine starves it for bursts of that order (8 frames
    /// overflowed under a load of 3–5 on 2 cores).
    pub queue_frames: usize,
}

/// How the recorder writes camera frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameEncoding {
    /// JPEG at this quality (1..=100), as `foxglove.CompressedImage`: a
    /// 720p frame in tens of kilobytes instead of 2.7 MB.
    Jpeg { quality: u8 },
    /// The pixels as they came, as `foxglove.RawImage` (exact, large).
    Raw,
}

impl Default for FrameEncoding {
    fn default() -> Self {
        // Foxglove's own default for image exports; visually lossless for a
        // hand at teleoperation distances, a tenth of the raw size or less.
        FrameEncoding::Jpeg { quality: 80 }
    }
}

/// A robot description to publish in every file (see
/// [`RecorderOptions::robot_descriptions`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotDescription {
    /// The `std_msgs/msg/String` channel, e.g. `/robot_description`.
    pub topic: String,
    /// The attachment, e.g. `urdf/shadow_right.urdf`.
    pub attachment: String,
    pub urdf: String,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            base_name: "teleopd".into(),
            // Measured (docs/RECORDING.md): for the bus streams zstd costs the
            // same CPU as lz4 and halves the file; lz4 is cheaper for images.
            compression: Compression::Zstd,
            compression_level: 0,
            chunk_size: 1 << 20,
            flush_interval: Duration::from_secs(1),
            rotate_bytes: None,
            rotate_duration: None,
            foxglove_channels: true,
            config: None,
            attachments: Vec::new(),
            robot_descriptions: Vec::new(),
            queue_messages: 16_384,
            max_total_bytes: None,
            frame_services: Vec::new(),
            frame_encoding: FrameEncoding::default(),
            queue_frames: 24,
        }
    }
}

/// The attachment media type of the daemon config.
pub const CONFIG_MEDIA_TYPE: &str = "application/x-teleopd-config";
/// The attachment media type of the URDFs.
pub const URDF_MEDIA_TYPE: &str = "application/xml";

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("cannot create recording `{path}`: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing recording `{path}`: {}", describe(source))]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("service index {0} is out of range")]
    BadService(usize),
    #[error("service `{service}` records {expected:?}, not {got:?}")]
    WrongKind {
        service: String,
        expected: MessageKind,
        got: MessageKind,
    },
    #[error("the recorder stopped after an earlier error")]
    Failed,
}

/// An mcap error with its cause (the OS error of an I/O failure).
pub(crate) fn describe(e: &mcap::McapError) -> String {
    match std::error::Error::source(e) {
        Some(cause) => format!("{e}: {cause}"),
        None => e.to_string(),
    }
}

/// Sequence gaps seen on one channel.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ChannelGaps {
    pub service: String,
    pub messages: u64,
    /// Messages missing between consecutive sequences of one source.
    pub gaps: u64,
    /// Times a source's numbering restarted (backwards: a restart or a
    /// replay; or a jump too large to be loss, see `sequence_step`).
    pub resets: u64,
    /// Messages the recorder received but could not write (its queue was
    /// full: explicit back-pressure). They are also in `gaps`, which counts
    /// every missing sequence number whatever lost it.
    pub dropped: u64,
    /// Missing messages per source id.
    pub by_source: BTreeMap<u32, u64>,
}

impl ChannelGaps {
    pub(crate) fn new(service: &str) -> Self {
        Self {
            service: service.to_string(),
            ..Default::default()
        }
    }

    /// Count a message with sequence `seq` from `source`, `last` being that
    /// source's previous sequence on this channel. Gaps and resets are
    /// [`teleopd_ipc_schemas::sequence_step`]'s: a jump beyond
    /// `MAX_SEQUENCE_GAP` (a foreign or crafted numbering) is a reset, never a
    /// gap of that size.
    pub(crate) fn count(&mut self, source: u32, last: Option<u64>, seq: u64) {
        let step = sequence_step(last, seq);
        let gap = step.missing();
        self.messages += 1;
        self.gaps += gap;
        self.resets += u64::from(step == SequenceStep::Reset);
        if gap > 0 {
            *self.by_source.entry(source).or_default() += gap;
        }
    }
}

/// What a finished recording wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordingSummary {
    pub files: Vec<PathBuf>,
    pub messages: u64,
    pub gaps: Vec<ChannelGaps>,
    /// Old files deleted to stay under [`RecorderOptions::max_total_bytes`].
    pub deleted: Deleted,
}

/// Files deleted to keep the output directory under its size cap.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Deleted {
    pub files: u64,
    pub bytes: u64,
}

/// Position-tracking writer (the file's size so far).
struct Counting<W> {
    inner: W,
    pos: Arc<AtomicU64>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counting<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let p = self.inner.seek(pos)?;
        self.pos.store(p, Ordering::Relaxed);
        Ok(p)
    }
}

type McapWriter = mcap::Writer<Counting<BufWriter<File>>>;

struct Channels {
    main: u16,
    /// foxglove.FrameTransforms (wrist poses, landmarks).
    tf: Option<u16>,
    /// foxglove.SceneUpdate (landmarks).
    scene: Option<u16>,
    /// sensor_msgs/msg/JointState (hand states).
    joint_state: Option<u16>,
    /// foxglove.ImageAnnotations (a camera's hands).
    annotations: Option<u16>,
}

/// The `std_msgs/msg/String` schema text and name.
const STRING_SCHEMA: &str = "std_msgs/msg/String";

struct Segment {
    writer: McapWriter,
    path: PathBuf,
    pos: Arc<AtomicU64>,
    /// Per service: its channels in this file, created with its first
    /// message (a subscribed stream that never publishes gets none).
    channels: Vec<Option<Channels>>,
    opened_ns: u64,
    last_flush_ns: u64,
    gaps: Vec<ChannelGaps>,
    /// Camera topics: their channel in this file and their gaps in it.
    images: Vec<(u16, ChannelGaps)>,
}

#[derive(Default, Clone)]
struct SeqState {
    last: BTreeMap<u32, u64>,
    /// The landmark views (scene, transform) last written: capture time
    /// and `valid`.
    view: Option<(u64, u8)>,
    /// A camera's hands of the frame being drawn (`…/hands/annotations`).
    frame: FrameHands,
}

/// The shortest time between two landmark views (`…/landmarks/scene` and
/// `…/tf`) of one stream: 5 ms, so every frame of a tracker up to ~150 Hz
/// gets its view even with jitter (hand tracking runs at 30–90 Hz), while a
/// flood of landmarks (a misbehaving sender at thousands per second) does not
/// multiply the largest messages of the file by as much. The JSON channel
/// keeps every message; a frame whose `valid` changes (hand lost / found)
/// always gets its view.
pub const MIN_VIEW_INTERVAL_NS: u64 = 5_000_000;

/// Writes bus messages into MCAP files. See `docs/RECORDING.md`.
pub struct Recorder {
    out_dir: PathBuf,
    services: Vec<ServiceSpec>,
    options: RecorderOptions,
    session: BTreeMap<String, String>,
    segment: Option<Segment>,
    files: Vec<PathBuf>,
    index: u32,
    seq: Vec<SeqState>,
    gaps: Vec<ChannelGaps>,
    messages: u64,
    failed: bool,
    /// One encoding buffer, reused for every message.
    scratch: Vec<u8>,
    /// Camera topics recorded so far: session gaps, last sequence.
    images: Vec<(ChannelGaps, Option<u64>)>,
    /// The clock of the MCAP times (Unix epoch, offset measured at start).
    time: TimeBase,
    deleted: Deleted,
    /// The size cap could not be met without deleting the open file (logged once).
    cap_warned: bool,
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// A UTC calendar time, from Unix-epoch seconds (no time-zone database).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcTime {
    pub year: i64,
    pub month: u32,
    pub day: u32,
    pub hour: u32,
    pub minute: u32,
    pub second: u32,
}

impl UtcTime {
    pub fn from_unix_seconds(secs: i64) -> Self {
        let days = secs.div_euclid(86_400);
        let sod = secs.rem_euclid(86_400) as u32;
        // Howard Hinnant's civil_from_days.
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z - era * 146_097;
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
        Self {
            year: yoe + era * 400 + i64::from(month <= 2),
            month,
            day,
            hour: sod / 3600,
            minute: sod % 3600 / 60,
            second: sod % 60,
        }
    }

    /// The time now (wall clock).
    pub fn now() -> Self {
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        Self::from_unix_seconds(secs as i64)
    }

    /// `YYYY-MM-DDTHH-MM-SSZ`: sortable, and valid in file names everywhere.
    pub fn file_stamp(&self) -> String {
        let Self {
            year,
            month,
            day,
            hour,
            minute,
            second,
        } = *self;
        format!("{year:04}-{month:02}-{day:02}T{hour:02}-{minute:02}-{second:02}Z")
    }
}

/// `YYYY-MM-DDTHH:MM:SS.nnnnnnnnnZ` for Unix-epoch nanoseconds.
pub(crate) fn utc_string(unix_ns: u128) -> String {
    let t = UtcTime::from_unix_seconds((unix_ns / 1_000_000_000) as i64);
    let nanos = (unix_ns % 1_000_000_000) as u32;
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{nanos:09}Z",
        t.year, t.month, t.day, t.hour, t.minute, t.second
    )
}

impl Recorder {
    /// Open `<out_dir>/<base_name>-0.mcap` (creating `out_dir`) with a channel
    /// per service, and write the session metadata and attachments.
    pub fn create(
        out_dir: &Path,
        services: &[ServiceSpec],
        options: RecorderOptions,
    ) -> Result<Self, RecorderError> {
        std::fs::create_dir_all(out_dir).map_err(|source| RecorderError::Create {
            path: out_dir.to_path_buf(),
            source,
        })?;
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        let time = TimeBase::now();
        let TimeBase::Unix { offset_ns } = time else {
            unreachable!("TimeBase::now is Unix-epoch")
        };
        let mut session = BTreeMap::new();
        session.insert("version".into(), env!("CARGO_PKG_VERSION").into());
        session.insert("host".into(), hostname());
        session.insert("pid".into(), std::process::id().to_string());
        session.insert(
            "schema_version".into(),
            teleopd_ipc_schemas::SCHEMA_VERSION.to_string(),
        );
        session.insert("start_wall_time".into(), utc_string(wall));
        session.insert("start_wall_time_unix_ns".into(), wall.to_string());
        session.insert(
            "start_monotonic_ns".into(),
            teleopd_bus::monotonic_ns().to_string(),
        );
        session.insert(time_base::TIME_BASE_KEY.into(), time_base::UNIX.into());
        session.insert(time_base::OFFSET_KEY.into(), offset_ns.to_string());
        if let Some((name, _)) = &options.config {
            session.insert("config".into(), name.clone());
        }
        let mut r = Self {
            out_dir: out_dir.to_path_buf(),
            services: services.to_vec(),
            options,
            session,
            segment: None,
            files: Vec::new(),
            index: 0,
            seq: vec![SeqState::default(); services.len()],
            gaps: services
                .iter()
                .map(|s| ChannelGaps::new(&s.service))
                .collect(),
            messages: 0,
            failed: false,
            scratch: Vec::with_capacity(16 << 10),
            images: Vec::new(),
            time,
            deleted: Deleted::default(),
            cap_warned: false,
        };
        r.open_segment(teleopd_bus::monotonic_ns())?;
        Ok(r)
    }

    fn open_segment(&mut self, now_ns: u64) -> Result<(), RecorderError> {
        let path = self
            .out_dir
            .join(format!("{}-{}.mcap", self.options.base_name, self.index));
        let created = |source| RecorderError::Create {
            path: path.clone(),
            source,
        };
        let file = File::create(&path).map_err(created)?;
        let pos = Arc::new(AtomicU64::new(0));
        let counting = Counting {
            // Small: whole chunks (≥ the capacity) then bypass the buffer
            // instead of being copied through it.
            inner: BufWriter::with_capacity(64 << 10, file),
            pos: pos.clone(),
        };
        let compression = match self.options.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let werr = |source| RecorderError::Write {
            path: path.clone(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library(format!("teleopd-recorder {}", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(self.options.compression_level)
            .compression_threads(0)
            .chunk_size(Some(self.options.chunk_size))
            // Chunk CRCs guard every record (recover relies on them); a CRC of
            // the whole data section on top would be a second pass over every
            // camera byte, and MCAP readers treat 0 as "not computed".
            .calculate_data_section_crc(false)
            .create(counting)
            .map_err(werr)?;
        let result = self.init_segment(&mut writer);
        let channels = match result {
            Ok(c) => c,
            Err(source) => {
                self.failed = true;
                return Err(werr(source));
            }
        };
        self.files.push(path.clone());
        self.enforce_size_cap(&path);
        self.segment = Some(Segment {
            writer,
            path,
            pos,
            channels,
            opened_ns: now_ns,
            last_flush_ns: now_ns,
            gaps: self
                .services
                .iter()
                .map(|s| ChannelGaps::new(&s.service))
                .collect(),
            images: Vec::new(),
        });
        Ok(())
    }

    fn init_segment(&self, w: &mut McapWriter) -> Result<Vec<Option<Channels>>, mcap::McapError> {
        let mut session = self.session.clone();
        session.insert("file_index".into(), self.index.to_string());
        w.write_metadata(&Metadata {
            name: "teleopd.session".into(),
            metadata: session,
        })?;
        let now = self.time.to_mcap(teleopd_bus::monotonic_ns());
        if let Some((name, data)) = &self.options.config {
            w.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: name.clone(),
                media_type: CONFIG_MEDIA_TYPE.into(),
                data: data.as_slice().into(),
            })?;
        }
        for (name, data) in &self.options.attachments {
            w.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: name.clone(),
                media_type: "text/plain".into(),
                data: data.as_slice().into(),
            })?;
        }
        // No latched topics in MCAP: each file carries its own copy, at its start.
        let mut cdr = Vec::new();
        for d in &self.options.robot_descriptions {
            w.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: d.attachment.clone(),
                media_type: URDF_MEDIA_TYPE.into(),
                data: d.urdf.as_bytes().into(),
            })?;
            let schema = w.add_schema(STRING_SCHEMA, "ros2msg", foxglove::STRING_MSG.as_bytes())?;
            let mut meta = BTreeMap::new();
            meta.insert("teleopd.attachment".into(), d.attachment.clone());
            let channel = w.add_channel(schema, &d.topic, "cdr", &meta)?;
            foxglove::string_cdr(&d.urdf, &mut cdr);
            let header = MessageHeader {
                channel_id: channel,
                sequence: 0,
                log_time: now,
                publish_time: now,
            };
            w.write_to_known_channel(&header, &cdr)?;
        }
        Ok(self.services.iter().map(|_| None).collect())
    }

    /// Start recording one more service (one discovered while running); returns
    /// its index for [`Recorder::record`]. Rotated files carry it too.
    pub fn add_service(&mut self, spec: ServiceSpec) -> Result<usize, RecorderError> {
        if self.failed {
            return Err(RecorderError::Failed);
        }
        if let Some(i) = self.services.iter().position(|s| s.service == spec.service) {
            return Ok(i);
        }
        let gaps = ChannelGaps::new(&spec.service);
        let seg = self.segment.as_mut().expect("a segment is open");
        seg.channels.push(None);
        seg.gaps.push(gaps.clone());
        self.gaps.push(gaps);
        self.seq.push(SeqState::default());
        self.services.push(spec);
        Ok(self.services.len() - 1)
    }

    /// Record `msg` from service `service` (an index into the services given
    /// to [`Recorder::create`]), received now.
    pub fn record<T: Message>(&mut self, service: usize, msg: &T) -> Result<(), RecorderError> {
        self.record_at(service, msg, teleopd_bus::monotonic_ns())
    }

    /// Record `msg` with an explicit receipt time (CLOCK_MONOTONIC ns, like
    /// the bus headers; written as Unix-epoch `log_time`, see [`TimeBase`]).
    pub fn record_at<T: Message>(
        &mut self,
        service: usize,
        msg: &T,
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        self.write(service, msg, log_time_ns)
    }

    /// [`Recorder::record_at`] for a message of any kind.
    pub fn record_message_at(
        &mut self,
        service: usize,
        msg: &BusMessage,
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        self.write(service, msg.payload(), log_time_ns)
    }

    fn write(
        &mut self,
        service: usize,
        msg: &dyn Payload,
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        if self.failed {
            return Err(RecorderError::Failed);
        }
        let spec = self
            .services
            .get(service)
            .ok_or(RecorderError::BadService(service))?;
        if spec.kind != msg.kind() {
            return Err(RecorderError::WrongKind {
                service: spec.service.clone(),
                expected: spec.kind,
                got: msg.kind(),
            });
        }
        self.rotate_if_due(log_time_ns)?;
        self.count_gap(service, msg.header());
        let h = msg.header();
        // MCAP times on the file's clock; the JSON keeps the bus's monotonic times.
        let stamp = self.time.to_mcap(h.capture_time_ns);
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: h.sequence as u32,
            log_time: self.time.to_mcap(log_time_ns),
            publish_time: stamp,
        };
        let seg = self.segment.as_mut().expect("a segment is open");
        if seg.channels[service].is_none() {
            let fox = self.options.foxglove_channels;
            match add_channels(&mut seg.writer, &self.services[service], fox) {
                Ok(c) => seg.channels[service] = Some(c),
                Err(source) => return Err(self.fail(source)),
            }
        }
        let any: &dyn std::any::Any = msg;
        let view = any.downcast_ref::<HandLandmarks>().is_some_and(|l| {
            let state = &mut self.seq[service].view;
            let due = state.is_none_or(|(t, valid)| {
                valid != l.valid
                    || l.header.capture_time_ns.saturating_sub(t) >= MIN_VIEW_INTERVAL_NS
                    || l.header.capture_time_ns < t
            });
            if due {
                *state = Some((l.header.capture_time_ns, l.valid));
            }
            due
        });
        let seg = self.segment.as_mut().expect("a segment is open");
        let ch = seg.channels[service].as_ref().expect("created above");
        let spec = &self.services[service];
        let buf = &mut self.scratch;
        let frame = &mut self.seq[service].frame;
        let time = self.time;
        let result = (|| {
            msg.encode_into(buf);
            seg.writer.write_to_known_channel(&header(ch.main), buf)?;
            if let Some(w) = any.downcast_ref::<WristPose>()
                && let Some(tf) = ch.tf
            {
                foxglove::wrist_transform(w, stamp, buf);
                seg.writer.write_to_known_channel(&header(tf), buf)?;
            }
            if let Some(l) = any.downcast_ref::<HandLandmarks>()
                && view
            {
                if let Some(tf) = ch.tf {
                    foxglove::landmarks_transform(l, stamp, buf);
                    seg.writer.write_to_known_channel(&header(tf), buf)?;
                }
                if let Some(sc) = ch.scene {
                    foxglove::landmarks_scene(l, stamp, buf);
                    seg.writer.write_to_known_channel(&header(sc), buf)?;
                }
            }
            if let Some(s) = any.downcast_ref::<HandState>()
                && let Some(js) = ch.joint_state
            {
                foxglove::joint_state_cdr(s, &spec.joint_names, stamp, spec.effort_scale, buf);
                seg.writer.write_to_known_channel(&header(js), buf)?;
            }
            if let Some(m) = any.downcast_ref::<HandImageLandmarks>()
                && let Some(an) = ch.annotations
            {
                // One drawing per frame, stamped like the frame's image.
                let log_time = time.to_mcap(log_time_ns);
                frame.push(m, |hands| {
                    write_annotations(&mut seg.writer, an, hands, time, log_time, buf)
                })?;
            }
            Ok(())
        })();
        self.messages += 1;
        result.map_err(|source| self.fail(source))
    }

    /// Record a camera frame on `topic` as `foxglove.RawImage` (protobuf; the
    /// channel is created on first use), received at `log_time_ns`. Sequence
    /// gaps are counted per topic like those of the bus streams. Copies the
    /// pixels once; [`Recorder::record_image_buffer`] does not.
    pub fn record_image(
        &mut self,
        topic: &str,
        info: &ImageInfo<'_>,
        pixels: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        let mut buf = std::mem::take(&mut self.scratch);
        image::raw_image(&self.stamped(info), pixels, &mut buf);
        let r = self.write_image(topic, info, &buf, log_time_ns);
        self.scratch = buf;
        r
    }

    /// [`Recorder::record_image`] without copying the pixels: the message
    /// header goes into the buffer's headroom.
    pub fn record_image_buffer(
        &mut self,
        topic: &str,
        info: &ImageInfo<'_>,
        buf: &mut ImageBuffer,
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        let message = buf.message(&self.stamped(info));
        self.write_image(topic, info, message, log_time_ns)
    }

    /// `info` with its capture time on the file's clock (the RawImage timestamp).
    fn stamped<'a>(&self, info: &ImageInfo<'a>) -> ImageInfo<'a> {
        ImageInfo {
            capture_time_ns: self.time.to_mcap(info.capture_time_ns),
            ..*info
        }
    }

    /// An encoded camera frame (`format`: `jpeg`, `png`) as
    /// `foxglove.CompressedImage` on `topic`; `info` gives its sequence,
    /// capture time and frame id (its sizes are in the encoded data).
    pub fn record_compressed_image(
        &mut self,
        topic: &str,
        info: &ImageInfo<'_>,
        format: &str,
        data: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        let mut buf = std::mem::take(&mut self.scratch);
        image::compressed_image(&self.stamped(info), format, data, &mut buf);
        let r = self.write_frame(topic, info, &buf, log_time_ns, ImageSchema::Compressed);
        self.scratch = buf;
        r
    }

    fn write_image(
        &mut self,
        topic: &str,
        frame: &ImageInfo<'_>,
        message: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecorderError> {
        self.write_frame(topic, frame, message, log_time_ns, ImageSchema::Raw)
    }

    fn write_frame(
        &mut self,
        topic: &str,
        frame: &ImageInfo<'_>,
        message: &[u8],
        log_time_ns: u64,
        schema: ImageSchema,
    ) -> Result<(), RecorderError> {
        if self.failed {
            return Err(RecorderError::Failed);
        }
        self.rotate_if_due(log_time_ns)?;
        let track = match self.images.iter().position(|(g, _)| g.service == topic) {
            Some(i) => i,
            None => {
                self.images.push((ChannelGaps::new(topic), None));
                self.images.len() - 1
            }
        };
        let seg = self.segment.as_mut().expect("a segment is open");
        let slot = match seg.images.iter().position(|(_, g)| g.service == topic) {
            Some(i) => i,
            None => {
                let (name, descriptor) = match schema {
                    ImageSchema::Raw => (RAW_IMAGE_SCHEMA_NAME, raw_image_descriptor()),
                    ImageSchema::Compressed => (
                        image::COMPRESSED_IMAGE_SCHEMA_NAME,
                        image::compressed_image_descriptor(),
                    ),
                };
                let added = seg
                    .writer
                    .add_schema(name, "protobuf", &descriptor)
                    .and_then(|schema| {
                        let mut meta = BTreeMap::new();
                        meta.insert("teleopd.type".into(), "CameraFrame".into());
                        seg.writer.add_channel(schema, topic, "protobuf", &meta)
                    });
                let channel = added.map_err(|source| self.fail(source))?;
                let seg = self.segment.as_mut().expect("a segment is open");
                seg.images.push((channel, ChannelGaps::new(topic)));
                seg.images.len() - 1
            }
        };
        let seg = self.segment.as_mut().expect("a segment is open");
        let (session_gaps, last) = &mut self.images[track];
        let prev = last.replace(frame.sequence);
        for g in [session_gaps, &mut seg.images[slot].1] {
            g.count(0, prev, frame.sequence);
        }
        let header = MessageHeader {
            channel_id: seg.images[slot].0,
            sequence: frame.sequence as u32,
            log_time: self.time.to_mcap(log_time_ns),
            publish_time: self.time.to_mcap(frame.capture_time_ns),
        };
        let result = seg.writer.write_to_known_channel(&header, message);
        self.messages += 1;
        result.map_err(|source| self.fail(source))
    }

    /// Sequence gaps per camera topic since the session started.
    pub fn image_gaps(&self) -> impl Iterator<Item = &ChannelGaps> {
        self.images.iter().map(|(g, _)| g)
    }

    fn fail(&mut self, source: mcap::McapError) -> RecorderError {
        self.failed = true;
        let path = self
            .segment
            .as_ref()
            .map(|s| s.path.clone())
            .unwrap_or_default();
        RecorderError::Write { path, source }
    }

    fn count_gap(&mut self, service: usize, h: &teleopd_ipc_schemas::Header) {
        let last = self.seq[service].last.insert(h.source_id, h.sequence);
        let seg = self.segment.as_mut().expect("a segment is open");
        for g in [&mut self.gaps[service], &mut seg.gaps[service]] {
            g.count(h.source_id, last, h.sequence);
        }
    }

    fn rotate_if_due(&mut self, now_ns: u64) -> Result<(), RecorderError> {
        let seg = self.segment.as_ref().expect("a segment is open");
        let by_size = self
            .options
            .rotate_bytes
            .is_some_and(|b| seg.writer_pos() >= b);
        let by_time = self
            .options
            .rotate_duration
            .is_some_and(|d| now_ns.saturating_sub(seg.opened_ns) >= d.as_nanos() as u64);
        if by_size || by_time {
            self.close_segment()?;
            self.index += 1;
            self.open_segment(now_ns)?;
        }
        Ok(())
    }

    fn close_segment(&mut self) -> Result<(), RecorderError> {
        let Some(mut seg) = self.segment.take() else {
            return Ok(());
        };
        let werr = |source| RecorderError::Write {
            path: seg.path.clone(),
            source,
        };
        // Streams with a channel in this file (a message, or a drop).
        let present = seg
            .gaps
            .iter()
            .zip(&seg.channels)
            .filter(|(g, c)| c.is_some() || g.dropped > 0)
            .map(|(g, _)| g);
        let result = seg
            .writer
            .write_metadata(&gaps_metadata(
                present.chain(seg.images.iter().map(|(_, g)| g)),
            ))
            .and_then(|_| seg.writer.finish().map(|_| ()));
        if let Err(e) = result {
            self.failed = true;
            return Err(werr(e));
        }
        let mut inner = seg.writer.into_inner().inner;
        inner.flush().map_err(|e| {
            self.failed = true;
            werr(e.into())
        })
    }

    /// Call periodically (the run loop does after every wake): closes the open
    /// chunk and flushes the file when `flush_interval` has passed, and rotates
    /// by duration even when no messages arrive.
    pub fn tick(&mut self) -> Result<(), RecorderError> {
        if self.failed {
            return Err(RecorderError::Failed);
        }
        let now = teleopd_bus::monotonic_ns();
        self.rotate_if_due(now)?;
        let seg = self.segment.as_mut().expect("a segment is open");
        if now.saturating_sub(seg.last_flush_ns) >= self.options.flush_interval.as_nanos() as u64 {
            self.flush()?;
        }
        Ok(())
    }

    /// Close the open chunk and flush it to the file now.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        if self.failed {
            return Err(RecorderError::Failed);
        }
        let seg = self.segment.as_mut().expect("a segment is open");
        seg.last_flush_ns = teleopd_bus::monotonic_ns();
        let r = seg.writer.flush();
        let open = seg.path.clone();
        r.map_err(|source| self.fail(source))?;
        self.enforce_size_cap(&open);
        Ok(())
    }

    /// Delete the oldest `.mcap` files of the output directory until it is
    /// under [`RecorderOptions::max_total_bytes`], never `open`. A directory
    /// that cannot be listed or a file that cannot be deleted is logged, not
    /// an error: recording goes on.
    fn enforce_size_cap(&mut self, open: &Path) {
        let Some(cap) = self.options.max_total_bytes else {
            return;
        };
        match prune_oldest(&self.out_dir, open, cap) {
            Ok(p) => {
                for (path, bytes) in &p.deleted {
                    tracing::info!(
                        "recorder: deleted {} ({bytes} bytes) to keep {} under {cap} bytes",
                        path.display(),
                        self.out_dir.display()
                    );
                    self.deleted.files += 1;
                    self.deleted.bytes += bytes;
                }
                if p.total > cap && !self.cap_warned {
                    self.cap_warned = true;
                    tracing::warn!(
                        "recorder: {} holds {} bytes, over its {cap}-byte cap, with nothing left to delete but the open file (make rotate_mib smaller than max_total_mib)",
                        self.out_dir.display(),
                        p.total
                    );
                }
            }
            Err(e) => tracing::warn!("recorder: size cap of {}: {e}", self.out_dir.display()),
        }
    }

    /// Old files deleted so far to stay under the size cap.
    pub fn deleted(&self) -> Deleted {
        self.deleted
    }

    /// The clock of this recording's MCAP times.
    pub fn time_base(&self) -> TimeBase {
        self.time
    }

    /// Count `n` messages of service `service` that were received but not
    /// written (the caller's queue was full). They still show as gaps when
    /// the next message of their source is recorded.
    pub fn count_dropped(&mut self, service: usize, n: u64) {
        if let Some(g) = self.gaps.get_mut(service) {
            g.dropped += n;
        }
        if let Some(g) = self
            .segment
            .as_mut()
            .and_then(|seg| seg.gaps.get_mut(service))
        {
            g.dropped += n;
        }
    }

    /// Sequence gaps per service since the session started.
    pub fn gaps(&self) -> &[ChannelGaps] {
        &self.gaps
    }

    /// The files written so far (the last is open).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    pub fn services(&self) -> &[ServiceSpec] {
        &self.services
    }

    /// Messages recorded (bus messages and raw writes, not derived channels).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// The annotations of frames whose last hand never came (a message lost
    /// just before the end), so the file has every frame's drawing.
    fn draw_waiting_frames(&mut self) -> Result<(), RecorderError> {
        let now = self.time.to_mcap(teleopd_bus::monotonic_ns());
        let time = self.time;
        let Some(seg) = self.segment.as_mut() else {
            return Ok(());
        };
        let buf = &mut self.scratch;
        for (state, ch) in self.seq.iter_mut().zip(&seg.channels) {
            let Some(an) = ch.as_ref().and_then(|c| c.annotations) else {
                continue;
            };
            let written = state
                .frame
                .flush(|hands| write_annotations(&mut seg.writer, an, hands, time, now, buf));
            if let Err(source) = written {
                self.failed = true;
                return Err(RecorderError::Write {
                    path: seg.path.clone(),
                    source,
                });
            }
        }
        Ok(())
    }

    /// Write the gaps metadata, the summary and footer, and close the file.
    pub fn finish(mut self) -> Result<RecordingSummary, RecorderError> {
        if !self.failed {
            self.draw_waiting_frames()?;
            self.close_segment()?;
        }
        Ok(RecordingSummary {
            files: std::mem::take(&mut self.files),
            messages: self.messages,
            deleted: self.deleted,
            gaps: std::mem::take(&mut self.gaps)
                .into_iter()
                .chain(self.images.drain(..).map(|(g, _)| g))
                .collect(),
        })
    }
}

/// One frame's `hands` as `foxglove.ImageAnnotations` on channel `an`,
/// stamped (timestamp and publish time) with the frame's capture time on the
/// file's clock: the stamp of that frame's image.
fn write_annotations(
    w: &mut McapWriter,
    an: u16,
    hands: &[HandImageLandmarks],
    time: TimeBase,
    log_time: u64,
    buf: &mut Vec<u8>,
) -> Result<(), mcap::McapError> {
    let first = &hands[0].header;
    let at = time.to_mcap(first.capture_time_ns);
    image_annotations::image_annotations(hands, at, buf);
    let h = MessageHeader {
        channel_id: an,
        sequence: first.sequence as u32,
        log_time,
        publish_time: at,
    };
    w.write_to_known_channel(&h, buf)
}

/// The schema(s) and channel(s) of one service in `w` (the writer deduplicates
/// schemas, so every service of a kind shares one).
fn add_channels(
    w: &mut McapWriter,
    s: &ServiceSpec,
    foxglove_channels: bool,
) -> Result<Channels, mcap::McapError> {
    let schema = serde_json::to_vec(&s.kind.json_schema()).expect("schema serialises");
    let schema = w.add_schema(s.kind.schema_name(), "jsonschema", &schema)?;
    let mut meta = BTreeMap::new();
    meta.insert("teleopd.type".into(), s.kind.type_name().into());
    let mut c = Channels {
        main: w.add_channel(schema, &s.service, "json", &meta)?,
        tf: None,
        scene: None,
        joint_state: None,
        annotations: None,
    };
    if !foxglove_channels {
        return Ok(c);
    }
    /// A derived channel's schema: name, schema encoding, schema, message encoding.
    type Derived = (&'static str, &'static str, &'static [u8], &'static str);
    const TF: Derived = (
        "foxglove.FrameTransforms",
        "jsonschema",
        foxglove::FRAME_TRANSFORMS_SCHEMA.as_bytes(),
        "json",
    );
    const SCENE: Derived = (
        "foxglove.SceneUpdate",
        "jsonschema",
        foxglove::SCENE_UPDATE_SCHEMA.as_bytes(),
        "json",
    );
    const ANNOTATIONS: Derived = (
        image_annotations::IMAGE_ANNOTATIONS_SCHEMA_NAME,
        "jsonschema",
        image_annotations::IMAGE_ANNOTATIONS_SCHEMA.as_bytes(),
        "json",
    );
    const JOINT_STATE: Derived = (
        "sensor_msgs/msg/JointState",
        "ros2msg",
        foxglove::JOINT_STATE_MSG.as_bytes(),
        "cdr",
    );
    let mut derived = |suffix: &str, (name, schema_encoding, schema, enc): Derived| {
        let id = w.add_schema(name, schema_encoding, schema)?;
        let mut meta = BTreeMap::new();
        meta.insert("teleopd.derived_from".into(), s.service.clone());
        w.add_channel(id, &format!("{}/{suffix}", s.service), enc, &meta)
    };
    if s.kind.is::<WristPose>() {
        c.tf = Some(derived("tf", TF)?);
    } else if s.kind.is::<HandLandmarks>() {
        c.tf = Some(derived("tf", TF)?);
        c.scene = Some(derived("scene", SCENE)?);
    } else if s.kind.is::<HandState>() {
        c.joint_state = Some(derived("joint_state", JOINT_STATE)?);
    } else if s.kind.is::<HandImageLandmarks>() {
        c.annotations = Some(derived("annotations", ANNOTATIONS)?);
    }
    Ok(c)
}

impl Segment {
    /// Bytes handed to the file so far (the open chunk is counted when it closes).
    fn writer_pos(&self) -> u64 {
        self.pos.load(Ordering::Relaxed)
    }
}

/// The `teleopd.gaps` metadata record: per topic, `messages=<n> gaps=<n>
/// resets=<n> dropped=<n>` plus `<topic>#<source_id>` = missing messages of
/// that source.
pub(crate) fn gaps_metadata<'a>(gaps: impl IntoIterator<Item = &'a ChannelGaps>) -> Metadata {
    let mut metadata = BTreeMap::new();
    for g in gaps {
        metadata.insert(
            g.service.clone(),
            format!(
                "messages={} gaps={} resets={} dropped={}",
                g.messages, g.gaps, g.resets, g.dropped
            ),
        );
        for (src, n) in &g.by_source {
            metadata.insert(format!("{}#{src:08x}", g.service), n.to_string());
        }
    }
    Metadata {
        name: "teleopd.gaps".into(),
        metadata,
    }
}

/// What [`prune_oldest`] did.
struct Pruned {
    deleted: Vec<(PathBuf, u64)>,
    /// Bytes of `.mcap` files left in the directory.
    total: u64,
}

/// Delete the oldest `.mcap` files in `dir` (by modification time, then
/// name) until their total is at most `cap` bytes; `open` is never deleted.
fn prune_oldest(dir: &Path, open: &Path, cap: u64) -> std::io::Result<Pruned> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let path = e.path();
        if path.extension().is_none_or(|x| x != "mcap") {
            continue;
        }
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let mtime = meta.modified().unwrap_or(UNIX_EPOCH);
        files.push((mtime, path, meta.len()));
    }
    files.sort();
    let mut total: u64 = files.iter().map(|f| f.2).sum();
    let mut deleted = Vec::new();
    for (_, path, len) in files {
        if total <= cap {
            break;
        }
        if path == open {
            continue;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => {
                total -= len;
                deleted.push((path, len));
            }
            Err(e) => tracing::warn!("recorder: cannot delete {}: {e}", path.display()),
        }
    }
    Ok(Pruned { deleted, total })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_jumps_near_u64_max_are_resets_not_gaps() {
        let mut g = ChannelGaps::new("t");
        g.count(1, None, 10);
        g.count(1, Some(10), 12);
        assert_eq!((g.gaps, g.resets), (1, 0));
        // A sender whose numbering jumps near u64::MAX: a reset, not 1.8e19 lost.
        g.count(1, Some(12), u64::MAX - 5);
        g.count(1, Some(u64::MAX - 5), u64::MAX - 4);
        g.count(1, Some(u64::MAX - 4), 3);
        assert_eq!((g.messages, g.gaps, g.resets), (5, 1, 2));
        assert_eq!(g.by_source.get(&1), Some(&1));
        // The largest jump still counted as loss.
        let max = teleopd_ipc_schemas::MAX_SEQUENCE_GAP;
        g.count(2, Some(0), max + 1);
        g.count(3, Some(0), max + 2);
        assert_eq!((g.gaps, g.resets), (1 + max, 3));
    }

    #[test]
    fn pruning_deletes_the_oldest_files_but_never_the_open_one() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, len: usize| {
            let p = dir.path().join(name);
            std::fs::write(&p, vec![0u8; len]).unwrap();
            // Distinct modification times, in creation order.
            std::thread::sleep(Duration::from_millis(15));
            p
        };
        let a = write("a-0.mcap", 400);
        let b = write("b-0.mcap", 400);
        let other = write("notes.txt", 5000);
        let c = write("c-0.mcap", 400);
        let p = prune_oldest(dir.path(), &c, 900).unwrap();
        assert_eq!(p.deleted, vec![(a.clone(), 400)]);
        assert_eq!(p.total, 800);
        assert!(!a.exists() && b.exists() && c.exists() && other.exists());
        // Over the cap with only the open file left: it stays.
        let p = prune_oldest(dir.path(), &c, 100).unwrap();
        assert_eq!(p.deleted, vec![(b, 400)]);
        assert_eq!(p.total, 400);
        assert!(c.exists());
    }
}

/// Which protobuf schema a camera topic's frames are written with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ImageSchema {
    Raw,
    Compressed,
}
