//! One 640x480 frame with 2x2 supersampling on one thread, at each scene's home: the desk, a
//! capture scene from TUM fr1_desk (frame 0 alone, and frames 0-8 fused; skipped with a message
//! when ../shared/data/tum is missing), and the glTF box room of the mesh tests; next to a plain
//! copy of a frame's bytes (RGB8 + u16 depth) for scale.
//!
//! `RENDER_FRAMES=n` renders n frames of `RENDER_SCENE` (a scene name, or `gltf-room`; default
//! desk) at its home and exits without Criterion, for CPU time and instruction counts:
//! `RENDER_FRAMES=1 valgrind --tool=callgrind --toggle-collect='*Renderer*render*' <bench binary>`.
#![allow(missing_docs)] // criterion_group! generates an undocumented public function

use std::path::Path;

use acr_sim::{default_intrinsics, scaled_intrinsics, Renderer, Scene, SceneSpec};
use criterion::{black_box, criterion_group, Criterion};

#[path = "../tests/support/room.rs"]
mod room;

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const SUPERSAMPLING: u32 = 2;
/// The fr1_desk scene files, relative to this crate.
const CAPTURES: [(&str, &str); 2] =
    [("render_rgbd_fr1_desk_1_frame", "fr1_desk_0.toml"), ("render_rgbd_fr1_desk_9_frames", "fr1_desk_0-8.toml")];

/// The camera a rig renders `scene` through at 640x480.
fn intrinsics(scene: &Scene) -> acr_protocol::Intrinsics {
    match scene.camera() {
        Some(k) => scaled_intrinsics(k, WIDTH, HEIGHT),
        None => default_intrinsics(WIDTH, HEIGHT),
    }
}

fn bench_scene(c: &mut Criterion, name: &str, scene: &Scene) {
    let k = intrinsics(scene);
    let pose = scene.default_world_from_camera();
    let mut renderer = Renderer::new();
    eprintln!("{name}: {} triangles", scene.triangle_count());
    c.bench_function(name, |b| b.iter(|| renderer.render(scene, &k, black_box(&pose), SUPERSAMPLING).expect("render")));
}

/// `RENDER_SCENE` value for the glTF room.
const GLTF_ROOM: &str = "gltf-room";

/// The mesh tests' glTF box room, written to a temporary folder and loaded, at its home.
fn gltf_room() -> Scene {
    let dir = std::env::temp_dir().join(format!("acr-render-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let glb = room::write_glb(&dir);
    let scene = Scene::load(&SceneSpec::Mesh(glb), 1, Some(room::home())).expect("glTF room");
    std::fs::remove_dir_all(&dir).expect("clean up");
    scene
}

fn bench_render(c: &mut Criterion) {
    bench_scene(c, "render_desk_640x480_ss2", &Scene::builtin("desk", 1).expect("built-in scene"));
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/scenes");
    if acr_testdata::folder().join("fr1_desk").is_dir() {
        for (name, file) in CAPTURES {
            let scene = Scene::load(&SceneSpec::Rgbd(scenes.join(file)), 1, None).expect("capture scene");
            bench_scene(c, name, &scene);
        }
    } else {
        eprintln!("skipping the capture scenes: ../shared/data/tum/fr1_desk is missing");
    }
    bench_scene(c, "render_gltf_room", &gltf_room());
    let frame_bytes = (WIDTH * HEIGHT) as usize * (3 + 2);
    let src = vec![7u8; frame_bytes];
    let mut dst = vec![0u8; frame_bytes];
    c.bench_function("memcpy_rgb_depth16_640x480", |b| {
        b.iter(|| {
            dst.copy_from_slice(black_box(&src));
            black_box(&mut dst);
        })
    });
}

criterion_group!(benches, bench_render);

fn main() {
    if let Some(frames) = std::env::var("RENDER_FRAMES").ok().and_then(|n| n.parse::<usize>().ok()) {
        let name = std::env::var("RENDER_SCENE").unwrap_or_else(|_| "desk".into());
        let scene = if name == GLTF_ROOM {
            gltf_room()
        } else {
            Scene::load(&name.parse().expect("scene name"), 1, None).expect("scene")
        };
        let k = intrinsics(&scene);
        let pose = scene.default_world_from_camera();
        let mut renderer = Renderer::new();
        eprintln!("{name}: {} triangles", scene.triangle_count());
        for _ in 0..frames {
            black_box(renderer.render(&scene, &k, black_box(&pose), SUPERSAMPLING).expect("render"));
        }
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
