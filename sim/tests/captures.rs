//! Capture scenes from a synthetic TUM-layout folder the test writes (a box face 1 m in front of a
//! wall 2 m away, photographs painted from closed-form colours): the home view is the photograph
//! with its depth, no triangle joins surfaces across a depth jump, holes show no depth and the
//! neutral grey, a second frame adds only what the first did not see, and bad folders and
//! scene.toml fields are typed errors naming the file and field.

#[path = "support/tum.rs"]
mod tum;

use std::path::Path;

use acr_sim::scene::NEUTRAL_GREY;
use acr_sim::{back_project, RenderedFrame, Renderer, Scene, SceneSpec, SimError};
use nalgebra::{Isometry3, Point3};

fn load(path: &Path) -> Result<Scene, SimError> {
    Scene::load(&SceneSpec::Rgbd(path.to_owned()), 1, None)
}

fn render(scene: &Scene, world_from_camera: &Isometry3<f64>, supersampling: u32) -> RenderedFrame {
    let k = scene.camera().expect("a capture has its camera").clone();
    Renderer::new().render(scene, &k, world_from_camera, supersampling).expect("render")
}

/// The closed-form depth and world point on pixel (u, v)'s ray from `world_from_camera`.
fn truth(world_from_camera: &Isometry3<f64>, u: usize, v: usize) -> (f64, Point3<f64>) {
    let ray = back_project(&tum::camera(), u as f64, v as f64, 1.0).coords;
    tum::cast(&Point3::from(world_from_camera.translation.vector), &(world_from_camera.rotation * ray)).expect("hit")
}

/// Pixel (u, v) and all within `r` pixels see the same plane from `world_from_camera`.
fn one_plane(world_from_camera: &Isometry3<f64>, u: usize, v: usize, r: usize) -> bool {
    let z = truth(world_from_camera, u, v).1.z;
    let (w, h) = (tum::WIDTH as usize, tum::HEIGHT as usize);
    (u.saturating_sub(r)..=(u + r).min(w - 1))
        .all(|x| (v.saturating_sub(r)..=(v + r).min(h - 1)).all(|y| truth(world_from_camera, x, y).1.z == z))
}

/// At home, through the capture's own camera with one sample a pixel, each pixel's texel is the
/// photograph's pixel: colours within one grey level (the fixed-point texel coordinate may land
/// a 1/256 texel short of the centre) and depths those of the capture (f32 storage) on planes.
/// Pixels within a grid cell and one pixel of the box's edge are left out (there the mesh is
/// broken), and so is the image's outer ring, whose centres lie on the mesh's outer edges.
#[test]
fn home_view_is_the_photograph_with_its_depth() {
    let dir = tum::write_synthetic(&tum::temp_dir("home"), 1, "");
    let scene = load(&dir).expect("scene");
    assert_eq!(scene.default_world_from_camera(), tum::pose(0));
    let frame = render(&scene, &tum::pose(0), 1);
    let mut checked = 0;
    for v in 1..tum::HEIGHT as usize - 1 {
        for u in 1..tum::WIDTH as usize - 1 {
            if !one_plane(&tum::pose(0), u, v, 5) {
                continue;
            }
            let i = v * tum::WIDTH as usize + u;
            let (z, p) = truth(&tum::pose(0), u, v);
            let expected = tum::colour(&p, 0);
            let rgb = &frame.rgb.data[3 * i..3 * i + 3];
            assert!(rgb.iter().zip(expected).all(|(&a, b)| a.abs_diff(b) <= 1), "({u}, {v}): {rgb:?} vs {expected:?}");
            let quantised = (z * tum::SCALE).round() / tum::SCALE;
            assert!((frame.depth[i] as f64 - quantised).abs() < 1e-6, "({u}, {v}): depth {} vs {z}", frame.depth[i]);
            checked += 1;
        }
    }
    assert!(checked > 12_000, "only {checked} of 19200 pixels checked");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// Seen from 0.3 m to the right, every rendered depth lies on the box face or the wall (a
/// triangle spanning the jump would put points in between), and the wall the box hid from the
/// capture is a hole: no depth, the neutral grey.
#[test]
fn no_triangle_joins_a_depth_jump_and_holes_are_neutral() {
    /// Vertices are quantised to 0.2 mm and pixels interpolate planes: 1 mm is far inside the 1 m jump.
    const ON_PLANE_M: f64 = 1e-3;
    let dir = tum::write_synthetic(&tum::temp_dir("jump"), 1, "");
    let scene = load(&dir).expect("scene");
    let side = tum::pose(1);
    let frame = render(&scene, &side, 2);
    let k = tum::camera();
    let (w, h) = (tum::WIDTH as usize, tum::HEIGHT as usize);
    let (mut holes, mut surface) = (0, 0);
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let z = frame.depth[v * w + u] as f64;
            if z > 0.0 {
                let p = side * back_project(&k, u as f64, v as f64, z);
                let on = (p.z - tum::BOX_Z).abs() < ON_PLANE_M || (p.z - tum::WALL_Z).abs() < ON_PLANE_M;
                assert!(on, "({u}, {v}): a point at world z {} between the surfaces", p.z);
                surface += 1;
            } else if (v - 1..=v + 1).all(|y| (u - 1..=u + 1).all(|x| frame.depth[y * w + x] == 0.0)) {
                let i = 3 * (v * w + u);
                assert_eq!(frame.rgb.data[i..i + 3], NEUTRAL_GREY, "({u}, {v}): a hole's colour");
                holes += 1;
            }
        }
    }
    // The wall hidden from frame 0 and seen from here: 0.3 m of it, about 22 px wide and 45 px
    // tall in this view (150 px focal length, 2 m away).
    assert!(holes > 300, "{holes} hole pixels");
    // The rest of the 18644 inner pixels but that strip, the 22 px beyond frame 0's right edge and
    // the gaps along the box's edges.
    assert!(surface > 13_000, "{surface} surface pixels");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// Fusing frame 1 (0.3 m to the right, its photograph greener) adds the wall it sees behind the
/// box's left edge and the strip beyond the right edge of frame 0, and leaves frame 0's surfaces
/// alone: at home, pixels frame 0 covers keep frame 0's colours and depths exactly, except within
/// 6 px (a grid cell and the 2x2 footprint) of frame 0's holes and of the image's right edge,
/// where frame 1's cells overlap frame 0's by up to a cell.
#[test]
fn a_second_frame_adds_only_what_the_first_did_not_see() {
    let single = load(&tum::write_synthetic(&tum::temp_dir("single"), 1, "")).expect("scene");
    let dir = tum::write_synthetic(&tum::temp_dir("fused"), 2, "");
    let fused = load(&dir).expect("scene");
    let (w, h) = (tum::WIDTH as usize, tum::HEIGHT as usize);
    let covered = |f: &RenderedFrame| f.depth.iter().filter(|&&z| z > 0.0).count();
    // From frame 1's pose the fused scene covers what frame 1 saw: all but the depth-jump gaps.
    let (s1, f1) = (render(&single, &tum::pose(1), 2), render(&fused, &tum::pose(1), 2));
    assert!(covered(&f1) > covered(&s1) + 1500, "coverage at frame 1: {} fused, {} single", covered(&f1), covered(&s1));
    assert!(covered(&f1) as f64 > 0.97 * (w * h) as f64, "fused coverage at frame 1: {}", covered(&f1));
    // What only the fused scene shows from frame 1's pose is frame 1's photograph: 30 levels greener
    // than frame 0's colours there (the check pattern is the same in both).
    let (mut only_fused, mut greener) = (0, 0.0);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if s1.depth[i] == 0.0 && f1.depth[i] > 0.0 {
                let frame0_green = tum::colour(&truth(&tum::pose(1), u, v).1, 0)[1] as f64;
                greener += f1.rgb.data[3 * i + 1] as f64 - frame0_green;
                only_fused += 1;
            }
        }
    }
    assert!(only_fused > 1500 && greener / only_fused as f64 > 20.0, "{only_fused} pixels, {greener} greener");
    // At home, frame 0's surfaces keep frame 0's photograph.
    let (s0, f0) = (render(&single, &tum::pose(0), 2), render(&fused, &tum::pose(0), 2));
    let near_hole = |x: usize, y: usize| {
        (y.saturating_sub(6)..=(y + 6).min(h - 1))
            .any(|b| (x.saturating_sub(6)..=(x + 6).min(w - 1)).any(|a| s0.depth[b * w + a] == 0.0))
    };
    let mut same = 0;
    for v in 0..h {
        for u in (0..w - 6).filter(|&u| !near_hole(u, v)) {
            let i = v * w + u;
            assert_eq!(f0.rgb.data[3 * i..3 * i + 3], s0.rgb.data[3 * i..3 * i + 3], "({u}, {v})");
            assert_eq!(f0.depth[i], s0.depth[i], "({u}, {v})");
            same += 1;
        }
    }
    assert!(same > 12_000, "only {same} pixels compared");
    // Frame 1 added cells, but far fewer than a whole second mesh.
    let added = fused.triangle_count() - single.triangle_count();
    assert!(added > 0 && added < single.triangle_count() / 2, "{added} triangles added to {}", single.triangle_count());
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn bad_folders_and_fields_are_typed_errors_naming_file_and_field() {
    let field = |extra: &str, name: &str| {
        let dir = tum::write_synthetic(&tum::temp_dir(&format!("field-{name}")), 1, extra);
        let e = load(&dir).expect_err(extra);
        let text = e.to_string();
        assert!(text.contains("scene.toml") && text.contains(name), "{extra}: {text}");
        std::fs::remove_dir_all(&dir).expect("clean up");
        e
    };
    assert!(matches!(field("frame = [0]\n", "frame"), SimError::SceneToml { .. }));
    assert!(matches!(field("frames = [3]\n", "frames"), SimError::SceneField { field: "frames", .. }));
    assert!(matches!(field("frames = [0, 0]\n", "frames"), SimError::SceneField { field: "frames", .. }));
    assert!(matches!(field("frames = []\n", "frames"), SimError::SceneField { field: "frames", .. }));
    assert!(matches!(field("grid_step = 0\n", "grid_step"), SimError::SceneField { field: "grid_step", .. }));
    assert!(matches!(field("distortion = [0.1, 0.2, 0.3]\n", "distortion"), SimError::SceneField { .. }));

    let dir = tum::write_synthetic(&tum::temp_dir("files"), 1, "dir = \"nowhere\"\n");
    let e = load(&dir).expect_err("no folder");
    assert!(matches!(&e, SimError::SceneFile { path, .. } if path.starts_with(dir.join("nowhere"))), "{e}");
    std::fs::remove_dir_all(&dir).expect("clean up");
    let dir = tum::write_synthetic(&tum::temp_dir("files"), 1, "");
    let toml = std::fs::read_to_string(dir.join("scene.toml")).expect("read");
    std::fs::write(dir.join("scene.toml"), toml.replace("depth_scale = 5000", "depth_scale = -5000")).expect("write");
    assert!(matches!(load(&dir), Err(SimError::SceneField { field: "depth_scale", .. })));
    std::fs::write(dir.join("scene.toml"), toml.replace("150.0, 150.0", "0.0, 150.0")).expect("write");
    assert!(matches!(load(&dir), Err(SimError::SceneField { field: "intrinsics", .. })));
    std::fs::write(dir.join("scene.toml"), &toml).expect("write");
    assert!(matches!(load(&dir.join("absent")), Err(SimError::SceneFile { .. })));
    let assoc = std::fs::read_to_string(dir.join("associations.txt")).expect("read");
    std::fs::write(dir.join("associations.txt"), format!("# comment\n{assoc}100.5 rgb/0.png\n")).expect("write");
    let e = load(&dir).expect_err("short row");
    assert!(matches!(&e, SimError::SceneData { line: 3, .. }) && e.to_string().contains("associations.txt"), "{e}");
    std::fs::write(dir.join("associations.txt"), assoc.replace("100.000000 ", "101.000000 ")).expect("write");
    assert!(matches!(load(&dir), Err(SimError::SceneData { line: 1, .. })), "no pose for the stamp");
    std::fs::write(dir.join("associations.txt"), &assoc).expect("write");
    // A photograph whose header claims 30000 x 30000 is refused from the header, not decoded.
    let rgb = std::fs::read(dir.join("rgb/0.png")).expect("read");
    std::fs::write(dir.join("rgb/0.png"), acr_testdata::png_claiming(30_000, 30_000)).expect("write");
    let e = load(&dir).expect_err("huge photograph");
    let text = e.to_string();
    assert!(matches!(&e, SimError::ImageContent { .. }) && text.contains("30000x30000"), "{text}");
    assert!(text.contains("before decoding"), "{text}");
    std::fs::write(dir.join("rgb/0.png"), rgb).expect("write");
    image::GrayImage::new(tum::WIDTH, tum::HEIGHT).save(dir.join("depth/0.png")).expect("write");
    assert!(matches!(load(&dir), Err(SimError::ImageContent { .. })), "8-bit depth");
    std::fs::remove_file(dir.join("frames_gt.txt")).expect("remove");
    let e = load(&dir).expect_err("no poses");
    assert!(matches!(&e, SimError::SceneFile { .. }) && e.to_string().contains("frames_gt.txt"), "{e}");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// A scene TOML file may live apart from its frames (`dir`, relative to the file): the same
/// scene as the folder's own scene.toml.
#[test]
fn a_scene_file_elsewhere_names_its_folder() {
    let root = tum::temp_dir("elsewhere");
    tum::write_synthetic(&root.join("capture"), 1, "");
    let toml = std::fs::read_to_string(root.join("capture/scene.toml")).expect("read");
    std::fs::write(root.join("mine.toml"), format!("dir = \"capture\"\n{toml}")).expect("write");
    let (a, b) = (load(&root.join("capture")).expect("folder"), load(&root.join("mine.toml")).expect("file"));
    assert_eq!(a.triangle_count(), b.triangle_count());
    assert_eq!(render(&a, &tum::pose(0), 1), render(&b, &tum::pose(0), 1));
    std::fs::remove_dir_all(&root).expect("clean up");
}
