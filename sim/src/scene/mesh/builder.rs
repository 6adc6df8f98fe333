//! What a mesh reader fills: triangles and the textures they use, each texture made once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};

use crate::scene::files::MAX_TRIANGLES;
use crate::scene::Triangle;
use crate::texture::Texture;
use crate::SimError;

/// Lighting factor of scanned surfaces.
const UNLIT: f32 = 1.0;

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

    /// Refused when `more` triangles would take the mesh over [`MAX_TRIANGLES`].
    pub fn room_for(&self, more: usize) -> Result<(), SimError> {
        if more > MAX_TRIANGLES.saturating_sub(self.triangles.len()) {
            return Err(self.error(format!("over {MAX_TRIANGLES} triangles")));
        }
        Ok(())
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
