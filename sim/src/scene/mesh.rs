//! Scanned meshes (`mesh:FILE`): glTF 2.0 (.glb, .gltf) with base-colour textures, or OBJ with
//! the diffuse textures of its MTL; metres, in the file's own frame (glTF's is y up). Home:
//! `--home-pose`, else `home` in a scene.toml beside the file. Surfaces are drawn unlit: a scan's
//! textures carry its lighting. Vertex colours and texture transforms are not read.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};

use super::toml_file::{self, field_error, MeshToml, SCENE_TOML};
use super::{gltf_file, obj_file, pose_from_written, Scene, SceneSpec, Triangle, MESH_EXTENSIONS};
use crate::texture::Texture;
use crate::SimError;

/// Lighting factor of scanned surfaces.
const UNLIT: f32 = 1.0;

/// Builds the scene of the mesh file at `path`, its home `home` or else the scene.toml's.
pub(super) fn load(path: &Path, home: Option<Isometry3<f64>>) -> Result<Scene, SimError> {
    let home = match home {
        Some(home) => home,
        None => home_from_toml(path)?,
    };
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let mesh = match ext.as_str() {
        "glb" | "gltf" => gltf_file::read(path)?,
        "obj" => obj_file::read(path)?,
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

/// How a surface is textured: by an image times a colour, or by the colour alone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Look {
    /// The loader's index of the image, if textured.
    pub image: Option<usize>,
    /// RGB factor on the image (or the colour), 0-1.
    pub factor: [f32; 3],
    /// Texture coordinates outside 0-1 repeat the texture (else they clamp to its edge).
    pub repeat: bool,
}

/// Triangles and textures as a loader gathers them from the file at `path`.
pub(super) struct MeshBuilder {
    path: PathBuf,
    pub triangles: Vec<Triangle>,
    pub textures: Vec<Texture>,
    /// Texture of each (image, factor) and of each plain colour, made once.
    made: HashMap<(Option<usize>, [u32; 3]), u32>,
}

impl MeshBuilder {
    pub fn new(path: &Path) -> MeshBuilder {
        MeshBuilder { path: path.to_owned(), triangles: Vec::new(), textures: Vec::new(), made: HashMap::new() }
    }

    /// A [`SimError::Mesh`] about the file being read.
    pub fn error(&self, what: impl Into<String>) -> SimError {
        SimError::Mesh { path: self.path.clone(), what: what.into() }
    }

    /// The texture of `look`, made on first use from the decoded image `rgb(image)` (width,
    /// height, RGB8 bytes).
    pub fn texture(
        &mut self,
        look: &Look,
        rgb: impl FnOnce(usize) -> Result<(usize, usize, Vec<u8>), SimError>,
    ) -> Result<u32, SimError> {
        let key = (look.image, look.factor.map(f32::to_bits));
        if let Some(&t) = self.made.get(&key) {
            return Ok(t);
        }
        let scale = |c: u8, f: f32| (c as f32 * f.clamp(0.0, 1.0)).round() as u8;
        let (w, h, mut data) = match look.image {
            Some(i) => rgb(i)?,
            None => (1, 1, vec![255; 3]),
        };
        for px in data.chunks_exact_mut(3) {
            for (c, f) in px.iter_mut().zip(look.factor) {
                *c = scale(*c, f);
            }
        }
        let texture = Texture::from_rgb(w, h, &data)
            .ok_or_else(|| self.error(format!("a {w}x{h} texture is empty or too large")))?;
        self.textures.push(texture);
        let index = (self.textures.len() - 1) as u32;
        self.made.insert(key, index);
        Ok(index)
    }

    /// Adds a triangle: world vertices in front-face (counter-clockwise) order, texture
    /// coordinates in texture widths and heights from the top-left corner, seen from the front
    /// only or from both sides.
    pub fn add(&mut self, vertices: [Point3<f64>; 3], uv: [[f64; 2]; 3], texture: u32, repeat: bool, two_sided: bool) {
        let t = &self.textures[texture as usize];
        let (w, h) = (t.width() as f64, t.height() as f64);
        // A repeating texture: the tile the triangle starts in is the texture (a triangle that
        // spans tiles clamps at the tile's edge).
        let shift = |c: usize| if repeat { uv.iter().map(|p| p[c]).fold(f64::INFINITY, f64::min).floor() } else { 0.0 };
        let (su, sv) = (shift(0), shift(1));
        if !(su.is_finite() && sv.is_finite()) {
            return;
        }
        let texels = uv.map(|[u, v]| [(u - su) * w, (v - sv) * h]);
        let front: Vector3<f64> = (vertices[1] - vertices[0]).cross(&(vertices[2] - vertices[0]));
        let sides: &[f64] = if two_sided { &[1.0, -1.0] } else { &[1.0] };
        for side in sides {
            if let Some(tri) = Triangle::mapped(vertices, texels, &(front * *side), texture, UNLIT) {
                self.triangles.push(tri);
            }
        }
    }
}
