//! One 640x480 frame of the desk scene at the default viewpoint with 2x2 supersampling on one
//! thread, next to a plain copy of a frame's bytes (RGB8 + u16 depth) for scale.
//!
//! `RENDER_FRAMES=n` renders n frames and exits without Criterion, for instruction counts:
//! `RENDER_FRAMES=1 valgrind --tool=callgrind --toggle-collect='*Renderer*render*' <bench binary>`.

use acr_sim::{default_intrinsics, Renderer, Scene};
use criterion::{black_box, criterion_group, Criterion};

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const SUPERSAMPLING: u32 = 2;

fn bench_render(c: &mut Criterion) {
    let scene = Scene::builtin("desk", 1).expect("built-in scene");
    let k = default_intrinsics(WIDTH, HEIGHT);
    let pose = scene.default_world_from_camera();
    let mut renderer = Renderer::new();
    c.bench_function("render_desk_640x480_ss2", |b| {
        b.iter(|| renderer.render(&scene, &k, black_box(&pose), SUPERSAMPLING).expect("render"))
    });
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
        let scene = Scene::builtin("desk", 1).expect("built-in scene");
        let k = default_intrinsics(WIDTH, HEIGHT);
        let pose = scene.default_world_from_camera();
        let mut renderer = Renderer::new();
        for _ in 0..frames {
            black_box(renderer.render(&scene, &k, black_box(&pose), SUPERSAMPLING).expect("render"));
        }
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
