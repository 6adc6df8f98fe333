//! Rig configuration files (TOML): what a rig's agents must know about its hardware, read once at
//! start: the platform's `[limits]` (docs/deploy.md, ops/rig.example.toml) and how its camera
//! and arm are reached in a ROS 2 system, `[ros2]` (docs/ros2.md); unknown
//! sections and fields are refused, so a typo never silently leaves a default limit in place.

use std::path::Path;

use acr_platform::{LimitsConfig, PlatformLimits};
use anyhow::Context;
use serde::Deserialize;

/// A rig configuration file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigFile {
    /// The platform's limits in people's units; absent fields keep the defaults.
    #[serde(default)]
    pub limits: LimitsConfig,
    /// Topics, frames and tolerances of a ROS 2 camera and arm; the flags of the same names win.
    #[serde(default)]
    pub ros2: acr_ros2::Ros2Config,
}

impl RigFile {
    /// The configuration `text` holds, refusing unknown sections and fields.
    pub fn parse(text: &str) -> anyhow::Result<RigFile> {
        Ok(toml::from_str(text)?)
    }
}

/// ops/rig.example.toml, every field with its default and what it means (`acr ops rig-config`
/// prints it, so a robot needs no checkout).
pub const EXAMPLE: &str = include_str!("../../ops/rig.example.toml");

/// The rig configuration of `path`, or an empty one (every default) when no file is given.
pub fn load(path: Option<&Path>) -> anyhow::Result<RigFile> {
    let Some(path) = path else { return Ok(RigFile::default()) };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading rig configuration {}", path.display()))?;
    RigFile::parse(&text).with_context(|| format!("rig configuration {}", path.display()))
}

/// The platform limits of `path`, or the defaults when no file is given.
pub fn limits(path: Option<&Path>) -> anyhow::Result<PlatformLimits> {
    let file = load(path)?;
    let where_ = || format!("rig configuration {}", path.map(|p| p.display().to_string()).unwrap_or_default());
    file.limits.limits().with_context(where_)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_holds_its_limits() {
        let file = RigFile::parse(EXAMPLE).unwrap();
        let limits = file.limits.limits().unwrap();
        assert_eq!(limits.workspace_box_m, Some([0.3, 0.3, 0.2]));
        assert_eq!(limits.max_rate_hz, 10.0);
        assert!((limits.max_step_m - 0.25).abs() < 1e-15);
        let arm = file.ros2.arm().unwrap();
        assert_eq!((arm.base_frame.as_str(), arm.hand_frame.as_str()), ("base_link", "tool0"));
        assert_eq!(file.ros2.camera().unwrap().settle.as_millis(), 150);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused() {
        assert!(RigFile::parse("[limits]\nmax_step_cm = 3\n").is_err(), "a misspelt field");
        assert!(RigFile::parse("[limit]\nmax_step_mm = 3\n").is_err(), "a misspelt section");
        assert!(RigFile::parse("[limits]\nworkspace_box_mm = [1, 2]\n").is_err(), "a box needs 3 extents");
        let negative = RigFile::parse("[limits]\nmax_rate_hz = -2\n").unwrap();
        assert_eq!(negative.limits.limits().unwrap_err().field, "max_rate_hz");
        let nan = RigFile::parse("[limits]\nmax_step_deg = nan\n").unwrap();
        assert_eq!(nan.limits.limits().unwrap_err().field, "max_step_deg");
        assert_eq!(RigFile::parse("").unwrap().limits.limits().unwrap(), PlatformLimits::default());
    }
}
