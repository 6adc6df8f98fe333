//! ACR-D, ACR-B and ACR-H run end to end through `run_job` against the geometry model: the
//! convergence region of eq. 3, iteration counts, and accuracy, over fixed seeded episodes.

use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig, Noise};
use acr_controller::{run_job, strategy_by_name, JobConfig, JobReport, StopReason, StrategyConfig};
use nalgebra::{Isometry3, Vector3};

/// Episodes per setting: enough for medians, small enough for a debug test run.
const EPISODES: u64 = 20;
/// Start poses come from their own seeds so the same start meets every hand-eye angle.
const START_SEED_OFFSET: u64 = 1000;

struct Episode {
    report: JobReport,
    initial_error_mm: f64,
}

fn episode(strategy: &str, hand_eye_deg: f64, seed: u64, cfg: &StrategyConfig) -> Episode {
    let model = GeometryModel::new(
        ModelConfig::new(hand_eye(hand_eye_deg, seed), seed),
        random_start(seed + START_SEED_OFFSET),
    );
    let initial_error_mm = model.error_mm();
    let mut rig = ModelRig::new(&acr_protocol::RigId::from_static("model"), model);
    let mut strategy = strategy_by_name(strategy, cfg).expect("known strategy");
    let job = JobConfig { retry_delay_ms: 0, ..JobConfig::job(1) };
    let runtime = tokio::runtime::Builder::new_current_thread().build().expect("runtime");
    let mut report =
        runtime.block_on(run_job(&mut rig, &acr_protocol::RigId::from_static("model"), strategy.as_mut(), &job));
    rig.fill_truth(&mut report);
    Episode { report, initial_error_mm }
}

fn episodes(strategy: &str, hand_eye_deg: f64, cfg: &StrategyConfig) -> Vec<Episode> {
    (0..EPISODES).map(|seed| episode(strategy, hand_eye_deg, seed, cfg)).collect()
}

fn median(mut v: Vec<u32>) -> u32 {
    v.sort_unstable();
    v[v.len() / 2]
}

fn iterations(eps: &[Episode]) -> Vec<u32> {
    eps.iter().map(|e| e.report.iterations).collect()
}

#[test]
fn one_model_step_reproduces_eq_3_with_the_papers_x_as_camera_from_hand() {
    // Paper, eq. 3 with its P = cur_from_ref and its X mapping hand into camera:
    // P' = X P^-1 X^-1 P. Ours: ref_from_cur' = ref_from_cur X^-1 M X with M = inverse(ref_from_cur).
    let x = hand_eye(40.0, 7);
    let start = random_start(8);
    let mut model = GeometryModel::new(ModelConfig::new(x, 1), start);
    model.apply_hand_motion(&start.inverse());
    let p = start.inverse();
    let x_paper = x.inverse();
    let paper = x_paper * p.inverse() * x_paper.inverse() * p;
    let ours = model.ref_from_cur().inverse();
    // Four products of unit-scale isometries: agreement to 1e-12 is exact arithmetic.
    assert!((ours.translation.vector - paper.translation.vector).norm() < 1e-12);
    assert!(ours.rotation.angle_to(&paper.rotation) < 1e-12);
}

#[test]
fn ideal_full_steps_contract_the_rotation_by_eq_3s_factor_below_60_degrees_only() {
    // Small rotations: R' ~ exp((I - R_X^T) w), whose gain perpendicular to the hand-eye axis
    // is sqrt(2 (1 - cos theta_X)): 0.77 at 45 degrees, 1.22 at 75. Measured over five full
    // steps from 0.5 degrees the linearisation holds to a few percent; allow 10%.
    for (angle, expect_shrink) in [(45.0_f64, true), (75.0, false)] {
        let x = Isometry3::new(Vector3::zeros(), Vector3::z() * angle.to_radians());
        let start = Isometry3::new(Vector3::zeros(), Vector3::x() * 0.5_f64.to_radians());
        let mut model = GeometryModel::new(ModelConfig::new(x, 2), start);
        for _ in 0..5 {
            let p = model.ref_from_cur();
            model.apply_hand_motion(&p.inverse());
        }
        let gain = (2.0 * (1.0 - angle.to_radians().cos())).sqrt();
        let ratio = model.error_deg() / 0.5;
        assert!((ratio / gain.powi(5) - 1.0).abs() < 0.1, "{angle} deg: ratio {ratio} vs {}", gain.powi(5));
        assert_eq!(ratio < 1.0, expect_shrink, "{angle} deg");
    }
}

#[test]
fn model_afd_is_zero_at_the_reference_and_grows_with_the_offset() {
    let model =
        |t: f64| GeometryModel::new(ModelConfig::new(Isometry3::identity(), 3), Isometry3::translation(t, 0.0, 0.0));
    let (afd0, visible) = model(0.0).afd_px().expect("scene in view");
    assert_eq!((afd0, visible), (0.0, acr_controller::model::SCENE_POINTS));
    // 1 mm sideways at 1-2.5 m with f = 554 px moves points 0.22-0.55 px.
    let (afd1, _) = model(1e-3).afd_px().expect("scene in view");
    assert!((0.22..0.56).contains(&afd1), "{afd1}");
    let (afd10, _) = model(10e-3).afd_px().expect("scene in view");
    assert!((afd10 / afd1 - 10.0).abs() < 0.1, "AFD is linear in small offsets: {afd10} vs {afd1}");
}

#[test]
fn acr_d_converges_at_hand_eye_rotations_0_15_30_45() {
    // The issue measured with such a model: median 4, max 6 iterations at 15 degrees, ~18 at
    // 45 (contraction 0.77 per iteration against a bound shrinking by 0.8). 30 iterations are
    // plenty up to 30 degrees (median 8, max 12); at 45 the slowest seeded start needs 26, so
    // allow 40.
    for (angle, max_iterations, max_median) in [(0.0, 30, 3), (15.0, 30, 5), (30.0, 30, 10), (45.0, 40, 22)] {
        let cfg = StrategyConfig { max_iterations, ..StrategyConfig::default() };
        let eps = episodes("acr-d", angle, &cfg);
        for (seed, e) in eps.iter().enumerate() {
            assert!(e.report.converged, "{angle} deg, seed {seed}: {:?}", e.report.stop_reason);
            assert!(matches!(e.report.stop_reason, StopReason::AfdBelowThreshold { .. }));
            // Sub-pixel AFD at 1-2.5 m means a few millimetres at most (0.5 px ~ 1-2.3 mm sideways).
            let err = e.report.final_error_mm.expect("filled");
            assert!(err < 5.0, "{angle} deg, seed {seed}: {err} mm");
        }
        let m = median(iterations(&eps));
        eprintln!("acr-d at {angle} deg: median {m} iterations, {:?}", iterations(&eps));
        assert!(m <= max_median, "{angle} deg: median {m}");
    }
}

#[test]
fn acr_d_does_not_converge_at_59_degrees_within_30_iterations() {
    // sqrt(2 (1 - cos 59 deg)) = 0.985: the rotation error barely shrinks per iteration.
    let eps = episodes("acr-d", 59.0, &StrategyConfig::default());
    for e in &eps {
        assert!(!e.report.converged, "{:?}", e.report.stop_reason);
        assert!(matches!(e.report.stop_reason, StopReason::MaxIterations { .. } | StopReason::Diverging { .. }));
    }
    eprintln!("acr-d at 59 deg: {:?}", iterations(&eps));
}

#[test]
fn acr_d_gives_up_cleanly_at_75_degrees_without_driving_the_camera_away() {
    // Full steps grow the error by 1.22 per iteration; the divergence window (3 rises) stops it
    // within a few iterations and the shrinking bounds cap every step, so the camera ends no
    // farther than 3 times its start distance (measured over 40 starts: at most 2.0).
    const MAX_GROWTH: f64 = 3.0;
    let eps = episodes("acr-d", 75.0, &StrategyConfig::default());
    for (seed, e) in eps.iter().enumerate() {
        assert!(!e.report.converged, "seed {seed}");
        assert!(
            matches!(e.report.stop_reason, StopReason::MaxIterations { .. } | StopReason::Diverging { .. }),
            "{:?}",
            e.report.stop_reason
        );
        let end = e.report.final_error_mm.expect("filled");
        assert!(end < MAX_GROWTH * e.initial_error_mm, "seed {seed}: {end} mm from {} mm", e.initial_error_mm);
    }
    eprintln!("acr-d at 75 deg: {:?}", iterations(&eps));
}

#[test]
fn acr_b_needs_at_least_twice_the_iterations_of_acr_d() {
    // The paper: ACR-D uses 1/3.5 to 1/2.1 of ACR-B's iterations. Same episodes, 15 degrees.
    let d = episodes("acr-d", 15.0, &StrategyConfig::default());
    let b = episodes("acr-b", 15.0, &StrategyConfig { max_iterations: 60, ..StrategyConfig::default() });
    assert!(b.iter().all(|e| e.report.converged), "ACR-B converges too, only slower");
    let (sum_d, sum_b) = (iterations(&d).iter().sum::<u32>(), iterations(&b).iter().sum::<u32>());
    eprintln!("15 deg: acr-d {:?} (sum {sum_d}), acr-b {:?} (sum {sum_b})", iterations(&d), iterations(&b));
    assert!(sum_b >= 2 * sum_d, "acr-b {sum_b} vs acr-d {sum_d}");
}

#[test]
fn acr_h_ends_clearly_less_accurate_than_acr_d() {
    // ACR-H meets the model's homography noise (0.2 deg / 3 mm, an order above EPnP's) with a
    // fixed gain and no shrinking bound, so the noise is never averaged out.
    let cfg = StrategyConfig::default();
    let final_afd = |eps: &[Episode]| {
        let mut v: Vec<f64> = eps.iter().map(|e| e.report.final_afd_px.expect("estimated")).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let d = final_afd(&episodes("acr-d", 15.0, &cfg));
    let h = final_afd(&episodes("acr-h", 15.0, &cfg));
    eprintln!("median final AFD at 15 deg: acr-d {d:.3} px, acr-h {h:.3} px");
    // ACR-D ends under its 0.5 px threshold; ACR-H's median at least 3 times that.
    assert!(d < cfg.afd_threshold_px && h > 3.0 * d, "acr-d {d}, acr-h {h}");
}

#[test]
fn noise_free_acr_d_lands_on_the_reference() {
    // Exact estimates with an identity hand-eye: the first motion is exactly inverse(P_A).
    let mut model_cfg = ModelConfig::new(Isometry3::identity(), 4);
    model_cfg.epnp_noise = Noise::NONE;
    let mut rig =
        ModelRig::new(&acr_protocol::RigId::from_static("model"), GeometryModel::new(model_cfg, random_start(5)));
    let mut strategy = strategy_by_name("acr-d", &StrategyConfig::default()).expect("known");
    let runtime = tokio::runtime::Builder::new_current_thread().build().expect("runtime");
    let job = JobConfig { retry_delay_ms: 0, ..JobConfig::job(1) };
    let report =
        runtime.block_on(run_job(&mut rig, &acr_protocol::RigId::from_static("model"), strategy.as_mut(), &job));
    assert!(report.converged && report.iterations == 1, "{report:?}");
    assert!(rig.model.error_mm() < 1e-9 && rig.model.error_deg() < 1e-9);
}
