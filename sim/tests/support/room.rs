//! A textured box room written as glTF 2.0 (.glb, or .gltf with a data-URI buffer and an image
//! file beside it) and as OBJ+MTL, with what it looks like in closed form: which face a world ray
//! meets, at what distance, and the texture colour there. Shared by the mesh tests and the render
//! benchmark; nothing here comes from outside the test.
#![allow(dead_code)] // each user takes a different part

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The room in its own frame: x, y, z ranges, metres.
pub const MIN: [f64; 3] = [-2.0, -1.5, 0.0];
pub const MAX: [f64; 3] = [2.0, 1.5, 2.5];
/// Texture side and checker square side, texels.
pub const TEXTURE_SIDE: u32 = 256;
pub const SQUARE: u32 = 32;
/// The floor is untextured: its material's base colour factor, and that colour in RGB8.
pub const FLOOR_FACTOR: [f32; 3] = [0.2, 0.6, 0.4];
pub const FLOOR_RGB: [u8; 3] = [51, 153, 102];
/// Index of the floor among [`faces`].
pub const FLOOR: usize = 0;

/// world_from_room: the room's node transform (rotated a quarter turn about z and moved), so
/// that a loader that ignores node transforms fails the tests.
pub fn world_from_room() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(1.0, 2.0, 0.5),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

/// Colour of checker square (i, j): distinct for every square, so a flipped or shifted texture
/// coordinate shows.
pub fn square_rgb(i: u32, j: u32) -> [u8; 3] {
    [(40 + 25 * i) as u8, (40 + 25 * j) as u8, (200 - 10 * (i + j)) as u8]
}

/// The texture: 8 x 8 checker squares of distinct colours.
pub fn texture_rgb() -> Vec<u8> {
    let mut out = Vec::with_capacity((TEXTURE_SIDE * TEXTURE_SIDE * 3) as usize);
    for y in 0..TEXTURE_SIDE {
        for x in 0..TEXTURE_SIDE {
            out.extend(square_rgb(x / SQUARE, y / SQUARE));
        }
    }
    out
}

/// The six faces as `(c00, c10, c01)` in the room frame: the face is `c00 + s (c10 - c00) + t
/// (c01 - c00)` for s, t in 0-1, texture coordinates (s, t); `(c10 - c00) x (c01 - c00)` points
/// out of the room, so the triangles (c00, c01, c11) and (c00, c11, c10) are counter-clockwise
/// (glTF's front faces) seen from inside. Floor first.
pub fn faces() -> [[Point3<f64>; 3]; 6] {
    let ([x0, y0, z0], [x1, y1, z1]) = (MIN, MAX);
    let p = Point3::new;
    [
        [p(x0, y1, z0), p(x1, y1, z0), p(x0, y0, z0)], // floor, z = z0
        [p(x0, y0, z1), p(x1, y0, z1), p(x0, y1, z1)], // ceiling
        [p(x0, y1, z1), p(x1, y1, z1), p(x0, y1, z0)], // y = y1
        [p(x1, y0, z1), p(x0, y0, z1), p(x1, y0, z0)], // y = y0
        [p(x0, y0, z1), p(x0, y1, z1), p(x0, y0, z0)], // x = x0
        [p(x1, y1, z1), p(x1, y0, z1), p(x1, y1, z0)], // x = x1
    ]
}

/// What a world ray from inside the room meets: face index, distance along `direction` (in its
/// units), texture coordinates (s, t).
pub fn cast(origin: &Point3<f64>, direction: &Vector3<f64>) -> (usize, f64, [f64; 2]) {
    let room_from_world = world_from_room().inverse();
    let (o, d) = (room_from_world * origin, room_from_world * direction);
    let mut best = (usize::MAX, f64::INFINITY, [0.0; 2]);
    for (i, [c00, c10, c01]) in faces().iter().enumerate() {
        let (eu, ev) = (c10 - c00, c01 - c00);
        let n = eu.cross(&ev);
        let t = n.dot(&(c00 - o)) / n.dot(&d);
        if t > 0.0 && t < best.1 {
            let hit = o + d * t - c00;
            best = (i, t, [hit.dot(&eu) / eu.norm_squared(), hit.dot(&ev) / ev.norm_squared()]);
        }
    }
    best
}

/// The camera at home: inside the room, looking at a corner with floor, ceiling and three walls in
/// view (world_from_camera).
pub fn home() -> Isometry3<f64> {
    let room = world_from_room();
    look_at(room * Point3::new(0.6, -0.5, 1.3), room * Point3::new(-1.8, 1.3, 0.9))
}

/// World-from-camera (OpenCV axes) at `eye` looking at `target`, rows parallel to the room's floor.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let forward = (target - eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(Translation3::from(eye.coords), UnitQuaternion::from_rotation_matrix(&r))
}

/// Vertices (room frame), texture coordinates and triangle indices of the faces `range`.
fn geometry(range: std::ops::Range<usize>) -> (Vec<[f32; 3]>, Vec<[f32; 2]>, Vec<u16>) {
    let (mut pos, mut uv, mut idx) = (Vec::new(), Vec::new(), Vec::new());
    for [c00, c10, c01] in &faces()[range] {
        let base = pos.len() as u16;
        let c11 = c10 + (c01 - c00);
        for (p, st) in [(*c00, [0.0, 0.0]), (*c10, [1.0, 0.0]), (c11, [1.0, 1.0]), (*c01, [0.0, 1.0])] {
            pos.push([p.x as f32, p.y as f32, p.z as f32]);
            uv.push(st);
        }
        // Vertices c00, c10, c11, c01: counter-clockwise seen from inside.
        idx.extend([base, base + 3, base + 2, base, base + 2, base + 1]);
    }
    (pos, uv, idx)
}

fn png(rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let img = image::RgbImage::from_raw(TEXTURE_SIDE, TEXTURE_SIDE, rgb.to_vec()).expect("texture size");
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).expect("encode png");
    out
}

fn bytes_of<const N: usize>(items: &[[f32; N]]) -> Vec<u8> {
    items.iter().flat_map(|a| a.iter().flat_map(|v| v.to_le_bytes())).collect()
}

/// The binary buffer (walls' and floor's positions, uvs, indices, then the PNG when
/// `embed_image`) and the glTF JSON describing it.
fn gltf_parts(embed_image: bool, image_uri: &str, buffer_uri: Option<String>) -> (serde_json::Value, Vec<u8>) {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut push = |bin: &mut Vec<u8>, data: Vec<u8>, target: Option<u32>| {
        bin.resize(bin.len().next_multiple_of(4), 0);
        let mut view = serde_json::json!({ "buffer": 0, "byteOffset": bin.len(), "byteLength": data.len() });
        if let Some(t) = target {
            view["target"] = t.into();
        }
        bin.extend(data);
        views.push(view);
        views.len() - 1
    };
    let mut accessors = Vec::new();
    let mut primitives = Vec::new();
    for (range, material) in [(1..6, 0), (0..1, 1)] {
        let (pos, uv, idx) = geometry(range);
        let (lo, hi) = pos.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
            (std::array::from_fn(|i| lo[i].min(p[i])), std::array::from_fn(|i| hi[i].max(p[i])))
        });
        let count = pos.len();
        let pv = push(&mut bin, bytes_of(&pos), Some(34962));
        let uvv = push(&mut bin, bytes_of(&uv), Some(34962));
        let iv = push(&mut bin, idx.iter().flat_map(|i| i.to_le_bytes()).collect(), Some(34963));
        let a = accessors.len();
        accessors.push(serde_json::json!({ "bufferView": pv, "componentType": 5126, "count": count, "type": "VEC3", "min": lo, "max": hi }));
        accessors.push(serde_json::json!({ "bufferView": uvv, "componentType": 5126, "count": count, "type": "VEC2" }));
        accessors
            .push(serde_json::json!({ "bufferView": iv, "componentType": 5123, "count": idx.len(), "type": "SCALAR" }));
        primitives.push(serde_json::json!({
            "attributes": { "POSITION": a, "TEXCOORD_0": a + 1 }, "indices": a + 2, "material": material
        }));
    }
    let image = if embed_image {
        let v = push(&mut bin, png(&texture_rgb()), None);
        serde_json::json!({ "bufferView": v, "mimeType": "image/png" })
    } else {
        serde_json::json!({ "uri": image_uri })
    };
    bin.resize(bin.len().next_multiple_of(4), 0);
    let mut buffer = serde_json::json!({ "byteLength": bin.len() });
    if let Some(uri) = buffer_uri {
        buffer["uri"] = uri.into();
    }
    let r = world_from_room();
    let q = r.rotation.quaternion();
    let json = serde_json::json!({
        "asset": { "version": "2.0", "generator": "acr-sim tests" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "children": [1], "translation": [r.translation.x, r.translation.y, r.translation.z] },
                  { "mesh": 0, "rotation": [q.i, q.j, q.k, q.w] }],
        "meshes": [{ "primitives": primitives }],
        "materials": [
            { "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 } } },
            { "pbrMetallicRoughness": { "baseColorFactor": [FLOOR_FACTOR[0], FLOOR_FACTOR[1], FLOOR_FACTOR[2], 1.0] } }
        ],
        "textures": [{ "source": 0, "sampler": 0 }],
        "samplers": [{ "wrapS": 33071, "wrapT": 33071 }],
        "images": [image],
        "buffers": [buffer],
        "bufferViews": views,
        "accessors": accessors,
    });
    (json, bin)
}

/// Writes `dir/room.glb` (everything in one file) and returns its path.
pub fn write_glb(dir: &Path) -> PathBuf {
    let (json, bin) = gltf_parts(true, "", None);
    let mut json = serde_json::to_vec(&json).expect("json");
    json.resize(json.len().next_multiple_of(4), b' ');
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    let path = dir.join("room.glb");
    std::fs::write(&path, out).expect("write glb");
    path
}

/// Writes `dir/room.gltf` with its buffer in a base64 data URI and its texture in
/// `dir/wall texture.png` (named by a percent-escaped URI); returns the .gltf path.
pub fn write_gltf(dir: &Path) -> PathBuf {
    use base64::Engine;
    let (_, bin) = gltf_parts(false, "", None);
    let uri =
        format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    let (json, _) = gltf_parts(false, "wall%20texture.png", Some(uri));
    std::fs::write(dir.join("wall texture.png"), png(&texture_rgb())).expect("write png");
    let path = dir.join("room.gltf");
    std::fs::write(&path, serde_json::to_vec_pretty(&json).expect("json")).expect("write gltf");
    path
}

/// Writes `dir/room.obj`, `dir/room.mtl` and `dir/checker.png`, vertices already in the world
/// frame (OBJ has no node transforms); returns the .obj path.
pub fn write_obj(dir: &Path) -> PathBuf {
    let r = world_from_room();
    let mut obj = String::from("mtllib room.mtl\n");
    let mut vertices = 0;
    for (range, material) in [(1..6, "walls"), (0..1, "floor")] {
        let (pos, uv, idx) = geometry(range);
        obj += &format!("o {material}\nusemtl {material}\n");
        for (p, t) in pos.iter().zip(&uv) {
            let w = r * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            obj += &format!("v {} {} {}\nvt {} {}\n", w.x, w.y, w.z, t[0], 1.0 - t[1]);
        }
        for f in idx.chunks(3) {
            let [a, b, c] = [f[0], f[1], f[2]].map(|i| i as usize + 1 + vertices);
            obj += &format!("f {a}/{a} {b}/{b} {c}/{c}\n");
        }
        vertices += pos.len();
    }
    let [fr, fg, fb] = FLOOR_FACTOR;
    let mtl = format!("newmtl walls\nKd 1 1 1\nmap_Kd checker.png\n\nnewmtl floor\nKd {fr} {fg} {fb}\n");
    std::fs::write(dir.join("room.mtl"), mtl).expect("write mtl");
    std::fs::write(dir.join("checker.png"), png(&texture_rgb())).expect("write png");
    let path = dir.join("room.obj");
    std::fs::write(&path, obj).expect("write obj");
    path
}

/// Writes a scene.toml with the home pose beside the mesh files in `dir`.
pub fn write_scene_toml(dir: &Path) {
    let h = home();
    let (t, q) = (h.translation.vector, h.rotation.quaternion());
    let text = format!("home = [{}, {}, {}, {}, {}, {}, {}]\n", t.x, t.y, t.z, q.i, q.j, q.k, q.w);
    std::fs::write(dir.join("scene.toml"), text).expect("write scene.toml");
}
