//! The acr wire protocol: messages ([`messages`], one module per key family), key expressions
//! and the ids that go into them ([`keys`]), the one codec ([`codec`], CBOR), the pose convention
//! ([`pose`]) and validation ([`ValidationError`]). Types only: the Zenoh plumbing is `acr-net`.
//! docs/protocol.md is the same contract for clients in other languages.

pub mod camera;
pub mod codec;
pub mod files;
pub mod keys;
pub mod messages;
#[cfg(feature = "png")]
pub mod png;
pub mod pose;
pub mod sync;
mod validation;

pub use camera::{DepthImage, Intrinsics, RgbImage};
pub use codec::{decode, encode, DecodeError};
pub use keys::{AgentId, RigId};
pub use messages::camera::{CaptureRequest, Frame};
pub use messages::controller::{ControllerStatus, JobRequest, JobResult, JobState};
pub use messages::estimator::{
    Estimate, EstimateError, EstimateErrorCode, EstimatePath, EstimateRequest, EstimatorProfile, EstimatorStatus,
    EstimatorStatusRequest, FailedAttempt, Method, Prediction, ReferenceRegistered, ReferenceRegistration,
    StageTimings, UnknownMethod,
};
pub use messages::platform::{
    ExecutionError, JobMotions, Lease, LeaseHolder, LeaseOp, LeaseRequest, LeaseSecret, MotionCommand, MotionOutcome,
    MotionResult, PlatformState, RefusalCode, StateRequest, LEASE_SECRET_LEN, MAX_HOLDER_BYTES, MAX_ID, MAX_ID_STEP,
    MAX_LEASE_MS, MAX_RETRY_AFTER_MS,
};
pub use messages::sim::{SimHand, SimHandRequest, Truth, TruthRequest};
pub use messages::{AgentError, AgentErrorCode, Message};
pub use pose::Pose;
pub use validation::ValidationError;

use sha2::{Digest, Sha256};

/// Protocol version carried as `v` by every message.
/// - 1: first release.
/// - 2: motion safety (leases, platform epochs, job ids, ids below 2^53) and typed agent errors;
///   a v1 MotionCommand would move a rig without a lease, so v1 peers are refused.
/// - 3: lease secrets (a v2 client could move under any job it saw in `platform/state`), ids that
///   advance at most [`MAX_ID_STEP`] at a time.
pub const PROTOCOL_VERSION: u16 = 3;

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

/// A fresh id in 1..=[`MAX_ID`] for a job or a platform epoch: SHA-256 of the wall clock in
/// nanoseconds, the process id and a per-process counter, so two starts or two jobs never share
/// one in practice (2^53 values) and the id reveals nothing of the machine.
pub fn random_id() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = Sha256::new();
    h.update(now_ns().to_le_bytes());
    h.update(std::process::id().to_le_bytes());
    h.update(COUNTER.fetch_add(1, Ordering::Relaxed).to_le_bytes());
    let digest = h.finalize();
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&digest[..8]);
    (u64::from_le_bytes(bytes) % MAX_ID) + 1
}

/// Nanoseconds since the Unix epoch, for message stamps.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
