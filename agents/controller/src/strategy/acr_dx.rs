//! ACR-DX: ACR-D that calibrates the hand-eye transform from its own motions. Every motion is a
//! pair `M X = X C`; once the pairs fix `X` ([`solve_hand_eye`]) the hand is sent `X P^-1 X^-1`,
//! which moves the camera by `P^-1`, so convergence no longer depends on the hand-eye rotation.

use std::fmt;

use acr_protocol::Method;
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;
use tracing::{info, warn};

use super::acr_d::next_bounds;
use super::stop::{metric_correction, StopRules};
use super::{clip_motion, Decision, Observation, Strategy, StrategyConfig};
use crate::hand_eye::{axis_spread, solve_hand_eye, HandEyeError, HandEyeEstimate, HandEyeLimits, MotionPair};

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
    Uncalibrated {
        /// Why no fit is trusted.
        reason: HandEyeError,
    },
    /// Motions are `X P^-1 X^-1` with this fit's `X`.
    Calibrated {
        /// The fit.
        estimate: HandEyeEstimate,
    },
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
/// Bounds, shrink ratio and stop rules are ACR-D's; when a fit is first trusted the bounds
/// restart at twice the present estimate, as uncalibrated motions may have moved the camera
/// away (at 90 degrees they do). Uncalibrated, the first correction's
/// rotation `c` is sent as `c/2 + q`, `q` perpendicular to `c` with `|q| = |c|/2`: with an identity
/// hand-eye it leaves a rotation error of `|c|/sqrt 2` about an axis perpendicular to the one just
/// turned, so the next (plain ACR-D) motion excites a second axis. A later uncalibrated motion
/// within the first `PROBE_MOTIONS` whose axis would not spread the sampled ones enough is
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
    /// The strategy's name (`--strategy`).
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
        if obs.metric {
            self.learn(obs);
        }
        let correction = match metric_correction(&self.cfg, &mut self.rules, obs) {
            Ok(c) => c,
            Err(stop) => return stop,
        };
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

    fn hand_from_camera_guess(&self) -> Isometry3<f64> {
        match &self.status {
            HandEyeStatus::Calibrated { estimate } => estimate.hand_from_camera(),
            HandEyeStatus::Uncalibrated { .. } => Isometry3::identity(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategy::{AcrD, StopReason};
    use acr_protocol::Pose;

    /// Products of a few unit-scale isometries agree to ~1e-15.
    const EXACT: f64 = 1e-12;

    fn obs(ref_from_cur: Isometry3<f64>, afd_px: f64) -> Observation {
        Observation { ref_from_cur, metric: true, afd_px, inliers: 100 }
    }

    fn motion(d: &Decision) -> Isometry3<f64> {
        match d {
            Decision::Move { hand_motion, .. } => *hand_motion,
            other => panic!("expected a move, got {other:?}"),
        }
    }

    fn start() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.08, -0.03, 0.05), Vector3::new(0.05, 0.08, -0.02))
    }

    #[test]
    fn the_first_motion_corrects_the_translation_and_turns_half_way_off_axis() {
        let p = start();
        let correction = p.inverse();
        let c = correction.rotation.scaled_axis();
        let m = motion(&AcrDx::new(StrategyConfig::default()).step(&obs(p, 20.0)));
        let r = m.rotation.scaled_axis();
        assert!((r.norm() - c.norm() / 2_f64.sqrt()).abs() < EXACT);
        assert!((r.normalize().dot(&c.normalize()) - 0.5_f64.sqrt()).abs() < EXACT, "45 degrees off the correction");
        assert!((m.translation.vector - correction.translation.vector).norm() < EXACT);
        // With an identity hand-eye the camera lands on the reference position, and what rotation
        // is left turns about an axis perpendicular to the one just turned.
        let after = p * m;
        assert!(after.translation.vector.norm() < EXACT);
        assert!(after.rotation.scaled_axis().dot(&r).abs() < 1e-3 * r.norm_squared());
    }

    #[test]
    fn inconsistent_pairs_leave_it_acr_d_and_say_why() {
        // Camera poses unrelated to the motions sent: no rigid X explains them.
        let poses = [
            start(),
            Isometry3::new(Vector3::new(0.01, 0.04, -0.02), Vector3::new(-0.06, 0.01, 0.03)),
            Isometry3::new(Vector3::new(-0.03, 0.0, 0.02), Vector3::new(0.0, -0.05, 0.04)),
        ];
        let cfg = StrategyConfig::default();
        let (mut dx, mut d) = (AcrDx::new(cfg.clone()), AcrD::new(cfg));
        for (i, p) in poses.iter().enumerate() {
            let (got, plain) = (dx.step(&obs(*p, 20.0 - i as f64)), d.step(&obs(*p, 20.0 - i as f64)));
            if i == 2 {
                let diff = motion(&plain).inverse() * motion(&got);
                assert!(diff.translation.vector.norm() < EXACT && diff.rotation.angle() < EXACT, "moves as ACR-D");
            }
        }
        let status = dx.hand_eye_status();
        assert!(
            matches!(status, HandEyeStatus::Uncalibrated { reason: HandEyeError::Inconsistent { .. } }),
            "{status:?}"
        );
        assert!(status.to_string().contains("disagree"), "{status}");
        assert_eq!(dx.hand_eye(), None);
    }

    #[test]
    fn a_warm_start_moves_the_camera_by_the_correction_and_still_stops_on_divergence() {
        let x = Isometry3::new(Vector3::new(0.05, 0.05, 0.05), Vector3::new(0.9, -0.6, 0.4));
        let prior = HandEyeEstimate {
            hand_from_camera: Pose::from_isometry(&x),
            samples: 3,
            residual_rad: 0.0,
            residual_m: 0.0,
        };
        let mut dx = AcrDx::with_hand_eye(StrategyConfig::default(), prior.clone());
        assert_eq!(dx.hand_eye(), Some(prior));
        let p = start();
        let m = motion(&dx.step(&obs(p, 4.0)));
        let camera = x.inverse() * m * x;
        let error = camera * p;
        assert!(error.translation.vector.norm() < EXACT && error.rotation.angle() < EXACT, "camera moved by P^-1");
        // The same estimate again with a rising AFD: the pair (camera did not move) contradicts
        // the prior, and three rises stop the job whatever the calibration.
        for afd in [5.0, 6.0] {
            assert!(matches!(dx.step(&obs(p, afd)), Decision::Move { .. }));
        }
        assert_eq!(dx.step(&obs(p, 7.0)), Decision::GiveUp { reason: StopReason::Diverging { rises: 3, afd_px: 7.0 } });
    }

    /// Four iterations of a noise-free loop with hidden hand-eye `x`: the camera moves by
    /// `X^-1 M X` for each hand motion `M` the strategy sends.
    fn run_loop(strategy: &mut dyn Strategy, x: &Isometry3<f64>) {
        let mut p = start();
        for i in 0..4 {
            match strategy.step(&obs(p, 20.0 - 4.0 * i as f64)) {
                Decision::Move { hand_motion, .. } => p *= x.inverse() * hand_motion * x,
                _ => break,
            }
        }
    }

    #[test]
    fn only_acr_dx_exposes_a_hand_eye_estimate() {
        let x = Isometry3::new(Vector3::new(0.05, 0.05, 0.05), Vector3::new(0.2, -0.3, 0.1));
        let cfg = StrategyConfig::default();
        let mut others: [Box<dyn Strategy>; 3] = [
            Box::new(AcrD::new(cfg.clone())),
            Box::new(crate::strategy::AcrB::new(cfg.clone())),
            Box::new(crate::strategy::AcrH::new(cfg.clone())),
        ];
        for s in &mut others {
            run_loop(s.as_mut(), &x);
            assert_eq!(s.hand_eye(), None, "{} learns no hand-eye transform", s.name());
        }
        let mut dx = AcrDx::new(cfg);
        assert_eq!(dx.hand_eye(), None, "nothing learned before a motion");
        run_loop(&mut dx, &x);
        let learned = dx.hand_eye().expect("acr-dx calibrated from its own motions").hand_from_camera.to_isometry();
        let error = learned.inverse() * x;
        assert!(error.translation.vector.norm() < 1e-6 && error.rotation.angle() < 1e-6, "the hidden X: {error}");
    }
}
