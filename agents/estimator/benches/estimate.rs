//! Per-stage and end-to-end timings on TUM fr1_desk 0->4 (TUM RGB-D benchmark, Sturm et al.,
//! IROS 2012, CC BY) at 640x480 and upscaled to 1280x720, for SIFT (default) and ORB (fast: the
//! speed claim of `EstimatorConfig::fast` is measured here, not in a test); brute force against
//! FLANN matching of N x N SIFT-like descriptors, side by side; and on a simulator frame near its
//! reference (as in a job's later iterations), the full path against guided matching, with the
//! reference's k-d trees built per call (the pipeline before) and cached.
#![allow(missing_docs)] // criterion_group! generates an undocumented public function

use acr_estimator::config::Matcher;
use acr_estimator::features::detect;
use acr_estimator::geometry::{solve_pnp, PnpSettings};
use acr_estimator::io::{load_depth, load_rgb, resize_depth, resize_rgb};
use acr_estimator::matching::{descriptor_pair, match_descriptors};
use acr_estimator::{
    estimate, estimate_with_inliers, pipeline, EstimatorConfig, Pipeline, Reference, ReferenceFeatures,
};
use acr_protocol::{EstimatePath, Frame, Intrinsics, Method, Pose, Prediction, PROTOCOL_VERSION};
use acr_sim::{Rig, RigConfig};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Vector3};

const REFERENCE: &str = "rgb/1305031453.359684.png";
const CURRENT: (&str, &str) = ("rgb/1305031453.491698.png", "depth/1305031453.505218.png");

fn intrinsics(width: u32, height: u32) -> Intrinsics {
    let k = acr_testdata::fr1_intrinsics();
    let (sx, sy) = (width as f64 / k.width as f64, height as f64 / k.height as f64);
    Intrinsics { fx: k.fx * sx, fy: k.fy * sy, cx: k.cx * sx, cy: k.cy * sy, width, height, ..k }
}

fn bench(c: &mut Criterion) {
    let dir = acr_testdata::folder().join("fr1_desk");
    let reference_rgb = load_rgb(&dir.join(REFERENCE)).expect("reference image");
    let rgb = load_rgb(&dir.join(CURRENT.0)).expect("current image");
    let depth = load_depth(&dir.join(CURRENT.1), acr_testdata::DEPTH_SCALE).expect("current depth");
    for (width, height) in [(640, 480), (1280, 720)] {
        let k = intrinsics(width, height);
        let reference_rgb = resize_rgb(&reference_rgb, width, height).expect("resize");
        let frame = Frame {
            v: PROTOCOL_VERSION,
            rig: acr_protocol::RigId::from_static("bench"),
            seq: 1,
            stamp_ns: 0,
            after_motion: 0,
            intrinsics: k.clone(),
            rgb: resize_rgb(&rgb, width, height).expect("resize"),
            depth: Some(resize_depth(&depth, width, height).expect("resize")),
        };
        for (name, config) in [("sift", EstimatorConfig::default()), ("orb", EstimatorConfig::fast())] {
            let id = |stage: &str| format!("{name}/{width}x{height}/{stage}");
            let reference = ReferenceFeatures::compute(&config, &k, &reference_rgb).expect("reference");
            let current = detect(&reference.settings, &frame.rgb).expect("detect");
            let (_, inliers) = estimate_with_inliers(&config, &reference, &frame, Method::Epnp).expect("estimate");
            let points: Vec<[f64; 3]> = inliers.current_points.iter().flatten().copied().collect();
            let pnp = PnpSettings::from(&config);
            c.bench_function(&id("detect"), |b| b.iter(|| detect(&reference.settings, &frame.rgb).expect("detect")));
            c.bench_function(&id("match"), |b| {
                b.iter(|| {
                    match_descriptors(
                        &current.descriptors,
                        &reference.features.descriptors,
                        config.ratio,
                        config.mutual_check,
                        config.matcher,
                    )
                    .expect("match")
                })
            });
            c.bench_function(&id("solve+refine (inliers)"), |b| {
                b.iter(|| solve_pnp(&points, &inliers.reference_px, &k, &pnp).expect("pnp"))
            });
            c.bench_function(&id("estimate cached"), |b| {
                b.iter(|| estimate(&config, &reference, &frame, Method::Epnp).expect("estimate"))
            });
            c.bench_function(&id("estimate recomputing reference"), |b| {
                b.iter(|| {
                    let r = ReferenceFeatures::compute(&config, &k, &reference_rgb).expect("reference");
                    estimate(&config, &r, &frame, Method::Epnp).expect("estimate")
                })
            });
        }
    }
}

fn matchers(c: &mut Criterion) {
    let Matcher::Flann { trees, checks, .. } = Matcher::default() else { unreachable!("FLANN is the default") };
    let always_flann = Matcher::Flann { trees, checks, above: 0 };
    for rows in [1000, 2000, 3000, 4000] {
        // N SIFT keypoints per image: the sim's textured scenes give about 4000, TUM far fewer.
        let (current, reference) = descriptor_pair(rows, 30);
        for (name, kind) in [("brute force", Matcher::BruteForce), ("flann", always_flann)] {
            c.bench_function(&format!("match {rows}x{rows}/{name}"), |b| {
                b.iter(|| match_descriptors(&current, &reference, 0.75, true, kind).expect("match"))
            });
        }
    }
}

/// A desk frame after a 1 degree / 10 mm hand motion, with a prediction 0.5 degree / 5 mm off its
/// true pose: the full path (the profile's settings, no prediction) against the guided path.
fn sim_paths(c: &mut Criterion) {
    let mut rig = Rig::new(RigConfig { scene: "desk".into(), seed: 3, ..RigConfig::default() }).expect("rig");
    let world_from_ref = rig.world_from_camera();
    let (reference_rgb, _) = rig.capture(false);
    rig.execute(&Isometry3::new(Vector3::new(0.006, -0.004, 0.005), Vector3::new(0.01, 0.012, -0.004)));
    let (rgb, depth) = rig.capture(true);
    let truth = world_from_ref.inverse() * rig.world_from_camera();
    let k = rig.intrinsics().clone();
    let frame = Frame {
        v: PROTOCOL_VERSION,
        rig: acr_protocol::RigId::from_static("bench"),
        seq: 2,
        stamp_ns: 0,
        after_motion: 1,
        intrinsics: k.clone(),
        rgb,
        depth,
    };
    let default = Pipeline::default();
    let (reference, _) = Reference::register(&default, &k, &reference_rgb).expect("reference");
    let off = Isometry3::new(Vector3::new(0.004, -0.003, 0.0), Vector3::new(0.004, 0.007, 0.0));
    let hint = Prediction { reference: reference.hash.clone(), ref_from_cur: Pose::from_isometry(&(truth * off)) };
    let guided = pipeline::estimate(&default, &reference, &frame, Method::Epnp, Some(&hint)).expect("guided");
    assert_eq!(guided.path, Some(EstimatePath::Guided), "{:?}", guided.failed_attempts);
    let config = EstimatorConfig::default();
    let features = ReferenceFeatures::compute(&config, &k, &reference_rgb).expect("features");
    c.bench_function("sim desk/full, trees per call (the pipeline before)", |b| {
        b.iter(|| estimate(&config, &features, &frame, Method::Epnp).expect("estimate"))
    });
    c.bench_function("sim desk/full, cached trees", |b| {
        b.iter(|| pipeline::estimate(&default, &reference, &frame, Method::Epnp, None).expect("estimate"))
    });
    c.bench_function("sim desk/guided", |b| {
        b.iter(|| pipeline::estimate(&default, &reference, &frame, Method::Epnp, Some(&hint)).expect("estimate"))
    });
}

criterion_group!(benches, bench, matchers, sim_paths);
criterion_main!(benches);
