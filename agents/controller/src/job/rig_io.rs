//! The rig as the job loop sees it ([`RigIo`]), and how talking to it fails.

use std::future::Future;

use acr_protocol::{
    AgentErrorCode, ControllerStatus, Estimate, EstimateError, Frame, Lease, LeaseOp, Method, MotionCommand,
    MotionResult, Prediction,
};
use thiserror::Error;

/// A transport-level failure talking to a camera, platform or estimator.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum IoError {
    /// No answer in time.
    #[error("{operation} timed out after {after_ms} ms")]
    Timeout {
        /// What was asked.
        operation: &'static str,
        /// How long it was waited for, ms.
        after_ms: u64,
    },
    /// The transport failed (or the answer was unusable).
    #[error("{operation} failed: {detail}")]
    Transport {
        /// What was asked.
        operation: &'static str,
        /// What went wrong.
        detail: String,
    },
    /// The agent answered with a typed refusal.
    #[error("{operation} refused ({}): {message}", code.as_str())]
    Refused {
        /// What was asked.
        operation: &'static str,
        /// The refusal's code.
        code: AgentErrorCode,
        /// The agent's words.
        message: String,
    },
}

/// Why [`RigIo::estimate`] produced no estimate.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum EstimateFailure {
    /// The estimator answered with a typed error (too few inliers, busy, unknown reference...).
    #[error("estimator: {0}")]
    Estimator(EstimateError),
    /// The estimator could not be reached or its answer not decoded.
    #[error(transparent)]
    Io(IoError),
}

/// The rig as the job loop sees it: a camera, an estimator that knows the job's reference, a
/// platform and a status sink.
///
/// Implementations keep the reference registered: when the estimator answers `UnknownReference`
/// (it restarted, or a standby took over), `estimate` should register the reference again and
/// retry itself. An `UnknownReference` that still reaches [`run_job`] ends the job with
/// [`StopReason::UnknownReference`] instead of looping. Timeouts and pacing are the
/// implementation's; each call either answers or fails.
///
/// [`run_job`]: super::run_job
/// [`StopReason::UnknownReference`]: crate::StopReason::UnknownReference
pub trait RigIo {
    /// A frame taken after motion `after_motion` was acknowledged (0 = before any motion).
    fn capture(&mut self, after_motion: u64) -> impl Future<Output = Result<Frame, IoError>> + Send;
    /// The pose of `frame` relative to the job's reference, by `method`; `prediction`, where the
    /// job expects the frame to be, goes to the estimator as a hint (guided matching).
    fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> impl Future<Output = Result<Estimate, EstimateFailure>> + Send;
    /// Take (and keep renewed), or give up, the platform's lease for `job`: who may move the rig.
    fn lease(&mut self, op: LeaseOp, job: u64) -> impl Future<Output = Result<Lease, IoError>> + Send;
    /// Send a hand motion and wait for the platform's answer (after it settled).
    fn execute(&mut self, command: MotionCommand) -> impl Future<Output = Result<MotionResult, IoError>> + Send;
    /// Publish progress; best effort.
    fn report(&mut self, status: &ControllerStatus) -> impl Future<Output = ()> + Send;
}
