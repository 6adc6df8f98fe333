//! Reading a recording back: its protocol messages in file order and what each channel holds,
//! for replay, `acr camera --driver replay` and tests. A file cut short is read up to its last
//! complete record.

use std::collections::BTreeMap;
use std::path::Path;

use acr_protocol::keys::Key;
use acr_protocol::{decode, Frame, RigId};
use anyhow::Context;

use crate::{Role, META_KEY, META_ROLE, PROTOCOL_ENCODING, SCHEMA_PREFIX};

/// One protocol message read back from a recording.
pub struct Recorded {
    /// The message type (`Frame`), from the channel's schema `acr.v1.Frame`.
    pub message_type: String,
    pub key: String,
    pub role: Role,
    pub log_time: u64,
    pub bytes: Vec<u8>,
}

/// Per channel: what it is and how many messages it holds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// A recording read back: its protocol messages in file order, every channel, and whether it was
/// closed cleanly (summary and footer) or ends early (a killed recorder).
pub struct Contents {
    pub protocol: Vec<Recorded>,
    pub channels: Vec<ChannelInfo>,
    pub messages: u64,
    pub chunks: Option<usize>,
    /// Why reading stopped before the end, for a file without a clean end.
    pub truncated: Option<String>,
}

/// The frames a rig's camera served in a recording, in recorded order: capture replies and
/// `camera/frame` publications, each capture once (the two carry the same frame, same `seq`).
pub fn camera_frames(contents: &Contents, rig: &RigId) -> anyhow::Result<Vec<Frame>> {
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
        let frame: Frame = decode(&m.bytes).with_context(|| format!("a recorded frame on {}", m.key))?;
        if seen.insert(frame.seq) {
            frames.push(frame);
        }
    }
    Ok(frames)
}

/// Read a recording; a file cut short is read up to its last complete record.
pub fn read(path: &Path) -> anyhow::Result<Contents> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let chunks = match mcap::Summary::read(&bytes) {
        Ok(summary) => summary.map(|s| s.chunk_indexes.len()),
        Err(_) => None,
    };
    let mut contents = Contents { protocol: Vec::new(), channels: Vec::new(), messages: 0, chunks, truncated: None };
    let mut by_channel: BTreeMap<u16, usize> = BTreeMap::new();
    let stream = mcap::MessageStream::new(&bytes).context("not an MCAP file")?;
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
