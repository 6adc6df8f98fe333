//! What the estimator does with one request ([`estimate`]): a frame with a prediction first takes
//! the guided path; otherwise, or when the guided result fails its checks, the full path with each
//! of the profile's settings in turn (`auto`: default, then low-texture) until one gives a pose.
//! The estimate says which settings and path produced it and lists the attempts that did not;
//! the stage timings add up every attempt's. A prediction is never returned as a result: at most
//! it decides where the guided path looks.

use std::time::Instant;

use acr_protocol::{
    Estimate, EstimateError, EstimateErrorCode, EstimatePath, EstimatorProfile, FailedAttempt, Frame, Method,
    Prediction, StageTimings,
};

use crate::config::{EstimatorConfig, Pipeline};
use crate::estimate::{check_request, full, guided, ms, Attempt, Inliers, Target};
use crate::reference::Reference;

/// Failures another attempt (other settings, or the full path after the guided one) may
/// overcome: too little found, or only a degenerate fit. Bad input and internal failures are not.
fn worth_another_attempt(e: &EstimateError) -> bool {
    matches!(
        e.code,
        EstimateErrorCode::TooFewFeatures
            | EstimateErrorCode::TooFewMatches
            | EstimateErrorCode::TooFewInliers
            | EstimateErrorCode::NoDepth
            | EstimateErrorCode::Degenerate
    )
}

/// `ref_from_cur` of `frame` against `reference` by `method`, with `prediction` as a hint.
pub fn estimate(
    pipeline: &Pipeline,
    reference: &Reference,
    frame: &Frame,
    method: Method,
    prediction: Option<&Prediction>,
) -> Result<Estimate, EstimateError> {
    estimate_with_inliers(pipeline, reference, frame, method, prediction).map(|(e, _)| e)
}

/// [`estimate`], also returning the inlier correspondences.
pub fn estimate_with_inliers(
    pipeline: &Pipeline,
    reference: &Reference,
    frame: &Frame,
    method: Method,
    prediction: Option<&Prediction>,
) -> Result<(Estimate, Inliers), EstimateError> {
    let start = Instant::now();
    pipeline.validate().map_err(|m| EstimateError::new(EstimateErrorCode::Internal, m))?;
    if let Some(p) = prediction {
        if p.reference != reference.hash {
            return Err(EstimateError::new(
                EstimateErrorCode::PredictionMismatch,
                format!("the prediction is relative to reference {}, the request to {}", p.reference, reference.hash),
            ));
        }
        p.ref_from_cur
            .validate()
            .map_err(|e| EstimateError::new(EstimateErrorCode::InvalidFrame, format!("prediction: {e}")))?;
    }
    let depth = check_request(frame, &reference.intrinsics, method)?;
    let attempts = pipeline.profile.attempts();
    let mut timings = StageTimings::default();
    let mut failed: Vec<FailedAttempt> = Vec::new();
    let done = |out: (Estimate, Inliers), profile, timings: StageTimings, failed: Vec<FailedAttempt>| {
        let (mut e, inliers) = out;
        e.profile = Some(profile);
        e.failed_attempts = failed;
        e.timings = StageTimings { total_ms: ms(start), ..timings };
        (e, inliers)
    };

    // Guided: with the first profile's solver settings (the tracking is the same for all).
    let first = attempts.first().copied().unwrap_or(EstimatorProfile::Default);
    if let (Some(p), Some(depth), true) = (prediction, depth, pipeline.guided.enabled) {
        let target = Target { hash: &reference.hash, intrinsics: &reference.intrinsics };
        let config = EstimatorConfig::of_profile(first);
        let attempt = Attempt { config: &config, target, frame, method };
        let outcome = reference.guide(&pipeline.guided).and_then(|guide| {
            let ref_from_cur = p.ref_from_cur.to_isometry();
            guided(&attempt, depth, &pipeline.guided, &guide, &ref_from_cur, &mut timings)
        });
        match outcome {
            Ok(out) => return Ok(done(out, first, timings, failed)),
            Err(e) => failed.push(failed_attempt(first, EstimatePath::Guided, e)),
        }
    }

    let mut last: Option<EstimateError> = None;
    for (i, &profile) in attempts.iter().enumerate() {
        let config = EstimatorConfig::of_profile(profile);
        let outcome = reference.features(profile).and_then(|f| {
            let target = Target { hash: &f.features.hash, intrinsics: &f.features.intrinsics };
            let attempt = Attempt { config: &config, target, frame, method };
            full(&attempt, &f.features, Some(&f.index), depth, &mut timings)
        });
        match outcome {
            Ok(out) => return Ok(done(out, profile, timings, failed)),
            Err(e) if worth_another_attempt(&e) && i + 1 < attempts.len() => {
                failed.push(failed_attempt(profile, EstimatePath::Full, e));
            }
            Err(e) => {
                last = Some(e);
                break;
            }
        }
    }
    let mut e = last.unwrap_or_else(|| EstimateError::new(EstimateErrorCode::Internal, "the pipeline has no profile"));
    if !failed.is_empty() {
        let before: Vec<String> = failed
            .iter()
            .map(|f| format!("{} {}: {}: {}", f.profile.as_str(), f.path.as_str(), f.code.as_str(), f.message))
            .collect();
        e.message = format!("{} (after {})", e.message, before.join("; "));
    }
    Err(e)
}

fn failed_attempt(profile: EstimatorProfile, path: EstimatePath, e: EstimateError) -> FailedAttempt {
    FailedAttempt { profile, path, code: e.code, message: e.message }
}
