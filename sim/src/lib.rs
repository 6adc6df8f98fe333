//! Simulated eye-in-hand RGB-D rig for acr: scenes (procedural rooms, RGB-D captures, scanned
//! meshes), a software renderer (RGB + depth in the OpenCV pinhole convention), sensor and motion
//! noise, and the hidden hand-eye transform.
//! No networking here: the sim agent serves this crate's frames and motions over Zenoh.

#[cfg(feature = "agent")]
pub mod agent;
#[cfg(feature = "agent")]
pub mod args;
pub mod camera;
pub mod noise;
pub mod render;
pub mod rig;
#[cfg(feature = "agent")]
pub mod ros2_rig;
pub mod scene;
mod texture;
pub mod truth;

pub use camera::{back_project, default_intrinsics, distort, project, scaled_intrinsics, undistort};
pub use noise::{quantise_depth, DepthDropout, DepthNoise, IlluminationChange, ImageNoise, MotionNoise, NoiseConfig};
pub use render::{RenderedFrame, Renderer};
pub use rig::{Rig, RigConfig};
pub use scene::edit::SceneEdit;
pub use scene::{Scene, SceneSpec};

use std::path::PathBuf;
use thiserror::Error;

/// Errors of scene construction, rendering, rig configuration and image IO.
#[derive(Debug, Error)]
pub enum SimError {
    #[error("unknown scene {name:?}; scenes are {known:?}, rgbd:PATH (RGB-D frames) or mesh:FILE (.glb, .gltf, .obj)")]
    UnknownScene { name: String, known: &'static [&'static str] },
    #[error("scene {name:?} names no path")]
    EmptyScenePath { name: String },
    #[error("mesh {path}: unsupported file type; mesh scenes are {known:?} files")]
    UnsupportedMesh { path: PathBuf, known: &'static [&'static str] },
    #[error("{path}: {source}")]
    SceneFile { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    SceneToml { path: PathBuf, message: String },
    #[error("{path}: field `{field}`: {reason}")]
    SceneField { path: PathBuf, field: &'static str, reason: String },
    #[error("{path} line {line}: {what}")]
    SceneData { path: PathBuf, line: usize, what: String },
    #[error("mesh {path}: {what}")]
    Mesh { path: PathBuf, what: String },
    #[error("mesh {path} has no home pose: pass --home-pose tx,ty,tz,qx,qy,qz,qw or write home = [tx, ty, tz, qx, qy, qz, qw] (world_from_camera) in {toml}")]
    NoHomePose { path: PathBuf, toml: PathBuf },
    #[error("edit {edit:?}: {reason}")]
    BadEdit { edit: String, reason: String },
    #[error("edit {edit}: scene {scene} has no object of that name; its objects are {known:?}")]
    UnknownObject { edit: String, scene: String, known: Vec<String> },
    #[error("edit {edit}: the reference view does not see that surface with room for it ({tries} spots tried)")]
    EditNotSeen { edit: String, tries: usize },
    #[error("scene {name} has no triangle to draw")]
    EmptyScene { name: String },
    #[error("invalid intrinsics: {0}")]
    BadIntrinsics(#[from] acr_protocol::ValidationError),
    #[error("the renderer models an ideal pinhole; intrinsics carry distortion {coefficients:?}")]
    Distortion { coefficients: Vec<f64> },
    #[error("supersampling factor {factor} must be between 1 and {max}")]
    BadSupersampling { factor: u32, max: u32 },
    #[error("depth scale {scale} must be finite and positive (units per metre)")]
    BadDepthScale { scale: f64 },
    #[error("image {path}: {source}")]
    Image { path: PathBuf, source: image::ImageError },
    #[error("image {path}: {what}")]
    ImageContent { path: PathBuf, what: String },
}
