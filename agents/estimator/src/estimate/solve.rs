//! Solving an attempt's matched pairs by the requested method (PnP on back-projected depth, the
//! five-point essential matrix, or the homography scaled by depth) and checking the result before
//! it becomes an estimate.

use std::time::Instant;

use acr_protocol::{
    DepthImage, Estimate, EstimateError, EstimateErrorCode, EstimatePath, Frame, Intrinsics, Method, Pose,
    StageTimings, PROTOCOL_VERSION,
};
use nalgebra::{Isometry3, Matrix2, Matrix3, Point3, Vector3};

use super::{ms, sampling, Attempt, Inliers, Pairs};
use crate::config::EstimatorConfig;
use crate::depth;
use crate::geometry::{self, GeometryError, PnpSettings, TwoViewSettings};
use crate::validation::degenerate;

/// PnP's minimal sample plus one point to pick among its solutions.
const PNP_MIN_POINTS: usize = 4;
/// Solves `pairs` with `method` and checks the result: enough inliers (and, when given, at
/// least `min_inlier_ratio` of the pairs with depth), spread out, reprojecting within the
/// inlier threshold, finite. Never a pose that fails one of these.
pub(super) fn conclude(
    attempt: &Attempt<'_>,
    depth: Option<&DepthImage>,
    pairs: &Pairs,
    path: EstimatePath,
    min_inlier_ratio: Option<f64>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
    let (config, target, frame, method) = (attempt.config, &attempt.target, attempt.frame, attempt.method);
    let solved = match method {
        Method::Epnp => solve_epnp(config, target.intrinsics, frame, depth, pairs)?,
        Method::FivePoint => solve_five_point(config, target.intrinsics, frame, pairs)?,
        Method::Homography => solve_homography(config, target.intrinsics, frame, depth, pairs)?,
    };
    timings.solve_ms += solved.solve_ms;
    timings.refine_ms += solved.refine_ms;

    let inliers = solved.inliers.len();
    if inliers < config.min_inliers {
        return Err(EstimateError::counted(EstimateErrorCode::TooFewInliers, config.min_inliers, inliers, "inliers"));
    }
    if let Some(ratio) = min_inlier_ratio {
        let candidates = solved.candidates;
        let required = (ratio * candidates as f64).ceil() as usize;
        if inliers < required {
            return Err(EstimateError::counted(
                EstimateErrorCode::TooFewInliers,
                required,
                inliers,
                &format!("inliers among {candidates} guided tracks with depth"),
            ));
        }
    }
    let ref_inliers: Vec<[f64; 2]> = solved.inliers.iter().map(|&i| pairs.reference[i]).collect();
    if spread(&ref_inliers) < config.min_inlier_spread_px {
        return Err(EstimateError::new(EstimateErrorCode::Degenerate, "inliers are collinear or clustered"));
    }
    let limit = match method {
        Method::Epnp => config.refine_threshold_px,
        Method::FivePoint | Method::Homography => config.two_view_threshold_px,
    };
    if solved.rms_px > limit {
        return Err(EstimateError::new(
            EstimateErrorCode::Degenerate,
            format!("inliers reproject {:.2} px RMS, more than the inlier threshold {limit} px", solved.rms_px),
        ));
    }
    let cur_inliers: Vec<[f64; 2]> = solved.inliers.iter().map(|&i| pairs.current[i]).collect();
    let afd_px = cur_inliers.iter().zip(&ref_inliers).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f64>()
        / inliers as f64;
    let ref_from_cur = Pose::from_isometry(&solved.ref_from_cur);
    if !(afd_px.is_finite() && solved.rms_px.is_finite()) || ref_from_cur.validate().is_err() {
        return Err(EstimateError::new(EstimateErrorCode::Degenerate, "non-finite result"));
    }
    let estimate = Estimate {
        v: PROTOCOL_VERSION,
        reference: target.hash.to_string(),
        method,
        frame_seq: frame.seq,
        after_motion: frame.after_motion,
        ref_from_cur,
        metric: method != Method::FivePoint,
        matches: pairs.len() as u32,
        inliers: inliers as u32,
        inlier_ratio: inliers as f64 / pairs.len() as f64,
        reprojection_rms_px: solved.rms_px,
        afd_px,
        timings: *timings,
        profile: None,
        path: Some(path),
        failed_attempts: Vec::new(),
    };
    let points = solved.points;
    let detail = Inliers {
        current_points: solved.inliers.iter().map(|&i| points.get(i).copied().flatten()).collect(),
        current_px: cur_inliers,
        reference_px: ref_inliers,
    };
    Ok((estimate, detail))
}

/// A pose and its inliers (indices into [`Pairs`]).
struct Solved {
    ref_from_cur: Isometry3<f64>,
    inliers: Vec<usize>,
    /// 3D current points per pair, where depth was used.
    points: Vec<Option<[f64; 3]>>,
    /// Pairs the solver could use (with depth, for the depth methods).
    candidates: usize,
    rms_px: f64,
    solve_ms: f64,
    refine_ms: f64,
}
/// Back-projects every current keypoint that has trustworthy depth (undistorting with the
/// current intrinsics).
fn back_project(
    config: &EstimatorConfig,
    frame: &Frame,
    depth: &DepthImage,
    pixels: &[[f64; 2]],
) -> Result<Vec<Option<[f64; 3]>>, EstimateError> {
    let normalised = geometry::normalise(pixels, &frame.intrinsics).map_err(degenerate("undistortion"))?;
    let s = sampling(config);
    Ok(pixels
        .iter()
        .zip(&normalised)
        .map(|(p, n)| depth::sample(depth, p[0], p[1], &s).map(|z| [n[0] * z, n[1] * z, z]))
        .collect())
}

fn need_depth(depth: Option<&DepthImage>) -> Result<&DepthImage, EstimateError> {
    depth.ok_or_else(|| EstimateError::new(EstimateErrorCode::NoDepth, "frame has no depth image"))
}

fn geometry_error(e: GeometryError) -> EstimateError {
    match e {
        GeometryError::TooFewInliers { required, found } => {
            EstimateError::counted(EstimateErrorCode::TooFewInliers, required, found, "RANSAC inliers")
        }
        other => EstimateError::new(EstimateErrorCode::Degenerate, other.to_string()),
    }
}

fn solve_epnp(
    config: &EstimatorConfig,
    reference: &Intrinsics,
    frame: &Frame,
    depth: Option<&DepthImage>,
    pairs: &Pairs,
) -> Result<Solved, EstimateError> {
    let stage = Instant::now();
    let points = back_project(config, frame, need_depth(depth)?, &pairs.current)?;
    let with_depth: Vec<usize> = (0..points.len()).filter(|&i| points[i].is_some()).collect();
    let required = config.min_inliers.max(PNP_MIN_POINTS);
    if with_depth.len() < required {
        return Err(EstimateError::counted(
            EstimateErrorCode::NoDepth,
            required,
            with_depth.len(),
            "matches with depth",
        ));
    }
    let obj: Vec<[f64; 3]> = with_depth.iter().filter_map(|&i| points[i]).collect();
    let img: Vec<[f64; 2]> = with_depth.iter().map(|&i| pairs.reference[i]).collect();
    let back_project_ms = ms(stage);
    let settings = PnpSettings::from(config);
    let pnp = geometry::solve_pnp(&obj, &img, reference, &settings).map_err(geometry_error)?;
    let in_ref: Vec<[f64; 3]> =
        pnp.inliers.iter().map(|&i| (pnp.ref_from_cur * Point3::from(obj[i])).coords.into()).collect();
    let projected = geometry::project(&in_ref, reference).map_err(degenerate("projection"))?;
    let rms_px = rms(projected.iter().zip(pnp.inliers.iter().map(|&i| &img[i])));
    Ok(Solved {
        ref_from_cur: pnp.ref_from_cur,
        inliers: pnp.inliers.iter().map(|&i| with_depth[i]).collect(),
        points,
        candidates: with_depth.len(),
        rms_px,
        solve_ms: back_project_ms + pnp.solve_ms,
        refine_ms: pnp.refine_ms,
    })
}

/// Current and reference undistorted normalised coordinates, with the RANSAC settings in them.
type NormalisedPairs = (Vec<[f64; 2]>, Vec<[f64; 2]>, TwoViewSettings);

/// Both cameras' undistorted normalised coordinates and a pixel threshold converted to them.
fn normalised_pairs(
    config: &EstimatorConfig,
    reference: &Intrinsics,
    frame: &Frame,
    pairs: &Pairs,
) -> Result<NormalisedPairs, EstimateError> {
    let cur = geometry::normalise(&pairs.current, &frame.intrinsics).map_err(degenerate("undistortion"))?;
    let refn = geometry::normalise(&pairs.reference, reference).map_err(degenerate("undistortion"))?;
    let settings = TwoViewSettings {
        threshold: config.two_view_threshold_px / mean_focal(reference),
        min_inliers: config.min_inliers,
        confidence: config.ransac_confidence,
        iterations: config.ransac_iterations,
    };
    Ok((cur, refn, settings))
}

fn mean_focal(k: &acr_protocol::Intrinsics) -> f64 {
    0.5 * (k.fx + k.fy)
}

fn solve_five_point(
    config: &EstimatorConfig,
    reference: &Intrinsics,
    frame: &Frame,
    pairs: &Pairs,
) -> Result<Solved, EstimateError> {
    let stage = Instant::now();
    let (cur, refn, settings) = normalised_pairs(config, reference, frame, pairs)?;
    let sol = geometry::five_point(&cur, &refn, &settings).map_err(geometry_error)?;
    let r = sol.ref_from_cur.rotation.to_rotation_matrix().into_inner();
    let t = sol.ref_from_cur.translation.vector;
    let f = mean_focal(reference);
    let rms_px = if t == Vector3::zeros() {
        // A pure rotation: each reference point against the rotated current ray, in pixels.
        rms_of(sol.inliers.iter().map(|&i| {
            let x = r * Vector3::new(cur[i][0], cur[i][1], 1.0);
            f * ((x.x / x.z - refn[i][0]).powi(2) + (x.y / x.z - refn[i][1]).powi(2)).sqrt()
        }))
    } else {
        // Distance of each reference point from its epipolar line, in reference pixels.
        let e = t.cross_matrix() * r;
        rms_of(sol.inliers.iter().map(|&i| {
            let line = e * Vector3::new(cur[i][0], cur[i][1], 1.0);
            let x2 = Vector3::new(refn[i][0], refn[i][1], 1.0);
            f * x2.dot(&line).abs() / line.xy().norm()
        }))
    };
    Ok(Solved {
        ref_from_cur: sol.ref_from_cur,
        inliers: sol.inliers,
        points: Vec::new(),
        candidates: pairs.len(),
        rms_px,
        solve_ms: ms(stage),
        refine_ms: 0.0,
    })
}

fn solve_homography(
    config: &EstimatorConfig,
    reference: &Intrinsics,
    frame: &Frame,
    depth: Option<&DepthImage>,
    pairs: &Pairs,
) -> Result<Solved, EstimateError> {
    let stage = Instant::now();
    let points = back_project(config, frame, need_depth(depth)?, &pairs.current)?;
    if points.iter().all(Option::is_none) {
        return Err(EstimateError::counted(EstimateErrorCode::NoDepth, 1, 0, "matches with depth"));
    }
    let (cur, refn, settings) = normalised_pairs(config, reference, frame, pairs)?;
    let (sol, h) = geometry::homography(&cur, &refn, &points, &settings).map_err(geometry_error)?;
    let k = reference;
    let errs = sol.inliers.iter().map(|&i| transfer_error_px(&h, cur[i], refn[i], k));
    let rms_px = rms_of(errs);
    Ok(Solved {
        ref_from_cur: sol.ref_from_cur,
        candidates: points.iter().filter(|p| p.is_some()).count(),
        inliers: sol.inliers,
        points,
        rms_px,
        solve_ms: ms(stage),
        refine_ms: 0.0,
    })
}

/// |H x_cur - x_ref| in undistorted reference pixels.
fn transfer_error_px(h: &Matrix3<f64>, cur: [f64; 2], refn: [f64; 2], k: &acr_protocol::Intrinsics) -> f64 {
    let p = h * Vector3::new(cur[0], cur[1], 1.0);
    if p.z.abs() < f64::EPSILON {
        return f64::INFINITY;
    }
    (k.fx * (p.x / p.z - refn[0])).hypot(k.fy * (p.y / p.z - refn[1]))
}

fn rms<'a>(pairs: impl Iterator<Item = (&'a [f64; 2], &'a [f64; 2])>) -> f64 {
    rms_of(pairs.map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])))
}

fn rms_of(errors: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = errors.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Standard deviation of 2D points along their narrowest direction.
fn spread(points: &[[f64; 2]]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p[0] / n, y + p[1] / n));
    let c = points.iter().fold(Matrix2::zeros(), |c, p| {
        let d = nalgebra::Vector2::new(p[0] - mx, p[1] - my);
        c + d * d.transpose() / n
    });
    c.symmetric_eigenvalues().min().max(0.0).sqrt()
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_detects_collinear_points() {
        let line: Vec<[f64; 2]> = (0..50).map(|i| [i as f64 * 3.0, i as f64 * 2.0]).collect();
        assert!(spread(&line) < 1e-6);
        let grid: Vec<[f64; 2]> = (0..50).map(|i| [(i % 7) as f64 * 20.0, (i / 7) as f64 * 20.0]).collect();
        assert!(spread(&grid) > 30.0);
    }
}
