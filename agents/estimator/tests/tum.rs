//! Accuracy on real RGB-D data: frames from the TUM RGB-D benchmark (Sturm, Engelhard, Endres,
//! Burgard, Cremers, "A Benchmark for the Evaluation of RGB-D SLAM Systems", IROS 2012; TUM,
//! Creative Commons Attribution), shipped in ../shared/data/tum. Missing data fails under CI=true.

mod common;

use acr_estimator::{
    estimate, estimate_with_inliers, geometry, pipeline, EstimatorConfig, Pipeline, Reference, ReferenceFeatures,
};
use acr_protocol::{Estimate, EstimatePath, EstimatorProfile, Method};
use nalgebra::{Isometry3, Point3};

use common::{data_root, fr1_desk, fr1_intrinsics, fr3_cabinet, pose_error, truth, TumFrame};

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

/// RMS reprojection (reference pixels) of an estimate's inliers through `pose`.
fn inlier_rms(pose: &Isometry3<f64>, inliers: &acr_estimator::Inliers, reference: &ReferenceFeatures) -> f64 {
    let (pts, px): (Vec<[f64; 3]>, Vec<[f64; 2]>) = inliers
        .current_points
        .iter()
        .zip(&inliers.reference_px)
        .filter_map(|(p, q)| {
            p.map(|p| {
                let r = pose * Point3::from(p);
                ([r.x, r.y, r.z], *q)
            })
        })
        .unzip();
    let proj = geometry::project(&pts, &reference.intrinsics).expect("projection");
    let sum: f64 = proj.iter().zip(&px).map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sum();
    (sum / proj.len() as f64).sqrt()
}

struct Run {
    deg: Vec<f64>,
    mm: Vec<f64>,
}

fn summary(label: &str, run: &Run) {
    println!(
        "{label}: median {:.2} deg {:.1} mm, worst {:.2} deg {:.1} mm",
        median(&run.deg),
        median(&run.mm),
        max(&run.deg),
        max(&run.mm)
    );
}

/// Frame 0 as the reference, 1..8 as current; prints one line per pair.
fn run_fr1(config: &EstimatorConfig, frames: &[TumFrame], label: &str) -> Run {
    let reference = ReferenceFeatures::compute(config, &frames[0].frame.intrinsics, &frames[0].frame.rgb)
        .expect("reference features");
    let mut run = Run { deg: Vec::new(), mm: Vec::new() };
    for (k, current) in frames.iter().enumerate().skip(1) {
        let gt = truth(&frames[0], current);
        let (e, inliers): (Estimate, _) = estimate_with_inliers(config, &reference, &current.frame, Method::Epnp)
            .unwrap_or_else(|e| panic!("{label} 0->{k}: {e}"));
        let (deg, mm) = pose_error(&e.ref_from_cur.to_isometry(), &gt);
        // The data's own limit: how well the ground truth itself explains the same inliers.
        let gt_rms = inlier_rms(&gt, &inliers, &reference);
        println!(
            "{label} 0->{k}: {deg:.2} deg {mm:5.1} mm | inliers {}/{} rms {:.2} px (through truth {gt_rms:.2} px) afd {:.1} px | {:.0} ms",
            e.inliers, e.matches, e.reprojection_rms_px, e.afd_px, e.timings.total_ms
        );
        run.deg.push(deg);
        run.mm.push(mm);
    }
    summary(label, &run);
    run
}

/// Default (SIFT) settings on fr1_desk 0->1..8 with lens distortion and sub-pixel depth. The
/// "through truth" column shows the data's own limit: the ground-truth pose reprojects the same
/// inliers worse than the estimate does (depth noise, RGB/depth capture offset of 9-15 ms).
#[test]
fn fr1_desk_epnp_meets_accuracy_targets() {
    let Some(root) = data_root() else { return };
    let frames = fr1_desk(&root, &fr1_intrinsics());
    let run = run_fr1(&EstimatorConfig::default(), &frames, "sift");
    assert_eq!(run.deg.len(), 8, "every pair estimated");
    assert!(median(&run.deg) <= 0.6, "median rotation {:.2} deg", median(&run.deg));
    assert!(median(&run.mm) <= 8.0, "median translation {:.1} mm", median(&run.mm));
    assert!(max(&run.deg) <= 1.5, "worst rotation {:.2} deg", max(&run.deg));
    assert!(max(&run.mm) <= 25.0, "worst translation {:.1} mm", max(&run.mm));

    // The fast setting's time against the default's is a benchmark (benches/estimate.rs), not
    // a test: here only its accuracy.
    let fast = run_fr1(&EstimatorConfig::fast(), &frames, "fast");
    assert!(median(&fast.deg) <= 1.0 && median(&fast.mm) <= 15.0, "fast setting median out of bounds");
}

/// What the estimator agent and `acr estimate` run by default (profile auto, frames without a
/// prediction: the full path): on fr1_desk the default settings succeed, so auto is the default
/// and its accuracy is the default's, within the same targets.
#[test]
fn fr1_desk_auto_pipeline_is_the_default_settings_and_meets_the_targets() {
    let Some(root) = data_root() else { return };
    let frames = fr1_desk(&root, &fr1_intrinsics());
    let auto = Pipeline::default();
    let (reference, _) =
        Reference::register(&auto, &frames[0].frame.intrinsics, &frames[0].frame.rgb).expect("reference");
    let mut run = Run { deg: Vec::new(), mm: Vec::new() };
    for (k, current) in frames.iter().enumerate().skip(1) {
        let e = pipeline::estimate(&auto, &reference, &current.frame, Method::Epnp, None)
            .unwrap_or_else(|e| panic!("auto 0->{k}: {e}"));
        assert_eq!((e.profile, e.path), (Some(EstimatorProfile::Default), Some(EstimatePath::Full)), "0->{k}");
        assert!(e.failed_attempts.is_empty(), "0->{k}: {:?}", e.failed_attempts);
        let (deg, mm) = pose_error(&e.ref_from_cur.to_isometry(), &truth(&frames[0], current));
        println!("auto 0->{k}: {deg:.2} deg {mm:5.1} mm | {} inliers of {}", e.inliers, e.matches);
        run.deg.push(deg);
        run.mm.push(mm);
    }
    summary("auto", &run);
    assert!(median(&run.deg) <= 0.6 && median(&run.mm) <= 8.0, "median out of bounds");
    assert!(max(&run.deg) <= 1.5 && max(&run.mm) <= 25.0, "worst out of bounds");
}

/// The baselines on the same pairs: five-point gives the rotation and the translation direction,
/// the homography a metric pose from a (here only roughly) planar fit.
#[test]
fn fr1_desk_baselines() {
    let Some(root) = data_root() else { return };
    let frames = fr1_desk(&root, &fr1_intrinsics());
    let config = EstimatorConfig::default();
    let reference = ReferenceFeatures::compute(&config, &frames[0].frame.intrinsics, &frames[0].frame.rgb)
        .expect("reference features");
    for (k, current) in frames.iter().enumerate().skip(1) {
        let gt = truth(&frames[0], current);
        let five = estimate(&config, &reference, &current.frame, Method::FivePoint).expect("five-point");
        assert!(!five.metric);
        let iso = five.ref_from_cur.to_isometry();
        let (deg, _) = pose_error(&iso, &gt);
        let dir = iso.translation.vector.angle(&gt.translation.vector).to_degrees();
        let homography = estimate(&config, &reference, &current.frame, Method::Homography).expect("homography");
        let (hdeg, hmm) = pose_error(&homography.ref_from_cur.to_isometry(), &gt);
        println!(
            "0->{k}: five-point {deg:.2} deg, direction off by {dir:.1} deg | homography {hdeg:.2} deg {hmm:.1} mm"
        );
        assert!(deg < FIVE_POINT_MAX_DEG, "five-point rotation {deg:.2} deg");
        if gt.translation.vector.norm() >= DIRECTION_MIN_BASELINE_M {
            assert!(dir < FIVE_POINT_MAX_DIRECTION_DEG, "five-point direction {dir:.1} deg");
        }
        assert!(hdeg < HOMOGRAPHY_MAX_DEG && hmm < HOMOGRAPHY_MAX_MM, "homography {hdeg:.2} deg {hmm:.1} mm");
    }
}

/// Bounds for the baselines (measured worst with a margin): the desk scene is far from planar,
/// and below a few centimetres of baseline at 1.5 m the translation direction is noise, so it
/// is only checked from [`DIRECTION_MIN_BASELINE_M`] on.
const FIVE_POINT_MAX_DEG: f64 = 3.0;
const FIVE_POINT_MAX_DIRECTION_DEG: f64 = 45.0;
const DIRECTION_MIN_BASELINE_M: f64 = 0.05;
const HOMOGRAPHY_MAX_DEG: f64 = 3.0;
const HOMOGRAPHY_MAX_MM: f64 = 40.0;

/// fr3_cabinet keyframes, consecutive pairs i -> i+1 for i in 0..21 with the low-texture setting:
/// at least 18 within 5 deg / 100 mm (the ground truth is good to 1-3 cm only), and every other
/// pair a typed error, never a wrong pose.
#[test]
fn fr3_cabinet_consecutive_pairs() {
    const PAIRS: usize = 21;
    let Some(root) = data_root() else { return };
    let frames = fr3_cabinet(&root, PAIRS + 1);
    assert_eq!(frames.len(), PAIRS + 1);
    let config = EstimatorConfig::low_texture();
    let mut within = 0;
    for i in 0..PAIRS {
        let (r, c) = (&frames[i], &frames[i + 1]);
        let outcome = ReferenceFeatures::compute(&config, &r.frame.intrinsics, &r.frame.rgb)
            .and_then(|reference| estimate(&config, &reference, &c.frame, Method::Epnp));
        match outcome {
            Ok(e) => {
                let (deg, mm) = pose_error(&e.ref_from_cur.to_isometry(), &truth(r, c));
                println!("{i}->{}: {deg:.2} deg {mm:.1} mm ({} inliers of {})", i + 1, e.inliers, e.matches);
                assert!(deg <= 5.0 && mm <= 100.0, "{i}->{}: wrong pose {deg:.2} deg {mm:.1} mm", i + 1);
                within += 1;
            }
            Err(e) => println!("{i}->{}: {e}", i + 1),
        }
    }
    println!("fr3_cabinet: {within} of {PAIRS} within 5 deg / 100 mm");
    assert!(within >= 18, "only {within} of {PAIRS} pairs within bounds");
}

/// The same pairs with the default pipeline (profile auto), as `acr estimate` and the estimator
/// agent run it with no flags: the default settings find too little on most of these compressed,
/// dull frames and the low-texture settings take over. At least 20 of 21 within 5 deg / 100 mm
/// (the ground truth is good to 1-3 cm), every other a typed error, never a wrong pose; each
/// estimate says which settings produced it.
#[test]
fn fr3_cabinet_consecutive_pairs_with_the_auto_profile() {
    const PAIRS: usize = 21;
    let Some(root) = data_root() else { return };
    let frames = fr3_cabinet(&root, PAIRS + 1);
    let auto = Pipeline::default();
    let (mut within, mut by_low_texture) = (0, 0);
    for i in 0..PAIRS {
        let (r, c) = (&frames[i], &frames[i + 1]);
        let outcome = Reference::register(&auto, &r.frame.intrinsics, &r.frame.rgb)
            .and_then(|(reference, _)| pipeline::estimate(&auto, &reference, &c.frame, Method::Epnp, None));
        match outcome {
            Ok(e) => {
                let (deg, mm) = pose_error(&e.ref_from_cur.to_isometry(), &truth(r, c));
                let tried: Vec<String> =
                    e.failed_attempts.iter().map(|f| format!("{}: {}", f.profile.as_str(), f.code.as_str())).collect();
                println!(
                    "{i}->{}: {deg:.2} deg {mm:.1} mm by {:?} ({} inliers of {}) after {tried:?}",
                    i + 1,
                    e.profile,
                    e.inliers,
                    e.matches
                );
                assert!(deg <= 5.0 && mm <= 100.0, "{i}->{}: wrong pose {deg:.2} deg {mm:.1} mm", i + 1);
                assert!(e.profile.is_some());
                by_low_texture += usize::from(e.profile == Some(EstimatorProfile::LowTexture));
                within += 1;
            }
            Err(e) => println!("{i}->{}: {e}", i + 1),
        }
    }
    println!(
        "fr3_cabinet, auto: {within} of {PAIRS} within 5 deg / 100 mm, {by_low_texture} by the low-texture settings"
    );
    assert!(within >= 20, "only {within} of {PAIRS} pairs within bounds");
}
