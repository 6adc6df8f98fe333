//! `rig/{rig}/controller/...`: job status, and jobs handed to a controller daemon.

use serde::{Deserialize, Serialize};

use super::{check_finite, message};
use crate::camera::{Intrinsics, RgbImage};
use crate::keys::RigId;
use crate::pose::Pose;
use crate::ValidationError;

/// Where a relocalization job stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// The job has begun.
    Starting,
    /// No estimator is alive yet.
    WaitingForEstimator,
    /// Waiting for a frame.
    Capturing,
    /// Waiting for an estimate.
    Estimating,
    /// A motion was sent.
    Moving,
    /// Relocalized: the job ended at the reference pose.
    Converged,
    /// The job ended without converging (see the message).
    Failed,
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            JobState::Starting => "starting",
            JobState::WaitingForEstimator => "waiting for an estimator",
            JobState::Capturing => "capturing",
            JobState::Estimating => "estimating",
            JobState::Moving => "moving",
            JobState::Converged => "converged",
            JobState::Failed => "failed",
        })
    }
}

/// Published by the controller after every step of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerStatus {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// When this was written, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// The job (its lease's id; 0 before it has one).
    pub job: u64,
    /// The strategy: `acr-d`, `acr-dx`, `acr-b` or `acr-h`.
    pub strategy: String,
    /// Where the job stands.
    pub state: JobState,
    /// Iterations completed (estimates that led to a motion or to the stop).
    pub iteration: u32,
    /// Last average feature displacement, pixels.
    pub afd_px: Option<f64>,
    /// Last estimate's `ref_from_cur`.
    pub estimate: Option<Pose>,
    /// Current bounds: rotation angle (radians) and translation length (metres).
    pub rotation_bound_rad: Option<f64>,
    /// Current translation bound, metres.
    pub translation_bound_m: Option<f64>,
    /// Last hand motion sent (`before_from_after`).
    pub motion: Option<Pose>,
    /// Human-readable detail: why it stopped, what it waits for.
    pub message: String,
}

message!(ControllerStatus, "ControllerStatus", rig, |self| {
    for p in self.estimate.iter().chain(&self.motion) {
        p.validate()?;
    }
    for v in [self.afd_px, self.rotation_bound_rad, self.translation_bound_m].into_iter().flatten() {
        check_finite("controller status", v)?;
    }
    Ok(())
});

/// Ask a controller daemon to relocalize its rig toward a reference image. Answered when the job
/// ends (minutes): query with a long timeout and watch `controller/status` meanwhile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The job's id (1..=2^53 - 1), chosen by the client: a daemon runs an id at most once.
    pub job: u64,
    /// Intrinsics of the camera that took the reference.
    pub reference_intrinsics: Intrinsics,
    /// The reference image to return to.
    pub reference: RgbImage,
    /// `acr-d`, `acr-b`, `acr-h` or `acr-dx`.
    pub strategy: String,
    /// Converged once the AFD is below this, pixels.
    pub afd_threshold_px: f64,
    /// Most motions the job may send.
    pub max_iterations: u32,
}

message!(JobRequest, "JobRequest", rig, |self| {
    if self.job == 0 || self.job > crate::MAX_ID {
        return Err(ValidationError::IdOutOfRange { field: "job", id: self.job });
    }
    self.reference_intrinsics.validate()?;
    self.reference.validate()?;
    if (self.reference.width, self.reference.height)
        != (self.reference_intrinsics.width, self.reference_intrinsics.height)
    {
        return Err(ValidationError::SizeMismatch { what: "reference image vs intrinsics" });
    }
    check_finite("afd_threshold_px", self.afd_threshold_px)
});

/// How a controller daemon's job ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The job's id, as requested.
    pub job: u64,
    /// Whether the job relocalized.
    pub converged: bool,
    /// Why the job stopped, for people.
    pub stop_reason: String,
    /// Motions sent.
    pub iterations: u32,
    /// Last average feature displacement, pixels.
    pub final_afd_px: Option<f64>,
    /// True final error, for simulated rigs.
    pub final_error_mm: Option<f64>,
    /// True final rotation error, degrees, for simulated rigs.
    pub final_error_deg: Option<f64>,
    /// The controller's full report (per-iteration history) as JSON text, the same document
    /// `acr relocalize --json` writes.
    pub report_json: String,
}

message!(JobResult, "JobResult", rig, |self| {
    for v in [self.final_afd_px, self.final_error_mm, self.final_error_deg].into_iter().flatten() {
        check_finite("job result", v)?;
    }
    Ok(())
});
