//! Writing a recording: a writer thread behind a bounded queue, so a slow disk drops recording
//! messages (with a warning), never holds up the job. Chunks are zstd-compressed and finished at
//! least every second, so a killed recorder leaves a file that MCAP readers read up to its last
//! complete chunk.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use acr_protocol::keys::Key;
use acr_protocol::{decode, encode, ControllerStatus, Frame, JobState, Message, MotionResult, PlatformState, Pose};

use crate::foxglove::{self, View};

/// Message encoding of the protocol channels.
pub const PROTOCOL_ENCODING: &str = "cbor";
/// Schema names of protocol channels: this prefix and the message type (`acr.v1.Frame`).
pub const SCHEMA_PREFIX: &str = "acr.v1.";
/// Channel metadata: the Zenoh key a message travelled on.
pub const META_KEY: &str = "key";
/// Channel metadata: the message's [`Role`] on its key.
pub const META_ROLE: &str = "role";
/// A chunk is finished once this much time has passed since the last one, or after this many
/// messages, whichever comes first; that bounds what a SIGKILL can lose.
const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
const FLUSH_MESSAGES: usize = 256;
/// Target uncompressed chunk size: about one RGB-D frame with its views at 640x480.
const CHUNK_SIZE: u64 = 4 << 20;
/// Messages waiting for the writer thread before callers drop new ones (a slow disk must not
/// stall the job); at 640x480 that is a few seconds of frames.
const QUEUE: usize = 64;

/// What a message was on its key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// A put (camera frames, platform states, controller statuses).
    Publication,
    /// A query's payload.
    Request,
    /// A query's reply.
    Reply,
    /// A query's error reply.
    Error,
}

/// Why a recording could not be started, or stopped before its end (a full disk).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file or its folder could not be made or looked at, or the writer thread not started.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The recording file could not be created.
    #[error("creating {}", path.display())]
    Create {
        /// The recording.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// MCAP did not write: `step` says what (`writing the MCAP header`, `finishing an MCAP
    /// chunk`, `writing the MCAP summary`).
    #[error("{step}")]
    Mcap {
        /// What was being written.
        step: &'static str,
        /// Why.
        #[source]
        source: mcap::McapError,
    },
    /// A message or a channel did not write.
    #[error(transparent)]
    Write(#[from] mcap::McapError),
    /// A Foxglove view did not encode.
    #[error(transparent)]
    View(#[from] serde_json::Error),
    /// The writer thread panicked.
    #[error("the MCAP writer thread panicked")]
    Panicked,
}

impl Role {
    /// The role's name in channel metadata (`publication`, `request`, `reply`, `error`).
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Publication => "publication",
            Role::Request => "request",
            Role::Reply => "reply",
            Role::Error => "error",
        }
    }

    /// The role named `s` ([`Role::as_str`]).
    pub fn parse(s: &str) -> Option<Role> {
        [Role::Publication, Role::Request, Role::Reply, Role::Error].into_iter().find(|r| r.as_str() == s)
    }

    /// The channel topic: the key itself for what agents publish or answer; requests and error
    /// replies get a suffix so that every topic carries one message type.
    fn topic(self, key: &str) -> String {
        match self {
            Role::Publication | Role::Reply => key.to_string(),
            Role::Request | Role::Error => format!("{key}/{}", self.as_str()),
        }
    }
}

/// The message type published on a key, for keys that carry publications.
pub fn publication_type(key: &Key) -> Option<&'static str> {
    match key {
        Key::CameraFrame { .. } => Some(Frame::NAME),
        Key::PlatformState { .. } => Some(PlatformState::NAME),
        Key::ControllerStatus { .. } => Some(ControllerStatus::NAME),
        _ => None,
    }
}

struct Entry {
    key: String,
    role: Role,
    type_name: &'static str,
    bytes: Vec<u8>,
    log_time: u64,
}

enum Command {
    Record(Entry),
    Finish,
}

/// A handle to a recording; cheap to clone, usable from any task. Recording is best effort: a
/// full queue or a failed writer drops messages (with a warning) rather than stall the caller.
#[derive(Clone)]
pub struct Recorder {
    tx: mpsc::SyncSender<Command>,
}

/// The writer thread of a recording; [`Recording::finish`] writes the summary and footer.
pub struct Recording {
    recorder: Recorder,
    thread: JoinHandle<Result<Stats, RecordError>>,
    path: PathBuf,
}

/// What a finished recording holds.
#[derive(Clone, Debug)]
pub struct Stats {
    /// Messages written, views included.
    pub messages: u64,
    /// Channels declared.
    pub channels: usize,
    /// Chunks written.
    pub chunks: usize,
    /// Sum of the message payloads, before compression.
    pub payload_bytes: u64,
    /// Size of the file.
    pub file_bytes: u64,
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const MB: f64 = 1e6;
        let ratio = self.payload_bytes as f64 / self.file_bytes.max(1) as f64;
        write!(
            f,
            "{} messages on {} channels in {} chunks, {:.1} MB ({:.1} MB of payload, compression {ratio:.2}x)",
            self.messages,
            self.channels,
            self.chunks,
            self.file_bytes as f64 / MB,
            self.payload_bytes as f64 / MB
        )
    }
}

impl Recording {
    /// Create `path` (and its folder) and start the writer thread. Should the writer fail (a full
    /// disk), `on_stop` hears why at once, on the writer thread; the job goes on without the
    /// recording and [`Recording::finish`] returns the error.
    pub fn create(path: &Path, on_stop: impl FnOnce(&RecordError) + Send + 'static) -> Result<Recording, RecordError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = File::create(path).map_err(|source| RecordError::Create { path: path.to_path_buf(), source })?;
        // Buffered chunks (no seeking back) so that the file only ever ends between records.
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .disable_seeking(true)
            .compression_threads(0)
            .library(concat!("acr ", env!("CARGO_PKG_VERSION")));
        let writer = options
            .create(BufWriter::new(file))
            .map_err(|source| RecordError::Mcap { step: "writing the MCAP header", source })?;
        let (tx, rx) = mpsc::sync_channel(QUEUE);
        let thread = std::thread::Builder::new().name("mcap-writer".into()).spawn(move || {
            let result = Writer::new(writer).run(rx);
            if let Err(e) = &result {
                // Said at once (the disk may be full), not only when the job ends.
                on_stop(e);
            }
            result
        })?;
        Ok(Recording { recorder: Recorder { tx }, thread, path: path.to_path_buf() })
    }

    /// A handle that records into this recording.
    pub fn recorder(&self) -> Recorder {
        self.recorder.clone()
    }

    /// Write what is queued, the summary and the footer; the file is complete afterwards.
    pub fn finish(self) -> Result<Stats, RecordError> {
        // A writer that already failed has hung up; its error comes out of join below.
        let _ = self.recorder.tx.send(Command::Finish);
        let mut stats = self.thread.join().map_err(|_| RecordError::Panicked)??;
        stats.file_bytes = std::fs::metadata(&self.path)?.len();
        Ok(stats)
    }
}

impl Recorder {
    /// Record a typed message sent or received on `key`.
    pub fn message<M: Message>(&self, key: &Key, role: Role, msg: &M) {
        self.raw(key.expr(), role, M::NAME, encode(msg));
    }

    /// Record a payload exactly as it travelled.
    pub fn raw(&self, key: String, role: Role, type_name: &'static str, bytes: Vec<u8>) {
        let entry = Entry { key, role, type_name, bytes, log_time: acr_protocol::now_ns() };
        match self.tx.try_send(Command::Record(entry)) {
            Ok(()) => {}
            Err(mpsc::TrySendError::Full(_)) => tracing::warn!("recording queue full; message dropped"),
            Err(mpsc::TrySendError::Disconnected(_)) => tracing::debug!("recording closed; message dropped"),
        }
    }
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    /// Channel id and next sequence number, by topic.
    channels: HashMap<String, (u16, u32)>,
    /// Last camera pose written per rig: statuses repeat it over an iteration's steps.
    camera_poses: HashMap<acr_protocol::RigId, Pose>,
    unflushed: usize,
    last_flush: Instant,
    messages: u64,
    payload_bytes: u64,
}

impl Writer {
    fn new(mcap: mcap::Writer<BufWriter<File>>) -> Self {
        Writer {
            mcap,
            channels: HashMap::new(),
            camera_poses: HashMap::new(),
            unflushed: 0,
            last_flush: Instant::now(),
            messages: 0,
            payload_bytes: 0,
        }
    }

    fn run(mut self, rx: mpsc::Receiver<Command>) -> Result<Stats, RecordError> {
        loop {
            let wait = FLUSH_INTERVAL.saturating_sub(self.last_flush.elapsed());
            match rx.recv_timeout(wait) {
                Ok(Command::Record(entry)) => self.record(entry)?,
                Ok(Command::Finish) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if self.unflushed >= FLUSH_MESSAGES || (self.unflushed > 0 && self.last_flush.elapsed() >= FLUSH_INTERVAL) {
                self.mcap.flush().map_err(|source| RecordError::Mcap { step: "finishing an MCAP chunk", source })?;
                self.unflushed = 0;
                self.last_flush = Instant::now();
            } else if self.unflushed == 0 {
                self.last_flush = Instant::now();
            }
        }
        let summary =
            self.mcap.finish().map_err(|source| RecordError::Mcap { step: "writing the MCAP summary", source })?;
        Ok(Stats {
            messages: self.messages,
            channels: self.channels.len(),
            chunks: summary.chunk_indexes.len(),
            payload_bytes: self.payload_bytes,
            file_bytes: 0,
        })
    }

    fn record(&mut self, e: Entry) -> Result<(), RecordError> {
        let metadata = BTreeMap::from([
            (META_KEY.to_string(), e.key.clone()),
            (META_ROLE.to_string(), e.role.as_str().to_string()),
        ]);
        // The protocol channels name their type; CBOR describes itself, so the schema has no body.
        let protocol = ChannelSpec {
            topic: e.role.topic(&e.key),
            schema_name: format!("{SCHEMA_PREFIX}{}", e.type_name),
            schema_encoding: "",
            schema: Vec::new(),
            message_encoding: PROTOCOL_ENCODING,
            metadata,
        };
        self.write(protocol, e.log_time, &e.bytes)?;
        if matches!(e.role, Role::Publication | Role::Reply) {
            for view in self.views(e.type_name, &e.bytes) {
                let spec = ChannelSpec {
                    topic: view.topic,
                    schema_name: view.kind.schema_name().to_string(),
                    schema_encoding: foxglove::SCHEMA_ENCODING,
                    schema: serde_json::to_vec(&view.kind.schema())?,
                    message_encoding: foxglove::ENCODING,
                    metadata: BTreeMap::new(),
                };
                self.write(spec, e.log_time, &serde_json::to_vec(&view.body)?)?;
            }
        }
        Ok(())
    }

    /// Foxglove views of a message; none for a payload that does not decode (it is still kept).
    fn views(&mut self, type_name: &str, bytes: &[u8]) -> Vec<View> {
        let views = match type_name {
            n if n == Frame::NAME => decoded::<Frame>(bytes).map(|f| foxglove::frame_views(&f)),
            n if n == PlatformState::NAME => decoded::<PlatformState>(bytes).map(|s| vec![foxglove::hand_view(&s)]),
            n if n == MotionResult::NAME => decoded::<MotionResult>(bytes).map(|r| vec![foxglove::hand_view(&r.state)]),
            n if n == ControllerStatus::NAME => decoded::<ControllerStatus>(bytes).map(|s| {
                let mut views = vec![foxglove::status_view(&s)];
                if let (JobState::Moving | JobState::Converged, Some(pose)) = (s.state, &s.estimate) {
                    if self.camera_poses.get(&s.rig) != Some(pose) {
                        self.camera_poses.insert(s.rig.clone(), *pose);
                        views.push(foxglove::camera_view(&s, pose));
                    }
                }
                views
            }),
            _ => None,
        };
        views.unwrap_or_default()
    }

    /// Write one message, declaring its channel (and schema) the first time its topic is seen.
    fn write(&mut self, spec: ChannelSpec, log_time: u64, data: &[u8]) -> Result<(), RecordError> {
        let (channel_id, sequence) = match self.channels.entry(spec.topic) {
            std::collections::hash_map::Entry::Occupied(c) => c.into_mut(),
            std::collections::hash_map::Entry::Vacant(slot) => {
                let schema_id = self.mcap.add_schema(&spec.schema_name, spec.schema_encoding, &spec.schema)?;
                let id = self.mcap.add_channel(schema_id, slot.key(), spec.message_encoding, &spec.metadata)?;
                slot.insert((id, 0))
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: *channel_id,
            sequence: *sequence,
            log_time,
            publish_time: log_time,
        };
        *sequence = sequence.wrapping_add(1);
        self.mcap.write_to_known_channel(&header, data)?;
        self.messages += 1;
        self.payload_bytes += data.len() as u64;
        self.unflushed += 1;
        Ok(())
    }
}

/// A channel as it is declared on first use.
struct ChannelSpec {
    topic: String,
    schema_name: String,
    schema_encoding: &'static str,
    schema: Vec<u8>,
    message_encoding: &'static str,
    metadata: BTreeMap<String, String>,
}

/// Decode a recorded payload for its views, saying why when it does not decode.
fn decoded<M: Message>(bytes: &[u8]) -> Option<M> {
    decode::<M>(bytes)
        .map_err(|e| tracing::warn!(message = M::NAME, error = %e, "recorded, but not decoded for the views"))
        .ok()
}
