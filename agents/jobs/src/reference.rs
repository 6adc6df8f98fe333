//! Reference images as files: a PNG with the intrinsics of the camera that took it beside it
//! (`REF.json` for `REF.png`), as `acr capture` writes them and `acr relocalize` reads them; and
//! hand motions from people's units.

use std::path::{Path, PathBuf};

use acr_protocol::{Intrinsics, RgbImage};
use anyhow::Context;
use nalgebra::{Isometry3, Vector3};

/// The intrinsics file that goes with a reference image.
pub fn intrinsics_path(image: &Path) -> PathBuf {
    image.with_extension("json")
}

/// Write a reference image and its intrinsics, creating the folder.
pub fn write_reference(path: &Path, rgb: &RgbImage, intrinsics: &Intrinsics) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    acr_sim::write_png_rgb(path, rgb)?;
    let sidecar = intrinsics_path(path);
    std::fs::write(&sidecar, serde_json::to_string_pretty(intrinsics)?)
        .with_context(|| format!("writing {}", sidecar.display()))
}

/// A reference image and, when its intrinsics file exists, its intrinsics.
pub fn read_reference(path: &Path) -> anyhow::Result<(RgbImage, Option<Intrinsics>)> {
    if !path.exists() {
        anyhow::bail!(
            "no reference image {}: take one where the camera is now with `acr capture --rig RIG --out {}`",
            path.display(),
            path.display()
        );
    }
    let image = acr_sim::read_png_rgb(path)?;
    let sidecar = intrinsics_path(path);
    if !sidecar.exists() {
        return Ok((image, None));
    }
    let text = std::fs::read_to_string(&sidecar).with_context(|| format!("reading {}", sidecar.display()))?;
    let intrinsics = serde_json::from_str(&text).with_context(|| format!("intrinsics {}", sidecar.display()))?;
    Ok((image, Some(intrinsics)))
}

/// The hand motion `before_from_after` for a rotation (degrees about an axis, normalised here)
/// and a translation (millimetres), both in the hand frame.
pub fn hand_motion(rotate_deg: f64, axis: [f64; 3], translate_mm: [f64; 3]) -> anyhow::Result<Isometry3<f64>> {
    let axis = Vector3::from(axis);
    let norm = axis.norm();
    anyhow::ensure!(norm.is_finite() && norm > 0.0, "rotation axis must be a non-zero vector");
    anyhow::ensure!(
        rotate_deg.is_finite() && translate_mm.iter().all(|v| v.is_finite()),
        "rotation and translation must be finite numbers"
    );
    Ok(Isometry3::new(Vector3::from(translate_mm) * 1e-3, axis / norm * rotate_deg.to_radians()))
}
