//! The TUM RGB-D frames of `../shared/data/tum` for tests and benchmarks (TUM RGB-D benchmark:
//! Sturm, Engelhard, Endres, Burgard, Cremers, "A Benchmark for the Evaluation of RGB-D SLAM
//! Systems", IROS 2012; TUM, Creative Commons Attribution): where they are, their cameras, depth
//! scale and ground truth. Images are returned as paths: each user decodes them as its crate does.
//!
//! Also the one malformed image file the input-bound tests write ([`png_claiming`]).
//!
//! [`root`] is the rule every user keeps: a missing data folder skips the test, except under
//! `CI=true`, where the test fails.

use std::path::{Path, PathBuf};

use acr_protocol::Intrinsics;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// TUM depth units per metre.
pub const DEPTH_SCALE: f64 = 5000.0;
/// Width of every TUM image, px.
pub const WIDTH: u32 = 640;
/// Height of every TUM image, px.
pub const HEIGHT: u32 = 480;
/// The fr1 colour camera's distortion, k1 k2 p1 p2 k3 (the data folder's README).
pub const FR1_DISTORTION: [f64; 5] = [0.2624, -0.9531, -0.0054, 0.0026, 1.1633];

/// The data folder, `<workspace>/../shared/data/tum`, whether or not it exists (benchmarks check
/// it themselves and skip quietly).
pub fn folder() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/tum")
}

/// The data folder when it exists. Missing: `None` (the test skips, saying so) unless `CI=true`,
/// where it panics so that the test fails.
pub fn root() -> Option<PathBuf> {
    let root = folder();
    if root.is_dir() {
        return Some(root);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("TUM data folder {} is missing (CI=true: failing instead of skipping)", root.display());
    }
    eprintln!("skipping: TUM data folder {} is missing", root.display());
    None
}

/// The fr1 colour camera, with its distortion.
pub fn fr1_intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 517.3,
        fy: 516.5,
        cx: 318.6,
        cy: 255.3,
        width: WIDTH,
        height: HEIGHT,
        distortion: FR1_DISTORTION.to_vec(),
    }
}

/// The fr3 colour camera (no distortion).
pub fn fr3_intrinsics() -> Intrinsics {
    Intrinsics { fx: 535.4, fy: 539.2, cx: 320.1, cy: 247.6, width: WIDTH, height: HEIGHT, distortion: vec![] }
}

/// The numbers of a whitespace-separated line (words that are not numbers are left out).
pub fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().filter_map(|w| w.parse().ok()).collect()
}

/// `tx ty tz qx qy qz qw` (TUM's order) as the isometry it writes: world_from_camera in the
/// data files.
pub fn parse_pose(fields: &[f64]) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(fields[6], fields[3], fields[4], fields[5]));
    Isometry3::from_parts(Translation3::new(fields[0], fields[1], fields[2]), q)
}

/// One RGB-D capture: its colour and depth files and its ground-truth pose.
#[derive(Clone, Debug)]
pub struct Capture {
    /// The colour image.
    pub rgb: PathBuf,
    /// The depth image (16-bit, [`DEPTH_SCALE`] units per metre, 0 = no reading).
    pub depth: PathBuf,
    /// The colour camera's ground-truth pose.
    pub world_from_camera: Isometry3<f64>,
}

/// The 9 fr1_desk frames under `root`: associations.txt for the files, frames_gt.txt for the
/// poses (row k of each).
pub fn fr1_desk(root: &Path) -> Vec<Capture> {
    let dir = root.join("fr1_desk");
    let assoc = std::fs::read_to_string(dir.join("associations.txt")).expect("associations.txt");
    let gt = std::fs::read_to_string(dir.join("frames_gt.txt")).expect("frames_gt.txt");
    let poses: Vec<Vec<f64>> =
        gt.lines().filter(|l| !l.starts_with('#')).map(numbers).filter(|v| v.len() == 8).collect();
    assoc
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .zip(poses)
        .map(|(line, pose)| {
            let f: Vec<&str> = line.split_whitespace().collect();
            Capture { rgb: dir.join(f[1]), depth: dir.join(f[3]), world_from_camera: parse_pose(&pose[1..]) }
        })
        .collect()
}

/// fr3_cabinet keyframes `0..count` under `root`: raw_imgs/NNNN_rgb_raw.jpg,
/// depth_imgs/NNNN_depth_raw.png, truth_cam_poses.txt row k (stamp then pose).
pub fn fr3_cabinet(root: &Path, count: usize) -> Vec<Capture> {
    let dir = root.join("fr3_cabinet_keyframes");
    let truth = std::fs::read_to_string(dir.join("truth_cam_poses.txt")).expect("truth_cam_poses.txt");
    truth
        .lines()
        .map(numbers)
        .filter(|v| v.len() == 8)
        .take(count)
        .enumerate()
        .map(|(i, pose)| Capture {
            rgb: dir.join(format!("raw_imgs/{i:04}_rgb_raw.jpg")),
            depth: dir.join(format!("depth_imgs/{i:04}_depth_raw.png")),
            world_from_camera: parse_pose(&pose[1..]),
        })
        .collect()
}

/// Ground truth `ref_from_cur = inv(world_from_ref) * world_from_cur`.
pub fn truth(world_from_ref: &Isometry3<f64>, world_from_cur: &Isometry3<f64>) -> Isometry3<f64> {
    world_from_ref.inverse() * world_from_cur
}

/// Rotation (degrees) and translation (millimetres) error of an estimate against the truth.
pub fn pose_error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = truth.inverse() * estimate;
    (d.rotation.angle().to_degrees(), (estimate.translation.vector - truth.translation.vector).norm() * 1e3)
}

/// A tiny PNG whose header claims `width` x `height` RGB8 pixels: the signature, an IHDR with its
/// CRC, and the start of an IDAT that stops after two bytes. A reader that trusts the header
/// before checking it allocates `width * height * 3` bytes.
pub fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend_from_slice(&13u32.to_be_bytes());
    out.extend_from_slice(&ihdr);
    out.extend_from_slice(&crc32fast::hash(&ihdr).to_be_bytes());
    out.extend_from_slice(&1000u32.to_be_bytes());
    out.extend_from_slice(b"IDAT\x78\x9c");
    out
}
