//! Capture scenes from real frames: TUM RGB-D freiburg1_desk (TUM RGB-D benchmark: Sturm, Engelhard,
//! Endres, Burgard, Cremers, IROS 2012; CC BY) in ../shared/data/tum, through the project's scene
//! files (bench/scenes). The home view reproduces photograph 0 and its depth; nine fused frames,
//! seen from frame k's pose, look like photograph k; a capture folder with its own scene.toml
//! builds the same scene. These tests fail when the data is missing and CI=true.

#[path = "support/tum.rs"]
mod tum;

use std::path::Path;

use acr_protocol::Intrinsics;
use acr_sim::{distort, RenderedFrame, Renderer, Scene, SceneSpec};
use acr_testdata::{DEPTH_SCALE, FR1_DISTORTION};
use nalgebra::Isometry3;

fn load(path: &Path) -> Scene {
    Scene::load(&SceneSpec::Rgbd(path.to_owned()), 1, None).expect("fr1_desk scene")
}

fn render(scene: &Scene, world_from_camera: &Isometry3<f64>) -> (Intrinsics, RenderedFrame) {
    let k = scene.camera().expect("a capture has its camera").clone();
    let frame = Renderer::new().render(scene, &k, world_from_camera, 2).expect("render");
    (k, frame)
}

/// frames_gt.txt read by the test data crate, apart from the loader: world_from_camera of each
/// frame.
fn poses(root: &Path) -> Vec<Isometry3<f64>> {
    acr_testdata::fr1_desk(root).into_iter().map(|c| c.world_from_camera).collect()
}

/// Photograph `i` (grey) and depth image `i` of fr1_desk, by associations.txt.
fn photo(root: &Path, i: usize) -> (image::GrayImage, image::ImageBuffer<image::Luma<u16>, Vec<u16>>) {
    let capture = acr_testdata::fr1_desk(root).into_iter().nth(i).expect("row");
    let rgb = image::open(&capture.rgb).expect("rgb").into_luma8();
    let depth = image::open(&capture.depth).expect("depth").into_luma16();
    (rgb, depth)
}

/// Where the photograph saw the ray of pinhole pixel (u, v): the distorted pixel.
fn photo_pixel(k: &Intrinsics, u: usize, v: usize) -> (f64, f64) {
    let (x, y) = distort(&FR1_DISTORTION, (u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
    (k.fx * x + k.cx, k.fy * y + k.cy)
}

fn bilinear(img: &image::GrayImage, x: f64, y: f64) -> Option<f64> {
    let (x0, y0) = (x.floor(), y.floor());
    if x0 < 0.0 || y0 < 0.0 || x0 + 1.0 >= img.width() as f64 || y0 + 1.0 >= img.height() as f64 {
        return None;
    }
    let (fx, fy, x0, y0) = (x - x0, y - y0, x0 as u32, y0 as u32);
    let p = |a: u32, b: u32| img.get_pixel(a, b)[0] as f64;
    let top = p(x0, y0) * (1.0 - fx) + p(x0 + 1, y0) * fx;
    let bottom = p(x0, y0 + 1) * (1.0 - fx) + p(x0 + 1, y0 + 1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

fn grey(frame: &RenderedFrame, i: usize) -> f64 {
    let p = &frame.rgb.data[3 * i..3 * i + 3];
    0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64
}

/// Mean absolute grey difference between a render and a photograph over the pixels the render
/// covers, and how many pixels that is.
fn photo_difference(k: &Intrinsics, frame: &RenderedFrame, photo: &image::GrayImage) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0);
    for v in 0..k.height as usize {
        for u in 0..k.width as usize {
            let i = v * k.width as usize + u;
            let (x, y) = photo_pixel(k, u, v);
            if let (true, Some(g)) = (frame.depth[i] > 0.0, bilinear(photo, x, y)) {
                sum += (grey(frame, i) - g).abs();
                n += 1;
            }
        }
    }
    (sum / n.max(1) as f64, n)
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q) as usize]
}

/// At home the render is photograph 0 through an ideal pinhole: mean grey difference under 4
/// levels (the 2x2 box filter and bilinear fetches blur edges; measured 1.5), and the depth the
/// sensor measured: median relative difference under 0.5 %, 90 % under 1 % (planar cells of 4 px
/// over a noisy depth map; measured 0.11 % and 0.31 %).
#[test]
fn fr1_desk_home_view_reproduces_photograph_0() {
    let Some(root) = tum::tum_root() else { return };
    let scene = load(&tum::fr1_desk_scene(false));
    let pose = poses(&root)[0];
    let d = scene.default_world_from_camera().inverse() * pose;
    assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9, "home is frame 0's pose");
    let (k, frame) = render(&scene, &pose);
    let (photo, depth) = photo(&root, 0);
    let (diff, covered) = photo_difference(&k, &frame, &photo);
    eprintln!("home: {covered} pixels covered, mean grey difference {diff:.2}");
    assert!(diff < 4.0, "mean grey difference {diff}");
    // Photograph 0 has depth on about 80 % of its pixels; edges lose a cell each side.
    assert!(covered > 200_000, "{covered} pixels covered");
    let mut relative = Vec::new();
    for v in 0..k.height as usize {
        for u in 0..k.width as usize {
            let z = frame.depth[v * k.width as usize + u] as f64;
            let (x, y) = photo_pixel(&k, u, v);
            let (x, y) = (x.round(), y.round());
            if z <= 0.0 || x < 0.0 || y < 0.0 || x >= k.width as f64 || y >= k.height as f64 {
                continue;
            }
            let measured = depth.get_pixel(x as u32, y as u32)[0] as f64 / DEPTH_SCALE;
            if measured > 0.0 {
                relative.push((z - measured).abs() / measured);
            }
        }
    }
    let (median, p90) = (percentile(relative.clone(), 0.5), percentile(relative, 0.9));
    eprintln!("home depth: median relative difference {median:.4}, 90 % {p90:.4}");
    assert!(median < 0.005 && p90 < 0.01, "depth: median {median}, 90 % {p90}");
}

/// Nine fused frames seen from frame k's pose look like photograph k, where the view from frame
/// 0's pose differs from photograph 8 several times more: the poses place each frame's surfaces
/// where its camera saw them. From frame 8's pose the fused scene covers more than frame 0 alone
/// (frames 1-8 saw the rest; measured 1.32 times as many pixels, bound 1.15).
#[test]
fn fr1_desk_fused_frames_agree_with_their_photographs() {
    /// Mean grey difference at frame k's own pose (measured 7.7 at frame 4 and 11.4 at frame 8:
    /// most surfaces keep photograph 0, seen from farther away the more frame k moved, so depth
    /// noise, pose error and exposure show more than at home), and how many times larger the
    /// wrong pose's must be (measured 4.2).
    const OWN_POSE: f64 = 15.0;
    const WRONG_POSE_FACTOR: f64 = 2.0;
    let Some(root) = tum::tum_root() else { return };
    let (fused, single) = (load(&tum::fr1_desk_scene(true)), load(&tum::fr1_desk_scene(false)));
    let poses = poses(&root);
    let mut own = Vec::new();
    for k in [4, 8] {
        let (intrinsics, frame) = render(&fused, &poses[k]);
        let (diff, covered) = photo_difference(&intrinsics, &frame, &photo(&root, k).0);
        eprintln!("frame {k}: {covered} pixels covered, mean grey difference {diff:.2}");
        assert!(diff < OWN_POSE && covered > 200_000, "frame {k}: difference {diff}, {covered} covered");
        own.push(diff);
    }
    let (intrinsics, at_0) = render(&fused, &poses[0]);
    let (wrong, _) = photo_difference(&intrinsics, &at_0, &photo(&root, 8).0);
    eprintln!("photograph 8 against the view from frame 0: {wrong:.2}");
    assert!(wrong > WRONG_POSE_FACTOR * own[1], "wrong pose {wrong} against {}", own[1]);
    let covered = |s: &Scene| render(s, &poses[8]).1.depth.iter().filter(|&&z| z > 0.0).count();
    let (f, s) = (covered(&fused), covered(&single));
    eprintln!("coverage at frame 8: fused {f}, frame 0 alone {s}");
    assert!(f as f64 > 1.15 * s as f64, "coverage at frame 8: fused {f}, single {s}");
}

/// `rgbd:DIR` with the scene.toml in the capture folder builds what the project's scene file does.
#[test]
fn a_capture_folder_with_its_scene_toml_builds_the_same_scene() {
    let Some(root) = tum::tum_root() else { return };
    let dir = tum::temp_dir("fr1-folder");
    let data = root.join("fr1_desk");
    for name in ["associations.txt", "frames_gt.txt"] {
        std::fs::copy(data.join(name), dir.join(name)).expect("copy");
    }
    for name in ["rgb", "depth"] {
        std::os::unix::fs::symlink(std::fs::canonicalize(data.join(name)).expect("path"), dir.join(name))
            .expect("link");
    }
    let file = std::fs::read_to_string(tum::fr1_desk_scene(false)).expect("scene file");
    let toml: String = file.lines().filter(|l| !l.starts_with("dir")).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.join("scene.toml"), toml).expect("write");
    let (a, b) = (load(&dir), load(&tum::fr1_desk_scene(false)));
    assert_eq!(a.triangle_count(), b.triangle_count());
    let pose = b.default_world_from_camera();
    assert_eq!(render(&a, &pose).1, render(&b, &pose).1);
    std::fs::remove_dir_all(&dir).expect("clean up");
}
