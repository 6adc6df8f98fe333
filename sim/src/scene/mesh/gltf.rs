//! glTF 2.0 (.glb or .gltf) through the `gltf` crate: the default scene's node tree with its
//! transforms, triangle primitives (lists, strips and fans), base-colour textures and factors,
//! one- or two-sided materials. Buffers and images come from the GLB chunk, `data:` URIs
//! (base64) or files beside the glTF; images are PNG or JPEG.

use std::path::Path;

use base64::Engine;
use gltf::mesh::Mode;
use gltf::texture::WrappingMode;
use nalgebra::{Matrix4, Point3};

use super::builder::{Look, MeshBuilder};
use crate::SimError;

/// Deepest node nesting followed (the format forbids cycles; this bounds a file that has one).
const MAX_NODE_DEPTH: usize = 64;
/// Most node visits in one scene: a node reachable twice (forbidden, like a cycle) is cut off.
const MAX_NODE_VISITS: usize = 1 << 20;

pub(super) fn read(path: &Path) -> Result<MeshBuilder, SimError> {
    let mut out = MeshBuilder::new(path);
    let bytes = std::fs::read(path).map_err(|source| SimError::SceneFile { path: path.to_owned(), source })?;
    let gltf = gltf::Gltf::from_slice(&bytes).map_err(|e| out.error(e.to_string()))?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut buffers = Vec::new();
    for buffer in gltf.buffers() {
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| out.error("no binary chunk for buffer 0"))?,
            gltf::buffer::Source::Uri(uri) => load_uri(dir, uri).map_err(|e| out.error(e))?,
        };
        if data.len() < buffer.length() {
            return Err(out.error(format!(
                "buffer {} has {} of its {} bytes",
                buffer.index(),
                data.len(),
                buffer.length()
            )));
        }
        buffers.push(data);
    }
    let scene = gltf.default_scene().or_else(|| gltf.scenes().next()).ok_or_else(|| out.error("no scene"))?;
    let mut stack: Vec<(gltf::Node, Matrix4<f64>, usize)> =
        scene.nodes().map(|n| (n, Matrix4::identity(), 0)).collect();
    let mut visits = 0;
    while let Some((node, parent, depth)) = stack.pop() {
        visits += 1;
        if depth > MAX_NODE_DEPTH || visits > MAX_NODE_VISITS {
            return Err(out.error("the node tree is too deep or not a tree"));
        }
        let local = Matrix4::from(node.transform().matrix()).cast::<f64>();
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                add_primitive(&mut out, &primitive, &world, &buffers, &gltf.document, path)?;
            }
        }
        stack.extend(node.children().map(|c| (c, world, depth + 1)));
    }
    Ok(out)
}

fn add_primitive(
    out: &mut MeshBuilder,
    primitive: &gltf::Primitive,
    world_from_mesh: &Matrix4<f64>,
    buffers: &[Vec<u8>],
    document: &gltf::Document,
    path: &Path,
) -> Result<(), SimError> {
    let mode = primitive.mode();
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        return Ok(()); // points and lines have no surface to draw
    }
    let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
    let positions: Vec<Point3<f64>> = reader
        .read_positions()
        .ok_or_else(|| out.error("a primitive without positions"))?
        .map(|p| world_from_mesh.transform_point(&Point3::from(p.map(f64::from))))
        .collect();
    let material = primitive.material();
    let pbr = material.pbr_metallic_roughness();
    let [r, g, b, _] = pbr.base_color_factor();
    let info = pbr.base_color_texture();
    let look = Look {
        image: info.as_ref().map(|i| i.texture().source().index()),
        factor: [r, g, b],
        repeat: info.as_ref().is_none_or(|i| {
            let s = i.texture().sampler();
            s.wrap_s() == WrappingMode::Repeat && s.wrap_t() == WrappingMode::Repeat
        }),
    };
    let uvs: Vec<[f64; 2]> = match &info {
        Some(i) => reader
            .read_tex_coords(i.tex_coord())
            .ok_or_else(|| out.error(format!("a textured primitive without TEXCOORD_{}", i.tex_coord())))?
            .into_f32()
            .map(|t| t.map(f64::from))
            .collect(),
        None => vec![[0.5, 0.5]; positions.len()],
    };
    if uvs.len() != positions.len() {
        return Err(out.error(format!("{} texture coordinates for {} positions", uvs.len(), positions.len())));
    }
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if let Some(bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(out.error(format!("index {bad} past the {} vertices of a primitive", positions.len())));
    }
    let texture = out.texture(&look, |i| decode_image(document, buffers, path, i))?;
    // A mirroring transform turns counter-clockwise faces clockwise.
    let mirrored = world_from_mesh.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    for [a, b, c] in triangles(mode, &indices) {
        let [a, b, c] = if mirrored { [a, c, b] } else { [a, b, c] }.map(|i| i as usize);
        out.add(
            [positions[a], positions[b], positions[c]],
            [uvs[a], uvs[b], uvs[c]],
            texture,
            look.repeat,
            material.double_sided(),
        );
    }
    Ok(())
}

/// The counter-clockwise triangles of a list, strip or fan of vertex indices.
fn triangles(mode: Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (2..idx.len())
            .map(|i| if i % 2 == 0 { [idx[i - 2], idx[i - 1], idx[i]] } else { [idx[i - 1], idx[i - 2], idx[i]] })
            .collect(),
        Mode::TriangleFan => (2..idx.len()).map(|i| [idx[0], idx[i - 1], idx[i]]).collect(),
        _ => idx.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    }
}

/// Image `index` of the document of the glTF file at `path` as RGB8: width, height, bytes.
fn decode_image(
    document: &gltf::Document,
    buffers: &[Vec<u8>],
    path: &Path,
    index: usize,
) -> Result<(usize, usize, Vec<u8>), SimError> {
    let error = |what: String| SimError::Mesh { path: path.to_owned(), what: format!("image {index}: {what}") };
    let dir = path.parent().unwrap_or(Path::new(""));
    let image = document.images().nth(index).ok_or_else(|| error("missing".into()))?;
    let bytes = match image.source() {
        gltf::image::Source::View { view, .. } => {
            let buffer = buffers.get(view.buffer().index()).ok_or_else(|| error("no such buffer".into()))?;
            buffer
                .get(view.offset()..view.offset() + view.length())
                .ok_or_else(|| error("past its buffer".into()))?
                .to_vec()
        }
        gltf::image::Source::Uri { uri, .. } => load_uri(dir, uri).map_err(error)?,
    };
    let rgb = image::load_from_memory(&bytes).map_err(|e| error(e.to_string()))?.into_rgb8();
    let (w, h) = rgb.dimensions();
    Ok((w as usize, h as usize, rgb.into_raw()))
}

/// The bytes a URI names: a base64 `data:` URI, or a file relative to the glTF's folder.
fn load_uri(dir: &Path, uri: &str) -> Result<Vec<u8>, String> {
    if let Some(data) = uri.strip_prefix("data:") {
        let (_, payload) = data.split_once(";base64,").ok_or("a data URI that is not base64")?;
        return base64::engine::general_purpose::STANDARD.decode(payload).map_err(|e| format!("data URI: {e}"));
    }
    let file = dir.join(percent_decode(uri)?);
    std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))
}

/// `%XX` escapes of a relative URI (as in `my%20scan.bin`) to the bytes they stand for.
fn percent_decode(uri: &str) -> Result<String, String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = uri.get(i + 1..i + 3).and_then(|h| u8::from_str_radix(h, 16).ok());
            out.push(hex.ok_or_else(|| format!("bad escape in URI {uri:?}"))?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("URI {uri:?} is not UTF-8"))
}
