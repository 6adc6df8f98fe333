//! Why a platform refused a command ([`Refusal`], with its wire code), and what a driver can say
//! went wrong ([`MotionDriverError`]). Nothing moves on a refusal.

use acr_protocol::RefusalCode;
use thiserror::Error;

/// A motion the driver did not execute, by what may have happened to the hand.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MotionDriverError {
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
    /// Planned against another start of the platform.
    #[error("the command was planned against platform epoch {planned}, but the platform restarted (epoch {now})")]
    Restarted {
        /// The epoch the command carries.
        planned: u64,
        /// This start's epoch.
        now: u64,
    },
    /// A known id with other content.
    #[error("motion id {id} was executed with other content (job {job}); refused rather than guessed")]
    Conflict {
        /// The motion id.
        id: u64,
        /// The job that sent it first.
        job: u64,
    },
    /// Another job holds the lease.
    #[error("the rig is held by {holder} for job {job}")]
    Busy {
        /// Who holds it.
        holder: String,
        /// The job holding it.
        job: u64,
    },
    /// Nobody holds the lease.
    #[error("nobody holds the rig's lease: take one (platform/lease) before moving")]
    NoLease,
    /// The lease's job without the lease's secret.
    #[error("the command names job {job}, which holds the lease, without the lease's secret: only its acquirer moves the rig")]
    NotHolder {
        /// The job it names.
        job: u64,
    },
    /// An id too far after the last one.
    #[error("motion id {id} is more than {max_step} after the last id {last}: ids advance one by one, a jump would use them up")]
    IdTooFar {
        /// The motion id.
        id: u64,
        /// The last id that reached the driver.
        last: u64,
        /// The largest step allowed.
        max_step: u64,
    },
    /// The driver is executing another motion (a caller that did not wait for its turn).
    #[error("the driver is executing another motion: motions are begun one at a time")]
    DriverBusy,
    /// No driver to execute it: it panicked mid-motion before.
    #[error("the platform's driver was lost ({0}): nothing moves until the platform restarts")]
    DriverLost(String),
    /// The job had a motion fail or end unknown.
    #[error("a motion of job {job} failed or ended unknown: the job must end, and moves nothing more")]
    JobStopped {
        /// The job.
        job: u64,
    },
    /// An id not after the last one that reached the driver.
    #[error("motion id {id} is older than the last executed id {last} and was never executed")]
    StaleId {
        /// The motion id.
        id: u64,
        /// The last id that reached the driver.
        last: u64,
    },
    /// One command moves too far.
    #[error("step of {angle_deg:.2} deg / {length_mm:.1} mm exceeds the per-command limit of {max_deg:.2} deg / {max_mm:.1} mm")]
    StepTooLarge {
        /// The step's rotation, degrees.
        angle_deg: f64,
        /// The step's translation, millimetres.
        length_mm: f64,
        /// The largest rotation allowed, degrees.
        max_deg: f64,
        /// The largest translation allowed, millimetres.
        max_mm: f64,
    },
    /// The hand would end too far from home.
    #[error("motion would leave the workspace ({distance_mm:.1} mm, {angle_deg:.2} deg from home)")]
    OutsideWorkspace {
        /// The hand's distance from home after it, millimetres.
        distance_mm: f64,
        /// The hand's rotation from home after it, degrees.
        angle_deg: f64,
    },
    /// The hand would end outside the workspace box.
    #[error("motion would leave the workspace box: {axis} = {position_mm:.1} mm from home, the box ends at ±{half_extent_mm:.1} mm")]
    OutsideBox {
        /// The axis (`x`, `y` or `z`) the box ends along.
        axis: char,
        /// The hand's position along it after the motion, millimetres.
        position_mm: f64,
        /// The box's half extent along it, millimetres.
        half_extent_mm: f64,
    },
    /// Too soon after the previous motion.
    #[error(
        "motion comes {since_ms:.0} ms after the previous one; the rate limit of {max_rate_hz} Hz needs {min_ms:.0} ms"
    )]
    RateExceeded {
        /// Time since the previous executed motion, ms.
        since_ms: f64,
        /// The time the rate limit needs, ms.
        min_ms: f64,
        /// The rate limit, Hz.
        max_rate_hz: f64,
    },
    /// The state file could not be written: nothing moves any more.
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
            Refusal::NotHolder { .. } => RefusalCode::NotHolder,
            Refusal::IdTooFar { .. } => RefusalCode::IdTooFar,
            Refusal::StaleId { .. } => RefusalCode::StaleId,
            Refusal::StepTooLarge { .. } => RefusalCode::StepTooLarge,
            Refusal::OutsideWorkspace { .. } | Refusal::OutsideBox { .. } => RefusalCode::OutsideWorkspace,
            Refusal::RateExceeded { .. } => RefusalCode::RateExceeded,
            Refusal::JobStopped { .. } | Refusal::StateFile(_) | Refusal::DriverLost(_) | Refusal::DriverBusy => {
                RefusalCode::Driver
            }
        }
    }
}
