//! Reference images as files: a PNG with the intrinsics of the camera that took it beside it
//! (`REF.json` for `REF.png`), as `acr capture` writes them and `acr relocalize` reads them; and
//! hand motions from people's units.

use std::path::{Path, PathBuf};

use acr_protocol::{png, Intrinsics, RgbImage};
use nalgebra::{Isometry3, Vector3};

use crate::error::{HandMotionError, ReferenceError};

/// The intrinsics file that goes with a reference image.
pub fn intrinsics_path(image: &Path) -> PathBuf {
    image.with_extension("json")
}

/// Write a reference image and its intrinsics, creating the folder.
pub fn write_reference(path: &Path, rgb: &RgbImage, intrinsics: &Intrinsics) -> Result<(), ReferenceError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ReferenceError::CreateDir { path: dir.to_path_buf(), source })?;
    }
    png::write_rgb(path, rgb)?;
    let sidecar = intrinsics_path(path);
    let text = serde_json::to_string_pretty(intrinsics)
        .map_err(|source| ReferenceError::Intrinsics { path: sidecar.clone(), source })?;
    std::fs::write(&sidecar, text).map_err(|source| ReferenceError::Sidecar { path: sidecar, writing: true, source })
}

/// A reference image and, when its intrinsics file exists, its intrinsics.
pub fn read_reference(path: &Path) -> Result<(RgbImage, Option<Intrinsics>), ReferenceError> {
    if !path.exists() {
        return Err(ReferenceError::Missing { path: path.to_path_buf() });
    }
    let image = png::read_rgb(path)?;
    let sidecar = intrinsics_path(path);
    if !sidecar.exists() {
        return Ok((image, None));
    }
    let text = std::fs::read_to_string(&sidecar).map_err(|source| ReferenceError::Sidecar {
        path: sidecar.clone(),
        writing: false,
        source,
    })?;
    let intrinsics =
        serde_json::from_str(&text).map_err(|source| ReferenceError::Intrinsics { path: sidecar, source })?;
    Ok((image, Some(intrinsics)))
}

/// The hand motion `before_from_after` for a rotation (degrees about an axis, normalised here)
/// and a translation (millimetres), both in the hand frame.
pub fn hand_motion(rotate_deg: f64, axis: [f64; 3], translate_mm: [f64; 3]) -> Result<Isometry3<f64>, HandMotionError> {
    let axis = Vector3::from(axis);
    let norm = axis.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(HandMotionError::Axis);
    }
    if !(rotate_deg.is_finite() && translate_mm.iter().all(|v| v.is_finite())) {
        return Err(HandMotionError::NotFinite);
    }
    Ok(Isometry3::new(Vector3::from(translate_mm) * 1e-3, axis / norm * rotate_deg.to_radians()))
}
