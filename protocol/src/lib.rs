//! The acr wire protocol: messages ([`messages`], one module per key family), key expressions
//! and the ids that go into them ([`keys`]), the one codec ([`codec`], CBOR), the pose convention
//! ([`pose`]) and validation ([`ValidationError`]). Types only: the Zenoh plumbing is `acr-net`.
//! docs/protocol.md is the same contract for clients in other languages.
#![deny(missing_docs)]

pub mod camera;
pub mod codec;
pub mod keys;
pub mod messages;
pub mod pose;
mod validation;

pub use camera::{DepthImage, Intrinsics, RgbImage};
pub use codec::{decode, encode, DecodeError};
pub use keys::{AgentId, RigId};
pub use messages::camera::{CaptureRequest, Frame};
pub use messages::controller::{ControllerStatus, JobRequest, JobResult, JobState};
pub use messages::estimator::{
    Estimate, EstimateError, EstimateErrorCode, EstimateRequest, Method, ReferenceRegistered, ReferenceRegistration,
    StageTimings,
};
pub use messages::platform::{
    ExecutionError, MotionCommand, MotionOutcome, MotionResult, PlatformState, RefusalCode, StateRequest,
};
pub use messages::sim::{SimHand, SimHandRequest, Truth, TruthRequest};
pub use messages::{AgentError, Message};
pub use pose::Pose;
pub use validation::ValidationError;

use sha2::{Digest, Sha256};

/// Protocol version carried as `v` by every message.
/// - 1: first release.
pub const PROTOCOL_VERSION: u16 = 1;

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
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
