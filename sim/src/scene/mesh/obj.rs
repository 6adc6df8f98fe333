//! Wavefront OBJ through `tobj`: faces (triangulated), `vt` texture coordinates (v up), and per
//! material the MTL's diffuse colour `Kd` and texture `map_Kd` (a path relative to the OBJ's
//! folder). OBJ says nothing of which side a face is seen from: faces are drawn two-sided.
//! The OBJ and its MTL are read within the bounds of [`files`](crate::scene::files) (regular
//! files, bounded sizes) before `tobj` parses them from memory.

use std::cell::RefCell;
use std::io::Cursor;
use std::path::Path;

use nalgebra::Point3;

use super::builder::{Look, MeshBuilder};
use crate::scene::files::{self, MAX_MESH_FILE_BYTES, MAX_TEXT_FILE_BYTES, MAX_VERTICES};
use crate::SimError;

pub(super) fn read(path: &Path) -> Result<MeshBuilder, SimError> {
    let mut out = MeshBuilder::new(path);
    let bytes = files::read_bounded(path, MAX_MESH_FILE_BYTES)
        .map_err(|source| SimError::SceneFile { path: path.to_owned(), source })?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let options = tobj::LoadOptions { single_index: true, triangulate: true, ignore_points: true, ignore_lines: true };
    // Why a material library was refused (tobj's error type carries no message).
    let refused = RefCell::new(None);
    let loaded = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |mtl| {
        let mtl = dir.join(mtl);
        match files::read_bounded(&mtl, MAX_TEXT_FILE_BYTES) {
            Ok(text) => tobj::load_mtl_buf(&mut Cursor::new(text)),
            Err(e) => {
                refused.replace(Some(format!("its material library {}: {e}", mtl.display())));
                Err(tobj::LoadError::OpenFileFailed)
            }
        }
    });
    let (models, materials) = loaded.map_err(|e| out.error(e.to_string()))?;
    let materials = materials.map_err(|e| out.error(refused.take().unwrap_or(format!("its material library: {e}"))))?;
    // The images of the materials' textures, in material order (`None`: untextured).
    let images: Vec<Option<&str>> = materials.iter().map(|m| m.diffuse_texture.as_deref()).collect();
    for model in &models {
        let mesh = &model.mesh;
        let material = mesh.material_id.and_then(|i| materials.get(i));
        let look = Look {
            image: mesh.material_id.filter(|&i| images.get(i).is_some_and(Option::is_some)),
            factor: material.and_then(|m| m.diffuse).unwrap_or([1.0; 3]),
            repeat: true,
        };
        let textured = look.image.is_some();
        let n = mesh.positions.len() / 3;
        if n > MAX_VERTICES {
            return Err(out.error(format!("object {:?}: {n} vertices, over the {MAX_VERTICES} accepted", model.name)));
        }
        out.room_for(2 * (mesh.indices.len() / 3))?;
        if textured && mesh.texcoords.len() / 2 != n {
            return Err(out.error(format!("object {:?}: textured, but not every vertex has a vt", model.name)));
        }
        let texture = out.texture(&look, |i| {
            let file = dir.join(images[i].unwrap_or_default());
            let rgb = files::open_image(&file)?.into_rgb8();
            let (w, h) = rgb.dimensions();
            Ok((w as usize, h as usize, rgb.into_raw()))
        })?;
        let position = |i: usize| {
            Point3::new(
                mesh.positions[3 * i] as f64,
                mesh.positions[3 * i + 1] as f64,
                mesh.positions[3 * i + 2] as f64,
            )
        };
        // OBJ's v grows upwards; texture rows grow downwards.
        let uv = |i: usize| {
            if textured {
                [mesh.texcoords[2 * i] as f64, 1.0 - mesh.texcoords[2 * i + 1] as f64]
            } else {
                [0.5, 0.5]
            }
        };
        for face in mesh.indices.chunks_exact(3) {
            let [a, b, c] = [face[0], face[1], face[2]].map(|i| i as usize);
            if a.max(b).max(c) >= n {
                return Err(out.error(format!("object {:?}: a face refers past its {n} vertices", model.name)));
            }
            out.add([position(a), position(b), position(c)], [uv(a), uv(b), uv(c)], texture, look.repeat, true);
        }
    }
    Ok(out)
}
