//! Scanned meshes (`mesh:FILE`): glTF 2.0 (.glb, .gltf) with base-colour textures, or OBJ with
//! the diffuse textures of its MTL; metres, in the file's own frame (glTF's is y up). Home:
//! `--home-pose`, else `home` in a scene.toml beside the file. Surfaces are drawn unlit: a scan's
//! textures carry its lighting. Vertex colours and texture transforms are not read.
//!
//! [`builder`] gathers triangles and textures; the two readers, [`gltf`] and [`obj`], fill one.

mod builder;
mod gltf;
mod obj;

use std::path::Path;

use nalgebra::Isometry3;

use super::toml_file::{self, field_error, MeshToml, SCENE_TOML};
use super::{pose_from_written, Scene, SceneSpec, MESH_EXTENSIONS};
use crate::SimError;

/// Builds the scene of the mesh file at `path`, its home `home` or else the scene.toml's.
pub(crate) fn load(path: &Path, home: Option<Isometry3<f64>>) -> Result<Scene, SimError> {
    let home = match home {
        Some(home) => home,
        None => home_from_toml(path)?,
    };
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let mesh = match ext.as_str() {
        "glb" | "gltf" => gltf::read(path)?,
        "obj" => obj::read(path)?,
        _ => return Err(SimError::UnsupportedMesh { path: path.to_owned(), known: MESH_EXTENSIONS }),
    };
    let name = SceneSpec::Mesh(path.to_owned()).to_string();
    if mesh.triangles.is_empty() {
        return Err(SimError::EmptyScene { name });
    }
    Ok(Scene::from_parts(name, mesh.triangles, mesh.textures, home, None))
}

/// `home` of the scene.toml beside the mesh file.
fn home_from_toml(path: &Path) -> Result<Isometry3<f64>, SimError> {
    let toml = path.parent().map(|d| d.join(SCENE_TOML)).unwrap_or_else(|| SCENE_TOML.into());
    if !toml.is_file() {
        return Err(SimError::NoHomePose { path: path.to_owned(), toml });
    }
    let cfg: MeshToml = toml_file::read(&toml)?;
    pose_from_written(cfg.home)
        .ok_or_else(|| field_error(&toml, "home", "not finite, or the quaternion is not of unit length"))
}
