//! ACR-DX: ACR-D that calibrates the hand-eye transform from its own motions. Every motion is a
//! pair `M X = X C`; once the pairs fix `X` ([`solve_hand_eye`]) the hand is sent `X P^-1 X^-1`,
//! which moves the camera by `P^-1`, so convergence no longer depends on the hand-eye rotation.

use std::fmt;

use acr_protocol::Method;
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;
use tracing::{info, warn};

use crate::hand_eye::{axis_spread, solve_hand_eye, HandEyeError, HandEyeEstimate, HandEyeLimits, MotionPair};
use crate::strategy::{
    below_resolution, clip_motion, next_bounds, Decision, Observation, StopReason, StopRules, Strategy, StrategyConfig,
};

/// Uncalibrated motions among the first this many may be tilted to excite a second rotation axis;
/// later ones are plain ACR-D, so a rig whose pairs never fit behaves as ACR-D.
const PROBE_MOTIONS: u32 = 3;

/// A correction rotating less than this is not tilted: the tilt would add more rotation error
/// than it is worth for calibration.
const MIN_PROBE_ROTATION_DEG: f64 = 2.0;

/// Where the hand-eye calibration stands, and so how motions are made.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum HandEyeStatus {
    /// No trusted fit: motions are ACR-D's (hand-eye guessed as identity), for this reason.
    Uncalibrated { reason: HandEyeError },
    /// Motions are `X P^-1 X^-1` with this fit's `X`.
    Calibrated { estimate: HandEyeEstimate },
}

impl fmt::Display for HandEyeStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Uncalibrated { reason } => write!(f, "uncalibrated, moving as ACR-D: {reason}"),
            Self::Calibrated { estimate } => write!(f, "calibrated: {estimate}"),
        }
    }
}

/// ACR-D plus hand-eye calibration from its own motions (see the module docs).
///
/// Bounds, shrink ratio and stop rules are ACR-D's. Uncalibrated, the first correction's
/// rotation `c` is sent as `c/2 + q`, `q` perpendicular to `c` with `|q| = |c|/2`: with an identity
/// hand-eye it leaves a rotation error of `|c|/sqrt 2` about an axis perpendicular to the one just
/// turned, so the next (plain ACR-D) motion excites a second axis. A later uncalibrated motion
/// within the first [`PROBE_MOTIONS`] whose axis would not spread the sampled ones enough is
/// tilted likewise, perpendicular to the last sampled axis. Calibrated, the camera correction is
/// clipped to the bounds, then conjugated into the hand frame.
#[derive(Clone, Debug)]
pub struct AcrDx {
    cfg: StrategyConfig,
    limits: HandEyeLimits,
    rules: StopRules,
    bounds: Option<(f64, f64)>,
    /// A saved fit this job started from, until this job's pairs contradict it.
    prior: Option<HandEyeEstimate>,
    pairs: Vec<MotionPair>,
    /// The estimate the last motion was computed from, and the motion sent.
    pending: Option<(Isometry3<f64>, Isometry3<f64>)>,
    status: HandEyeStatus,
}

impl AcrDx {
    pub const NAME: &'static str = "acr-dx";

    /// Starts uncalibrated, as ACR-D.
    pub fn new(cfg: StrategyConfig) -> Self {
        let reason = HandEyeError::TooFewSamples { samples: 0, required: crate::hand_eye::MIN_SAMPLES };
        Self::build(cfg, None, HandEyeStatus::Uncalibrated { reason })
    }

    /// Starts calibrated with a previously learned `X` (e.g. [`crate::profile::load_profile`]),
    /// refining it with this job's pairs and dropping it if they contradict it.
    pub fn with_hand_eye(cfg: StrategyConfig, estimate: HandEyeEstimate) -> Self {
        Self::build(cfg, Some(estimate.clone()), HandEyeStatus::Calibrated { estimate })
    }

    fn build(cfg: StrategyConfig, prior: Option<HandEyeEstimate>, status: HandEyeStatus) -> Self {
        AcrDx {
            rules: StopRules::new(&cfg),
            cfg,
            limits: HandEyeLimits::default(),
            bounds: None,
            prior,
            pairs: Vec::new(),
            pending: None,
            status,
        }
    }

    /// How motions are made now, and why.
    pub fn hand_eye_status(&self) -> &HandEyeStatus {
        &self.status
    }

    /// Adds the pair the last motion made, now that `obs` shows where it took the camera, and refits.
    fn learn(&mut self, obs: &Observation) {
        let Some((before, hand)) = self.pending.take() else {
            return;
        };
        self.pairs.push(MotionPair { hand, camera: before.inverse() * obs.ref_from_cur });
        let mut fit = solve_hand_eye(&self.pairs, self.prior.as_ref(), &self.limits);
        if let (Err(reason), Some(_)) = (&fit, &self.prior) {
            warn!(strategy = Self::NAME, %reason, "this job's motions contradict the saved hand-eye transform; dropping it");
            self.prior = None;
            fit = solve_hand_eye(&self.pairs, None, &self.limits);
        }
        let was_calibrated = matches!(self.status, HandEyeStatus::Calibrated { .. });
        self.status = match fit {
            Ok(estimate) => HandEyeStatus::Calibrated { estimate },
            Err(reason) => HandEyeStatus::Uncalibrated { reason },
        };
        if !was_calibrated && matches!(self.status, HandEyeStatus::Calibrated { .. }) {
            // A new motion model: its bounds start again from twice the present estimate, as
            // ACR-D's do from the first, since uncalibrated motions may have left the camera farther.
            self.bounds = None;
        }
        info!(strategy = Self::NAME, pairs = self.pairs.len(), status = %self.status, "hand-eye");
    }

    /// ACR-D's motion, its rotation tilted while the sampled axes do not yet fix `X`.
    fn uncalibrated_motion(&self, correction: &Isometry3<f64>, phi: f64, tau: f64) -> Isometry3<f64> {
        let motion = clip_motion(correction, phi, tau);
        let c = motion.rotation.scaled_axis();
        if self.rules.moves() >= PROBE_MOTIONS || c.norm() < MIN_PROBE_ROTATION_DEG.to_radians() {
            return motion;
        }
        let sampled: Vec<Vector3<f64>> = self
            .pairs
            .iter()
            .map(|p| p.hand.rotation.scaled_axis())
            .filter(|r| r.norm() >= self.limits.min_rotation_rad)
            .collect();
        if axis_spread(sampled.iter().copied().chain([c])) >= self.limits.min_axis_spread {
            return motion;
        }
        let tilt_axis = sampled.last().and_then(|a| c.cross(a).try_normalize(0.0)).unwrap_or_else(|| perpendicular(&c));
        Isometry3::new(motion.translation.vector, c / 2.0 + tilt_axis * (c.norm() / 2.0))
    }
}

/// A unit vector perpendicular to the non-zero `v`.
fn perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let least = v.iamin();
    v.cross(&Vector3::ith(least, 1.0)).normalize()
}

impl Strategy for AcrDx {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn method(&self) -> Method {
        Method::Epnp
    }

    fn step(&mut self, obs: &Observation) -> Decision {
        if !obs.metric {
            return Decision::GiveUp { reason: StopReason::NotMetric };
        }
        self.learn(obs);
        if let Some(stop) = self.rules.check(obs.afd_px) {
            return stop;
        }
        let correction = obs.ref_from_cur.inverse();
        if let Some(stop) = below_resolution(&self.cfg, &correction) {
            return stop;
        }
        let (phi, tau) = next_bounds(&self.cfg, &mut self.bounds, &correction);
        let motion = match &self.status {
            HandEyeStatus::Calibrated { estimate } => {
                let x = estimate.hand_from_camera();
                x * clip_motion(&correction, phi, tau) * x.inverse()
            }
            HandEyeStatus::Uncalibrated { .. } => self.uncalibrated_motion(&correction, phi, tau),
        };
        self.pending = Some((obs.ref_from_cur, motion));
        self.rules.moved(motion, phi, tau)
    }

    fn hand_eye(&self) -> Option<HandEyeEstimate> {
        match &self.status {
            HandEyeStatus::Calibrated { estimate } => Some(estimate.clone()),
            HandEyeStatus::Uncalibrated { .. } => None,
        }
    }
}
