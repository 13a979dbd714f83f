//! Reading a finished recording back as typed bus messages, for `teleopd
//! replay` and `teleopd plot`.
//!
//! Only the `teleopd.*` JSON channels are read; the derived Foxglove / ROS 2
//! channels (`…/tf`, `…/scene`, `…/joint_state`, images) are skipped.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::codec::DecodeError;
use crate::file_reader::{self, FileRecord};
use crate::image::{ImageReadError, RecordedImage, read_image};
use crate::inspect::{InspectError, inspect_bytes, read};
use crate::kind::{BusMessage, MessageKind};
use crate::time_base::TimeBase;

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Inspect(#[from] InspectError),
    #[error("`{path}`: message at log time {log_time} on {topic}: not a valid {schema}: {source}")]
    BadMessage {
        path: PathBuf,
        log_time: u64,
        topic: String,
        schema: &'static str,
        source: DecodeError,
    },
    #[error("`{path}`: frame at log time {log_time} on {topic}: {source}")]
    BadImage {
        path: PathBuf,
        log_time: u64,
        topic: String,
        source: ImageReadError,
    },
}

/// A recorded camera frame of [`for_each_image`].
#[derive(Debug, Clone, Copy)]
pub struct ImageRecord<'a> {
    /// The MCAP message sequence (the frame's bus sequence, low 32 bits).
    pub sequence: u32,
    pub log_time: u64,
    pub image: RecordedImage<'a>,
}

/// Every recorded frame on `topic` (`foxglove.RawImage` or
/// `foxglove.CompressedImage` channels), in file order, to `visit` (which
/// returns false to stop). The file is checked as by [`read_session`].
pub fn for_each_image(
    path: &Path,
    topic: &str,
    mut visit: impl FnMut(ImageRecord<'_>) -> bool,
) -> Result<(), SessionError> {
    use crate::image::{COMPRESSED_IMAGE_SCHEMA_NAME, RAW_IMAGE_SCHEMA_NAME};
    let buf = read(path)?;
    inspect_bytes(path, &buf)?;
    let mut schemas: HashMap<u16, bool> = HashMap::new(); // id → compressed
    let mut channels: HashMap<u16, bool> = HashMap::new();
    let mut bad = None;
    file_reader::scan(&buf, |r| {
        match r {
            FileRecord::Schema { id, name, .. }
                if name == RAW_IMAGE_SCHEMA_NAME || name == COMPRESSED_IMAGE_SCHEMA_NAME =>
            {
                schemas.insert(id, name == COMPRESSED_IMAGE_SCHEMA_NAME);
            }
            FileRecord::Channel {
                id,
                schema_id,
                topic: t,
                ..
            } if t == topic => {
                if let Some(&compressed) = schemas.get(&schema_id) {
                    channels.insert(id, compressed);
                }
            }
            FileRecord::Message {
                channel_id,
                sequence,
                log_time,
                data,
                ..
            } => {
                let Some(&compressed) = channels.get(&channel_id) else {
                    return true;
                };
                match read_image(data, compressed) {
                    Ok(image) => {
                        return visit(ImageRecord {
                            sequence,
                            log_time,
                            image,
                        });
                    }
                    Err(source) => {
                        bad = Some(SessionError::BadImage {
                            path: path.to_path_buf(),
                            log_time,
                            topic: topic.to_string(),
                            source,
                        });
                        return false;
                    }
                }
            }
            _ => {}
        }
        true
    });
    match bad {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A recorded message: when the recorder received it, on which channel.
#[derive(Debug, Clone)]
pub struct SessionMessage {
    pub log_time: u64,
    /// Index into [`Session::channels`].
    pub channel: usize,
    pub msg: BusMessage,
}

#[derive(Debug, Clone)]
pub struct SessionChannel {
    pub topic: String,
    pub kind: MessageKind,
}

/// A whole recording, decoded.
#[derive(Debug, Clone)]
pub struct Session {
    pub channels: Vec<SessionChannel>,
    /// In log-time order.
    pub messages: Vec<SessionMessage>,
    /// The recorded `teleopd.toml`, when there is one.
    pub config_text: Option<String>,
    /// Attachments by name (the config, every hand spec).
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// The clock of `log_time`: Unix epoch, or CLOCK_MONOTONIC in files
    /// written before. Replay and plot use only differences of log times,
    /// which are the same in both.
    pub time_base: TimeBase,
}

impl Session {
    /// The channel index of `topic`, if it was recorded.
    pub fn channel(&self, topic: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.topic == topic)
    }
}

/// Read and decode a finished recording: the channels of the registry's
/// message kinds ([`MessageKind::ALL`]). A truncated or damaged file is an
/// error that says where (and to run `teleopd recover`); every length in the
/// file is checked before it is used (`file_reader`).
pub fn read_session(path: &Path) -> Result<Session, SessionError> {
    read_session_with(path, &MessageKind::ALL)
}

/// [`read_session`] of the channels whose schema is one of `kinds` (the
/// registry's and others, e.g. a plug-in's own message types).
pub fn read_session_with(path: &Path, kinds: &[MessageKind]) -> Result<Session, SessionError> {
    // Read once; `inspect` validates the whole file and words truncation /
    // damage errors.
    let buf = read(path)?;
    let info = inspect_bytes(path, &buf)?;
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut by_id: HashMap<u16, Option<usize>> = HashMap::new();
    let mut session = Session {
        channels: Vec::new(),
        messages: Vec::new(),
        config_text: info.config_text,
        attachments: BTreeMap::new(),
        time_base: info.time_base,
    };
    let mut bad = None;
    file_reader::scan(&buf, |r| {
        match r {
            FileRecord::Schema { id, name, .. } => {
                schemas.entry(id).or_insert_with(|| name.to_string());
            }
            FileRecord::Channel {
                id,
                schema_id,
                topic,
                message_encoding,
                ..
            } => {
                if by_id.contains_key(&id) {
                    return true;
                }
                let kind = schemas
                    .get(&schema_id)
                    .and_then(|name| MessageKind::find(kinds, name));
                let slot = match kind {
                    Some(kind) if message_encoding == "json" => {
                        session.channels.push(SessionChannel {
                            topic: topic.to_string(),
                            kind,
                        });
                        Some(session.channels.len() - 1)
                    }
                    _ => None,
                };
                by_id.insert(id, slot);
            }
            FileRecord::Message {
                channel_id,
                log_time,
                data,
                ..
            } => {
                let Some(Some(ci)) = by_id.get(&channel_id) else {
                    return true;
                };
                let ch = &session.channels[*ci];
                match ch.kind.decode(data) {
                    Ok(msg) => session.messages.push(SessionMessage {
                        log_time,
                        channel: *ci,
                        msg,
                    }),
                    Err(source) => {
                        bad = Some(SessionError::BadMessage {
                            path: path.to_path_buf(),
                            log_time,
                            topic: ch.topic.clone(),
                            schema: ch.kind.schema_name(),
                            source,
                        });
                        return false;
                    }
                }
            }
            FileRecord::Attachment { name, data, .. } => {
                session
                    .attachments
                    .entry(name.to_string())
                    .or_insert_with(|| data.to_vec());
            }
            FileRecord::Metadata { .. } => {}
        }
        true
    });
    if let Some(e) = bad {
        return Err(e);
    }
    session.messages.sort_by_key(|m| m.log_time);
    Ok(session)
}
