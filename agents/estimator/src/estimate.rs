//! One attempt at an estimate: validate the frame, find correspondences against the reference
//! (the full path: detect and match; or the guided path: track from a prediction, [`crate::guided`]),
//! solve with the requested method, check the result, and report the pose with its quality figures
//! and per-stage timings. [`crate::pipeline`] chains attempts.

use std::time::Instant;

use acr_protocol::{
    DepthImage, Estimate, EstimateError, EstimateErrorCode, EstimatePath, Frame, Intrinsics, Method, Pose,
    StageTimings, PROTOCOL_VERSION,
};
use nalgebra::{Isometry3, Matrix2, Matrix3, Point3, Vector3};

use crate::config::{EstimatorConfig, GuidedConfig};
use crate::depth::{self, DepthSampling};
use crate::features::{detect, Features, ReferenceFeatures};
use crate::geometry::{self, GeometryError, PnpSettings, TwoViewSettings};
use crate::guided::{self, Guide};
use crate::matching::{match_descriptors, match_with_index, Match, ReferenceIndex};
use crate::validation::{check_frame, check_intrinsics, degenerate, internal};

/// PnP's minimal sample plus one point to pick among its solutions.
const PNP_MIN_POINTS: usize = 4;

/// The inlier correspondences behind an estimate, for diagnostics and tests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Inliers {
    /// Keypoint positions in the current image, pixels.
    pub current_px: Vec<[f64; 2]>,
    /// Matched keypoint positions in the reference image, pixels.
    pub reference_px: Vec<[f64; 2]>,
    /// Back-projected current-camera points, metres, where depth had a reading.
    pub current_points: Vec<Option<[f64; 3]>>,
}

/// Estimates `ref_from_cur` of `frame` against `reference` with `method` on the full path, with one
/// setting and no cached k-d trees. The current image is described with the reference's detector
/// settings (`reference.settings`); the rest of `config` (matching, RANSAC, depth) applies as
/// given. [`crate::pipeline::estimate`] is what the estimator agent and `acr estimate` run.
pub fn estimate(
    config: &EstimatorConfig,
    reference: &ReferenceFeatures,
    frame: &Frame,
    method: Method,
) -> Result<Estimate, EstimateError> {
    estimate_with_inliers(config, reference, frame, method).map(|(e, _)| e)
}

/// [`estimate`], also returning the inlier correspondences.
pub fn estimate_with_inliers(
    config: &EstimatorConfig,
    reference: &ReferenceFeatures,
    frame: &Frame,
    method: Method,
) -> Result<(Estimate, Inliers), EstimateError> {
    let start = Instant::now();
    config.validate().map_err(|m| EstimateError::new(EstimateErrorCode::Internal, m))?;
    let depth = check_request(frame, &reference.intrinsics, method)?;
    let mut timings = StageTimings::default();
    let out = full(config, reference, None, frame, method, depth, &mut timings);
    out.map(|(mut e, inliers)| {
        timings.total_ms = ms(start);
        e.timings = timings;
        (e, inliers)
    })
}

/// Validates the frame and the reference camera, and returns the depth the method needs.
pub(crate) fn check_request<'a>(
    frame: &'a Frame,
    reference: &Intrinsics,
    method: Method,
) -> Result<Option<&'a DepthImage>, EstimateError> {
    check_frame(frame)?;
    check_intrinsics(reference)?;
    match method {
        Method::Epnp | Method::Homography => Ok(Some(frame.depth.as_ref().ok_or_else(|| {
            EstimateError::new(EstimateErrorCode::NoDepth, format!("{} needs a depth image", method.as_str()))
        })?)),
        Method::FivePoint => Ok(None),
    }
}

/// The full path: detect over the whole frame, match against the reference's descriptors (with
/// its cached k-d trees when given), solve, check. Stage times are added to `timings`.
pub(crate) fn full(
    config: &EstimatorConfig,
    reference: &ReferenceFeatures,
    index: Option<&ReferenceIndex>,
    frame: &Frame,
    method: Method,
    depth: Option<&DepthImage>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
    let stage = Instant::now();
    let current = detect(&reference.settings, &frame.rgb).map_err(internal("detection"))?;
    timings.detect_ms += ms(stage);
    for (what, n) in [("current keypoints", current.len()), ("reference keypoints", reference.features.len())] {
        if n < config.min_features {
            return Err(EstimateError::counted(EstimateErrorCode::TooFewFeatures, config.min_features, n, what));
        }
    }

    let stage = Instant::now();
    let (cur, refd) = (&current.descriptors, &reference.features.descriptors);
    let matches = match index {
        Some(index) => match_with_index(cur, refd, index, config.ratio, config.mutual_check, config.matcher),
        None => match_descriptors(cur, refd, config.ratio, config.mutual_check, config.matcher),
    }
    .map_err(internal("matching"))?;
    let pairs = Pairs::new(&current, &reference.features, &matches);
    timings.match_ms += ms(stage);
    if pairs.len() < config.min_matches {
        return Err(EstimateError::counted(
            EstimateErrorCode::TooFewMatches,
            config.min_matches,
            pairs.len(),
            "matches",
        ));
    }
    let target = Target { hash: &reference.hash, intrinsics: &reference.intrinsics };
    conclude(config, &target, frame, method, depth, &pairs, EstimatePath::Full, None, timings)
}

/// The guided path: track the reference's corners from where `ref_from_cur` (a prediction)
/// puts them, then solve and check as the full path does, with the guided inlier ratio on top.
#[allow(clippy::too_many_arguments)]
pub(crate) fn guided(
    config: &EstimatorConfig,
    guided_config: &GuidedConfig,
    target: &Target<'_>,
    guide: &Guide,
    frame: &Frame,
    method: Method,
    depth: &DepthImage,
    ref_from_cur: &Isometry3<f64>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
    let stage = Instant::now();
    let gray = crate::features::grayscale(&frame.rgb);
    let tracks =
        guided::track(guide, frame, &gray, depth, ref_from_cur, target.intrinsics, guided_config, &sampling(config))
            .map_err(internal("guided tracking"))?;
    timings.track_ms += ms(stage);
    if tracks.current.len() < config.min_matches {
        return Err(EstimateError::counted(
            EstimateErrorCode::TooFewMatches,
            config.min_matches,
            tracks.current.len(),
            &format!("guided tracks (of {} corners placed by the prediction)", tracks.placed),
        ));
    }
    let pairs = Pairs { current: tracks.current, reference: tracks.reference };
    let ratio = guided_config.min_inlier_ratio;
    conclude(config, target, frame, method, Some(depth), &pairs, EstimatePath::Guided, Some(ratio), timings)
}

/// The reference an attempt is posed against: its hash and camera.
pub(crate) struct Target<'a> {
    pub hash: &'a str,
    pub intrinsics: &'a Intrinsics,
}

/// Solves `pairs` with `method` and checks the result: enough inliers (and, when given, at
/// least `min_inlier_ratio` of the pairs with depth), spread out, reprojecting within the
/// inlier threshold, finite. Never a pose that fails one of these.
#[allow(clippy::too_many_arguments)]
fn conclude(
    config: &EstimatorConfig,
    target: &Target<'_>,
    frame: &Frame,
    method: Method,
    depth: Option<&DepthImage>,
    pairs: &Pairs,
    path: EstimatePath,
    min_inlier_ratio: Option<f64>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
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

/// Matched keypoint positions, index-aligned (matches with out-of-range indices are dropped).
struct Pairs {
    current: Vec<[f64; 2]>,
    reference: Vec<[f64; 2]>,
}

impl Pairs {
    fn new(current: &Features, reference: &Features, matches: &[Match]) -> Self {
        let (cur, refp) = matches
            .iter()
            .filter_map(|m| Some((*current.keypoints.get(m.current)?, *reference.keypoints.get(m.reference)?)))
            .unzip();
        Pairs { current: cur, reference: refp }
    }

    fn len(&self) -> usize {
        self.current.len()
    }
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

pub(crate) fn sampling(config: &EstimatorConfig) -> DepthSampling {
    DepthSampling {
        edge_ratio: config.depth_edge_ratio,
        min_m: config.min_depth_m,
        max_m: config.max_depth_m,
        correction: config.depth_correction,
    }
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

pub(crate) fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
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
