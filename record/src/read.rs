//! Reading a recording back: its protocol messages in file order and what each channel holds,
//! for replay, `acr camera --driver replay` and tests. A file cut short is read up to its last
//! complete record.

use std::collections::BTreeMap;
use std::path::Path;

use acr_protocol::keys::Key;
use acr_protocol::{decode, DecodeError, Frame, RigId};

use crate::{Role, META_KEY, META_ROLE, PROTOCOL_ENCODING, SCHEMA_PREFIX};

/// Why a recording could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("reading {}", path.display())]
    File {
        /// The recording.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start as MCAP.
    #[error("not an MCAP file")]
    NotMcap(#[source] mcap::McapError),
    /// A recorded message does not decode as its type.
    #[error("a recorded frame on {key}")]
    Decode {
        /// The key it was recorded on.
        key: String,
        /// Why.
        #[source]
        source: DecodeError,
    },
}

/// One protocol message read back from a recording.
pub struct Recorded {
    /// The message type (`Frame`), from the channel's schema `acr.v1.Frame`.
    pub message_type: String,
    /// The Zenoh key it travelled on.
    pub key: String,
    /// What it was on its key.
    pub role: Role,
    /// When it was recorded, nanoseconds since the Unix epoch.
    pub log_time: u64,
    /// Its CBOR bytes, exactly as they travelled.
    pub bytes: Vec<u8>,
}

/// Per channel: what it is and how many messages it holds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ChannelInfo {
    /// The channel's topic.
    pub topic: String,
    /// Its schema's name (empty without one).
    pub schema: String,
    /// Its schema's encoding (empty without one).
    pub schema_encoding: String,
    /// How its messages are encoded (`cbor` for protocol messages, `json` for views).
    pub message_encoding: String,
    /// How many messages it holds.
    pub messages: u64,
}

/// A recording read back: its protocol messages in file order, every channel, and whether it was
/// closed cleanly (summary and footer) or ends early (a killed recorder).
pub struct Contents {
    /// The protocol messages, in file order.
    pub protocol: Vec<Recorded>,
    /// Every channel, in the order first seen.
    pub channels: Vec<ChannelInfo>,
    /// Messages of every channel.
    pub messages: u64,
    /// Chunks, from the summary (none without one).
    pub chunks: Option<usize>,
    /// Why reading stopped before the end, for a file without a clean end.
    pub truncated: Option<String>,
}

/// The frames a rig's camera served in a recording, in recorded order: capture replies and
/// `camera/frame` publications, each capture once (the two carry the same frame, same `seq`).
pub fn camera_frames(contents: &Contents, rig: &RigId) -> Result<Vec<Frame>, ReadError> {
    let mut seen = std::collections::HashSet::new();
    let mut frames = Vec::new();
    for m in &contents.protocol {
        let served = match Key::parse(&m.key) {
            Ok(Key::CameraCapture { rig: r }) => &r == rig && m.role == Role::Reply,
            Ok(Key::CameraFrame { rig: r }) => &r == rig && m.role == Role::Publication,
            _ => false,
        };
        if !served {
            continue;
        }
        let frame: Frame = decode(&m.bytes).map_err(|source| ReadError::Decode { key: m.key.clone(), source })?;
        if seen.insert(frame.seq) {
            frames.push(frame);
        }
    }
    Ok(frames)
}

/// Read a recording; a file cut short is read up to its last complete record.
pub fn read(path: &Path) -> Result<Contents, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::File { path: path.to_path_buf(), source })?;
    let chunks = match mcap::Summary::read(&bytes) {
        Ok(summary) => summary.map(|s| s.chunk_indexes.len()),
        Err(_) => None,
    };
    let mut contents = Contents { protocol: Vec::new(), channels: Vec::new(), messages: 0, chunks, truncated: None };
    let mut by_channel: BTreeMap<u16, usize> = BTreeMap::new();
    let stream = mcap::MessageStream::new(&bytes).map_err(ReadError::NotMcap)?;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                contents.truncated = Some(e.to_string());
                break;
            }
        };
        let channel = &message.channel;
        let index = *by_channel.entry(channel.id).or_insert_with(|| {
            contents.channels.push(ChannelInfo {
                topic: channel.topic.clone(),
                schema: channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                schema_encoding: channel.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
                message_encoding: channel.message_encoding.clone(),
                messages: 0,
            });
            contents.channels.len() - 1
        });
        contents.channels[index].messages += 1;
        contents.messages += 1;
        if channel.message_encoding != PROTOCOL_ENCODING {
            continue;
        }
        let key = channel.metadata.get(META_KEY);
        let role = channel.metadata.get(META_ROLE).and_then(|r| Role::parse(r));
        let message_type = channel.schema.as_ref().and_then(|s| s.name.strip_prefix(SCHEMA_PREFIX));
        if let (Some(key), Some(role), Some(message_type)) = (key, role, message_type) {
            contents.protocol.push(Recorded {
                message_type: message_type.to_string(),
                key: key.clone(),
                role,
                log_time: message.log_time,
                bytes: message.data.into_owned(),
            });
        }
    }
    if contents.chunks.is_none() && contents.truncated.is_none() {
        contents.truncated = Some("no summary: the recorder did not close the file".into());
    }
    Ok(contents)
}
