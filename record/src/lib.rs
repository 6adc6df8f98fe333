//! Recordings and reports of acr jobs. A recording is MCAP: every protocol message kept as its
//! exact CBOR bytes (one channel per key and message type, so it replays byte for byte), beside
//! Foxglove views derived from it ([`writer`], [`mod@read`]); [`tap::Tap`] records a job as it runs;
//! [`report`] draws the pictures of a job and of a benchmark. docs/recording.md has the layout.

mod foxglove;
pub mod read;
pub mod report;
pub mod tap;
pub mod writer;

pub use read::{camera_frames, read, ChannelInfo, Contents, ReadError, Recorded};
pub use writer::{
    publication_type, RecordError, Recorder, Recording, Role, Stats, META_KEY, META_ROLE, PROTOCOL_ENCODING,
    SCHEMA_PREFIX,
};
