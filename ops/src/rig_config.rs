//! Rig configuration files (TOML): what a rig's agents must know about its hardware, read once at
//! start. Today the platform's `[limits]` (docs/deploy.md, ops/rig.example.toml); unknown
//! sections and fields are refused, so a typo never silently leaves a default limit in place.

use std::path::Path;

use acr_platform::{LimitsConfig, PlatformLimits};
use anyhow::Context;
use serde::Deserialize;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigFile {
    /// The platform's limits in people's units; absent fields keep the defaults.
    #[serde(default)]
    pub limits: LimitsConfig,
}

impl RigFile {
    pub fn parse(text: &str) -> anyhow::Result<RigFile> {
        Ok(toml::from_str(text)?)
    }
}

/// The platform limits of `path`, or the defaults when no file is given.
pub fn limits(path: Option<&Path>) -> anyhow::Result<PlatformLimits> {
    let Some(path) = path else { return Ok(PlatformLimits::default()) };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading rig configuration {}", path.display()))?;
    let file = RigFile::parse(&text).with_context(|| format!("rig configuration {}", path.display()))?;
    file.limits.limits().with_context(|| format!("rig configuration {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_holds_its_limits() {
        let file = RigFile::parse(include_str!("../../ops/rig.example.toml")).unwrap();
        let limits = file.limits.limits().unwrap();
        assert_eq!(limits.workspace_box_m, Some([0.3, 0.3, 0.2]));
        assert_eq!(limits.max_rate_hz, 10.0);
        assert!((limits.max_step_m - 0.25).abs() < 1e-15);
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
