//! The one codec: CBOR (RFC 8949) through serde, via `ciborium`.
//!
//! A message is a CBOR map with text keys named as the struct fields, `v` (the protocol
//! version) written first; pixel buffers are byte strings (major type 2), never arrays.
//! [`decode`] checks, in order: the version in the leading `v` entry, the CBOR structure,
//! that nothing trails the message, and the message's own [`Message::validate`].

use thiserror::Error;

use crate::messages::Message;
use crate::{ValidationError, PROTOCOL_VERSION};

/// Nesting deeper than this is refused before serde sees it (our messages nest at most 4 levels).
const MAX_NESTING: usize = 16;

/// Why a payload is not a valid message.
#[derive(Debug, Error, PartialEq)]
pub enum DecodeError {
    /// Nothing at all.
    #[error("empty payload")]
    Empty,
    /// A protocol version this build does not speak.
    #[error("protocol version {found} is not supported (this build speaks {supported})")]
    UnknownVersion {
        /// The version of the payload.
        found: u64,
        /// The version this build speaks.
        supported: u16,
    },
    /// The payload ends in the middle of the message.
    #[error("payload truncated: the message ends early")]
    Truncated,
    /// Bytes after the end of the message.
    #[error("{count} trailing bytes after the message")]
    TrailingBytes {
        /// How many.
        count: usize,
    },
    /// Not the message's structure (a field missing or of the wrong type, not CBOR).
    #[error("not a valid {message}: {detail}")]
    Malformed {
        /// The message type expected.
        message: &'static str,
        /// What was wrong.
        detail: String,
    },
    /// The message's structure, with content its validation refuses.
    #[error("invalid {message}: {source}")]
    Invalid {
        /// The message type.
        message: &'static str,
        /// What validation refused.
        source: ValidationError,
    },
}

/// Encode a message. Infallible for our types (serialising into a `Vec` cannot fail).
pub fn encode<T: Message>(msg: &T) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(msg, &mut out).expect("CBOR serialisation into a Vec cannot fail");
    out
}

/// Decode and validate a message; see the module docs for the order of checks.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    let version = peek_version(bytes).map_err(|e| match e {
        Peek::Empty => DecodeError::Empty,
        Peek::Truncated => DecodeError::Truncated,
        Peek::NoVersion(detail) => DecodeError::Malformed { message: T::NAME, detail },
    })?;
    if version != PROTOCOL_VERSION as u64 {
        return Err(DecodeError::UnknownVersion { found: version, supported: PROTOCOL_VERSION });
    }
    let mut reader = bytes;
    let msg: T = ciborium::de::from_reader_with_recursion_limit(&mut reader, MAX_NESTING).map_err(|e| match e {
        ciborium::de::Error::Io(_) => DecodeError::Truncated,
        ciborium::de::Error::Syntax(offset) => {
            DecodeError::Malformed { message: T::NAME, detail: format!("not CBOR (syntax error at byte {offset})") }
        }
        ciborium::de::Error::Semantic(_, detail) => DecodeError::Malformed { message: T::NAME, detail },
        ciborium::de::Error::RecursionLimitExceeded => {
            DecodeError::Malformed { message: T::NAME, detail: format!("nested deeper than {MAX_NESTING} levels") }
        }
    })?;
    if !reader.is_empty() {
        return Err(DecodeError::TrailingBytes { count: reader.len() });
    }
    msg.validate().map_err(|source| DecodeError::Invalid { message: T::NAME, source })?;
    Ok(msg)
}

enum Peek {
    /// Nothing at all.
    Empty,
    /// The payload ends in the middle of the message.
    Truncated,
    NoVersion(String),
}

/// Read the leading `v` entry of a CBOR map without decoding the rest.
fn peek_version(b: &[u8]) -> Result<u64, Peek> {
    let first = *b.first().ok_or(Peek::Empty)?;
    if first >> 5 != 5 {
        return Err(Peek::NoVersion("a message is a CBOR map".into()));
    }
    let (_, rest) = read_arg(b).map_err(|_| Peek::Truncated)?;
    // The key must be the text string "v": 0x61 'v'.
    match rest {
        [] | [_] => Err(Peek::Truncated),
        [0x61, b'v', value @ ..] => {
            let major = value.first().ok_or(Peek::Truncated)? >> 5;
            if major != 0 {
                return Err(Peek::NoVersion("`v` must be an unsigned integer".into()));
            }
            read_arg(value).map(|(v, _)| v).map_err(|_| Peek::Truncated)
        }
        _ => Err(Peek::NoVersion("the first map key must be \"v\"".into())),
    }
}

/// The argument of a CBOR initial byte (RFC 8949 §3) and the bytes after it.
fn read_arg(b: &[u8]) -> Result<(u64, &[u8]), ()> {
    let info = b.first().ok_or(())? & 0x1f;
    let rest = &b[1..];
    let n = match info {
        0..=23 => return Ok((info as u64, rest)),
        24 => 1,
        25 => 2,
        26 => 4,
        27 => 8,
        // 31 is an indefinite-length map: no count, the entries follow.
        31 => return Ok((u64::MAX, rest)),
        _ => return Err(()),
    };
    if rest.len() < n {
        return Err(());
    }
    let v = rest[..n].iter().fold(0u64, |acc, &x| (acc << 8) | x as u64);
    Ok((v, &rest[n..]))
}
