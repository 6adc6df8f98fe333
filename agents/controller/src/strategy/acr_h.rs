//! ACR-H, the homography baseline.

use acr_protocol::Method;
use nalgebra::Isometry3;

use super::stop::{metric_correction, StopRules};
use super::{Decision, Observation, Strategy, StrategyConfig};

/// ACR-H (weak baseline): metric homography estimates (scale from the median depth); each
/// iteration applies a fixed fraction `homography_gain` of `inverse(estimate)`, with no shrinking
/// bound to average out estimation noise.
#[derive(Clone, Debug)]
pub struct AcrH {
    cfg: StrategyConfig,
    rules: StopRules,
}

impl AcrH {
    /// The strategy's name (`--strategy`).
    pub const NAME: &'static str = "acr-h";

    /// The strategy with settings `cfg`.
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
