//! ACR-B, the bisection baseline.

use acr_protocol::Method;
use nalgebra::{Isometry3, Vector3};

use super::stop::{StopReason, StopRules};
use super::{clip_length, unit_or_none, Decision, Observation, Strategy, StrategyConfig};

/// ACR-B tolerates this many times the configured run of AFD rises before calling it divergence.
const ACR_B_DIVERGENCE_FACTOR: u32 = 2;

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
    /// The strategy's name (`--strategy`).
    pub const NAME: &'static str = "acr-b";

    /// The strategy with settings `cfg`.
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
