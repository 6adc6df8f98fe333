//! The two-view solvers, on normalised points without depth: the five-point essential matrix (with
//! a pure rotation recognised first) and the homography, decomposed and its valid solution chosen.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Rect, Vector, CV_64F};
use opencv::prelude::*;

use super::{identity, isometry, mat3, median, points2, vec3, GeometryError};

/// Fraction of inliers that must lie in front of both cameras for a homography decomposition to
/// count as physically valid.
const VISIBLE_FRACTION: f64 = 0.9;
/// Triangulated points farther than this many baselines are left out of the cheirality vote: at
/// 1e5, a 0.1 mm baseline still counts points out to 10 m.
const CHEIRALITY_DISTANCE_BASELINES: f64 = 1e5;
/// How far from orthonormal (Frobenius norm of HᵀH - I) a scaled homography may be and still be
/// read as a pure rotation. H = R + t nᵀ/d puts it near 2|t|/d: 0.002 is about 1.5 mm at 1.5 m,
/// half a pixel of feature displacement at 640x480, where a direction is noise anyway.
const PURE_ROTATION_TOLERANCE: f64 = 0.002;
/// Below this |t/d| OpenCV reports a homography as a pure rotation (zero normal, zero
/// translation): near convergence, where no plane and no scale can be recovered or are needed.
const PURE_ROTATION_T_OVER_D: f64 = 1e-9;

/// RANSAC settings for the two-view solvers, thresholds in normalised image units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoViewSettings {
    /// RANSAC inlier threshold, normalised image units.
    pub threshold: f64,
    /// Fewer RANSAC inliers than this is a failure before any decomposition.
    pub min_inliers: usize,
    /// RANSAC confidence in (0, 1).
    pub confidence: f64,
    /// RANSAC iteration cap.
    pub iterations: u32,
}

/// A two-view pose: `ref_from_cur` (unit translation for the essential matrix) and inliers.
#[derive(Clone, Debug)]
pub struct TwoViewSolution {
    /// The pose (unit translation for the essential matrix).
    pub ref_from_cur: Isometry3<f64>,
    /// Inlier indices into the input points.
    pub inliers: Vec<usize>,
}

fn mask_indices(mask: &Mat, n: usize) -> opencv::Result<Vec<usize>> {
    if mask.empty() {
        return Ok(Vec::new());
    }
    let bytes = mask.data_bytes()?;
    Ok(bytes.iter().take(n).enumerate().filter(|(_, &b)| b != 0).map(|(i, _)| i).collect())
}

/// Five-point essential matrix (RANSAC) and cheirality check on normalised points.
/// `recoverPose(E, p1, p2)` returns `x2 = R x1 + t`; with p1 = current and p2 = reference that is
/// exactly `ref_from_cur`. The translation is a unit direction.
pub fn five_point(
    cur: &[[f64; 2]],
    reference: &[[f64; 2]],
    s: &TwoViewSettings,
) -> Result<TwoViewSolution, GeometryError> {
    let (p1, p2) = (points2(cur), points2(reference));
    let eye = identity()?;
    let solve = |method: i32| -> Result<TwoViewSolution, GeometryError> {
        let mut mask = Mat::default();
        let e = calib3d::find_essential_mat(
            &p1,
            &p2,
            &eye,
            method,
            s.confidence,
            s.threshold,
            s.iterations.min(i32::MAX as u32) as i32,
            &mut mask,
        )?;
        // Several stacked 3x3 solutions may come back; the first ranks best.
        if e.rows() < 3 || e.cols() != 3 {
            return Err(GeometryError::NoModel);
        }
        let e = Mat::roi(&e, Rect::new(0, 0, 3, 3))?.try_clone()?;
        let mut r = Mat::default();
        let mut t = Mat::default();
        // The essential matrix's inlier mask goes in; those in front of both cameras come out.
        // (The overload without a distance keeps only points within 50 baselines: with a 5 mm
        // baseline that is nothing beyond 25 cm, and every point of a near-converged view failed.)
        let mut triangulated = Mat::default();
        calib3d::recover_pose_triangulated(
            &e,
            &p1,
            &p2,
            &eye,
            &mut r,
            &mut t,
            CHEIRALITY_DISTANCE_BASELINES,
            &mut mask,
            &mut triangulated,
        )?;
        let inliers = mask_indices(&mask, cur.len())?;
        if inliers.len() < s.min_inliers {
            return Err(GeometryError::TooFewInliers { required: s.min_inliers, found: inliers.len() });
        }
        let t = vec3(&t)?;
        let norm = t.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(GeometryError::NonFinite);
        }
        Ok(TwoViewSolution { ref_from_cur: isometry(&mat3(&r)?, t / norm)?, inliers })
    };
    // USAC_ACCURATE refits E on its inliers (plain RANSAC keeps a minimal-sample model that can sit
    // ~1 deg off along the rotation/translation ambiguity); on a plane seen under pure translation
    // its degeneracy handling finds no usable model, and RANSAC's answer is the one there is.
    // Near convergence the translation vanishes; every E = [t]x R then fits and the five-point
    // samples are degenerate. A homography that is a rotation identifies that case first.
    pure_rotation(&p1, &p2, cur.len(), s).or_else(|_| solve(calib3d::USAC_ACCURATE)).or_else(|_| solve(calib3d::RANSAC))
}

/// Two views related by the infinite homography, H = R in normalised coordinates, within
/// [`PURE_ROTATION_TOLERANCE`]: the nearest rotation is the estimate, with a zero translation
/// (no direction can be known from a baseline this small).
fn pure_rotation(
    p1: &Vector<Point2d>,
    p2: &Vector<Point2d>,
    n: usize,
    s: &TwoViewSettings,
) -> Result<TwoViewSolution, GeometryError> {
    let mut mask = Mat::default();
    let iterations = s.iterations.min(i32::MAX as u32) as i32;
    let h = calib3d::find_homography_ext(p1, p2, calib3d::RANSAC, s.threshold, &mut mask, iterations, s.confidence)?;
    if h.rows() != 3 || h.cols() != 3 || h.typ() != CV_64F {
        return Err(GeometryError::NoModel);
    }
    let inliers = mask_indices(&mask, n)?;
    if inliers.len() < s.min_inliers {
        return Err(GeometryError::TooFewInliers { required: s.min_inliers, found: inliers.len() });
    }
    let h = mat3(&h)?;
    let det = h.determinant();
    if !(det.is_finite() && det > 0.0) {
        return Err(GeometryError::NoModel);
    }
    let r = h / det.cbrt();
    if (r.transpose() * r - Matrix3::identity()).norm() > PURE_ROTATION_TOLERANCE {
        return Err(GeometryError::NoModel);
    }
    let nearest = Rotation3::from_matrix(&r);
    Ok(TwoViewSolution { ref_from_cur: isometry(nearest.matrix(), Vector3::zeros())?, inliers })
}

/// One decomposition of `H = R + t n^T / d` (plane `n . X = d` in the current camera).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HomographyCandidate {
    /// The rotation `R`.
    pub rotation: Matrix3<f64>,
    /// Translation divided by the plane distance.
    pub t_over_d: Vector3<f64>,
    /// The plane's unit normal `n`, current camera.
    pub normal: Vector3<f64>,
}

/// Picks the physically valid decomposition: at least `VISIBLE_FRACTION` of the inliers in
/// front of both cameras, then the candidate whose plane best fits the measured 3D points (the
/// smallest relative spread of `n . X`). Returns its index and the plane distance, the median of
/// `n . X` (the median depth for a fronto-parallel plane).
pub fn choose_homography(
    candidates: &[HomographyCandidate],
    cur: &[[f64; 2]],
    reference: &[[f64; 2]],
    cur_points: &[[f64; 3]],
) -> Option<(usize, f64)> {
    let visible = |c: &HomographyCandidate| {
        let n2 = c.rotation * c.normal;
        // Distance of the plane from the reference camera relative to d: 1 + n . (R^T t / d).
        let d2 = 1.0 + c.normal.dot(&(c.rotation.transpose() * c.t_over_d));
        let ok = cur
            .iter()
            .zip(reference)
            .filter(|(a, b)| {
                let (x1, x2) = (Vector3::new(a[0], a[1], 1.0), Vector3::new(b[0], b[1], 1.0));
                c.normal.dot(&x1) > 0.0 && d2 / n2.dot(&x2) > 0.0
            })
            .count();
        ok as f64 >= VISIBLE_FRACTION * cur.len() as f64
    };
    if let Some(i) = candidates.iter().position(|c| c.t_over_d.norm() < PURE_ROTATION_T_OVER_D) {
        // Any plane distance gives the same zero translation.
        return Some((i, 1.0));
    }
    candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| visible(c))
        .filter_map(|(i, c)| {
            let mut d: Vec<f64> = cur_points.iter().map(|p| c.normal.dot(&Point3::from(*p).coords)).collect();
            let med = median(&mut d)?;
            if med.is_nan() || med <= 0.0 {
                return None;
            }
            let mut dev: Vec<f64> = d.iter().map(|v| (v - med).abs()).collect();
            Some((i, med, median(&mut dev)? / med))
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(i, med, _)| (i, med))
}

/// Homography (RANSAC) on normalised points, decomposed, the valid solution chosen with
/// [`choose_homography`] and its translation scaled to metres. `cur_points` are the 3D current
/// points of the same matches where depth had a reading. Also returns H (normalised coordinates).
pub fn homography(
    cur: &[[f64; 2]],
    reference: &[[f64; 2]],
    cur_points: &[Option<[f64; 3]>],
    s: &TwoViewSettings,
) -> Result<(TwoViewSolution, Matrix3<f64>), GeometryError> {
    let mut mask = Mat::default();
    let h = calib3d::find_homography_ext(
        &points2(cur),
        &points2(reference),
        calib3d::RANSAC,
        s.threshold,
        &mut mask,
        s.iterations.min(i32::MAX as u32) as i32,
        s.confidence,
    )?;
    if h.rows() != 3 || h.cols() != 3 || h.typ() != CV_64F {
        return Err(GeometryError::NoModel);
    }
    let inliers = mask_indices(&mask, cur.len())?;
    if inliers.len() < s.min_inliers {
        return Err(GeometryError::TooFewInliers { required: s.min_inliers, found: inliers.len() });
    }
    let mut rotations = Vector::<Mat>::new();
    let mut translations = Vector::<Mat>::new();
    let mut normals = Vector::<Mat>::new();
    calib3d::decompose_homography_mat(&h, &identity()?, &mut rotations, &mut translations, &mut normals)?;
    let mut candidates = Vec::with_capacity(rotations.len());
    for i in 0..rotations.len() {
        candidates.push(HomographyCandidate {
            rotation: mat3(&rotations.get(i)?)?,
            t_over_d: vec3(&translations.get(i)?)?,
            normal: vec3(&normals.get(i)?)?,
        });
    }
    let pick = |v: &[[f64; 2]]| inliers.iter().filter_map(|&i| v.get(i).copied()).collect::<Vec<_>>();
    let inlier_points: Vec<[f64; 3]> = inliers.iter().filter_map(|&i| cur_points.get(i).copied().flatten()).collect();
    let (best, d) = choose_homography(&candidates, &pick(cur), &pick(reference), &inlier_points)
        .ok_or(GeometryError::NoValidDecomposition)?;
    let c = candidates[best];
    let pose = isometry(&c.rotation, c.t_over_d * d)?;
    Ok((TwoViewSolution { ref_from_cur: pose, inliers }, mat3(&h)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// OpenCV decomposes a homography of a pure rotation (the last iterations of ACR-H) into one
    /// candidate with zero normal and zero translation; it has no plane to test visibility
    /// against, and must still be chosen rather than reported as degenerate.
    #[test]
    fn a_pure_rotation_decomposition_is_chosen() {
        let pure =
            HomographyCandidate { rotation: Matrix3::identity(), t_over_d: Vector3::zeros(), normal: Vector3::zeros() };
        let px = [[0.1, 0.2], [-0.1, 0.05], [0.0, -0.2]];
        let pts = [[0.2, 0.4, 2.0], [-0.2, 0.1, 2.0], [0.0, -0.4, 2.0]];
        assert_eq!(choose_homography(&[pure], &px, &px, &pts), Some((0, 1.0)));
    }

    /// A 5 mm baseline to points 1.5-3 m away (300-600 baselines): the cheirality vote must still
    /// count them (OpenCV's default distance of 50 baselines dropped every one).
    #[test]
    fn five_point_keeps_far_points_of_a_small_baseline() {
        let truth = Isometry3::new(Vector3::new(0.004, -0.002, 0.003), Vector3::new(0.002, 0.01, -0.004));
        let (mut cur, mut reference) = (Vec::new(), Vec::new());
        for i in 0..300 {
            let (u, v) = ((i % 20) as f64 / 20.0 - 0.5, (i / 20) as f64 / 15.0 - 0.5);
            let x = Vector3::new(u * 0.8, v * 0.6, 1.0) * (1.5 + (i % 11) as f64 * 0.15);
            let y = truth * Point3::from(x);
            cur.push([x.x / x.z, x.y / x.z]);
            reference.push([y.x / y.z, y.y / y.z]);
        }
        let s = TwoViewSettings { threshold: 0.2 / 525.0, min_inliers: 20, confidence: 0.999, iterations: 2000 };
        let sol = five_point(&cur, &reference, &s).expect("a pose");
        assert!(sol.inliers.len() > 250, "{} of 300 points kept", sol.inliers.len());
        let dir = sol.ref_from_cur.translation.vector.angle(&truth.translation.vector).to_degrees();
        assert!(dir < 5.0, "direction off by {dir} deg");
    }

    /// Without translation the essential matrix vanishes; five-point must still give the rotation
    /// (from the infinite homography) with a zero translation, not a typed failure.
    #[test]
    fn five_point_on_a_pure_rotation_gives_the_rotation() {
        let truth = Rotation3::from_scaled_axis(Vector3::new(0.01, -0.02, 0.005));
        let (mut cur, mut reference) = (Vec::new(), Vec::new());
        for i in 0..200 {
            let (u, v) = ((i % 20) as f64 / 20.0 - 0.5, (i / 20) as f64 / 10.0 - 0.5);
            let x = Vector3::new(u * 0.8, v * 0.6, 1.0) * (1.0 + (i % 7) as f64 * 0.3);
            let y = truth * x;
            cur.push([x.x / x.z, x.y / x.z]);
            reference.push([y.x / y.z, y.y / y.z]);
        }
        let s = TwoViewSettings { threshold: 1.0 / 525.0, min_inliers: 20, confidence: 0.999, iterations: 2000 };
        let sol = five_point(&cur, &reference, &s).expect("a rotation");
        let err = (truth.inverse() * sol.ref_from_cur.rotation.to_rotation_matrix()).angle().to_degrees();
        assert!(err < 1e-3, "rotation off by {err} deg");
        assert_eq!(sol.ref_from_cur.translation.vector, Vector3::zeros());
    }
}
