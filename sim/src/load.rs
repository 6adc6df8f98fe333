//! [`Scene::load`]: the scene a [`SceneSpec`] names, built in, fused from an RGB-D capture or
//! read from a mesh file. It sits above `scene` and `render` because a capture's fusion renders
//! (`render::coverage`) while the renderer draws scenes: neither module imports the other back.

use nalgebra::Isometry3;

use crate::render::coverage;
use crate::scene::{mesh, Scene, SceneSpec};
use crate::SimError;

impl Scene {
    /// Builds the scene `spec` names; `seed` makes the built-in scenes' textures. `home`
    /// (world_from_camera), when given, replaces the scene's own default viewpoint (a mesh's
    /// scene.toml, a capture's first frame); a mesh needs one or the other.
    pub fn load(spec: &SceneSpec, seed: u64, home: Option<Isometry3<f64>>) -> Result<Scene, SimError> {
        let mut scene = match spec {
            SceneSpec::Builtin(name) => Scene::builtin(name, seed)?,
            SceneSpec::Rgbd(path) => coverage::load_capture(path)?,
            SceneSpec::Mesh(path) => mesh::load(path, home)?,
        };
        if let Some(home) = home {
            scene.set_default_world_from_camera(home);
        }
        Ok(scene)
    }
}
