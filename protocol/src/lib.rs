//! The acr wire protocol: messages ([`messages`]), key expressions ([`keys`]), the one codec
//! ([`codec`], CBOR), the pose convention ([`pose`]) and validation. Every agent and tool speaks
//! through this crate; docs/protocol.md is the same contract for clients in other languages.

pub mod camera;
pub mod codec;
pub mod keys;
pub mod messages;
#[cfg(feature = "net")]
pub mod net;
pub mod pose;

pub use camera::{DepthImage, Intrinsics, RgbImage};
pub use codec::{decode, encode, DecodeError};
pub use messages::*;
pub use pose::Pose;

use sha2::{Digest, Sha256};
use thiserror::Error;

/// Protocol version carried as `v` by every message.
/// - 1: first release.
pub const PROTOCOL_VERSION: u16 = 1;

/// Content checks made on every decoded message.
#[derive(Debug, Error, PartialEq)]
pub enum ValidationError {
    #[error("image size {width}x{height} is zero or over {max} pixels a side", max = camera::MAX_IMAGE_SIDE)]
    BadSize { width: u32, height: u32 },
    #[error("{field} holds {actual} bytes, expected {expected} (width * height * bytes per pixel)")]
    BadImageLength { field: &'static str, expected: usize, actual: usize },
    #[error("intrinsic {field} = {value} must be finite (and positive for focal lengths)")]
    BadIntrinsics { field: &'static str, value: f64 },
    #[error("distortion has {len} coefficients; expected 0, 4, 5 or 8")]
    BadDistortion { len: usize },
    #[error("depth scale {scale} must be finite and positive (units per metre)")]
    BadDepthScale { scale: f64 },
    #[error("image sizes disagree: {what}")]
    SizeMismatch { what: &'static str },
    #[error("non-finite number in {field}")]
    NonFinite { field: &'static str },
    #[error("quaternion norm {norm} is not 1")]
    NonUnitQuaternion { norm: f64 },
    #[error("rig id {rig:?} is not 1-64 characters of [a-z0-9_-]")]
    BadRigId { rig: String },
    #[error("motion id 0 is reserved for 'no motion'")]
    ZeroMotionId,
    #[error("a motion result carries a refusal code if and only if its outcome is refused")]
    RefusalMismatch,
    #[error("reference hash {claimed:?} does not match the content ({expected})")]
    HashMismatch { claimed: String, expected: String },
}

/// Content address of a reference: SHA-256, lowercase hex, over the intrinsics (fx, fy, cx, cy as
/// little-endian f64, width, height as little-endian u32, each distortion coefficient as f64)
/// followed by the RGB8 pixels.
pub fn reference_hash(intrinsics: &Intrinsics, image: &RgbImage) -> String {
    let mut h = Sha256::new();
    for v in [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy] {
        h.update(v.to_le_bytes());
    }
    h.update(intrinsics.width.to_le_bytes());
    h.update(intrinsics.height.to_le_bytes());
    for d in &intrinsics.distortion {
        h.update(d.to_le_bytes());
    }
    h.update(&image.data);
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Nanoseconds since the Unix epoch, for message stamps.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
