//! Built-in scenes: full depth coverage and range at the default viewpoint, determinism by seed,
//! texture richness, argument checks and PNG round trips.

use acr_protocol::png::{
    read_rgb as read_png_rgb, write_depth16 as write_png_depth16, write_rgb as write_png_rgb, PngError,
};
use acr_protocol::DepthImage;
use acr_sim::{default_intrinsics, Renderer, Scene, SimError};

fn render(scene: &Scene, width: u32, height: u32) -> acr_sim::RenderedFrame {
    let k = default_intrinsics(width, height);
    Renderer::new().render(scene, &k, &scene.default_world_from_camera(), 2).expect("render")
}

/// Rooms are closed, so every pixel has depth; the interesting part is 0.4-3 m away. Bound: 99 %
/// of pixels in 0.4-3 m and all in 0.3-3.5 m (walls seen at the corners of the image may be farther
/// than the objects; measured maxima are about 2.0, 2.0 and 2.5 m).
#[test]
fn default_viewpoints_are_fully_covered_within_range() {
    for name in Scene::NAMES {
        let scene = Scene::builtin(name, 1).expect("scene");
        let frame = render(&scene, 640, 480);
        assert!(frame.depth.iter().all(|&z| z > 0.0), "{name}: a pixel without depth");
        let in_range = frame.depth.iter().filter(|&&z| (0.4..=3.0).contains(&z)).count();
        assert!(in_range as f64 >= 0.99 * frame.depth.len() as f64, "{name}: {in_range} pixels in 0.4-3 m");
        assert!(frame.depth.iter().all(|&z| (0.3..=3.5).contains(&z)), "{name}: depth outside 0.3-3.5 m");
    }
}

#[test]
fn renders_1280x720_fully_covered() {
    let scene = Scene::builtin("shelf", 1).expect("scene");
    let frame = render(&scene, 1280, 720);
    assert_eq!((frame.rgb.width, frame.rgb.height, frame.depth.len()), (1280, 720, 1280 * 720));
    assert!(frame.depth.iter().all(|&z| z > 0.0));
}

/// The seed makes the textures; geometry (and so depth) is the same for every seed.
#[test]
fn same_seed_same_bytes_other_seed_other_textures() {
    let a = render(&Scene::builtin("wall", 7).expect("scene"), 320, 240);
    let b = render(&Scene::builtin("wall", 7).expect("scene"), 320, 240);
    let c = render(&Scene::builtin("wall", 8).expect("scene"), 320, 240);
    assert_eq!(a, b);
    assert_eq!(a.depth, c.depth);
    let differing = a.rgb.data.chunks(3).zip(c.rgb.data.chunks(3)).filter(|(p, q)| p != q).count();
    assert!(differing > a.depth.len() * 9 / 10, "only {differing} pixels differ between seeds");
}

/// Feature detectors need texture everywhere: every 16x16 block of the noise-free default view
/// has a grey-level standard deviation of at least 2 (a flat painted wall would have ~0).
#[test]
fn textures_have_no_flat_regions() {
    const BLOCK: usize = 16;
    const MIN_STD: f64 = 2.0;
    for name in Scene::NAMES {
        let frame = render(&Scene::builtin(name, 2).expect("scene"), 640, 480);
        let grey: Vec<f64> =
            frame.rgb.data.chunks(3).map(|p| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).collect();
        let mut weakest = f64::MAX;
        for by in 0..480 / BLOCK {
            for bx in 0..640 / BLOCK {
                let values: Vec<f64> =
                    (0..BLOCK * BLOCK).map(|i| grey[(by * BLOCK + i / BLOCK) * 640 + bx * BLOCK + i % BLOCK]).collect();
                let mean = values.iter().sum::<f64>() / values.len() as f64;
                let var = values.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / values.len() as f64;
                weakest = weakest.min(var.sqrt());
            }
        }
        eprintln!("{name}: weakest {BLOCK}x{BLOCK} block grey std {weakest:.2}");
        assert!(weakest >= MIN_STD, "{name}: a {BLOCK}x{BLOCK} block with grey std {weakest}");
    }
}

#[test]
fn bad_arguments_are_errors() {
    assert!(matches!(Scene::builtin("kitchen", 1), Err(SimError::UnknownScene { .. })));
    let scene = Scene::builtin("desk", 1).expect("scene");
    let pose = scene.default_world_from_camera();
    let mut r = Renderer::new();
    let mut k = default_intrinsics(64, 48);
    assert!(matches!(r.render(&scene, &k, &pose, 0), Err(SimError::BadSupersampling { .. })));
    k.distortion = vec![0.1, 0.0, 0.0, 0.0];
    assert!(matches!(r.render(&scene, &k, &pose, 1), Err(SimError::Distortion { .. })));
    k.distortion.clear();
    k.fx = -1.0;
    assert!(matches!(r.render(&scene, &k, &pose, 1), Err(SimError::BadIntrinsics(_))));
}

#[test]
fn png_round_trip() {
    let frame = render(&Scene::builtin("desk", 1).expect("scene"), 64, 48);
    let dir = std::env::temp_dir().join(format!("acr-sim-png-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rgb_path = dir.join("rgb.png");
    write_png_rgb(&rgb_path, &frame.rgb).expect("write rgb");
    assert_eq!(read_png_rgb(&rgb_path).expect("read rgb"), frame.rgb);
    let values: Vec<u16> = frame.depth.iter().map(|&z| acr_sim::quantise_depth(z as f64, 5000.0)).collect();
    let depth = DepthImage::from_values(64, 48, 5000.0, &values);
    let depth_path = dir.join("depth.png");
    write_png_depth16(&depth_path, &depth).expect("write depth");
    let back = image::open(&depth_path).expect("open depth").into_luma16().into_raw();
    assert_eq!(back, values);
    assert!(matches!(read_png_rgb(dir.join("missing.png")), Err(PngError::Image { .. })));
    std::fs::remove_dir_all(&dir).expect("clean up");
}
