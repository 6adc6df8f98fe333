//! Relative-pose solvers over matched points: PnP (AP3P RANSAC + LM refinement with inlier
//! re-selection), the five-point essential matrix, and homography decomposition with the
//! physically valid solution chosen. Every result is `ref_from_cur` (current -> reference camera).

use std::time::Instant;

use acr_protocol::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d;
use opencv::core::{no_array, Mat, Point2d, Point3d, TermCriteria, TermCriteria_COUNT, TermCriteria_EPS, Vector};
use opencv::prelude::*;
use thiserror::Error;

mod two_view;

pub use two_view::{choose_homography, five_point, homography, HomographyCandidate, TwoViewSettings, TwoViewSolution};

/// Iterations of OpenCV's iterative undistortion (its default of 5 leaves ~0.1 px at the corners
/// with strong radial distortion such as TUM fr1's).
const UNDISTORT_ITERATIONS: i32 = 30;
const UNDISTORT_EPSILON: f64 = 1e-12;
/// PnP inlier re-selection: robust standard deviations kept, and the floor in pixels.
const ADAPTIVE_SIGMAS: f64 = 4.0;
const ADAPTIVE_FLOOR_PX: f64 = 1.0;

/// Why a solver produced no pose.
#[derive(Debug, Error)]
pub enum GeometryError {
    /// OpenCV's solver failed.
    #[error("solver failed: {0}")]
    Solver(#[from] opencv::Error),
    /// RANSAC found no model.
    #[error("solver found no model")]
    NoModel,
    /// The model has too few inliers.
    #[error("{found} inliers, need at least {required}")]
    TooFewInliers {
        /// Inliers needed.
        required: usize,
        /// Inliers found.
        found: usize,
    },
    /// The pose is not finite.
    #[error("non-finite pose")]
    NonFinite,
    /// No decomposition of the homography is physical.
    #[error("no homography decomposition has the points in front of both cameras")]
    NoValidDecomposition,
}

fn mat_f64(rows: i32, cols: i32, data: &[f64]) -> opencv::Result<Mat> {
    Mat::new_rows_cols_with_data(rows, cols, data)?.try_clone()
}

/// The 3x3 camera matrix K.
pub fn camera_matrix(k: &Intrinsics) -> opencv::Result<Mat> {
    mat_f64(3, 3, &[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0])
}

/// Distortion coefficients as OpenCV wants them (an empty Mat for an ideal pinhole).
pub fn distortion(k: &Intrinsics) -> opencv::Result<Mat> {
    if k.has_distortion() {
        mat_f64(1, k.distortion.len() as i32, &k.distortion)
    } else {
        Ok(Mat::default())
    }
}

fn identity() -> opencv::Result<Mat> {
    mat_f64(3, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
}

fn points2(p: &[[f64; 2]]) -> Vector<Point2d> {
    p.iter().map(|q| Point2d::new(q[0], q[1])).collect()
}

fn points3(p: &[[f64; 3]]) -> Vector<Point3d> {
    p.iter().map(|q| Point3d::new(q[0], q[1], q[2])).collect()
}

/// Pixel positions to undistorted normalised image coordinates (x/z, y/z).
pub fn normalise(pixels: &[[f64; 2]], k: &Intrinsics) -> opencv::Result<Vec<[f64; 2]>> {
    if !k.has_distortion() {
        return Ok(pixels.iter().map(|p| [(p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy]).collect());
    }
    if pixels.is_empty() {
        return Ok(Vec::new());
    }
    let mut out = Vector::<Point2d>::new();
    let criteria = TermCriteria::new(TermCriteria_COUNT + TermCriteria_EPS, UNDISTORT_ITERATIONS, UNDISTORT_EPSILON)?;
    calib3d::undistort_points_iter(
        &points2(pixels),
        &mut out,
        &camera_matrix(k)?,
        &distortion(k)?,
        &no_array(),
        &no_array(),
        criteria,
    )?;
    Ok(out.iter().map(|p| [p.x, p.y]).collect())
}

/// Projects camera-frame points (already in the target camera) into pixels with distortion.
pub fn project(points: &[[f64; 3]], k: &Intrinsics) -> opencv::Result<Vec<[f64; 2]>> {
    if points.is_empty() {
        return Ok(Vec::new());
    }
    if !k.has_distortion() {
        return Ok(points.iter().map(|p| [k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy]).collect());
    }
    let zero = mat_f64(3, 1, &[0.0; 3])?;
    let mut out = Vector::<Point2d>::new();
    calib3d::project_points_def(&points3(points), &zero, &zero, &camera_matrix(k)?, &distortion(k)?, &mut out)?;
    Ok(out.iter().map(|p| [p.x, p.y]).collect())
}

fn vec3(m: &Mat) -> opencv::Result<Vector3<f64>> {
    Ok(Vector3::new(*m.at::<f64>(0)?, *m.at::<f64>(1)?, *m.at::<f64>(2)?))
}

fn mat3(m: &Mat) -> opencv::Result<Matrix3<f64>> {
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = *m.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(r)
}

fn isometry(rotation: &Matrix3<f64>, translation: Vector3<f64>) -> Result<Isometry3<f64>, GeometryError> {
    if !rotation.iter().chain(translation.iter()).all(|v| v.is_finite()) {
        return Err(GeometryError::NonFinite);
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(rotation));
    Ok(Isometry3::from_parts(Translation3::from(translation), rotation))
}

/// RANSAC and refinement settings for [`solve_pnp`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PnpSettings {
    /// RANSAC inlier threshold, reference pixels.
    pub threshold_px: f64,
    /// RANSAC confidence in (0, 1).
    pub confidence: f64,
    /// RANSAC iteration cap.
    pub iterations: u32,
    /// Inlier threshold after refinement, reference pixels.
    pub refine_threshold_px: f64,
    /// Refine-and-reselect rounds after RANSAC.
    pub refine_rounds: u32,
    /// Fewest inliers accepted.
    pub min_inliers: usize,
}

/// A PnP pose with its inliers (indices into the input) and how long each half took.
#[derive(Clone, Debug)]
pub struct PnpSolution {
    /// The pose.
    pub ref_from_cur: Isometry3<f64>,
    /// Inlier indices into the input points.
    pub inliers: Vec<usize>,
    /// Time of the RANSAC solve, ms.
    pub solve_ms: f64,
    /// Time of the refinement, ms.
    pub refine_ms: f64,
}

/// `ref_from_cur` from 3D points in the current camera and their pixels in the reference image
/// (distorted, with the reference's intrinsics). AP3P inside RANSAC, then Levenberg-Marquardt on
/// the inliers, re-selecting inliers at `refine_threshold_px` between rounds.
pub fn solve_pnp(
    cur_points: &[[f64; 3]],
    ref_pixels: &[[f64; 2]],
    reference: &Intrinsics,
    s: &PnpSettings,
) -> Result<PnpSolution, GeometryError> {
    let start = Instant::now();
    let k = camera_matrix(reference)?;
    let dist = distortion(reference)?;
    let object = points3(cur_points);
    let image = points2(ref_pixels);
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let mut ransac_inliers = Vector::<i32>::new();
    let found = calib3d::solve_pnp_ransac(
        &object,
        &image,
        &k,
        &dist,
        &mut rvec,
        &mut tvec,
        false,
        s.iterations.min(i32::MAX as u32) as i32,
        s.threshold_px as f32,
        s.confidence,
        &mut ransac_inliers,
        calib3d::SOLVEPNP_AP3P,
    )?;
    let mut inliers: Vec<usize> =
        ransac_inliers.iter().filter_map(|i| usize::try_from(i).ok()).filter(|&i| i < cur_points.len()).collect();
    if !found || inliers.len() < s.min_inliers.max(4) {
        return Err(GeometryError::TooFewInliers { required: s.min_inliers.max(4), found: inliers.len() });
    }
    let solve_ms = ms(start);
    let start = Instant::now();
    for round in 0..s.refine_rounds.max(1) {
        let obj: Vector<Point3d> = inliers.iter().map(|&i| object.get(i)).collect::<opencv::Result<_>>()?;
        let img: Vector<Point2d> = inliers.iter().map(|&i| image.get(i)).collect::<opencv::Result<_>>()?;
        calib3d::solve_pnp_refine_lm_def(&obj, &img, &k, &dist, &mut rvec, &mut tvec)?;
        if round + 1 == s.refine_rounds.max(1) {
            break;
        }
        let mut projected = Vector::<Point2d>::new();
        calib3d::project_points_def(&object, &rvec, &tvec, &k, &dist, &mut projected)?;
        let residuals: Vec<f64> =
            projected.iter().zip(image.iter()).map(|(p, q)| (p.x - q.x).hypot(p.y - q.y)).collect();
        let threshold =
            adaptive_threshold(&inliers.iter().map(|&i| residuals[i]).collect::<Vec<_>>(), s.refine_threshold_px);
        let reselected: Vec<usize> =
            residuals.iter().enumerate().filter(|(_, r)| **r < threshold).map(|(i, _)| i).collect();
        if reselected.len() < s.min_inliers.max(4) || reselected == inliers {
            break;
        }
        inliers = reselected;
    }
    let rotation = Rotation3::from_scaled_axis(vec3(&rvec)?);
    let ref_from_cur = isometry(rotation.matrix(), vec3(&tvec)?)?;
    Ok(PnpSolution { ref_from_cur, inliers, solve_ms, refine_ms: ms(start) })
}

/// Inlier re-selection threshold: `ADAPTIVE_SIGMAS` robust standard deviations (1.4826 x the
/// median absolute residual) of the current inliers, never above `ceiling_px` nor below
/// `ADAPTIVE_FLOOR_PX`. Clean data (the simulator) then keeps only its consistent points, while
/// noisy sensor data keeps the loose ceiling that measured best on TUM.
fn adaptive_threshold(inlier_residuals: &[f64], ceiling_px: f64) -> f64 {
    let mut r = inlier_residuals.to_vec();
    match median(&mut r) {
        Some(m) if m.is_finite() => (ADAPTIVE_SIGMAS * 1.4826 * m).clamp(ADAPTIVE_FLOOR_PX, ceiling_px),
        _ => ceiling_px,
    }
}

/// Median (the upper one for an even count), `None` for no values. Reorders `values`.
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    Some(*m)
}

fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}
