//! What a job reports: the outcome of [`run_job`](super::run_job) and a record of each iteration.

use acr_protocol::{EstimatePath, EstimatorProfile, Pose, RigId, StageTimings};
use serde::{Deserialize, Serialize};

use crate::hand_eye::HandEyeEstimate;
use crate::strategy::StopReason;

/// One estimate the strategy acted on. People-facing units: millimetres and degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// 1-based.
    pub iteration: u32,
    pub frame_seq: u64,
    pub after_motion: u64,
    pub afd_px: f64,
    pub inliers: u32,
    pub estimated_rotation_deg: f64,
    /// `None` when the estimate is a direction only (five-point).
    pub estimated_translation_mm: Option<f64>,
    pub rotation_bound_deg: Option<f64>,
    pub translation_bound_mm: Option<f64>,
    /// The motion sent after this estimate, if any.
    pub motion_id: Option<u64>,
    pub motion_angle_deg: Option<f64>,
    pub motion_length_mm: Option<f64>,
    pub timings: StageTimings,
    /// The estimator settings and path that produced the estimate (absent from older estimators).
    #[serde(default)]
    pub profile: Option<EstimatorProfile>,
    #[serde(default)]
    pub path: Option<EstimatePath>,
    /// Whether the request carried a prediction.
    #[serde(default)]
    pub predicted: bool,
    /// Ground truth at this frame, filled by callers that know it (simulated rigs).
    pub true_error_mm: Option<f64>,
    pub true_error_deg: Option<f64>,
}

/// The outcome of [`run_job`], for people and benchmarks.
///
/// [`run_job`]: super::run_job
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobReport {
    pub rig: RigId,
    /// The job's id.
    pub job: u64,
    pub strategy: String,
    pub converged: bool,
    pub stop_reason: StopReason,
    /// Motions acknowledged by the platform.
    pub iterations: u32,
    /// AFD of the last estimate.
    pub final_afd_px: Option<f64>,
    /// Captures or estimates that failed and were retried, over the whole job.
    pub failed_attempts: u32,
    pub history: Vec<IterationRecord>,
    /// Ground truth at the end, filled by callers that know it (simulated rigs).
    pub final_error_mm: Option<f64>,
    pub final_error_deg: Option<f64>,
    /// The hand-eye transform the strategy learned (acr-dx), for the rig's profile.
    pub hand_eye: Option<HandEyeEstimate>,
    /// The hidden hand-eye transform, filled by callers that know it (simulated rigs).
    pub true_hand_from_camera: Option<Pose>,
}
