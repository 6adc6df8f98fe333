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
}
pub(crate) use message;

pub(crate) fn check_finite(field: &'static str, v: f64) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite { field })
    }
}

/// A camera, platform, sim or controller request that could not be served (bad request, stale
/// motion id, unknown reference pose, driver failure). Sent as the query's error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentError {
    /// Protocol version.
    pub v: u16,
    /// What went wrong, for people.
    pub message: String,
}

message!(AgentError, "AgentError", |self| { Ok(()) });

impl AgentError {
    /// An error with this message.
    pub fn new(message: impl Into<String>) -> Self {
        AgentError { v: PROTOCOL_VERSION, message: message.into() }
    }
}

impl std::fmt::Display for AgentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for AgentError {}
