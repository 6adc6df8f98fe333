//! Loads the TUM RGB-D frames shipped in ../shared/data/tum (TUM RGB-D benchmark: Sturm,
//! Engelhard, Endres, Burgard, Cremers, "A Benchmark for the Evaluation of RGB-D SLAM Systems",
//! IROS 2012; Creative Commons Attribution) with their ground-truth poses.
#![allow(dead_code)] // each test binary uses a different part of this module

use std::path::{Path, PathBuf};

use acr_estimator::io::{load_depth, load_rgb};
use acr_protocol::{Frame, Intrinsics, PROTOCOL_VERSION};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// TUM depth units per metre.
pub const TUM_DEPTH_SCALE: f64 = 5000.0;
pub const WIDTH: u32 = 640;
pub const HEIGHT: u32 = 480;

/// The data folder, `<workspace>/../shared/data/tum`. Missing: `None` (the test skips) unless
/// CI=true, where it panics so the test fails.
pub fn data_root() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/tum");
    if root.is_dir() {
        return Some(root);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("TUM data folder {} is missing (CI=true: failing instead of skipping)", root.display());
    }
    eprintln!("skipping: TUM data folder {} is missing", root.display());
    None
}

/// fr1 colour camera (README of the data folder), with its distortion.
pub fn fr1_intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 517.3,
        fy: 516.5,
        cx: 318.6,
        cy: 255.3,
        width: WIDTH,
        height: HEIGHT,
        distortion: vec![0.2624, -0.9531, -0.0054, 0.0026, 1.1633],
    }
}

pub fn fr3_intrinsics() -> Intrinsics {
    Intrinsics { fx: 535.4, fy: 539.2, cx: 320.1, cy: 247.6, width: WIDTH, height: HEIGHT, distortion: vec![] }
}

/// `tx ty tz qx qy qz qw` as T_world_from_camera.
pub fn parse_pose(fields: &[f64]) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(fields[6], fields[3], fields[4], fields[5]));
    Isometry3::from_parts(Translation3::new(fields[0], fields[1], fields[2]), q)
}

/// One RGB-D capture with its ground-truth pose.
pub struct TumFrame {
    pub rgb_path: PathBuf,
    pub frame: Frame,
    pub world_from_cam: Isometry3<f64>,
}

fn frame(rgb: &Path, depth: &Path, intrinsics: Intrinsics, seq: u64) -> Frame {
    Frame {
        v: PROTOCOL_VERSION,
        rig: acr_protocol::RigId::from_static("tum"),
        seq,
        stamp_ns: 0,
        after_motion: seq,
        intrinsics,
        rgb: load_rgb(rgb).expect("rgb image"),
        depth: Some(load_depth(depth, TUM_DEPTH_SCALE).expect("depth image")),
    }
}

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().filter_map(|w| w.parse().ok()).collect()
}

/// The 9 fr1_desk frames: associations.txt for the files, frames_gt.txt for the poses.
pub fn fr1_desk(root: &Path, intrinsics: &Intrinsics) -> Vec<TumFrame> {
    let dir = root.join("fr1_desk");
    let assoc = std::fs::read_to_string(dir.join("associations.txt")).expect("associations.txt");
    let gt = std::fs::read_to_string(dir.join("frames_gt.txt")).expect("frames_gt.txt");
    let poses: Vec<Vec<f64>> =
        gt.lines().filter(|l| !l.starts_with('#')).map(numbers).filter(|v| v.len() == 8).collect();
    assoc
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .zip(poses)
        .enumerate()
        .map(|(i, (line, pose))| {
            let f: Vec<&str> = line.split_whitespace().collect();
            let (rgb, depth) = (dir.join(f[1]), dir.join(f[3]));
            TumFrame {
                frame: frame(&rgb, &depth, intrinsics.clone(), i as u64 + 1),
                rgb_path: rgb,
                world_from_cam: parse_pose(&pose[1..]),
            }
        })
        .collect()
}

/// fr3_cabinet keyframes `0..count`: raw_imgs/NNNN_rgb_raw.jpg, depth_imgs/NNNN_depth_raw.png,
/// truth_cam_poses.txt row k (stamp then pose).
pub fn fr3_cabinet(root: &Path, count: usize) -> Vec<TumFrame> {
    let dir = root.join("fr3_cabinet_keyframes");
    let truth = std::fs::read_to_string(dir.join("truth_cam_poses.txt")).expect("truth_cam_poses.txt");
    truth
        .lines()
        .map(numbers)
        .filter(|v| v.len() == 8)
        .take(count)
        .enumerate()
        .map(|(i, pose)| {
            let rgb = dir.join(format!("raw_imgs/{i:04}_rgb_raw.jpg"));
            let depth = dir.join(format!("depth_imgs/{i:04}_depth_raw.png"));
            TumFrame {
                frame: frame(&rgb, &depth, fr3_intrinsics(), i as u64 + 1),
                rgb_path: rgb,
                world_from_cam: parse_pose(&pose[1..]),
            }
        })
        .collect()
}

/// Ground truth ref_from_cur = inv(T_w_ref) * T_w_cur.
pub fn truth(reference: &TumFrame, current: &TumFrame) -> Isometry3<f64> {
    reference.world_from_cam.inverse() * current.world_from_cam
}

/// Rotation (degrees) and translation (millimetres) error of an estimate against the truth.
pub fn pose_error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = truth.inverse() * estimate;
    (d.rotation.angle().to_degrees(), (estimate.translation.vector - truth.translation.vector).norm() * 1e3)
}
