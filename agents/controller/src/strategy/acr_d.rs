//! ACR-D, the paper's method.

use acr_protocol::Method;
use nalgebra::Isometry3;

use super::stop::{metric_correction, StopRules};
use super::{clip_motion, Decision, Observation, Strategy, StrategyConfig};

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
    /// The strategy's name (`--strategy`).
    pub const NAME: &'static str = "acr-d";

    /// The strategy with settings `cfg`.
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
