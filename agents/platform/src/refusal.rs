//! Why a platform refused a command ([`Refusal`], with its wire code), and what a driver can say
//! went wrong ([`DriverError`]). Nothing moves on a refusal.

use acr_protocol::RefusalCode;
use thiserror::Error;

/// A motion the driver did not execute, by what may have happened to the hand.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DriverError {
    /// Refused before anything reached the hardware: nothing moved, the id may be sent again.
    #[error("platform driver: {0}")]
    NotSent(String),
    /// Sent, and not completed (a goal not reached in time): the hand may have moved part of the
    /// way. Refused with the `driver` code; the id is spent and its job stops.
    #[error("platform driver: {0}")]
    Failed(String),
    /// Sent, and the driver cannot tell what happened (it died or hung mid-move): the outcome
    /// is `unknown`; the id is spent and its job stops.
    #[error("platform driver: outcome unknown: {0}")]
    Unknown(String),
}

/// Why a command was refused. Nothing moves on a refusal.
#[derive(Debug, Error, PartialEq)]
pub enum Refusal {
    #[error("the command was planned against platform epoch {planned}, but the platform restarted (epoch {now})")]
    Restarted { planned: u64, now: u64 },
    #[error("motion id {id} was executed with other content (job {job}); refused rather than guessed")]
    Conflict { id: u64, job: u64 },
    #[error("the rig is held by {holder} for job {job}")]
    Busy { holder: String, job: u64 },
    #[error("nobody holds the rig's lease: take one (platform/lease) before moving")]
    NoLease,
    #[error("a motion of job {job} failed or ended unknown: the job must end, and moves nothing more")]
    JobStopped { job: u64 },
    #[error("motion id {id} is older than the last executed id {last} and was never executed")]
    StaleId { id: u64, last: u64 },
    #[error("step of {angle_deg:.2} deg / {length_mm:.1} mm exceeds the per-command limit of {max_deg:.2} deg / {max_mm:.1} mm")]
    StepTooLarge { angle_deg: f64, length_mm: f64, max_deg: f64, max_mm: f64 },
    #[error("motion would leave the workspace ({distance_mm:.1} mm, {angle_deg:.2} deg from home)")]
    OutsideWorkspace { distance_mm: f64, angle_deg: f64 },
    #[error("motion would leave the workspace box: {axis} = {position_mm:.1} mm from home, the box ends at ±{half_extent_mm:.1} mm")]
    OutsideBox { axis: char, position_mm: f64, half_extent_mm: f64 },
    #[error(
        "motion comes {since_ms:.0} ms after the previous one; the rate limit of {max_rate_hz} Hz needs {min_ms:.0} ms"
    )]
    RateExceeded { since_ms: f64, min_ms: f64, max_rate_hz: f64 },
    #[error("the platform's state file could not be written, so no further motion is safe: {0}")]
    StateFile(String),
}

impl Refusal {
    /// The code that travels in [`acr_protocol::MotionResult::refusal`].
    pub fn code(&self) -> RefusalCode {
        match self {
            Refusal::Restarted { .. } => RefusalCode::PlatformRestarted,
            Refusal::Conflict { .. } => RefusalCode::Conflict,
            Refusal::Busy { .. } => RefusalCode::RigBusy,
            Refusal::NoLease => RefusalCode::NoLease,
            Refusal::StaleId { .. } => RefusalCode::StaleId,
            Refusal::StepTooLarge { .. } => RefusalCode::StepTooLarge,
            Refusal::OutsideWorkspace { .. } | Refusal::OutsideBox { .. } => RefusalCode::OutsideWorkspace,
            Refusal::RateExceeded { .. } => RefusalCode::RateExceeded,
            Refusal::JobStopped { .. } | Refusal::StateFile(_) => RefusalCode::Driver,
        }
    }
}
