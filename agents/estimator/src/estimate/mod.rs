//! One attempt at an estimate: validate the frame, find correspondences against the reference
//! (the full path: detect and match; or the guided path: track from a prediction, [`crate::guided`]),
//! solve with the requested method, check the result, and report the pose with its quality figures
//! and per-stage timings. [`crate::pipeline`] chains attempts.

use std::time::Instant;

use acr_protocol::{
    DepthImage, Estimate, EstimateError, EstimateErrorCode, EstimatePath, Frame, Intrinsics, Method, StageTimings,
};
use nalgebra::Isometry3;

use crate::config::{EstimatorConfig, GuidedConfig};
use crate::depth::DepthSampling;
use crate::features::{detect, Features, ReferenceFeatures};
use crate::guided::{self, Guide};
use crate::matching::{match_descriptors, match_with_index, Match, ReferenceIndex};
use crate::validation::{check_frame, check_intrinsics, internal};

mod solve;

use solve::conclude;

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
    let target = Target { hash: &reference.hash, intrinsics: &reference.intrinsics };
    let attempt = Attempt { config, target, frame, method };
    let out = full(&attempt, reference, None, depth, &mut timings);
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

/// The full path: detect over the whole frame, match against the descriptors of `reference` (the
/// attempt's target, with its cached k-d trees when given), solve, check. Stage times are added
/// to `timings`.
pub(crate) fn full(
    attempt: &Attempt<'_>,
    reference: &ReferenceFeatures,
    index: Option<&ReferenceIndex>,
    depth: Option<&DepthImage>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
    let (config, frame) = (attempt.config, attempt.frame);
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
    conclude(attempt, depth, &pairs, EstimatePath::Full, None, timings)
}

/// The guided path: track the reference's corners from where `ref_from_cur` (a prediction)
/// puts them, then solve and check as the full path does, with the guided inlier ratio on top.
pub(crate) fn guided(
    attempt: &Attempt<'_>,
    depth: &DepthImage,
    guided_config: &GuidedConfig,
    guide: &Guide,
    ref_from_cur: &Isometry3<f64>,
    timings: &mut StageTimings,
) -> Result<(Estimate, Inliers), EstimateError> {
    let (config, frame) = (attempt.config, attempt.frame);
    let stage = Instant::now();
    let gray = crate::features::grayscale(&frame.rgb);
    let current = guided::Current { frame, gray: &gray, depth };
    let reference_k = attempt.target.intrinsics;
    let tracks = guided::track(guide, &current, ref_from_cur, reference_k, guided_config, &sampling(config))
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
    conclude(attempt, Some(depth), &pairs, EstimatePath::Guided, Some(ratio), timings)
}

/// One attempt at an estimate: the settings it solves with, the reference it is posed against,
/// the frame and the method.
pub(crate) struct Attempt<'a> {
    pub config: &'a EstimatorConfig,
    pub target: Target<'a>,
    pub frame: &'a Frame,
    pub method: Method,
}

/// The reference an attempt is posed against: its hash and camera.
pub(crate) struct Target<'a> {
    pub hash: &'a str,
    pub intrinsics: &'a Intrinsics,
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
pub(crate) fn sampling(config: &EstimatorConfig) -> DepthSampling {
    DepthSampling {
        edge_ratio: config.depth_edge_ratio,
        min_m: config.min_depth_m,
        max_m: config.max_depth_m,
        correction: config.depth_correction,
    }
}
pub(crate) fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}
