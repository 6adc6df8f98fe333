//! Relocalization strategies as plain state machines: each is fed the estimate taken after the
//! previous motion and answers with the next bounded hand motion or a stop. No clock, no I/O, so
//! every rule here is unit-tested with hand-made observations.

use std::fmt;

use acr_protocol::{Estimate, Method, Pose};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize, Serializer};
use thiserror::Error;

use crate::acr_dx::AcrDx;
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

/// Why a job stopped, whether by a strategy's rule or by the job loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopReason {
    /// The AFD fell under the threshold: relocalized.
    AfdBelowThreshold { afd_px: f64, threshold_px: f64 },
    /// The estimated motion is smaller than the platform can execute.
    BelowResolution { rotation_rad: f64, translation_m: f64 },
    /// ACR-B: the bisected step length and the angle bound are both below the platform's resolution.
    StepsExhausted { step_m: f64, angle_bound_rad: f64 },
    /// The iteration budget is spent.
    MaxIterations { iterations: u32 },
    /// The AFD grew `rises` times in a row (e.g. a hand-eye rotation beyond 60 degrees).
    Diverging { rises: u32, afd_px: f64 },
    /// The strategy needs a metric translation and was given a direction only.
    NotMetric,
    /// Capture or estimation failed `attempts` times in a row; no motion was guessed.
    EstimatesFailed { attempts: u32, last_error: String },
    /// The estimator does not know the reference and the rig I/O did not re-register it.
    UnknownReference { message: String },
    /// The platform refused motion `id`.
    MotionRefused { id: u64, reason: String },
    /// Motion `id` was sent `attempts` times without an acknowledgement: the platform state is unknown.
    MotionUnacknowledged { id: u64, attempts: u32, last_error: String },
    /// The job configuration is inconsistent.
    InvalidJob { detail: String },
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
            Self::MotionUnacknowledged { id, attempts, last_error } => {
                write!(f, "motion {id} unacknowledged after {attempts} attempts; last: {last_error}")
            }
            Self::InvalidJob { detail } => write!(f, "invalid job: {detail}"),
        }
    }
}

/// A strategy's answer to one observation.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "decision", rename_all = "snake_case")]
pub enum Decision {
    /// Send this hand motion (`before_from_after`, hand frame), already bounded.
    Move {
        #[serde(serialize_with = "serialize_isometry")]
        hand_motion: Isometry3<f64>,
        /// Bounds the motion was clipped to: rotation angle (radians), translation length (metres).
        rotation_bound_rad: f64,
        translation_bound_m: f64,
    },
    Converged {
        reason: StopReason,
    },
    GiveUp {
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
    pub resolution_rotation_rad: f64,
    /// ACR-D: bound shrink ratio per iteration.
    pub lambda: f64,
    /// ACR-D: floors of the rotation and translation bounds.
    pub phi_min_rad: f64,
    pub tau_min_m: f64,
    /// Give up when the AFD grew this many iterations in a row.
    pub divergence_window: u32,
    /// ACR-B: initial translation step length and rotation angle bound.
    pub initial_step_m: f64,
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
    #[error("unknown strategy {name:?} (expected one of {STRATEGY_NAMES:?})")]
    Unknown { name: String },
    #[error("strategy setting {field} = {value} is out of range ({expected})")]
    InvalidConfig { field: &'static str, value: f64, expected: &'static str },
}

impl StrategyConfig {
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

/// ACR-B tolerates this many times the configured run of AFD rises before calling it divergence.
const ACR_B_DIVERGENCE_FACTOR: u32 = 2;

/// Converged when the whole estimated correction is below what the platform can execute.
pub(crate) fn below_resolution(cfg: &StrategyConfig, correction: &Isometry3<f64>) -> Option<Decision> {
    let rotation_rad = correction.rotation.angle();
    let translation_m = correction.translation.vector.norm();
    (rotation_rad < cfg.resolution_rotation_rad && translation_m < cfg.resolution_translation_m)
        .then_some(Decision::Converged { reason: StopReason::BelowResolution { rotation_rad, translation_m } })
}

/// ACR-D (the paper): metric EPnP estimates, hand motion `inverse(P_A)` with the hand-eye
/// transform guessed as identity, clipped to bounds `phi`, `tau` that start at twice the first
/// estimate and shrink by `lambda` per iteration down to the floors.
#[derive(Clone, Debug)]
pub struct AcrD {
    cfg: StrategyConfig,
    rules: StopRules,
    /// `(phi, tau)` for the next motion; set from the first estimate.
    bounds: Option<(f64, f64)>,
}

impl AcrD {
    pub const NAME: &'static str = "acr-d";

    pub fn new(cfg: StrategyConfig) -> Self {
        AcrD { rules: StopRules::new(&cfg), cfg, bounds: None }
    }
}

impl Strategy for AcrD {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn method(&self) -> Method {
        Method::Epnp
    }

    fn step(&mut self, obs: &Observation) -> Decision {
        let correction = match metric_correction(&self.cfg, &mut self.rules, obs) {
            Ok(c) => c,
            Err(stop) => return stop,
        };
        let (phi, tau) = next_bounds(&self.cfg, &mut self.bounds, &correction);
        self.rules.moved(clip_motion(&correction, phi, tau), phi, tau)
    }
}

/// ACR-D's bounds `(phi, tau)` for this motion: twice the first `correction`, then shrunk by
/// `lambda` per call down to the floors. `bounds` holds the next ones between calls.
pub(crate) fn next_bounds(
    cfg: &StrategyConfig,
    bounds: &mut Option<(f64, f64)>,
    correction: &Isometry3<f64>,
) -> (f64, f64) {
    let (phi, tau) = *bounds.get_or_insert_with(|| {
        (
            (2.0 * correction.rotation.angle()).max(cfg.phi_min_rad),
            (2.0 * correction.translation.vector.norm()).max(cfg.tau_min_m),
        )
    });
    *bounds = Some(((phi * cfg.lambda).max(cfg.phi_min_rad), (tau * cfg.lambda).max(cfg.tau_min_m)));
    (phi, tau)
}

/// ACR-B (the baseline of Tian et al.): five-point estimates give a translation direction only.
/// The translation is a step `S` along it, halved whenever the direction flips; the rotation is
/// clipped to an angle bound halved whenever the rotation axis flips.
#[derive(Clone, Debug)]
pub struct AcrB {
    cfg: StrategyConfig,
    rules: StopRules,
    step_m: f64,
    angle_bound_rad: f64,
    last_axis: Option<Vector3<f64>>,
    last_direction: Option<Vector3<f64>>,
}

impl AcrB {
    pub const NAME: &'static str = "acr-b";

    pub fn new(cfg: StrategyConfig) -> Self {
        // Bisection reciprocates by design: every overshoot raises the AFD before the halved step
        // brings it down, so a run of rises is its normal course, not divergence.
        let rules_cfg =
            StrategyConfig { divergence_window: cfg.divergence_window * ACR_B_DIVERGENCE_FACTOR, ..cfg.clone() };
        AcrB {
            rules: StopRules::new(&rules_cfg),
            step_m: cfg.initial_step_m,
            angle_bound_rad: cfg.initial_angle_bound_rad,
            cfg,
            last_axis: None,
            last_direction: None,
        }
    }
}

/// Whether `now` points against `before` (both present and a negative dot product).
fn flipped(before: Option<Vector3<f64>>, now: Option<Vector3<f64>>) -> bool {
    matches!((before, now), (Some(b), Some(n)) if b.dot(&n) < 0.0)
}

impl Strategy for AcrB {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn method(&self) -> Method {
        Method::FivePoint
    }

    fn step(&mut self, obs: &Observation) -> Decision {
        if let Some(stop) = self.rules.check(obs.afd_px) {
            return stop;
        }
        let correction = obs.ref_from_cur.inverse();
        let axis = unit_or_none(correction.rotation.scaled_axis());
        let direction = unit_or_none(correction.translation.vector);
        if flipped(self.last_axis, axis) {
            self.angle_bound_rad /= 2.0;
        }
        if flipped(self.last_direction, direction) {
            self.step_m /= 2.0;
        }
        self.last_axis = axis.or(self.last_axis);
        self.last_direction = direction.or(self.last_direction);
        if self.step_m < self.cfg.resolution_translation_m && self.angle_bound_rad < self.cfg.resolution_rotation_rad {
            // Not converged: the AFD is still over its threshold (or the rules would have stopped).
            let reason = StopReason::StepsExhausted { step_m: self.step_m, angle_bound_rad: self.angle_bound_rad };
            return Decision::GiveUp { reason };
        }
        let rotation = clip_length(correction.rotation.scaled_axis(), self.angle_bound_rad);
        let translation = direction.map_or(Vector3::zeros(), |d| d * self.step_m);
        self.rules.moved(Isometry3::new(translation, rotation), self.angle_bound_rad, self.step_m)
    }
}

/// ACR-H (weak baseline): metric homography estimates (scale from the median depth); each
/// iteration applies a fixed fraction `homography_gain` of `inverse(estimate)`, with no shrinking
/// bound to average out estimation noise.
#[derive(Clone, Debug)]
pub struct AcrH {
    cfg: StrategyConfig,
    rules: StopRules,
}

impl AcrH {
    pub const NAME: &'static str = "acr-h";

    pub fn new(cfg: StrategyConfig) -> Self {
        AcrH { rules: StopRules::new(&cfg), cfg }
    }
}

impl Strategy for AcrH {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn method(&self) -> Method {
        Method::Homography
    }

    fn step(&mut self, obs: &Observation) -> Decision {
        let correction = match metric_correction(&self.cfg, &mut self.rules, obs) {
            Ok(c) => c,
            Err(stop) => return stop,
        };
        let gain = self.cfg.homography_gain;
        let motion = Isometry3::new(correction.translation.vector * gain, correction.rotation.scaled_axis() * gain);
        // ACR-H has no bounds; the applied motion's own size is reported in their place.
        let (angle, length) = (motion.rotation.angle(), motion.translation.vector.norm());
        self.rules.moved(motion, angle, length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact arithmetic on f64 bounds: products of a few factors agree to ~1e-15 relative.
    const EXACT: f64 = 1e-12;

    fn obs(rotation_vector: Vector3<f64>, translation: Vector3<f64>, afd_px: f64) -> Observation {
        Observation { ref_from_cur: Isometry3::new(translation, rotation_vector), metric: true, afd_px, inliers: 100 }
    }

    /// An estimate `ref_from_cur` whose correction `inverse(P_A)` is (rotation_vector, translation).
    fn obs_correction(rotation_vector: Vector3<f64>, translation: Vector3<f64>, afd_px: f64) -> Observation {
        Observation {
            ref_from_cur: Isometry3::new(translation, rotation_vector).inverse(),
            metric: true,
            afd_px,
            inliers: 100,
        }
    }

    fn bounds(d: &Decision) -> (f64, f64) {
        match d {
            Decision::Move { rotation_bound_rad, translation_bound_m, .. } => {
                (*rotation_bound_rad, *translation_bound_m)
            }
            other => panic!("expected a move, got {other:?}"),
        }
    }

    fn motion(d: &Decision) -> Isometry3<f64> {
        match d {
            Decision::Move { hand_motion, .. } => *hand_motion,
            other => panic!("expected a move, got {other:?}"),
        }
    }

    #[test]
    fn acr_d_first_bounds_are_twice_the_first_estimate_and_the_first_motion_is_unclipped() {
        let theta0 = 4_f64.to_radians();
        let t0 = 0.05;
        let o = obs(Vector3::new(0.0, theta0, 0.0), Vector3::new(t0, 0.0, 0.0), 10.0);
        let mut d = AcrD::new(StrategyConfig::default());
        let first = d.step(&o);
        let (phi, tau) = bounds(&first);
        assert!((phi - 2.0 * theta0).abs() < EXACT && (tau - 2.0 * t0).abs() < EXACT);
        // Bounds at twice the estimate leave the first motion whole: exactly inverse(P_A).
        let m = motion(&first) * o.ref_from_cur;
        assert!(m.translation.vector.norm() < EXACT && m.rotation.angle() < EXACT);
    }

    #[test]
    fn acr_d_bounds_shrink_by_lambda_per_iteration_down_to_the_floors() {
        let cfg = StrategyConfig { max_iterations: 100, divergence_window: 100, ..StrategyConfig::default() };
        let o = obs(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.2), 10.0);
        let (phi0, tau0) = (0.2, 0.4);
        let mut d = AcrD::new(cfg.clone());
        for k in 0..60 {
            let (phi, tau) = bounds(&d.step(&o));
            let expect_phi = (phi0 * cfg.lambda.powi(k)).max(cfg.phi_min_rad);
            let expect_tau = (tau0 * cfg.lambda.powi(k)).max(cfg.tau_min_m);
            assert!((phi - expect_phi).abs() <= EXACT * phi0, "phi at {k}: {phi} vs {expect_phi}");
            assert!((tau - expect_tau).abs() <= EXACT * tau0, "tau at {k}: {tau} vs {expect_tau}");
        }
        // 0.2 rad * 0.8^59 ~ 4e-7 rad is far under the 1.7e-4 rad floor: both floors were reached.
        let (phi, tau) = bounds(&d.step(&o));
        assert_eq!((phi, tau), (cfg.phi_min_rad, cfg.tau_min_m));
    }

    #[test]
    fn clipping_keeps_axis_and_direction() {
        let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
        let dir = Vector3::new(-0.3, 0.4, 1.2).normalize();
        let m = Isometry3::new(dir * 0.2, axis * 20_f64.to_radians());
        let (phi, tau) = (5_f64.to_radians(), 0.01);
        let c = clip_motion(&m, phi, tau);
        assert!((c.rotation.angle() - phi).abs() < EXACT);
        assert!((c.translation.vector.norm() - tau).abs() < EXACT);
        assert!((c.rotation.scaled_axis().normalize().dot(&axis) - 1.0).abs() < EXACT);
        assert!((c.translation.vector.normalize().dot(&dir) - 1.0).abs() < EXACT);
        // Within the bounds nothing changes.
        let small = clip_motion(&c, 1.0, 1.0);
        assert!((small.translation.vector - c.translation.vector).norm() < EXACT);
        assert!(small.rotation.angle_to(&c.rotation) < EXACT);
    }

    #[test]
    fn afd_under_threshold_converges() {
        let mut d = AcrD::new(StrategyConfig::default());
        let got = d.step(&obs(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.01, 0.0, 0.0), 0.49));
        assert!(matches!(got, Decision::Converged { reason: StopReason::AfdBelowThreshold { .. } }), "{got:?}");
    }

    #[test]
    fn estimate_below_resolution_converges() {
        let cfg = StrategyConfig::default();
        let mut d = AcrD::new(cfg.clone());
        let tiny = obs(
            Vector3::new(0.0, 0.0, cfg.resolution_rotation_rad * 0.9),
            Vector3::new(cfg.resolution_translation_m * 0.9, 0.0, 0.0),
            2.0,
        );
        let got = d.step(&tiny);
        assert!(matches!(got, Decision::Converged { reason: StopReason::BelowResolution { .. } }), "{got:?}");
        // Only the rotation under the resolution is not enough.
        let mut d = AcrD::new(cfg.clone());
        let half = obs(Vector3::zeros(), Vector3::new(cfg.resolution_translation_m * 2.0, 0.0, 0.0), 2.0);
        assert!(matches!(d.step(&half), Decision::Move { .. }));
    }

    #[test]
    fn max_iterations_gives_up_after_exactly_that_many_motions() {
        let cfg = StrategyConfig { max_iterations: 7, ..StrategyConfig::default() };
        let mut d = AcrD::new(cfg);
        let o = obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 0.03, 0.0), 5.0);
        for _ in 0..7 {
            assert!(matches!(d.step(&o), Decision::Move { .. }));
        }
        assert_eq!(d.step(&o), Decision::GiveUp { reason: StopReason::MaxIterations { iterations: 7 } });
    }

    #[test]
    fn rising_afd_gives_up_after_the_divergence_window() {
        let o = |afd| obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 0.03, 0.0), afd);
        let mut d = AcrD::new(StrategyConfig::default());
        for afd in [4.0, 5.0, 6.0] {
            assert!(matches!(d.step(&o(afd)), Decision::Move { .. }), "rises so far < 3 at {afd}");
        }
        let got = d.step(&o(7.0));
        assert_eq!(got, Decision::GiveUp { reason: StopReason::Diverging { rises: 3, afd_px: 7.0 } });
        // A dip resets the count: 4 5 6 5.5 6 7 has at most two rises in a row.
        let mut d = AcrD::new(StrategyConfig::default());
        for afd in [4.0, 5.0, 6.0, 5.5, 6.0, 7.0] {
            assert!(matches!(d.step(&o(afd)), Decision::Move { .. }), "at {afd}");
        }
    }

    #[test]
    fn acr_d_refuses_a_direction_only_estimate() {
        let mut o = obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), 5.0);
        o.metric = false;
        assert_eq!(AcrD::new(StrategyConfig::default()).step(&o), Decision::GiveUp { reason: StopReason::NotMetric });
    }

    #[test]
    fn acr_b_halves_step_on_direction_flip_and_angle_bound_on_axis_flip() {
        let cfg = StrategyConfig::default();
        let mut b = AcrB::new(cfg.clone());
        let x = Vector3::x();
        let z = Vector3::z();
        let big = 20_f64.to_radians();
        // First: full step along the direction, rotation clipped to the 5 degree bound.
        let first = b.step(&obs_correction(z * big, x, 10.0));
        let m = motion(&first);
        assert!((m.translation.vector - x * cfg.initial_step_m).norm() < EXACT);
        assert!((m.rotation.angle() - cfg.initial_angle_bound_rad).abs() < EXACT);
        // Same direction and axis: nothing halves.
        assert_eq!(
            bounds(&b.step(&obs_correction(z * big, x, 9.0))),
            (cfg.initial_angle_bound_rad, cfg.initial_step_m)
        );
        // Translation flips, axis does not: only S halves.
        let (phi, s) = bounds(&b.step(&obs_correction(z * big, -x, 8.0)));
        assert_eq!((phi, s), (cfg.initial_angle_bound_rad, cfg.initial_step_m / 2.0));
        // Axis flips, translation does not: only the angle bound halves.
        let (phi, s) = bounds(&b.step(&obs_correction(-z * big, -x, 7.0)));
        assert_eq!((phi, s), (cfg.initial_angle_bound_rad / 2.0, cfg.initial_step_m / 2.0));
        // A small rotation inside the bound is applied whole.
        let small = 0.5_f64.to_radians();
        let m = motion(&b.step(&obs_correction(-z * small, -x, 6.0)));
        assert!((m.rotation.angle() - small).abs() < EXACT);
    }

    #[test]
    fn acr_b_stops_when_step_and_angle_bound_are_below_resolution() {
        let cfg = StrategyConfig { max_iterations: 100, divergence_window: 100, ..StrategyConfig::default() };
        let mut b = AcrB::new(cfg.clone());
        let mut sign = 1.0;
        // Alternate direction and axis every iteration: both halve each time after the first.
        // 30 mm / 2^10 < 0.05 mm and 5 deg / 2^10 < 0.005 deg, so the 11th observation stops.
        for i in 0..11 {
            let d = b.step(&obs_correction(Vector3::z() * 0.1 * sign, Vector3::x() * sign, 5.0));
            sign = -sign;
            if i < 10 {
                assert!(matches!(d, Decision::Move { .. }), "iteration {i}: {d:?}");
            } else {
                assert!(matches!(d, Decision::GiveUp { reason: StopReason::StepsExhausted { .. } }), "{d:?}");
            }
        }
    }

    #[test]
    fn acr_h_applies_a_fixed_fraction_of_the_correction() {
        let cfg = StrategyConfig::default();
        let mut h = AcrH::new(cfg.clone());
        let rv = Vector3::new(0.0, 0.1, 0.0);
        let t = Vector3::new(0.02, 0.0, 0.04);
        for afd in [9.0, 8.0] {
            let m = motion(&h.step(&obs_correction(rv, t, afd)));
            assert!((m.rotation.scaled_axis() - rv * cfg.homography_gain).norm() < EXACT);
            assert!((m.translation.vector - t * cfg.homography_gain).norm() < EXACT);
        }
    }

    #[test]
    fn strategies_by_name_need_their_methods() {
        let cfg = StrategyConfig::default();
        for (name, method) in [
            ("acr-d", Method::Epnp),
            ("acr-dx", Method::Epnp),
            ("acr-b", Method::FivePoint),
            ("acr-h", Method::Homography),
        ] {
            let s = strategy_by_name(name, &cfg).expect("known strategy");
            assert_eq!((s.name(), s.method()), (name, method));
        }
        assert!(matches!(strategy_by_name("acr-x", &cfg), Err(StrategyError::Unknown { .. })));
        let bad = StrategyConfig { lambda: 1.0, ..cfg };
        assert!(matches!(strategy_by_name("acr-d", &bad), Err(StrategyError::InvalidConfig { field: "lambda", .. })));
    }

    #[test]
    fn decisions_serialize_with_tagged_reasons() {
        let d = Decision::GiveUp { reason: StopReason::MaxIterations { iterations: 30 } };
        let json = serde_json::to_value(&d).expect("serializable");
        assert_eq!(
            json,
            serde_json::json!({"decision": "give_up", "reason": {"kind": "max_iterations", "iterations": 30}})
        );
        let m =
            Decision::Move { hand_motion: Isometry3::identity(), rotation_bound_rad: 0.1, translation_bound_m: 0.2 };
        let json = serde_json::to_value(&m).expect("serializable");
        assert_eq!(json["hand_motion"]["rotation_xyzw"], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
        let cfg: StrategyConfig = serde_json::from_str(r#"{"lambda": 0.7}"#).expect("partial config");
        assert_eq!((cfg.lambda, cfg.max_iterations), (0.7, 30));
    }
}
