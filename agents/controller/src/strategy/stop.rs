//! Why a job stops ([`StopReason`]), and the stop rules every strategy shares: the AFD threshold,
//! the divergence window, the iteration budget, and a correction below the platform's resolution.

use std::fmt;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::{Decision, Observation, StrategyConfig};

/// Why a job stopped, whether by a strategy's rule or by the job loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopReason {
    /// The AFD fell under the threshold: relocalized.
    AfdBelowThreshold {
        /// The last AFD, pixels.
        afd_px: f64,
        /// The threshold, pixels.
        threshold_px: f64,
    },
    /// The estimated motion is smaller than the platform can execute.
    BelowResolution {
        /// The estimated rotation, radians.
        rotation_rad: f64,
        /// The estimated translation, metres.
        translation_m: f64,
    },
    /// ACR-B: the bisected step length and the angle bound are both below the platform's resolution.
    StepsExhausted {
        /// The step length, metres.
        step_m: f64,
        /// The angle bound, radians.
        angle_bound_rad: f64,
    },
    /// The iteration budget is spent.
    MaxIterations {
        /// The budget.
        iterations: u32,
    },
    /// The AFD grew `rises` times in a row (e.g. a hand-eye rotation beyond 60 degrees).
    Diverging {
        /// How many rises in a row.
        rises: u32,
        /// The last AFD, pixels.
        afd_px: f64,
    },
    /// The strategy needs a metric translation and was given a direction only.
    NotMetric,
    /// Capture or estimation failed `attempts` times in a row; no motion was guessed.
    EstimatesFailed {
        /// How many attempts.
        attempts: u32,
        /// Why the last one failed.
        last_error: String,
    },
    /// The estimator does not know the reference and the rig I/O did not re-register it.
    UnknownReference {
        /// The estimator's words.
        message: String,
    },
    /// The platform refused motion `id`.
    MotionRefused {
        /// The motion id.
        id: u64,
        /// The platform's reason.
        reason: String,
    },
    /// The platform cannot say whether motion `id` moved the hand (its driver died or hung
    /// mid-move); the job ends rather than send it again.
    MotionOutcomeUnknown {
        /// The motion id.
        id: u64,
        /// The platform's reason.
        reason: String,
    },
    /// Motion `id` was sent `attempts` times without an acknowledgement: the platform state is unknown.
    MotionUnacknowledged {
        /// The motion id.
        id: u64,
        /// How many sendings.
        attempts: u32,
        /// Why the last one got no acknowledgement.
        last_error: String,
    },
    /// The job configuration is inconsistent.
    InvalidJob {
        /// What is inconsistent.
        detail: String,
    },
    /// Another job holds the rig (the message names it); nothing moved.
    RigBusy {
        /// The platform's words.
        message: String,
    },
    /// The platform would not grant the lease (or could not be asked); nothing moved.
    LeaseRefused {
        /// Why.
        reason: String,
    },
    /// The job's lease ended before the job did (it expired, or its token went away).
    LeaseLost {
        /// The platform's reason.
        reason: String,
    },
    /// The platform restarted during the job: its next motion was planned for a pose the
    /// platform no longer knows, so the job ends.
    PlatformRestarted {
        /// The platform's reason.
        reason: String,
    },
    /// Motion ids reached 2^53 - 1 on this platform.
    IdsExhausted {
        /// The last id used.
        last: u64,
    },
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::AfdBelowThreshold { afd_px, threshold_px } => {
                write!(f, "AFD {afd_px:.3} px is below the threshold {threshold_px} px")
            }
            Self::BelowResolution { rotation_rad, translation_m } => write!(
                f,
                "estimated motion {:.4} deg / {:.4} mm is below the platform's resolution",
                rotation_rad.to_degrees(),
                translation_m * 1e3
            ),
            Self::StepsExhausted { step_m, angle_bound_rad } => write!(
                f,
                "step {:.4} mm and angle bound {:.4} deg are below the platform's resolution",
                step_m * 1e3,
                angle_bound_rad.to_degrees()
            ),
            Self::MaxIterations { iterations } => write!(f, "no convergence after {iterations} iterations"),
            Self::Diverging { rises, afd_px } => {
                write!(f, "diverging: AFD grew {rises} times in a row, now {afd_px:.2} px")
            }
            Self::NotMetric => write!(f, "the strategy needs a metric translation estimate"),
            Self::EstimatesFailed { attempts, last_error } => {
                write!(f, "{attempts} captures or estimates failed in a row; last: {last_error}")
            }
            Self::UnknownReference { message } => write!(f, "estimator does not know the reference: {message}"),
            Self::MotionRefused { id, reason } => write!(f, "platform refused motion {id}: {reason}"),
            Self::MotionOutcomeUnknown { id, reason } => {
                write!(f, "the outcome of motion {id} is unknown (not sent again): {reason}")
            }
            Self::MotionUnacknowledged { id, attempts, last_error } => {
                write!(f, "motion {id} unacknowledged after {attempts} attempts; last: {last_error}")
            }
            Self::InvalidJob { detail } => write!(f, "invalid job: {detail}"),
            Self::RigBusy { message } => write!(f, "rig busy: {message}"),
            Self::LeaseRefused { reason } => write!(f, "the platform's lease was not granted: {reason}"),
            Self::LeaseLost { reason } => write!(f, "the job lost the platform's lease: {reason}"),
            Self::PlatformRestarted { reason } => write!(f, "the platform restarted during the job: {reason}"),
            Self::IdsExhausted { last } => write!(f, "motion ids are exhausted after {last}"),
        }
    }
}

/// The stop rules every strategy shares: AFD threshold, divergence window, iteration budget.
#[derive(Clone, Debug)]
pub(crate) struct StopRules {
    afd_threshold_px: f64,
    max_iterations: u32,
    divergence_window: u32,
    moves: u32,
    last_afd: Option<f64>,
    rises: u32,
}

impl StopRules {
    pub(crate) fn new(cfg: &StrategyConfig) -> Self {
        StopRules {
            afd_threshold_px: cfg.afd_threshold_px,
            max_iterations: cfg.max_iterations,
            divergence_window: cfg.divergence_window,
            moves: 0,
            last_afd: None,
            rises: 0,
        }
    }

    /// A stop decision for this AFD, if any rule fires.
    pub(crate) fn check(&mut self, afd_px: f64) -> Option<Decision> {
        if afd_px < self.afd_threshold_px {
            let reason = StopReason::AfdBelowThreshold { afd_px, threshold_px: self.afd_threshold_px };
            return Some(Decision::Converged { reason });
        }
        self.rises = match self.last_afd {
            Some(last) if afd_px > last => self.rises + 1,
            _ => 0,
        };
        self.last_afd = Some(afd_px);
        if self.rises >= self.divergence_window {
            return Some(Decision::GiveUp { reason: StopReason::Diverging { rises: self.rises, afd_px } });
        }
        if self.moves >= self.max_iterations {
            return Some(Decision::GiveUp { reason: StopReason::MaxIterations { iterations: self.moves } });
        }
        None
    }

    /// Motions sent so far.
    pub(crate) fn moves(&self) -> u32 {
        self.moves
    }

    pub(crate) fn moved(
        &mut self,
        hand_motion: Isometry3<f64>,
        rotation_bound_rad: f64,
        translation_bound_m: f64,
    ) -> Decision {
        self.moves += 1;
        Decision::Move { hand_motion, rotation_bound_rad, translation_bound_m }
    }
}

/// What every metric strategy checks first: a metric estimate, the stop rules, and the
/// correction `inverse(P_A)` unless it is already below the platform's resolution.
pub(crate) fn metric_correction(
    cfg: &StrategyConfig,
    rules: &mut StopRules,
    obs: &Observation,
) -> Result<Isometry3<f64>, Decision> {
    if !obs.metric {
        return Err(Decision::GiveUp { reason: StopReason::NotMetric });
    }
    if let Some(stop) = rules.check(obs.afd_px) {
        return Err(stop);
    }
    let correction = obs.ref_from_cur.inverse();
    match below_resolution(cfg, &correction) {
        Some(stop) => Err(stop),
        None => Ok(correction),
    }
}

/// Converged when the whole estimated correction is below what the platform can execute.
pub(crate) fn below_resolution(cfg: &StrategyConfig, correction: &Isometry3<f64>) -> Option<Decision> {
    let rotation_rad = correction.rotation.angle();
    let translation_m = correction.translation.vector.norm();
    (rotation_rad < cfg.resolution_rotation_rad && translation_m < cfg.resolution_translation_m)
        .then_some(Decision::Converged { reason: StopReason::BelowResolution { rotation_rad, translation_m } })
}
