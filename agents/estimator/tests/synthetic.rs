//! Geometry and failure handling without real data: points projected through known poses for
//! the solvers, a generated texture (shifted to make a second view) for the full pipeline, and
//! malformed or unrelated inputs that must give typed errors, never a panic or a pose.

use std::sync::Arc;

use acr_estimator::geometry::{self, TwoViewSettings};
use acr_estimator::{
    estimate, pipeline, EstimatorConfig, Pipeline, Profile, Reference, ReferenceCache, ReferenceFeatures,
};
use acr_protocol::{DepthImage, EstimateErrorCode, Frame, Intrinsics, Method, RgbImage, PROTOCOL_VERSION};
use nalgebra::{Isometry3, Point3, Vector3};

const W: u32 = 640;
const H: u32 = 480;
/// Depth of the textured plane, metres, and its depth scale (millimetres).
const PLANE_Z_M: f64 = 1.5;
const DEPTH_SCALE: f64 = 1000.0;
/// Noise-free correspondences: solvers must recover the pose to numerical precision; the
/// bounds leave room for RANSAC's final refit only.
const EXACT_DEG: f64 = 0.05;
/// Five-point runs USAC_ACCURATE, whose local optimisation refits E on the inliers: noise-free it
/// is as exact as the others (plain RANSAC kept a minimal-sample model up to ~1 deg off along the
/// rotation/translation ambiguity, every point still within the threshold).
const FIVE_POINT_DEG: f64 = EXACT_DEG;
const FIVE_POINT_DIRECTION_DEG: f64 = EXACT_DEG;

/// Deterministic xorshift, so the tests need no RNG crate and always see the same data.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn intrinsics() -> Intrinsics {
    Intrinsics { fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: W, height: H, distortion: vec![] }
}

/// Random grey rectangles on a grey background: corners and blobs at every scale.
fn texture(seed: u64) -> RgbImage {
    let mut rng = Rng(seed);
    let mut g = vec![128u8; (W * H) as usize];
    for _ in 0..600 {
        let (x0, y0) = (rng.range(0.0, W as f64) as u32, rng.range(0.0, H as f64) as u32);
        let (w, h) = (rng.range(4.0, 60.0) as u32, rng.range(4.0, 60.0) as u32);
        let v = rng.range(0.0, 255.0) as u8;
        for y in y0..(y0 + h).min(H) {
            for x in x0..(x0 + w).min(W) {
                g[(y * W + x) as usize] = v;
            }
        }
    }
    RgbImage { width: W, height: H, data: g.iter().flat_map(|&v| [v, v, v]).collect() }
}

/// `image` moved left by `dx` pixels (the right edge repeats): a fronto-parallel plane seen by
/// a camera translated by `dx * Z / fx` along x.
fn shifted(image: &RgbImage, dx: u32) -> RgbImage {
    let mut data = Vec::with_capacity(image.data.len());
    for y in 0..H {
        for x in 0..W {
            data.extend_from_slice(&image.pixel((x + dx).min(W - 1), y));
        }
    }
    RgbImage { width: W, height: H, data }
}

fn flat_depth(z_m: f64) -> DepthImage {
    let v = (z_m * DEPTH_SCALE) as u16;
    DepthImage::from_values(W, H, DEPTH_SCALE, &vec![v; (W * H) as usize])
}

fn frame(rgb: RgbImage, depth: Option<DepthImage>) -> Frame {
    Frame {
        v: PROTOCOL_VERSION,
        rig: acr_protocol::RigId::from_static("synthetic"),
        seq: 7,
        stamp_ns: 0,
        after_motion: 3,
        intrinsics: intrinsics(),
        rgb,
        depth,
    }
}

fn reference(config: &EstimatorConfig, seed: u64) -> ReferenceFeatures {
    ReferenceFeatures::compute(config, &intrinsics(), &texture(seed)).expect("reference features")
}

fn known_pose() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.12, -0.05, 0.08), Vector3::new(0.05, -0.1, 0.03))
}

/// Normalised projections of `points` (current camera) in the current and reference cameras.
fn project_pair(points: &[Point3<f64>], ref_from_cur: &Isometry3<f64>) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    points
        .iter()
        .map(|p| {
            let q = ref_from_cur * p;
            ([p.x / p.z, p.y / p.z], [q.x / q.z, q.y / q.z])
        })
        .unzip()
}

fn two_view_settings() -> TwoViewSettings {
    TwoViewSettings { threshold: 1.0 / 525.0, min_inliers: 20, confidence: 0.999, iterations: 2000 }
}

#[test]
fn five_point_returns_ref_from_cur_with_the_right_direction() {
    let mut rng = Rng(42);
    let points: Vec<Point3<f64>> =
        (0..200).map(|_| Point3::new(rng.range(-1.0, 1.0), rng.range(-0.8, 0.8), rng.range(1.5, 4.0))).collect();
    let truth = known_pose();
    let (cur, refn) = project_pair(&points, &truth);
    let sol = geometry::five_point(&cur, &refn, &two_view_settings()).expect("five-point");
    let rot = (truth.rotation.inverse() * sol.ref_from_cur.rotation).angle().to_degrees();
    let dir = sol.ref_from_cur.translation.vector.angle(&truth.translation.vector).to_degrees();
    assert!(rot < FIVE_POINT_DEG, "rotation off by {rot} deg");
    assert!(dir < FIVE_POINT_DIRECTION_DEG, "direction off by {dir} deg (a sign error would be ~180)");
    assert!((sol.ref_from_cur.translation.vector.norm() - 1.0).abs() < 1e-9, "unit translation");
}

#[test]
fn homography_picks_the_physical_decomposition_and_metric_scale() {
    let mut rng = Rng(7);
    // A tilted plane in front of the current camera: n . X = d.
    let normal = Vector3::new(0.2, -0.3, 1.0).normalize();
    let d = 2.0;
    let points: Vec<Point3<f64>> = (0..150)
        .map(|_| {
            let (x, y) = (rng.range(-0.5, 0.5), rng.range(-0.4, 0.4));
            let z = d / normal.dot(&Vector3::new(x, y, 1.0));
            Point3::new(x * z, y * z, z)
        })
        .collect();
    let truth = known_pose();
    let (cur, refn) = project_pair(&points, &truth);
    let with_depth: Vec<Option<[f64; 3]>> = points.iter().map(|p| Some([p.x, p.y, p.z])).collect();
    let (sol, _) = geometry::homography(&cur, &refn, &with_depth, &two_view_settings()).expect("homography");
    let rot = (truth.rotation.inverse() * sol.ref_from_cur.rotation).angle().to_degrees();
    let t_err = (sol.ref_from_cur.translation.vector - truth.translation.vector).norm();
    assert!(rot < EXACT_DEG, "rotation off by {rot} deg");
    assert!(t_err < 1e-3, "translation off by {t_err} m");
}

#[test]
fn epnp_recovers_a_known_shift_with_metric_translation() {
    const SHIFT_PX: u32 = 15;
    let config = EstimatorConfig::default();
    let reference = reference(&config, 1);
    let current = frame(shifted(&texture(1), SHIFT_PX), Some(flat_depth(PLANE_Z_M)));
    let e = estimate(&config, &reference, &current, Method::Epnp).expect("estimate");
    let expected = SHIFT_PX as f64 * PLANE_Z_M / intrinsics().fx;
    let t = e.ref_from_cur.translation;
    // Depth is quantised to 1 mm; the bound is a few times that.
    assert!(
        (t[0] - expected).abs() < 3e-3 && t[1].abs() < 3e-3 && t[2].abs() < 3e-3,
        "translation {t:?}, expected x = {expected}"
    );
    assert!(e.ref_from_cur.angle().to_degrees() < 0.1);
    assert!(e.metric && e.inliers as usize >= config.min_inliers);
    assert!((e.afd_px - SHIFT_PX as f64).abs() < 0.5, "afd {}", e.afd_px);
    assert_eq!((e.frame_seq, e.after_motion, e.v), (7, 3, PROTOCOL_VERSION));
    assert_eq!(e.reference, reference.hash);
    let t = e.timings;
    assert!(t.total_ms >= t.detect_ms + t.match_ms + t.solve_ms + t.refine_ms - 1e-6);

    let h = estimate(&config, &reference, &current, Method::Homography).expect("homography");
    assert!((h.ref_from_cur.translation[0] - expected).abs() < 5e-3, "homography {:?}", h.ref_from_cur.translation);
    let fast = estimate(
        &EstimatorConfig::fast(),
        &ReferenceFeatures::compute(&EstimatorConfig::fast(), &intrinsics(), &texture(1)).expect("orb reference"),
        &current,
        Method::Epnp,
    )
    .expect("orb estimate");
    assert!((fast.ref_from_cur.translation[0] - expected).abs() < 5e-3);
}

fn code(result: Result<acr_protocol::Estimate, acr_protocol::EstimateError>) -> EstimateErrorCode {
    match result {
        Ok(e) => panic!("expected an error, got a pose {:?}", e.ref_from_cur),
        Err(e) => e.code,
    }
}

#[test]
fn typed_errors_instead_of_poses() {
    let config = EstimatorConfig::default();
    let reference = reference(&config, 1);
    let good = frame(shifted(&texture(1), 5), Some(flat_depth(PLANE_Z_M)));

    let no_depth = Frame { depth: None, ..good.clone() };
    assert_eq!(code(estimate(&config, &reference, &no_depth, Method::Epnp)), EstimateErrorCode::NoDepth);
    assert_eq!(code(estimate(&config, &reference, &no_depth, Method::Homography)), EstimateErrorCode::NoDepth);
    let fp = estimate(&config, &reference, &no_depth, Method::FivePoint);
    assert!(fp.is_ok(), "five-point needs no depth: {fp:?}");
    let zero_depth =
        Frame { depth: Some(DepthImage::from_values(W, H, DEPTH_SCALE, &vec![0; (W * H) as usize])), ..good.clone() };
    assert_eq!(code(estimate(&config, &reference, &zero_depth, Method::Epnp)), EstimateErrorCode::NoDepth);

    let blank = frame(RgbImage { width: W, height: H, data: vec![90; (W * H * 3) as usize] }, Some(flat_depth(1.0)));
    assert_eq!(code(estimate(&config, &reference, &blank, Method::Epnp)), EstimateErrorCode::TooFewFeatures);
    let blank_ref = ReferenceFeatures::compute(&config, &intrinsics(), &blank.rgb);
    assert_eq!(blank_ref.map(|_| ()).map_err(|e| e.code), Err(EstimateErrorCode::TooFewFeatures));

    for seed in [2, 3, 4] {
        let unrelated = frame(texture(seed), Some(flat_depth(PLANE_Z_M)));
        for method in [Method::Epnp, Method::FivePoint, Method::Homography] {
            let c = code(estimate(&config, &reference, &unrelated, method));
            assert!(
                matches!(c, EstimateErrorCode::TooFewMatches | EstimateErrorCode::TooFewInliers),
                "unrelated image {seed} with {method:?}: {c:?}"
            );
        }
    }
}

#[test]
fn malformed_frames_are_rejected_without_panicking() {
    let config = EstimatorConfig::default();
    let reference = reference(&config, 1);
    let good = frame(shifted(&texture(1), 5), Some(flat_depth(PLANE_Z_M)));
    let mut cases: Vec<(Frame, EstimateErrorCode)> = Vec::new();
    let mut f = good.clone();
    f.rgb.data.truncate(100);
    cases.push((f, EstimateErrorCode::InvalidFrame));
    let mut f = good.clone();
    f.intrinsics.fx = f64::NAN;
    cases.push((f, EstimateErrorCode::BadIntrinsics));
    let mut f = good.clone();
    f.intrinsics.fx = -500.0;
    cases.push((f, EstimateErrorCode::BadIntrinsics));
    let mut f = good.clone();
    // No intrinsics at all (an uncalibrated camera's all-zero matrix): missing, not bad.
    (f.intrinsics.fx, f.intrinsics.fy) = (0.0, 0.0);
    cases.push((f, EstimateErrorCode::MissingIntrinsics));
    let mut f = good.clone();
    f.intrinsics.distortion = vec![0.1, 0.2, 0.3];
    cases.push((f, EstimateErrorCode::BadIntrinsics));
    let mut f = good.clone();
    // Intrinsics of another image size (the principal point still inside it): not this frame's.
    f.intrinsics.width = 600;
    cases.push((f, EstimateErrorCode::InvalidFrame));
    let mut f = good.clone();
    // A principal point outside the middle half of the image: not intrinsics of this camera.
    f.intrinsics.cx = 5.0;
    cases.push((f, EstimateErrorCode::BadIntrinsics));
    let mut f = good.clone();
    f.depth = Some(DepthImage::from_values(2, 2, DEPTH_SCALE, &[1000; 4]));
    cases.push((f, EstimateErrorCode::InvalidFrame));
    let mut f = good.clone();
    if let Some(d) = f.depth.as_mut() {
        d.scale = 0.0;
    }
    cases.push((f, EstimateErrorCode::InvalidFrame));
    let mut f = good.clone();
    f.rgb = RgbImage { width: 0, height: 0, data: vec![] };
    cases.push((f, EstimateErrorCode::InvalidFrame));
    for (i, (f, expected)) in cases.into_iter().enumerate() {
        for method in [Method::Epnp, Method::FivePoint, Method::Homography] {
            assert_eq!(code(estimate(&config, &reference, &f, method)), expected, "case {i} {method:?}");
        }
    }
    let mut bad_ref = intrinsics();
    bad_ref.fy = -1.0;
    assert_eq!(
        ReferenceFeatures::compute(&config, &bad_ref, &texture(1)).map(|_| ()).map_err(|e| e.code),
        Err(EstimateErrorCode::BadIntrinsics)
    );
    let bad_config = EstimatorConfig { ratio: f64::NAN, ..config.clone() };
    assert_eq!(code(estimate(&bad_config, &reference, &good, Method::Epnp)), EstimateErrorCode::Internal);
}

#[test]
fn cache_evicts_least_recently_used_and_shares_across_threads() {
    let pipeline = Pipeline { profile: Profile::Fast, ..Pipeline::default() };
    let cache = ReferenceCache::new(2);
    let refs: Vec<Arc<Reference>> = (1..=3)
        .map(|s| Arc::new(Reference::register(&pipeline, &intrinsics(), &texture(s)).expect("features").0))
        .collect();
    assert!(cache.insert(Arc::clone(&refs[0])).is_none());
    assert!(cache.insert(Arc::clone(&refs[1])).is_none());
    assert!(cache.get(&refs[0].hash).is_some()); // refs[1] is now the least recently used
    assert_eq!(cache.insert(Arc::clone(&refs[2])), Some(refs[1].hash.clone()));
    assert_eq!(cache.len(), 2);
    assert!(cache.get(&refs[1].hash).is_none());
    let current = frame(shifted(&texture(3), 10), Some(flat_depth(PLANE_Z_M)));
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let r = cache.get(&refs[2].hash).expect("cached");
                pipeline::estimate(&pipeline, &r, &current, Method::Epnp, None)
                    .expect("estimate from a shared reference");
            });
        }
    });
}
