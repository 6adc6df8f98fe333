//! Mesh scenes: a textured box room, written by the test as .glb, as .gltf (a base64 buffer and
//! an image file beside it) and as OBJ+MTL, renders with depth exact to half a quantisation step
//! against a closed-form ray cast and with the texture's colours where the closed form says; home
//! poses come from a scene.toml or the caller; bad files are typed errors.

#[path = "support/room.rs"]
mod room;

use std::path::{Path, PathBuf};

use acr_sim::{back_project, default_intrinsics, quantise_depth, Renderer, Rig, RigConfig, Scene, SceneSpec, SimError};
use nalgebra::{Isometry3, Point3};

const SCALE: f64 = 5000.0;
const STEP: usize = 4;
/// Checked pixels keep this many texels from a checker square's edges: the 2x2 sub-samples reach
/// 1/4 px from the centre and the bilinear fetch one texel, far under 1.5 texels at these scales.
const SQUARE_MARGIN: f64 = 1.5;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("acr-sim-meshes-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn load(path: &Path, home: Option<Isometry3<f64>>) -> Result<Scene, SimError> {
    Scene::load(&SceneSpec::Mesh(path.to_owned()), 1, home)
}

/// A second view: from another corner, looking up at the ceiling and the other walls.
fn other_view() -> Isometry3<f64> {
    let room = room::world_from_room();
    room::look_at(room * Point3::new(-1.2, 1.0, 0.8), room * Point3::new(1.9, -1.4, 2.2))
}

/// Renders `scene` from `pose` and checks every 4th pixel against the closed form: the depth of
/// pixels whose corners see one face, and the colour of pixels whose footprint lies in one
/// checker square (or on the untextured floor). Returns (depths, colours) checked.
fn check_room(scene: &Scene, pose: &Isometry3<f64>) -> (usize, usize) {
    /// Half a quantisation step plus f32 storage of metre-scale depths (under 1 um).
    const BOUND: f64 = 0.5 / SCALE + 1e-6;
    let k = default_intrinsics(640, 480);
    let frame = Renderer::new().render(scene, &k, pose, 2).expect("render");
    let origin = Point3::from(pose.translation.vector);
    // Camera-frame rays have z = 1, so the ray parameter is the depth.
    let cast = |u: f64, v: f64| room::cast(&origin, &(pose.rotation * back_project(&k, u, v, 1.0).coords));
    let (mut depths, mut colours) = (0, 0);
    for v in (STEP / 2..480).step_by(STEP) {
        for u in (STEP / 2..640).step_by(STEP) {
            let (face, truth, _) = cast(u as f64, v as f64);
            let corners =
                [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)].map(|(du, dv)| cast(u as f64 + du, v as f64 + dv));
            if corners.iter().any(|c| c.0 != face) {
                continue;
            }
            let i = v * 640 + u;
            let z = quantise_depth(frame.depth[i] as f64, SCALE) as f64 / SCALE;
            assert!((z - truth).abs() <= BOUND, "({u}, {v}) face {face}: depth {z} vs closed form {truth}");
            depths += 1;
            let rgb = &frame.rgb.data[3 * i..3 * i + 3];
            let expected = if face == room::FLOOR {
                Some(room::FLOOR_RGB)
            } else {
                let side = room::TEXTURE_SIDE as f64;
                let squares: Vec<(u32, u32)> = corners
                    .iter()
                    .filter_map(|&(_, _, [s, t])| {
                        let (x, y) = (s * side, t * side);
                        let q = room::SQUARE as f64;
                        let margin = |c: f64| (c - (c / q).floor() * q).min((c / q).ceil() * q - c);
                        (margin(x) > SQUARE_MARGIN && margin(y) > SQUARE_MARGIN)
                            .then(|| ((x / q) as u32, (y / q) as u32))
                    })
                    .collect();
                (squares.len() == 4 && squares.iter().all(|&s| s == squares[0]))
                    .then(|| room::square_rgb(squares[0].0, squares[0].1))
            };
            if let Some(expected) = expected {
                assert_eq!(rgb, expected, "({u}, {v}) face {face}: colour");
                colours += 1;
            }
        }
    }
    (depths, colours)
}

/// At least this many of the 19200 grid pixels are checked per view: all but those on a face's
/// edge for depth (measured 19065), and for colour those also inside one checker square
/// (measured 15000-15700).
const MIN_DEPTHS: usize = 18_500;
const MIN_COLOURS: usize = 13_000;

#[test]
fn glb_room_matches_the_closed_form_with_home_from_scene_toml() {
    let dir = temp_dir("glb");
    let glb = room::write_glb(&dir);
    room::write_scene_toml(&dir);
    let scene = load(&glb, None).expect("glb room");
    let home = scene.default_world_from_camera();
    let d = home.inverse() * room::home();
    assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9, "home from scene.toml: {home}");
    for pose in [home, other_view()] {
        let (depths, colours) = check_room(&scene, &pose);
        eprintln!("glb: {depths} depths, {colours} colours checked");
        assert!(depths >= MIN_DEPTHS && colours >= MIN_COLOURS, "{depths} depths, {colours} colours checked");
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// The same room with its buffer in a data URI and its image in a file named by an escaped URI
/// renders to the same bytes as the .glb.
#[test]
fn gltf_with_data_uri_and_image_file_renders_as_the_glb() {
    let dir = temp_dir("gltf");
    let (glb, gltf) = (room::write_glb(&dir), room::write_gltf(&dir));
    let k = default_intrinsics(320, 240);
    let pose = room::home();
    let render = |path: &Path| {
        let scene = load(path, Some(pose)).expect("room");
        Renderer::new().render(&scene, &k, &pose, 2).expect("render")
    };
    assert_eq!(render(&gltf), render(&glb));
    let (depths, colours) = check_room(&load(&gltf, Some(pose)).expect("room"), &other_view());
    assert!(depths >= MIN_DEPTHS && colours >= MIN_COLOURS, "{depths} depths, {colours} colours checked");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// OBJ+MTL: vertices in the world frame, v growing upwards, a diffuse texture and a plain `Kd`.
/// OBJ faces are two-sided, glTF's one-sided unless the material says otherwise: from 6 m
/// outside, the centre of the view meets the OBJ room's near wall (4.5 m away) and the glTF room's
/// far wall (7.5 m), seen through the near wall's back.
#[test]
fn obj_room_matches_the_closed_form() {
    let dir = temp_dir("obj");
    let (obj, glb) = (room::write_obj(&dir), room::write_glb(&dir));
    let scene = load(&obj, Some(room::home())).expect("obj room");
    for pose in [room::home(), other_view()] {
        let (depths, colours) = check_room(&scene, &pose);
        eprintln!("obj: {depths} depths, {colours} colours checked");
        assert!(depths >= MIN_DEPTHS && colours >= MIN_COLOURS, "{depths} depths, {colours} colours checked");
    }
    let room = room::world_from_room();
    let outside = room::look_at(room * Point3::new(0.0, -6.0, 1.2), room * Point3::new(0.0, 0.0, 1.2));
    let k = default_intrinsics(160, 120);
    let centre_depth = |path: &Path| {
        let scene = load(path, Some(outside)).expect("room");
        let frame = Renderer::new().render(&scene, &k, &outside, 1).expect("render");
        frame.depth[60 * 160 + 80] as f64
    };
    assert!((centre_depth(&obj) - 4.5).abs() < 1e-3, "OBJ: {}", centre_depth(&obj));
    assert!((centre_depth(&glb) - 7.5).abs() < 1e-3, "glTF: {}", centre_depth(&glb));
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// A rig on a mesh scene starts at the home it is given (over the scene.toml's) and sees the room.
#[test]
fn rig_home_from_the_caller_overrides_scene_toml() {
    let dir = temp_dir("rig");
    let glb = room::write_glb(&dir);
    room::write_scene_toml(&dir);
    let home = other_view();
    let x = RigConfig::default().hand_from_camera;
    let config = RigConfig {
        scene: format!("mesh:{}", glb.display()),
        home_world_from_camera: Some(home),
        noise: acr_sim::NoiseConfig::none(),
        width: 160,
        height: 120,
        ..RigConfig::default()
    };
    let mut rig = Rig::new(config).expect("rig");
    // Composed and inverted once: rounding of metre-scale products (1e-12).
    for at_home in [rig.world_from_camera(), rig.world_from_home() * x] {
        let d = at_home.inverse() * home;
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12, "{at_home} vs {home}");
    }
    let (_, depth) = rig.capture(true);
    assert!(depth.expect("depth").values().iter().all(|&z| z > 0), "a closed room: depth everywhere");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn missing_home_bad_scene_toml_and_bad_files_are_typed_errors() {
    let dir = temp_dir("errors");
    let glb = room::write_glb(&dir);
    assert!(matches!(load(&glb, None), Err(SimError::NoHomePose { .. })));
    std::fs::write(dir.join("scene.toml"), "hom = [0, 0, 0, 0, 0, 0, 1]\n").expect("write");
    let e = load(&glb, None).expect_err("unknown field");
    let text = e.to_string();
    assert!(matches!(e, SimError::SceneToml { .. }) && text.contains("scene.toml") && text.contains("hom"), "{text}");
    std::fs::write(dir.join("scene.toml"), "home = [0, 0, 0, 0, 0, 0, 3]\n").expect("write");
    let e = load(&glb, None).expect_err("bad quaternion");
    assert!(matches!(&e, SimError::SceneField { field: "home", .. }) && e.to_string().contains("scene.toml"), "{e}");
    let home = Some(room::home());
    assert!(matches!(load(&dir.join("absent.glb"), home), Err(SimError::SceneFile { .. })));
    assert!(matches!(load(&dir.join("absent.obj"), home), Err(SimError::SceneFile { .. })));
    std::fs::write(dir.join("junk.glb"), b"glTF\x02\0\0\0junk").expect("write");
    assert!(matches!(load(&dir.join("junk.glb"), home), Err(SimError::Mesh { .. })));
    assert!(matches!("mesh:room.stl".parse::<SceneSpec>(), Err(SimError::UnsupportedMesh { .. })));
    assert!(matches!("mesh:".parse::<SceneSpec>(), Err(SimError::EmptyScenePath { .. })));
    assert!(matches!("kitchen".parse::<SceneSpec>(), Err(SimError::UnknownScene { .. })));
    let spec: SceneSpec = format!("mesh:{}", glb.display()).parse().expect("spec");
    assert_eq!(spec.to_string().parse::<SceneSpec>().expect("round trip"), spec);
    std::fs::remove_dir_all(&dir).expect("clean up");
}
