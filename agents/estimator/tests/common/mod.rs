//! The TUM RGB-D frames of ../shared/data/tum (TUM RGB-D benchmark: Sturm, Engelhard, Endres,
//! Burgard, Cremers, "A Benchmark for the Evaluation of RGB-D SLAM Systems", IROS 2012; Creative
//! Commons Attribution) as estimator frames: [`acr_testdata`] says where the files and poses are,
//! the estimator's own image reader decodes them.
#![allow(dead_code)] // each test binary uses a different part of this module

use std::path::PathBuf;

use acr_estimator::io::{load_depth, load_rgb};
use acr_protocol::{Frame, Intrinsics, PROTOCOL_VERSION};
pub use acr_testdata::{fr1_intrinsics, fr3_intrinsics, pose_error, root as data_root, Capture};
use nalgebra::Isometry3;

/// One RGB-D capture with its ground-truth pose.
pub struct TumFrame {
    pub rgb_path: PathBuf,
    pub frame: Frame,
    pub world_from_cam: Isometry3<f64>,
}

fn frame(capture: Capture, intrinsics: Intrinsics, seq: u64) -> TumFrame {
    let frame = Frame {
        v: PROTOCOL_VERSION,
        rig: acr_protocol::RigId::from_static("tum"),
        seq,
        stamp_ns: 0,
        after_motion: seq,
        intrinsics,
        rgb: load_rgb(&capture.rgb).expect("rgb image"),
        depth: Some(load_depth(&capture.depth, acr_testdata::DEPTH_SCALE).expect("depth image")),
    };
    TumFrame { rgb_path: capture.rgb, frame, world_from_cam: capture.world_from_camera }
}

/// The 9 fr1_desk frames, seq 1..9.
pub fn fr1_desk(root: &std::path::Path, intrinsics: &Intrinsics) -> Vec<TumFrame> {
    let captures = acr_testdata::fr1_desk(root).into_iter();
    captures.enumerate().map(|(i, c)| frame(c, intrinsics.clone(), i as u64 + 1)).collect()
}

/// fr3_cabinet keyframes `0..count`, seq 1..
pub fn fr3_cabinet(root: &std::path::Path, count: usize) -> Vec<TumFrame> {
    let captures = acr_testdata::fr3_cabinet(root, count).into_iter();
    captures.enumerate().map(|(i, c)| frame(c, fr3_intrinsics(), i as u64 + 1)).collect()
}

/// Ground truth ref_from_cur = inv(T_w_ref) * T_w_cur.
pub fn truth(reference: &TumFrame, current: &TumFrame) -> Isometry3<f64> {
    acr_testdata::truth(&reference.world_from_cam, &current.world_from_cam)
}
