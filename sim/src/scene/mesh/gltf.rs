//! glTF 2.0 (.glb or .gltf) through the `gltf` crate: the default scene's node tree with its
//! transforms, triangle primitives (lists, strips and fans), base-colour textures and factors,
//! one- or two-sided materials. Buffers and images come from the GLB chunk, `data:` URIs
//! (base64) or files beside the glTF; images are PNG or JPEG. Every accessor is checked against
//! its buffer view ([`check_accessor`]) before the `gltf` crate's readers touch it; files are
//! read within the bounds of [`files`](crate::scene::files).

use std::path::Path;

use base64::Engine;
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use gltf::texture::WrappingMode;
use gltf::Semantic;
use nalgebra::{Matrix4, Point3};

use super::builder::{Look, MeshBuilder};
use crate::scene::files::{self, MAX_INDICES, MAX_MESH_FILE_BYTES, MAX_VERTICES};
use crate::SimError;

/// Deepest node nesting followed (the format forbids cycles; this bounds a file that has one).
const MAX_NODE_DEPTH: usize = 64;
/// Most node visits in one scene: a node reachable twice (forbidden, like a cycle) is cut off.
const MAX_NODE_VISITS: usize = 1 << 20;

pub(super) fn read(path: &Path) -> Result<MeshBuilder, SimError> {
    let mut out = MeshBuilder::new(path);
    let bytes = files::read_bounded(path, MAX_MESH_FILE_BYTES)
        .map_err(|source| SimError::SceneFile { path: path.to_owned(), source })?;
    let gltf = gltf::Gltf::from_slice(&bytes).map_err(|e| out.error(e.to_string()))?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let (mut buffers, mut total) = (Vec::new(), 0);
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
        total += data.len() as u64;
        if total > MAX_MESH_FILE_BYTES {
            return Err(out.error(format!("its buffers are over {MAX_MESH_FILE_BYTES} bytes together")));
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
    let check = |a: Option<gltf::Accessor>, what: &str, kinds: &[(Dimensions, DataType)], max: usize| match a {
        Some(a) => check_accessor(&a, buffers, what, kinds, max).map_err(|e| out.error(e)),
        None => Ok(()),
    };
    let position = primitive.get(&Semantic::Positions).ok_or_else(|| out.error("a primitive without positions"))?;
    check(Some(position), "POSITION", &[(Dimensions::Vec3, DataType::F32)], MAX_VERTICES)?;
    let info = primitive.material().pbr_metallic_roughness().base_color_texture();
    if let Some(i) = &info {
        let uv = [DataType::F32, DataType::U8, DataType::U16].map(|t| (Dimensions::Vec2, t));
        let set = i.tex_coord();
        check(primitive.get(&Semantic::TexCoords(set)), &format!("TEXCOORD_{set}"), &uv, MAX_VERTICES)?;
    }
    let index_kinds = [DataType::U8, DataType::U16, DataType::U32].map(|t| (Dimensions::Scalar, t));
    check(primitive.indices(), "indices", &index_kinds, MAX_INDICES)?;
    let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
    let positions: Vec<Point3<f64>> = reader
        .read_positions()
        .ok_or_else(|| out.error("a primitive without positions"))?
        .map(|p| world_from_mesh.transform_point(&Point3::from(p.map(f64::from))))
        .collect();
    let material = primitive.material();
    let pbr = material.pbr_metallic_roughness();
    let [r, g, b, _] = pbr.base_color_factor();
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
    let triangles = triangles(mode, &indices);
    out.room_for(if material.double_sided() { 2 } else { 1 } * triangles.len())?;
    let texture = out.texture(&look, |i| decode_image(document, buffers, path, i))?;
    // A mirroring transform turns counter-clockwise faces clockwise.
    let mirrored = world_from_mesh.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    for [a, b, c] in triangles {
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

/// Refuses accessor `a` (the `what` of a primitive) unless the `gltf` crate can read it without
/// panicking or reading past its data: not sparse, of one of `kinds`, 1 to `max` elements, a
/// stride of at least the element's size, every element inside its view and the view inside its
/// buffer.
fn check_accessor(
    a: &gltf::Accessor,
    buffers: &[Vec<u8>],
    what: &str,
    kinds: &[(Dimensions, DataType)],
    max: usize,
) -> Result<(), String> {
    let at = |s: String| format!("accessor {} ({what}): {s}", a.index());
    if a.sparse().is_some() {
        return Err(at("sparse accessors are not read".into()));
    }
    if !kinds.contains(&(a.dimensions(), a.data_type())) {
        return Err(at(format!("{:?} of {:?} is not a kind read here", a.dimensions(), a.data_type())));
    }
    let (count, elem, offset) = (a.count(), a.size(), a.offset());
    if count == 0 {
        return Err(at("count 0: an accessor has at least one element".into()));
    }
    let view = a.view().ok_or_else(|| at("no buffer view".into()))?;
    let stride = view.stride().unwrap_or(elem);
    if stride < elem {
        return Err(at(format!("byteStride {stride} is under its {elem}-byte elements")));
    }
    let end = (count - 1).checked_mul(stride).and_then(|n| n.checked_add(elem)).and_then(|n| n.checked_add(offset));
    if end.is_none_or(|end| end > view.length()) {
        return Err(at(format!(
            "{count} elements of {elem} bytes every {stride} from byte {offset} do not fit its buffer view of {} bytes",
            view.length()
        )));
    }
    if count > max {
        return Err(at(format!("{count} elements, over the {max} accepted")));
    }
    let buffer = buffers.get(view.buffer().index()).map_or(0, Vec::len);
    if view.offset().checked_add(view.length()).is_none_or(|end| end > buffer) {
        return Err(at(format!("its buffer view does not fit its buffer of {buffer} bytes")));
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
            let end = view.offset().checked_add(view.length()).ok_or_else(|| error("past its buffer".into()))?;
            buffer.get(view.offset()..end).ok_or_else(|| error("past its buffer".into()))?.to_vec()
        }
        gltf::image::Source::Uri { uri, .. } => load_uri(dir, uri).map_err(error)?,
    };
    let rgb = files::decode_image(&bytes).map_err(error)?.into_rgb8();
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
    files::read_bounded(&file, MAX_MESH_FILE_BYTES).map_err(|e| format!("{}: {e}", file.display()))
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
