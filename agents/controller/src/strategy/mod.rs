//! Relocalization strategies as plain state machines: each is fed the estimate taken after the
//! previous motion and answers with the next bounded hand motion or a stop. No clock, no I/O, so
//! every rule is unit-tested with hand-made observations. One file per strategy ([`acr_d`],
//! [`acr_dx`], [`acr_b`], [`acr_h`]); the stop rules they share, and why a job stops, in [`stop`].

pub mod acr_b;
pub mod acr_d;
pub mod acr_dx;
pub mod acr_h;
pub mod stop;
#[cfg(test)]
mod tests;

use acr_protocol::{Estimate, Method, Pose};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize, Serializer};
use thiserror::Error;

pub use acr_b::AcrB;
pub use acr_d::AcrD;
pub use acr_dx::{AcrDx, HandEyeStatus};
pub use acr_h::AcrH;
pub use stop::StopReason;

use crate::hand_eye::HandEyeEstimate;

/// Names accepted by [`strategy_by_name`].
pub const STRATEGY_NAMES: [&str; 4] = [AcrD::NAME, AcrDx::NAME, AcrB::NAME, AcrH::NAME];

/// Axes or directions shorter than this carry no direction (a zero rotation or translation).
const DIRECTION_EPSILON: f64 = 1e-12;

/// What a strategy sees of one estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The current camera's pose in the reference camera (`P_A` in the paper).
    pub ref_from_cur: Isometry3<f64>,
    /// Whether the translation is metric; false means a unit direction (five-point).
    pub metric: bool,
    /// Average feature displacement against the reference, pixels.
    pub afd_px: f64,
    /// Correspondences the estimate kept.
    pub inliers: u32,
}

impl From<&Estimate> for Observation {
    fn from(e: &Estimate) -> Self {
        Observation {
            ref_from_cur: e.ref_from_cur.to_isometry(),
            metric: e.metric,
            afd_px: e.afd_px,
            inliers: e.inliers,
        }
    }
}

/// A strategy's answer to one observation.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "decision", rename_all = "snake_case")]
pub enum Decision {
    /// Send this hand motion (`before_from_after`, hand frame), already bounded.
    Move {
        /// The motion.
        #[serde(serialize_with = "serialize_isometry")]
        hand_motion: Isometry3<f64>,
        /// Bounds the motion was clipped to: rotation angle (radians) ...
        rotation_bound_rad: f64,
        /// ... and translation length (metres).
        translation_bound_m: f64,
    },
    /// Relocalized: the job ends.
    Converged {
        /// By which rule.
        reason: StopReason,
    },
    /// No relocalization to be had: the job ends.
    GiveUp {
        /// Why.
        reason: StopReason,
    },
}

fn serialize_isometry<S: Serializer>(iso: &Isometry3<f64>, s: S) -> Result<S::Ok, S::Error> {
    Pose::from_isometry(iso).serialize(s)
}

/// A relocalization strategy: a state machine over observations.
pub trait Strategy: Send {
    /// One of [`STRATEGY_NAMES`].
    fn name(&self) -> &'static str;
    /// The estimator method whose estimates this strategy expects.
    fn method(&self) -> Method;
    /// Feed the estimate taken after the previous motion was acknowledged; decide.
    fn step(&mut self, observation: &Observation) -> Decision;
    /// The hand-eye transform the strategy learned, if it learns one (ACR-DX), to save in the
    /// rig's profile after the job.
    fn hand_eye(&self) -> Option<HandEyeEstimate> {
        None
    }
    /// The strategy's best guess of `hand_from_camera` now, with which the job predicts where a
    /// motion takes the camera (a hint for the estimator, never used to steer): the identity,
    /// as ACR-D assumes, unless the strategy learned better.
    fn hand_from_camera_guess(&self) -> Isometry3<f64> {
        Isometry3::identity()
    }
}

/// Tuning shared by the strategies. Lengths in metres, angles in radians.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StrategyConfig {
    /// Converged when the AFD is below this (pixels).
    pub afd_threshold_px: f64,
    /// Most motions a job may send.
    pub max_iterations: u32,
    /// Smallest translation and rotation the platform executes.
    pub resolution_translation_m: f64,
    /// ... and rotation.
    pub resolution_rotation_rad: f64,
    /// ACR-D: bound shrink ratio per iteration.
    pub lambda: f64,
    /// ACR-D: floors of the rotation and translation bounds.
    pub phi_min_rad: f64,
    /// ... and translation.
    pub tau_min_m: f64,
    /// Give up when the AFD grew this many iterations in a row.
    pub divergence_window: u32,
    /// ACR-B: initial translation step length and rotation angle bound.
    pub initial_step_m: f64,
    /// ... and rotation angle bound.
    pub initial_angle_bound_rad: f64,
    /// ACR-H: fraction of the estimated correction applied per iteration.
    pub homography_gain: f64,
}

impl Default for StrategyConfig {
    /// The paper's lambda = 0.8 and sub-pixel threshold; the authors' ACR-B start (S = 30 mm,
    /// 5 degrees). The floors are twice the platform resolution (0.05 mm / 0.005 deg), so a bounded
    /// motion is always one the platform can execute, yet an order below typical EPnP noise
    /// (~0.3 mm / 0.02 deg) so late, noisy estimates can only nudge the camera.
    fn default() -> Self {
        StrategyConfig {
            afd_threshold_px: 0.5,
            max_iterations: 30,
            resolution_translation_m: 0.05e-3,
            resolution_rotation_rad: 0.005_f64.to_radians(),
            lambda: 0.8,
            phi_min_rad: 0.01_f64.to_radians(),
            tau_min_m: 0.1e-3,
            divergence_window: 3,
            initial_step_m: 30e-3,
            initial_angle_bound_rad: 5_f64.to_radians(),
            homography_gain: 0.5,
        }
    }
}

/// A configuration or name [`strategy_by_name`] cannot build a strategy from.
#[derive(Debug, Error, PartialEq)]
pub enum StrategyError {
    /// No strategy of this name.
    #[error("unknown strategy {name:?} (expected one of {STRATEGY_NAMES:?})")]
    Unknown {
        /// The name given.
        name: String,
    },
    /// A setting out of its range.
    #[error("strategy setting {field} = {value} is out of range ({expected})")]
    InvalidConfig {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Its range.
        expected: &'static str,
    },
}

impl StrategyConfig {
    /// Whether every setting is in its range.
    pub fn validate(&self) -> Result<(), StrategyError> {
        let positive = [
            ("afd_threshold_px", self.afd_threshold_px),
            ("resolution_translation_m", self.resolution_translation_m),
            ("resolution_rotation_rad", self.resolution_rotation_rad),
            ("phi_min_rad", self.phi_min_rad),
            ("tau_min_m", self.tau_min_m),
            ("initial_step_m", self.initial_step_m),
            ("initial_angle_bound_rad", self.initial_angle_bound_rad),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(StrategyError::InvalidConfig { field, value, expected: "finite, > 0" });
            }
        }
        let unit = [("lambda", self.lambda, false), ("homography_gain", self.homography_gain, true)];
        for (field, value, one_allowed) in unit {
            let ok = value > 0.0 && (value < 1.0 || (one_allowed && value == 1.0));
            if !ok {
                let expected = if one_allowed { "in (0, 1]" } else { "in (0, 1)" };
                return Err(StrategyError::InvalidConfig { field, value, expected });
            }
        }
        for (field, value) in [("max_iterations", self.max_iterations), ("divergence_window", self.divergence_window)] {
            if value == 0 {
                return Err(StrategyError::InvalidConfig { field, value: 0.0, expected: ">= 1" });
            }
        }
        Ok(())
    }
}

/// Builds the strategy called `name` ([`STRATEGY_NAMES`]) after checking `cfg`.
pub fn strategy_by_name(name: &str, cfg: &StrategyConfig) -> Result<Box<dyn Strategy>, StrategyError> {
    cfg.validate()?;
    match name {
        AcrD::NAME => Ok(Box::new(AcrD::new(cfg.clone()))),
        AcrDx::NAME => Ok(Box::new(AcrDx::new(cfg.clone()))),
        AcrB::NAME => Ok(Box::new(AcrB::new(cfg.clone()))),
        AcrH::NAME => Ok(Box::new(AcrH::new(cfg.clone()))),
        _ => Err(StrategyError::Unknown { name: name.to_string() }),
    }
}

/// `motion` with its rotation angle clipped to `max_angle` and its translation length to
/// `max_length`, keeping the rotation axis and the translation direction.
pub fn clip_motion(motion: &Isometry3<f64>, max_angle: f64, max_length: f64) -> Isometry3<f64> {
    let rotation = motion.rotation.scaled_axis();
    let translation = motion.translation.vector;
    Isometry3::new(clip_length(translation, max_length), clip_length(rotation, max_angle))
}

fn clip_length(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

fn unit_or_none(v: Vector3<f64>) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n > DIRECTION_EPSILON).then(|| v / n)
}
