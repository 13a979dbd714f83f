//! Reading recordings back: [`inspect`] a finished file, [`recover`] a damaged one.

use std::collections::BTreeMap;
use std::fmt;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use serde::Serialize;

use crate::recorder::{CONFIG_MEDIA_TYPE, ChannelGaps, gaps_metadata};

#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error("`{path}`: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("`{path}`: not an MCAP file")]
    NotMcap { path: PathBuf },
    #[error("`{path}`: truncated at byte {at} of {size}; run `teleopd recover`")]
    Truncated { path: PathBuf, at: u64, size: u64 },
    #[error("`{path}`: damaged at byte {at} ({message}); run `teleopd recover`")]
    Corrupt {
        path: PathBuf,
        at: u64,
        message: String,
    },
    #[error("`{path}`: nothing readable to recover")]
    NothingToRecover { path: PathBuf },
    #[error("writing `{path}`: {}", crate::recorder::describe(source))]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
}

/// One readable record: top-level, or from inside a chunk.
enum Item<'a> {
    Record(Record<'a>),
}

struct Scan<'a> {
    items: Vec<Item<'a>>,
    /// End of the last record read whole.
    good_end: u64,
    /// Where reading stopped early, and why.
    stopped: Option<(u64, String)>,
    /// A footer and the closing magic were read.
    complete: bool,
}

fn scan(buf: &[u8]) -> Option<Scan<'_>> {
    let magic = mcap::MAGIC;
    if buf.len() < magic.len() || &buf[..magic.len()] != magic {
        return None;
    }
    let mut s = Scan {
        items: Vec::new(),
        good_end: magic.len() as u64,
        stopped: None,
        complete: false,
    };
    let mut pos = magic.len();
    loop {
        if buf.len() - pos < 9 {
            s.stopped = Some((pos as u64, "file ends before the footer".into()));
            return Some(s);
        }
        let op = buf[pos];
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let start = pos + 9;
        if len > (buf.len() - start) as u64 {
            s.stopped = Some((pos as u64, "record runs past the end of the file".into()));
            return Some(s);
        }
        let end = start + len as usize;
        let record = match mcap::parse_record(op, &buf[start..end]) {
            Ok(r) => r,
            Err(e) => {
                s.stopped = Some((pos as u64, e.to_string()));
                return Some(s);
            }
        };
        match record {
            Record::Chunk { header, data } => {
                let inner: Result<Vec<_>, _> = mcap::read::ChunkReader::new(header, &data)
                    .and_then(|r| r.collect::<Result<Vec<_>, _>>());
                match inner {
                    Ok(records) => s
                        .items
                        .extend(records.into_iter().map(|r| Item::Record(r.into_owned()))),
                    Err(e) => {
                        s.stopped = Some((pos as u64, format!("bad chunk: {e}")));
                        return Some(s);
                    }
                }
            }
            Record::Footer(_) => {
                s.good_end = end as u64;
                s.complete = &buf[end..] == magic;
                if !s.complete {
                    s.stopped = Some((end as u64, "no closing magic after the footer".into()));
                }
                return Some(s);
            }
            other => s.items.push(Item::Record(other)),
        }
        s.good_end = end as u64;
        pos = end;
    }
}

pub(crate) fn read(path: &Path) -> Result<Vec<u8>, InspectError> {
    std::fs::read(path).map_err(|source| InspectError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// What [`recover`] saved.
#[derive(Debug, Clone, Serialize)]
pub struct RecoverReport {
    pub messages_recovered: u64,
    pub channels: usize,
    /// Bytes after the last readable record (the open chunk, a partial record).
    pub lost_bytes: u64,
    /// Where reading stopped, when the input was damaged or truncated.
    pub truncated_at: Option<u64>,
    /// Whether the input already was a complete file.
    pub input_complete: bool,
    /// Whether `teleopd.gaps` was missing and recomputed from the messages.
    pub gaps_recomputed: bool,
}

impl fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "recovered {} messages on {} channels",
            self.messages_recovered, self.channels
        )?;
        match self.truncated_at {
            Some(at) => write!(
                f,
                "; input damaged or truncated at byte {at}, {} bytes lost",
                self.lost_bytes
            ),
            None => write!(f, "; input was complete, nothing lost"),
        }
    }
}

/// Rewrite every readable record of a damaged or truncated MCAP file (e.g. one
/// left by a SIGKILLed recorder: no summary, maybe a partial chunk) into a
/// valid, indexed file at `output`. Reading stops at the first damaged record.
/// Metadata and attachments are kept; a missing `teleopd.gaps` record is
/// recomputed from the recovered messages' headers.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, InspectError> {
    let buf = read(input)?;
    let scan = scan(&buf).ok_or_else(|| InspectError::NotMcap {
        path: input.to_path_buf(),
    })?;
    let out_err = |source| InspectError::Write {
        path: output.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(output).map_err(|source| InspectError::Io {
        path: output.to_path_buf(),
        source,
    })?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .compression(Some(mcap::Compression::Lz4))
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(out_err)?;
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut schema_names: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (u16, bool, String)> = BTreeMap::new();
    let mut messages = 0u64;
    let mut had_gaps = false;
    let mut gaps: BTreeMap<String, (ChannelGaps, BTreeMap<u32, u64>)> = BTreeMap::new();
    for Item::Record(r) in scan.items {
        match r {
            Record::Schema { header, data } => {
                if let std::collections::btree_map::Entry::Vacant(e) = schemas.entry(header.id) {
                    let id = w
                        .add_schema(&header.name, &header.encoding, &data)
                        .map_err(out_err)?;
                    e.insert(id);
                    schema_names.insert(header.id, header.name.clone());
                }
            }
            Record::Channel(c) => {
                if channels.contains_key(&c.id) {
                    continue;
                }
                let schema = if c.schema_id == 0 {
                    0
                } else {
                    match schemas.get(&c.schema_id) {
                        Some(&id) => id,
                        None => continue,
                    }
                };
                let teleopd = schema_names
                    .get(&c.schema_id)
                    .is_some_and(|n| n.starts_with("teleopd."))
                    && c.message_encoding == "json";
                let id = w
                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(out_err)?;
                channels.insert(c.id, (id, teleopd, c.topic.clone()));
            }
            Record::Message { header, data } => {
                let Some((id, teleopd, topic)) = channels.get(&header.channel_id) else {
                    continue;
                };
                w.write_to_known_channel(
                    &MessageHeader {
                        channel_id: *id,
                        ..header
                    },
                    &data,
                )
                .map_err(out_err)?;
                messages += 1;
                if *teleopd {
                    let (g, last) = gaps.entry(topic.clone()).or_insert_with(|| {
                        (
                            ChannelGaps {
                                service: topic.clone(),
                                ..Default::default()
                            },
                            BTreeMap::new(),
                        )
                    });
                    count_json_gap(g, last, &data);
                }
            }
            Record::Metadata(m) => {
                had_gaps |= m.name == "teleopd.gaps";
                w.write_metadata(&m).map_err(out_err)?;
            }
            Record::Attachment { header, data, .. } => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(out_err)?;
            }
            _ => {}
        }
    }
    let gaps_recomputed = !had_gaps;
    if gaps_recomputed {
        let list: Vec<ChannelGaps> = gaps.into_values().map(|(g, _)| g).collect();
        w.write_metadata(&gaps_metadata(&list)).map_err(out_err)?;
    }
    w.finish().map_err(out_err)?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner).map_err(|e| out_err(e.into()))?;
    Ok(RecoverReport {
        messages_recovered: messages,
        channels: channels.len(),
        lost_bytes: buf.len() as u64 - scan.good_end,
        truncated_at: scan.stopped.map(|(at, _)| at),
        input_complete: scan.complete,
        gaps_recomputed,
    })
}

fn count_json_gap(g: &mut ChannelGaps, last: &mut BTreeMap<u32, u64>, data: &[u8]) {
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    let h = &v["header"];
    let (Some(src), Some(seq)) = (h["source_id"].as_u64(), h["sequence"].as_u64()) else {
        return;
    };
    let src = src as u32;
    g.count(src, last.insert(src, seq), seq);
}

/// One channel of an [`Inspection`].
#[derive(Debug, Clone, Serialize)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub message_encoding: String,
    pub messages: u64,
    /// First and last log time (CLOCK_MONOTONIC ns); 0 without messages.
    pub first_log_time_ns: u64,
    pub last_log_time_ns: u64,
    /// Messages per second between the first and the last.
    pub rate_hz: f64,
}

/// A summary of a finished recording.
#[derive(Debug, Clone, Serialize)]
pub struct Inspection {
    pub path: PathBuf,
    pub file_size: u64,
    pub messages: u64,
    pub start_log_time_ns: u64,
    pub end_log_time_ns: u64,
    pub duration_s: f64,
    pub channels: Vec<ChannelInfo>,
    /// The `teleopd.session` metadata.
    pub session: BTreeMap<String, String>,
    /// The `teleopd.gaps` metadata (absent in a recovered file's source).
    pub gaps: BTreeMap<String, String>,
    pub config_name: Option<String>,
    pub config_text: Option<String>,
    /// Names of all attachments.
    pub attachments: Vec<String>,
}

/// Read a finished recording. Truncated or damaged files are an error that
/// says where, and to run `teleopd recover`.
pub fn inspect(path: &Path) -> Result<Inspection, InspectError> {
    inspect_bytes(path, &read(path)?)
}

/// [`inspect`] of a file already read into `buf`.
pub(crate) fn inspect_bytes(path: &Path, buf: &[u8]) -> Result<Inspection, InspectError> {
    let p = || path.to_path_buf();
    let scan = scan(buf).ok_or_else(|| InspectError::NotMcap { path: p() })?;
    if !scan.complete {
        let (at, message) = scan.stopped.unwrap_or((scan.good_end, String::new()));
        let truncated =
            message.contains("end of the file") || message.contains("before the footer");
        return Err(if truncated {
            InspectError::Truncated {
                path: p(),
                at,
                size: buf.len() as u64,
            }
        } else {
            InspectError::Corrupt {
                path: p(),
                at,
                message,
            }
        });
    }
    let mut schema_names = BTreeMap::new();
    let mut chans: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let mut i = Inspection {
        path: p(),
        file_size: buf.len() as u64,
        messages: 0,
        start_log_time_ns: 0,
        end_log_time_ns: 0,
        duration_s: 0.0,
        channels: Vec::new(),
        session: BTreeMap::new(),
        gaps: BTreeMap::new(),
        config_name: None,
        config_text: None,
        attachments: Vec::new(),
    };
    let (mut start, mut end) = (u64::MAX, 0u64);
    for Item::Record(r) in scan.items {
        match r {
            Record::Schema { header, .. } => {
                schema_names.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                chans.entry(c.id).or_insert_with(|| ChannelInfo {
                    topic: c.topic,
                    schema: schema_names.get(&c.schema_id).cloned().unwrap_or_default(),
                    message_encoding: c.message_encoding,
                    messages: 0,
                    first_log_time_ns: 0,
                    last_log_time_ns: 0,
                    rate_hz: 0.0,
                });
            }
            Record::Message { header, .. } => {
                let t = header.log_time;
                start = start.min(t);
                end = end.max(t);
                i.messages += 1;
                if let Some(c) = chans.get_mut(&header.channel_id) {
                    if c.messages == 0 || t < c.first_log_time_ns {
                        c.first_log_time_ns = t;
                    }
                    c.last_log_time_ns = c.last_log_time_ns.max(t);
                    c.messages += 1;
                }
            }
            Record::Metadata(m) => match m.name.as_str() {
                "teleopd.session" => i.session = m.metadata,
                "teleopd.gaps" => i.gaps = m.metadata,
                _ => {}
            },
            Record::Attachment { header, data, .. } => {
                if header.media_type == CONFIG_MEDIA_TYPE && i.config_text.is_none() {
                    i.config_name = Some(header.name.clone());
                    i.config_text = Some(String::from_utf8_lossy(&data).into_owned());
                }
                i.attachments.push(header.name);
            }
            _ => {}
        }
    }
    if i.messages > 0 {
        i.start_log_time_ns = start;
        i.end_log_time_ns = end;
        i.duration_s = (end - start) as f64 * 1e-9;
    }
    i.channels = chans
        .into_values()
        .map(|mut c| {
            let span = c.last_log_time_ns.saturating_sub(c.first_log_time_ns) as f64 * 1e-9;
            if c.messages > 1 && span > 0.0 {
                c.rate_hz = (c.messages - 1) as f64 / span;
            }
            c
        })
        .collect();
    Ok(i)
}

impl fmt::Display for Inspection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.path.display())?;
        writeln!(
            f,
            "  {} bytes, {} messages, {:.3} s (log time = CLOCK_MONOTONIC)",
            self.file_size, self.messages, self.duration_s
        )?;
        if let Some(t) = self.session.get("start_wall_time") {
            let host = self.session.get("host").map(String::as_str).unwrap_or("?");
            writeln!(f, "  started {t} on {host}")?;
        }
        writeln!(f, "  channels:")?;
        for c in &self.channels {
            writeln!(
                f,
                "    {:<40} {:>8} msgs {:>9.1} Hz  {} ({})",
                c.topic, c.messages, c.rate_hz, c.schema, c.message_encoding
            )?;
        }
        let gaps: Vec<_> = self.gaps.iter().filter(|(k, _)| !k.contains('#')).collect();
        if !gaps.is_empty() {
            writeln!(f, "  sequence gaps:")?;
            for (k, v) in gaps {
                writeln!(f, "    {k:<40} {v}")?;
            }
        }
        if !self.attachments.is_empty() {
            writeln!(f, "  attachments: {}", self.attachments.join(", "))?;
        }
        if let Some(name) = &self.config_name {
            writeln!(f, "  config: {name}")?;
        }
        Ok(())
    }
}
