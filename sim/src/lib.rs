//! Simulated eye-in-hand RGB-D rig for acr: scenes (procedural rooms, RGB-D captures, scanned
//! meshes), a software renderer (RGB + depth in the OpenCV pinhole convention), sensor and motion
//! noise, and the hidden hand-eye transform.
//! No networking here: the sim agent serves this crate's frames and motions over Zenoh.

#[cfg(feature = "agent")]
pub mod agent;
#[cfg(feature = "agent")]
pub mod args;
pub mod camera;
mod load;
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
    /// No scene of that name.
    #[error("unknown scene {name:?}; scenes are {known:?}, rgbd:PATH (RGB-D frames) or mesh:FILE (.glb, .gltf, .obj)")]
    UnknownScene {
        /// The name given.
        name: String,
        /// The built-in scenes.
        known: &'static [&'static str],
    },
    /// `rgbd:` or `mesh:` with nothing after it.
    #[error("scene {name:?} names no path")]
    EmptyScenePath {
        /// The name given.
        name: String,
    },
    /// A mesh file of a type no reader reads.
    #[error("mesh {path}: unsupported file type; mesh scenes are {known:?} files")]
    UnsupportedMesh {
        /// The file.
        path: PathBuf,
        /// The endings read.
        known: &'static [&'static str],
    },
    /// A scene file could not be read.
    #[error("{path}: {source}")]
    SceneFile {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A scene TOML file is not valid TOML of the expected shape.
    #[error("{path}: {message}")]
    SceneToml {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field of a scene TOML file holds a value that cannot be used.
    #[error("{path}: field `{field}`: {reason}")]
    SceneField {
        /// The file.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// What is wrong with its value.
        reason: String,
    },
    /// A line of a capture's data files (associations, poses) cannot be used.
    #[error("{path} line {line}: {what}")]
    SceneData {
        /// The file.
        path: PathBuf,
        /// The line, from 1 (0: the file as a whole).
        line: usize,
        /// What is wrong with it.
        what: String,
    },
    /// A mesh file cannot be read as a scene.
    #[error("mesh {path}: {what}")]
    Mesh {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// A mesh scene with neither `--home-pose` nor a scene.toml's `home`.
    #[error("mesh {path} has no home pose: pass --home-pose tx,ty,tz,qx,qy,qz,qw or write home = [tx, ty, tz, qx, qy, qz, qw] (world_from_camera) in {toml}")]
    NoHomePose {
        /// The mesh file.
        path: PathBuf,
        /// The scene.toml looked for.
        toml: PathBuf,
    },
    /// A scene edit that cannot be parsed or applied.
    #[error("edit {edit:?}: {reason}")]
    BadEdit {
        /// The edit as written.
        edit: String,
        /// Why.
        reason: String,
    },
    /// A scene edit names an object the scene does not have.
    #[error("edit {edit}: scene {scene} has no object of that name; its objects are {known:?}")]
    UnknownObject {
        /// The edit as written.
        edit: String,
        /// The scene.
        scene: String,
        /// The scene's objects.
        known: Vec<String>,
    },
    /// No spot of the surface an edit adds to is seen by the reference view.
    #[error("edit {edit}: the reference view does not see that surface with room for it ({tries} spots tried)")]
    EditNotSeen {
        /// The edit as written.
        edit: String,
        /// Spots tried.
        tries: usize,
    },
    /// A scene with nothing to draw.
    #[error("scene {name} has no triangle to draw")]
    EmptyScene {
        /// The scene.
        name: String,
    },
    /// Intrinsics that are not valid.
    #[error("invalid intrinsics: {0}")]
    BadIntrinsics(#[from] acr_protocol::ValidationError),
    /// Intrinsics with distortion, which the renderer does not model.
    #[error("the renderer models an ideal pinhole; intrinsics carry distortion {coefficients:?}")]
    Distortion {
        /// The distortion coefficients given.
        coefficients: Vec<f64>,
    },
    /// A supersampling factor out of range.
    #[error("supersampling factor {factor} must be between 1 and {max}")]
    BadSupersampling {
        /// The factor given.
        factor: u32,
        /// The largest accepted.
        max: u32,
    },
    /// A depth scale that is not finite and positive.
    #[error("depth scale {scale} must be finite and positive (units per metre)")]
    BadDepthScale {
        /// The scale given.
        scale: f64,
    },
    /// An image file that cannot be read, decoded or written.
    #[error("image {path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's error.
        source: image::ImageError,
    },
    /// An image whose content cannot be used (size, pixel format).
    #[error("image {path}: {what}")]
    ImageContent {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
}
