//! A rig profile: the hand-eye transform a job learned ([`HandEyeEstimate`]), kept per rig as a
//! small JSON file so the next job starts calibrated ([`crate::AcrDx::with_hand_eye`]). Writes are
//! atomic (temporary file, fsync, rename): a crash leaves the old profile or the new one.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use acr_protocol::RigId;
use thiserror::Error;

use crate::hand_eye::HandEyeEstimate;

/// A profile that could not be read or written.
#[derive(Debug, Error)]
pub enum ProfileError {
    /// The file could not be read or written.
    #[error("rig profile {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why not.
        source: io::Error,
    },
    /// The file is not a profile.
    #[error("rig profile {} is corrupt: {detail}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// No folder to keep profiles in.
    #[error("no folder for rig profiles: pass --profile-dir or set ACR_CONFIG_DIR or HOME")]
    NoFolder,
}

/// Writes `estimate` to `path` (creating its folder), replacing any previous profile atomically.
pub fn save_profile(path: &Path, estimate: &HandEyeEstimate) -> Result<(), ProfileError> {
    let io_error = |source| ProfileError::Io { path: path.to_path_buf(), source };
    let mut json = serde_json::to_vec_pretty(estimate).map_err(|e| io_error(io::Error::other(e)))?;
    json.push(b'\n');
    acr_protocol::files::write_atomic(path, &json).map_err(io_error)
}

/// acr's configuration folder: `dir` if given, else `$ACR_CONFIG_DIR`, else
/// `$XDG_CONFIG_HOME/acr`, else `~/.config/acr`.
pub fn config_dir(dir: Option<&Path>) -> Result<PathBuf, ProfileError> {
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    dir.map(Path::to_path_buf)
        .or_else(|| env("ACR_CONFIG_DIR"))
        .or_else(|| env("XDG_CONFIG_HOME").map(|d| d.join("acr")))
        .or_else(|| env("HOME").map(|d| d.join(".config/acr")))
        .ok_or(ProfileError::NoFolder)
}

/// Where a rig's hand-eye profile lives: `DIR/rigs/RIG/hand_eye.json` in [`config_dir`].
pub fn profile_path(dir: Option<&Path>, rig: &RigId) -> Result<PathBuf, ProfileError> {
    Ok(config_dir(dir)?.join("rigs").join(rig.as_str()).join("hand_eye.json"))
}

/// The profile at `path`: `None` when there is none yet; an error when it cannot be read, does
/// not parse, or holds a non-unit rotation or non-finite numbers.
pub fn load_profile(path: &Path) -> Result<Option<HandEyeEstimate>, ProfileError> {
    let bytes = match fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(ProfileError::Io { path: path.to_path_buf(), source }),
    };
    let corrupt = |detail: String| ProfileError::Corrupt { path: path.to_path_buf(), detail };
    let estimate: HandEyeEstimate = serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
    estimate.hand_from_camera.validate().map_err(|e| corrupt(e.to_string()))?;
    if !(estimate.residual_rad.is_finite() && estimate.residual_m.is_finite()) {
        return Err(corrupt("non-finite residual".into()));
    }
    Ok(Some(estimate))
}

#[cfg(test)]
mod tests {
    use super::*;
    use acr_protocol::Pose;
    use nalgebra::{Isometry3, Vector3};

    /// A fresh directory under the system's temporary one, removed by the test.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("acr-profile-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    fn estimate() -> HandEyeEstimate {
        let x = Isometry3::new(Vector3::new(0.05, -0.02, 0.1), Vector3::new(0.3, -0.1, 0.7));
        HandEyeEstimate { hand_from_camera: Pose::from_isometry(&x), samples: 4, residual_rad: 4e-4, residual_m: 6e-4 }
    }

    /// JSON keeps f64s to the last unit or so (serde_json parses without `float_roundtrip`).
    fn same(a: &HandEyeEstimate, b: &HandEyeEstimate) -> bool {
        let (x, y) = (a.hand_from_camera.to_isometry(), b.hand_from_camera.to_isometry());
        (x.translation.vector - y.translation.vector).norm() < 1e-15
            && x.rotation.angle_to(&y.rotation) < 1e-12
            && a.samples == b.samples
            && (a.residual_rad - b.residual_rad).abs() < 1e-18
            && (a.residual_m - b.residual_m).abs() < 1e-18
    }

    #[test]
    fn profiles_round_trip_and_replace_the_old_one_without_leftovers() {
        let dir = scratch("round-trip");
        let path = dir.join("rig-a.json");
        assert!(load_profile(&path).expect("missing is fine").is_none());
        save_profile(&path, &estimate()).expect("saved");
        assert!(same(&load_profile(&path).expect("loads").expect("present"), &estimate()));
        let newer = HandEyeEstimate { samples: 9, ..estimate() };
        save_profile(&path, &newer).expect("replaced");
        assert!(same(&load_profile(&path).expect("loads").expect("present"), &newer));
        let files: Vec<_> = fs::read_dir(&dir).expect("listable").collect();
        assert_eq!(files.len(), 1, "no temporary file left: {files:?}");
        fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn corrupt_profiles_are_errors_naming_the_file() {
        let dir = scratch("corrupt");
        let path = dir.join("rig-b.json");
        fs::write(&path, b"{\"hand_from_camera\": ").expect("written");
        let err = load_profile(&path).expect_err("truncated JSON");
        assert!(matches!(err, ProfileError::Corrupt { .. }), "{err:?}");
        assert!(err.to_string().contains("rig-b.json"), "{err}");
        // Parses, but the rotation is no unit quaternion.
        let mut bad = serde_json::to_value(estimate()).expect("serializable");
        bad["hand_from_camera"]["rotation_xyzw"] = serde_json::json!([0.0, 0.0, 0.0, 2.0]);
        fs::write(&path, bad.to_string()).expect("written");
        assert!(matches!(load_profile(&path), Err(ProfileError::Corrupt { .. })));
        fs::remove_dir_all(&dir).expect("cleanup");
    }
}
