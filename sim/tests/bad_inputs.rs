//! Hostile scene files are typed errors that name their cause, refused before anything sized by
//! them is read or allocated: glTF accessors that do not fit their views (10^9 elements on 36
//! bytes, count 0, a byteStride under the element, sparse accessors), buffers and material
//! libraries that are no regular file (`/dev/zero`), and textures whose header claims
//! 30000 x 30000 pixels (refused from the header, not decoded).

use std::path::{Path, PathBuf};

use acr_sim::{Scene, SceneSpec, SimError};
use nalgebra::Isometry3;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("acr-sim-bad-inputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn load(path: &Path) -> Result<Scene, SimError> {
    Scene::load(&SceneSpec::Mesh(path.to_owned()), 1, Some(Isometry3::identity()))
}

/// The message of `load(path)`'s error, which must be a [`SimError::Mesh`].
fn mesh_error(path: &Path) -> String {
    match load(path) {
        Err(e @ SimError::Mesh { .. }) => e.to_string(),
        Err(e) => panic!("expected a mesh error, got {e:?}"),
        Ok(_) => panic!("{} loaded", path.display()),
    }
}

/// A glTF of one triangle: a 36-byte buffer (`uri`) and view, the position accessor's `count`
/// and extra `accessor` and `view` fields.
fn write_gltf(dir: &Path, name: &str, uri: &str, count: u64, accessor: &str, view: &str) -> PathBuf {
    let floats: [f32; 9] = [0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0];
    std::fs::write(dir.join("tri.bin"), floats.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>())
        .expect("write");
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
"buffers":[{{"uri":"{uri}","byteLength":36}}],
"bufferViews":[{{"buffer":0,"byteLength":36{view}}}],
"accessors":[{{"componentType":5126,"type":"VEC3","count":{count},"min":[0,0,1],"max":[1,1,1]{accessor}}}]}}"#
    );
    let path = dir.join(name);
    std::fs::write(&path, json).expect("write");
    path
}

#[test]
fn gltf_accessors_are_checked_against_their_views() {
    let dir = temp_dir("gltf");
    let view = r#","bufferView":0"#;
    let good = write_gltf(&dir, "good.gltf", "tri.bin", 3, view, "");
    assert!(load(&good).is_ok(), "the well-formed triangle loads");
    let huge = mesh_error(&write_gltf(&dir, "huge.gltf", "tri.bin", 1_000_000_000, view, ""));
    assert!(huge.contains("1000000000 elements") && huge.contains("do not fit its buffer view of 36"), "{huge}");
    let long = mesh_error(&write_gltf(&dir, "long.gltf", "tri.bin", 4, view, ""));
    assert!(long.contains("do not fit its buffer view of 36 bytes"), "{long}");
    let empty = mesh_error(&write_gltf(&dir, "empty.gltf", "tri.bin", 0, view, ""));
    assert!(empty.contains("count 0"), "{empty}");
    let stride = mesh_error(&write_gltf(&dir, "stride.gltf", "tri.bin", 3, view, r#","byteStride":4"#));
    assert!(stride.contains("byteStride 4 is under its 12-byte elements"), "{stride}");
    let sparse = r#","sparse":{"count":1,"indices":{"bufferView":0,"componentType":5125},"values":{"bufferView":0}}"#;
    let sparse = mesh_error(&write_gltf(&dir, "sparse.gltf", "tri.bin", 1_000_000_000, sparse, ""));
    assert!(sparse.contains("sparse accessors are not read"), "{sparse}");
    // A texture whose header claims 30000 x 30000: TEXCOORD_0 reads the first 24 bytes.
    std::fs::write(dir.join("big.png"), acr_testdata::png_claiming(30_000, 30_000)).expect("write");
    let texture = r#","bufferView":0},{"bufferView":0,"componentType":5126,"type":"VEC2","count":3}],
"materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0}}}],
"textures":[{"source":0}],"images":[{"uri":"big.png"}],"x":[{"x":0"#;
    let path = write_gltf(&dir, "texture.gltf", "tri.bin", 3, texture, "");
    let json = std::fs::read_to_string(&path).expect("read");
    std::fs::write(&path, json.replace(r#"{"POSITION":0}"#, r#"{"POSITION":0,"TEXCOORD_0":1},"material":0"#))
        .expect("write");
    let big = mesh_error(&path);
    assert!(big.contains("image 0") && big.contains("30000x30000") && big.contains("before decoding"), "{big}");
    let zero = mesh_error(&write_gltf(&dir, "zero.gltf", "/dev/zero", 3, view, ""));
    assert!(zero.contains("/dev/zero") && zero.contains("not a regular file"), "{zero}");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn obj_material_libraries_and_textures_are_bounded() {
    let dir = temp_dir("obj");
    let obj = dir.join("zero.obj");
    std::fs::write(&obj, "mtllib /dev/zero\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 1 2 3\n").expect("write");
    let zero = mesh_error(&obj);
    assert!(zero.contains("material library /dev/zero") && zero.contains("not a regular file"), "{zero}");
    std::fs::write(dir.join("big.png"), acr_testdata::png_claiming(30_000, 30_000)).expect("write");
    std::fs::write(dir.join("big.mtl"), "newmtl big\nKd 1 1 1\nmap_Kd big.png\n").expect("write");
    let obj = dir.join("big.obj");
    let faces = "v 0 0 1\nv 1 0 1\nv 0 1 1\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl big\nf 1/1 2/2 3/3\n";
    std::fs::write(&obj, format!("mtllib big.mtl\n{faces}")).expect("write");
    match load(&obj) {
        Err(e @ SimError::ImageContent { .. }) => {
            let text = e.to_string();
            assert!(text.contains("30000x30000") && text.contains("before decoding"), "{text}");
        }
        other => panic!("expected a refused texture, got {:?}", other.err()),
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}
