//! Every message that crosses Zenoh, one module per key family. Each carries `v` (the protocol
//! version) as its first field and is validated on decode ([`crate::codec::decode`]). Units on
//! the wire: metres, radians, nanoseconds; people-facing millimetres and degrees appear only in
//! tools' output.

pub mod camera;
pub mod controller;
pub mod estimator;
pub mod platform;
pub mod sim;

use serde::{Deserialize, Serialize};

use crate::{ValidationError, PROTOCOL_VERSION};

/// Implemented by every wire message: lets the codec check version and content after decoding.
pub trait Message: Serialize + for<'de> Deserialize<'de> {
    /// Name used in errors and docs.
    const NAME: &'static str;
    /// The protocol version the message was written in.
    fn version(&self) -> u16;
    /// Content checks beyond what the types enforce.
    fn validate(&self) -> Result<(), ValidationError>;
    /// The rig a message is about, for messages that name one: it must be the rig of the key
    /// the message travels on.
    fn rig(&self) -> Option<&crate::RigId> {
        None
    }
}

macro_rules! message {
    ($t:ty, $name:literal, |$s:ident| $body:block) => {
        impl $crate::messages::Message for $t {
            const NAME: &'static str = $name;
            fn version(&self) -> u16 {
                self.v
            }
            fn validate(&$s) -> Result<(), $crate::ValidationError> $body
        }
    };
    ($t:ty, $name:literal, rig, |$s:ident| $body:block) => {
        impl $crate::messages::Message for $t {
            const NAME: &'static str = $name;
            fn version(&self) -> u16 {
                self.v
            }
            fn validate(&$s) -> Result<(), $crate::ValidationError> $body
            fn rig(&self) -> Option<&$crate::RigId> {
                Some(&self.rig)
            }
        }
    };
}
pub(crate) use message;

pub(crate) fn check_finite(field: &'static str, v: f64) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite { field })
    }
}

/// What kind of failure an [`AgentError`] reports, for programs to act on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentErrorCode {
    /// The payload is not a message of the expected type (not CBOR, a field missing or mistyped).
    Malformed,
    /// The payload is in a protocol version this agent does not speak.
    UnsupportedVersion,
    /// The message decoded but its content is invalid (sizes, ranges, non-finite numbers).
    Invalid,
    /// The payload is larger than this key accepts.
    TooLarge,
    /// The payload names another rig than the key it came on.
    WrongRig,
    /// The query's key is not this agent's own (a wildcard, or another rig's key).
    WrongKey,
    /// A capture after a motion the platform has not acknowledged (yet, or in time).
    NotAcknowledged,
    /// A capture after a motion from a camera that has no platform.
    NoPlatform,
    /// A replay camera has served every recorded frame.
    Exhausted,
    /// The hardware (or the driver process) failed.
    Driver,
    /// The simulator never served a frame with that reference hash.
    UnknownReference,
    /// Another job holds the rig's lease (the message names it).
    RigBusy,
    /// A lease renewal or release from a job that does not hold the lease.
    NotHolder,
    /// A lease asked for by a holder whose liveliness token is not there.
    TokenMissing,
    /// A controller daemon was asked to start a job id it has seen before.
    JobSeen,
    /// A controller daemon could not run the job (the message says why).
    JobFailed,
    /// The agent is at capacity; ask again later.
    Busy,
    /// The agent failed on its own account.
    Internal,
}

impl AgentErrorCode {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::UnsupportedVersion => "unsupported_version",
            Self::Invalid => "invalid",
            Self::TooLarge => "too_large",
            Self::WrongRig => "wrong_rig",
            Self::WrongKey => "wrong_key",
            Self::NotAcknowledged => "not_acknowledged",
            Self::NoPlatform => "no_platform",
            Self::Exhausted => "exhausted",
            Self::Driver => "driver",
            Self::UnknownReference => "unknown_reference",
            Self::RigBusy => "rig_busy",
            Self::NotHolder => "not_holder",
            Self::TokenMissing => "token_missing",
            Self::JobSeen => "job_seen",
            Self::JobFailed => "job_failed",
            Self::Busy => "busy",
            Self::Internal => "internal",
        }
    }
}

/// A camera, platform, sim or controller request that could not be served (bad request, stale
/// motion, unknown reference pose, driver failure, a busy rig). Sent as the query's error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentError {
    /// Protocol version.
    pub v: u16,
    /// What kind of failure, for programs.
    pub code: AgentErrorCode,
    /// What went wrong, for people.
    pub message: String,
}

message!(AgentError, "AgentError", |self| { Ok(()) });

impl AgentError {
    /// An error with this code and message.
    pub fn new(code: AgentErrorCode, message: impl Into<String>) -> Self {
        AgentError { v: PROTOCOL_VERSION, code, message: message.into() }
    }

    /// The error for a request that did not decode: `unsupported_version`, `malformed` or
    /// `invalid`, by what the decoder found.
    pub fn undecodable(what: &str, error: &crate::DecodeError) -> Self {
        use crate::DecodeError;
        let code = match error {
            DecodeError::UnknownVersion { .. } => AgentErrorCode::UnsupportedVersion,
            DecodeError::Invalid { .. } => AgentErrorCode::Invalid,
            DecodeError::Empty | DecodeError::Truncated | DecodeError::TrailingBytes { .. } => {
                AgentErrorCode::Malformed
            }
            DecodeError::Malformed { .. } => AgentErrorCode::Malformed,
        };
        AgentError::new(code, format!("{what}: {error}"))
    }
}

impl std::fmt::Display for AgentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.code.as_str(), self.message)
    }
}

impl std::error::Error for AgentError {}
