//! scene.toml: what turns a capture folder or a mesh file into a scene. Unknown fields are
//! refused; every error names the file, and the field where one is at fault.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Deserialize;

use crate::SimError;

/// The file a capture folder or a mesh file's folder describes itself in.
pub const SCENE_TOML: &str = "scene.toml";

/// A capture's scene.toml.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CaptureToml {
    /// `[fx, fy, cx, cy]` of the colour camera, pixels (pixel centres at integers).
    pub intrinsics: [f64; 4],
    /// Depth units per metre of the depth images (TUM: 5000).
    pub depth_scale: f64,
    /// OpenCV distortion of the colour camera, `k1 k2 p1 p2 [k3 [k4 k5 k6]]`; default none.
    #[serde(default)]
    pub distortion: Vec<f64>,
    /// Rows of associations.txt to fuse, counted from 0; the first is the home. Default: all.
    pub frames: Option<Vec<usize>>,
    /// The TUM-layout folder, relative to this file; default: the file's own folder.
    pub dir: Option<PathBuf>,
    /// Depth-map pixels between neighbouring mesh vertices; default
    /// [`super::capture::DEFAULT_GRID_STEP`].
    pub grid_step: Option<u32>,
}

/// A mesh's scene.toml, beside the mesh file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MeshToml {
    /// The camera at home, world_from_camera in the mesh file's frame: `[tx, ty, tz, qx, qy, qz,
    /// qw]`, metres.
    pub home: [f64; 7],
}

/// Reads and parses a scene TOML file: a missing file is [`SimError::SceneFile`], bad TOML, an
/// unknown or missing field or a value of the wrong type [`SimError::SceneToml`] (the message
/// names the field and its line).
pub(super) fn read<T: DeserializeOwned>(path: &Path) -> Result<T, SimError> {
    let text = super::files::read_text(path)?;
    toml::from_str(&text).map_err(|e| SimError::SceneToml { path: path.to_owned(), message: e.to_string() })
}

/// A [`SimError::SceneField`] for `field` of the file at `path`.
pub(super) fn field_error(path: &Path, field: &'static str, reason: impl Into<String>) -> SimError {
    SimError::SceneField { path: path.to_owned(), field, reason: reason.into() }
}
