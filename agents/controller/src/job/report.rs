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
    /// The frame estimated.
    pub frame_seq: u64,
    /// The motion the frame was taken after.
    pub after_motion: u64,
    /// Average feature displacement to the reference, pixels.
    pub afd_px: f64,
    /// Correspondences the estimate kept.
    pub inliers: u32,
    /// Rotation of the estimated `ref_from_cur`, degrees.
    pub estimated_rotation_deg: f64,
    /// `None` when the estimate is a direction only (five-point).
    pub estimated_translation_mm: Option<f64>,
    /// The strategy's rotation bound for the motion it decided, degrees.
    pub rotation_bound_deg: Option<f64>,
    /// The strategy's translation bound for the motion it decided, millimetres.
    pub translation_bound_mm: Option<f64>,
    /// The motion sent after this estimate, if any.
    pub motion_id: Option<u64>,
    /// Rotation of the motion decided, degrees.
    pub motion_angle_deg: Option<f64>,
    /// Translation of the motion decided, millimetres.
    pub motion_length_mm: Option<f64>,
    /// How long the estimator's stages took.
    pub timings: StageTimings,
    /// The estimator settings and path that produced the estimate (absent from older estimators).
    #[serde(default)]
    pub profile: Option<EstimatorProfile>,
    /// The path the estimator took (absent from older estimators).
    #[serde(default)]
    pub path: Option<EstimatePath>,
    /// Whether the request carried a prediction.
    #[serde(default)]
    pub predicted: bool,
    /// Ground truth at this frame, filled by callers that know it (simulated rigs).
    pub true_error_mm: Option<f64>,
    /// Ground truth rotation error at this frame, degrees (simulated rigs).
    pub true_error_deg: Option<f64>,
}

/// The outcome of [`run_job`], for people and benchmarks.
///
/// [`run_job`]: super::run_job
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobReport {
    /// The rig relocalized.
    pub rig: RigId,
    /// The job's id.
    pub job: u64,
    /// The strategy's name.
    pub strategy: String,
    /// Whether it ended converged.
    pub converged: bool,
    /// Why it ended.
    pub stop_reason: StopReason,
    /// Motions acknowledged by the platform.
    pub iterations: u32,
    /// AFD of the last estimate.
    pub final_afd_px: Option<f64>,
    /// Captures or estimates that failed and were retried, over the whole job.
    pub failed_attempts: u32,
    /// Every estimate acted on, in order.
    pub history: Vec<IterationRecord>,
    /// Ground truth at the end, filled by callers that know it (simulated rigs).
    pub final_error_mm: Option<f64>,
    /// Ground truth rotation error at the end, degrees (simulated rigs).
    pub final_error_deg: Option<f64>,
    /// The hand-eye transform the strategy learned (acr-dx), for the rig's profile.
    pub hand_eye: Option<HandEyeEstimate>,
    /// The hidden hand-eye transform, filled by callers that know it (simulated rigs).
    pub true_hand_from_camera: Option<Pose>,
}
