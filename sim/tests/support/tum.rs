//! Capture folders for the capture tests: a synthetic one in the TUM layout, written by the test
//! (a box face 1 m away in front of a wall 2 m away, photographs painted from closed-form world
//! colours), and the real TUM RGB-D frames of ../shared/data/tum through [`acr_testdata`] (TUM
//! RGB-D benchmark: Sturm, Engelhard, Endres, Burgard, Cremers, "A Benchmark for the Evaluation
//! of RGB-D SLAM Systems", IROS 2012; Creative Commons Attribution), which tests fail without
//! when CI=true.
#![allow(dead_code)] // each user takes a different part

use std::path::{Path, PathBuf};

use acr_protocol::Intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};

pub const WIDTH: u32 = 160;
pub const HEIGHT: u32 = 120;
pub const SCALE: f64 = 5000.0;
/// The box face: the plane z = 1 (world) over this x, y rectangle; the wall: z = 2 everywhere.
pub const BOX_Z: f64 = 1.0;
pub const WALL_Z: f64 = 2.0;
pub const BOX_HALF: [f64; 2] = [0.25, 0.15];
/// The check squares painted on both surfaces, metres.
const CHECK: f64 = 0.04;
/// Frame 1 stands this far to the right of frame 0 (world x), looking the same way.
pub const BASELINE_M: f64 = 0.3;

pub fn camera() -> Intrinsics {
    Intrinsics { fx: 150.0, fy: 150.0, cx: 79.5, cy: 59.5, width: WIDTH, height: HEIGHT, distortion: Vec::new() }
}

/// world_from_camera of synthetic frame `i` (frame 0's camera frame is the world).
pub fn pose(i: usize) -> Isometry3<f64> {
    Isometry3::translation(BASELINE_M * i as f64, 0.0, 0.0)
}

/// Where a world ray meets the synthetic scene: the distance along `d` (in its units) and the
/// point.
pub fn cast(o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Point3<f64>)> {
    let on_box = |p: &Point3<f64>| p.x.abs() <= BOX_HALF[0] && p.y.abs() <= BOX_HALF[1];
    for z in [BOX_Z, WALL_Z] {
        let t = (z - o.z) / d.z;
        let p = o + d * t;
        if t > 0.0 && (z == WALL_Z || on_box(&p)) {
            return Some((t, p));
        }
    }
    None
}

/// The colour of world point `p` in the photograph of frame `frame` (frame 1 is greener, so
/// tests can tell whose photograph a surface shows).
pub fn colour(p: &Point3<f64>, frame: usize) -> [u8; 3] {
    let check = ((p.x / CHECK).floor() + (p.y / CHECK).floor()).rem_euclid(2.0) as u8;
    let base = if p.z < 1.5 { [200, 80, 60] } else { [60, 90, 190] };
    let shade = 40 * check;
    [base[0] - shade, base[1] - shade / 2 + 30 * (frame % 2) as u8, base[2] - shade]
}

/// Writes a TUM-layout folder with `frames` synthetic frames and a scene.toml whose extra lines
/// are `toml_extra`; returns the folder.
pub fn write_synthetic(dir: &Path, frames: usize, toml_extra: &str) -> PathBuf {
    std::fs::create_dir_all(dir.join("rgb")).expect("rgb dir");
    std::fs::create_dir_all(dir.join("depth")).expect("depth dir");
    let k = camera();
    let (mut assoc, mut poses) = (String::new(), String::from("# stamp tx ty tz qx qy qz qw\n"));
    for f in 0..frames {
        let (mut rgb, mut depth) = (Vec::new(), Vec::new());
        let world_from_camera = pose(f);
        let origin = Point3::from(world_from_camera.translation.vector);
        for v in 0..HEIGHT {
            for u in 0..WIDTH {
                let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let (z, p) = cast(&origin, &(world_from_camera.rotation * ray)).expect("the wall is everywhere");
                rgb.extend(colour(&p, f));
                depth.push((z * SCALE).round() as u16);
            }
        }
        let stamp = 100.0 + f as f64 * 0.5;
        image::RgbImage::from_raw(WIDTH, HEIGHT, rgb)
            .expect("size")
            .save(dir.join(format!("rgb/{f}.png")))
            .expect("rgb");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(WIDTH, HEIGHT, depth)
            .expect("size")
            .save(dir.join(format!("depth/{f}.png")))
            .expect("depth");
        assoc += &format!("{stamp:.6} rgb/{f}.png {:.6} depth/{f}.png\n", stamp + 0.01);
        let t = world_from_camera.translation.vector;
        poses += &format!("{stamp:.6} {} {} {} 0 0 0 1\n", t.x, t.y, t.z);
    }
    std::fs::write(dir.join("associations.txt"), assoc).expect("associations");
    std::fs::write(dir.join("frames_gt.txt"), poses).expect("poses");
    let toml = format!("intrinsics = [150.0, 150.0, 79.5, 59.5]\ndepth_scale = {SCALE}\n{toml_extra}");
    std::fs::write(dir.join("scene.toml"), toml).expect("scene.toml");
    dir.to_owned()
}

pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("acr-sim-captures-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The TUM data folder ([`acr_testdata::root`]: missing, the test skips, or fails when CI=true).
pub fn tum_root() -> Option<PathBuf> {
    acr_testdata::root()
}

/// The project's scene files for fr1_desk (bench/scenes), which read the frames from the data
/// folder: frame 0 alone, and frames 0-8 fused.
pub fn fr1_desk_scene(fused: bool) -> PathBuf {
    let file = if fused { "fr1_desk_0-8.toml" } else { "fr1_desk_0.toml" };
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/scenes").join(file)
}
