//! The limits a platform enforces on every command, in wire units ([`PlatformLimits`]) and as a
//! rig configuration file writes them, in people's units ([`LimitsConfig`]).

use std::time::Duration;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Limits the platform enforces on every command. Defaults suit a bench-top 6-DoF stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlatformLimits {
    /// Largest rotation of one command, radians.
    pub max_step_rad: f64,
    /// Largest translation of one command, metres.
    pub max_step_m: f64,
    /// Workspace: the hand must stay within this distance of home, metres ...
    pub workspace_radius_m: f64,
    /// ... and within this rotation of home, radians ...
    pub workspace_angle_rad: f64,
    /// ... and, if set, inside this box: half extents along home's x, y, z, metres.
    pub workspace_box_m: Option<[f64; 3]>,
    /// Executed motions per second at most: one that comes sooner than `1 / max_rate_hz` after
    /// the previous executed one is refused.
    pub max_rate_hz: f64,
}

/// Default rate limit. An ACR iteration (capture, estimate, decide) takes well over 100 ms, so
/// 10 Hz never slows a job; it stops a runaway client from streaming commands.
pub const DEFAULT_MAX_RATE_HZ: f64 = 10.0;

impl Default for PlatformLimits {
    fn default() -> Self {
        PlatformLimits {
            max_step_rad: 45f64.to_radians(),
            max_step_m: 0.5,
            workspace_radius_m: 1.0,
            workspace_angle_rad: 90f64.to_radians(),
            workspace_box_m: None,
            max_rate_hz: DEFAULT_MAX_RATE_HZ,
        }
    }
}

/// A limit that cannot be enforced: every limit must be a finite number above zero.
#[derive(Debug, Error, PartialEq)]
#[error("platform limit {field} = {value} must be a finite number above zero")]
pub struct LimitsError {
    /// The limit's field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
}

impl PlatformLimits {
    /// Whether every limit can be enforced: each a finite number above zero.
    pub fn validate(&self) -> Result<(), LimitsError> {
        let box_m = self.workspace_box_m.unwrap_or([1.0; 3]);
        for (field, value) in [
            ("max_step_rad", self.max_step_rad),
            ("max_step_m", self.max_step_m),
            ("workspace_radius_m", self.workspace_radius_m),
            ("workspace_angle_rad", self.workspace_angle_rad),
            ("workspace_box_m[x]", box_m[0]),
            ("workspace_box_m[y]", box_m[1]),
            ("workspace_box_m[z]", box_m[2]),
            ("max_rate_hz", self.max_rate_hz),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LimitsError { field, value });
            }
        }
        Ok(())
    }

    /// Shortest time between two executed motions.
    pub fn min_interval(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.max_rate_hz)
    }
}

/// The `[limits]` section of a rig configuration file, in people's units (degrees, millimetres,
/// hertz). Absent fields keep the [`PlatformLimits`] defaults.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Largest rotation of one command, degrees.
    pub max_step_deg: Option<f64>,
    /// Largest translation of one command, millimetres.
    pub max_step_mm: Option<f64>,
    /// Largest distance of the hand from home, millimetres.
    pub workspace_radius_mm: Option<f64>,
    /// Largest rotation of the hand from home, degrees.
    pub workspace_angle_deg: Option<f64>,
    /// Half extents of the workspace box along home's x, y, z, millimetres.
    pub workspace_box_mm: Option<[f64; 3]>,
    /// Most executed motions per second.
    pub max_rate_hz: Option<f64>,
}

impl LimitsConfig {
    /// The limits in wire units, checked.
    pub fn limits(&self) -> Result<PlatformLimits, LimitsError> {
        // Checked in the file's own units first, so that the error names the field as written.
        for (field, value) in [
            ("max_step_deg", self.max_step_deg),
            ("max_step_mm", self.max_step_mm),
            ("workspace_radius_mm", self.workspace_radius_mm),
            ("workspace_angle_deg", self.workspace_angle_deg),
            ("workspace_box_mm[x]", self.workspace_box_mm.map(|b| b[0])),
            ("workspace_box_mm[y]", self.workspace_box_mm.map(|b| b[1])),
            ("workspace_box_mm[z]", self.workspace_box_mm.map(|b| b[2])),
            ("max_rate_hz", self.max_rate_hz),
        ] {
            if let Some(value) = value.filter(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(LimitsError { field, value });
            }
        }
        let d = PlatformLimits::default();
        let limits = PlatformLimits {
            max_step_rad: self.max_step_deg.map_or(d.max_step_rad, f64::to_radians),
            max_step_m: self.max_step_mm.map_or(d.max_step_m, |mm| mm * 1e-3),
            workspace_radius_m: self.workspace_radius_mm.map_or(d.workspace_radius_m, |mm| mm * 1e-3),
            workspace_angle_rad: self.workspace_angle_deg.map_or(d.workspace_angle_rad, f64::to_radians),
            workspace_box_m: self.workspace_box_mm.map(|b| b.map(|mm| mm * 1e-3)),
            max_rate_hz: self.max_rate_hz.unwrap_or(d.max_rate_hz),
        };
        limits.validate()?;
        Ok(limits)
    }
}
