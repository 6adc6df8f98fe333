//! ACR-DX against the geometry model: it converges at any hand-eye rotation once its own motions
//! fix X, a warm start from a saved profile converges in one or two motions, and a contradicted
//! profile is dropped and relearned. `--nocapture` prints the iteration table against ACR-D.

use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig};
use acr_controller::{
    load_profile, run_job, save_profile, AcrD, AcrDx, HandEyeEstimate, HandEyeStatus, JobConfig, JobReport, Strategy,
    StrategyConfig,
};
use acr_protocol::Pose;
use nalgebra::{Isometry3, Vector3};

/// Episodes per hand-eye rotation.
const EPISODES: u64 = 20;
/// Start poses and estimator noise come from their own seeds; the warm job's from another set.
const START_SEED_OFFSET: u64 = 1000;
const WARM_SEED_OFFSET: u64 = 500;

/// Runs one job on a rig with hand-eye `x`, start and noise from `start_seed`.
fn job(strategy: &mut dyn Strategy, x: Isometry3<f64>, start_seed: u64) -> JobReport {
    let model = GeometryModel::new(ModelConfig::new(x, start_seed), random_start(start_seed + START_SEED_OFFSET));
    let mut rig = ModelRig::new(&acr_protocol::RigId::from_static("model"), model);
    let cfg = JobConfig { retry_delay_ms: 0, ..JobConfig::job(1) };
    let runtime = tokio::runtime::Builder::new_current_thread().build().expect("runtime");
    let mut report = runtime.block_on(run_job(&mut rig, &acr_protocol::RigId::from_static("model"), strategy, &cfg));
    rig.fill_truth(&mut report);
    report
}

/// Median and max of the iterations of converged jobs, and how many did not converge.
struct Summary {
    median: u32,
    max: u32,
    failed: usize,
}

fn summary(reports: &[JobReport]) -> Summary {
    let mut its: Vec<u32> = reports.iter().filter(|r| r.converged).map(|r| r.iterations).collect();
    its.sort_unstable();
    Summary {
        median: its.get(its.len() / 2).copied().unwrap_or(0),
        max: its.last().copied().unwrap_or(0),
        failed: reports.len() - its.len(),
    }
}

fn cell(s: &Summary) -> String {
    match s.failed {
        0 => format!("{:>2} / {:>2}", s.median, s.max),
        n if n as u64 == EPISODES => "no convergence".into(),
        n => format!("{:>2} / {:>2} ({n} failed)", s.median, s.max),
    }
}

#[test]
fn the_model_obeys_m_x_equals_x_c_with_x_hand_from_camera() {
    // Hand motion M sent, camera motion C = inverse(P_before) * P_after seen: M X = X C.
    let x = hand_eye(70.0, 9);
    let mut model = GeometryModel::new(ModelConfig::new(x, 9), random_start(9));
    let before = model.ref_from_cur();
    let m = Isometry3::new(Vector3::new(0.02, -0.01, 0.03), Vector3::new(0.05, -0.02, 0.08));
    model.apply_hand_motion(&m);
    let c = before.inverse() * model.ref_from_cur();
    let error = (x * c).inverse() * m * x;
    assert!(error.translation.vector.norm() < 1e-12 && error.rotation.angle() < 1e-12);
}

#[test]
fn acr_dx_converges_at_any_hand_eye_rotation_and_a_warm_start_in_two() {
    // Bounds from the targets: median <= 4 and max 6 cold at every rotation (measured over
    // 40 seeds: median 3-4, max 5, once 6 at 75 and 90 degrees where the last steps meet the
    // 0.02 deg noise floor); warm median <= 2 (measured 1-2, max 3).
    let cfg = StrategyConfig::default();
    eprintln!("hand-eye | acr-d med/max | acr-dx med/max | warm med/max | worst learned X error");
    for angle in [0.0, 15.0, 30.0, 45.0, 59.0, 75.0, 90.0] {
        let (mut d, mut dx, mut warm) = (Vec::new(), Vec::new(), Vec::new());
        let (mut worst_deg, mut worst_mm) = (0.0_f64, 0.0_f64);
        for seed in 0..EPISODES {
            let x = hand_eye(angle, seed);
            d.push(job(&mut AcrD::new(cfg.clone()), x, seed));
            let mut cold = AcrDx::new(cfg.clone());
            let report = job(&mut cold, x, seed);
            assert!(report.converged, "{angle} deg, seed {seed}: {} ({})", report.stop_reason, cold.hand_eye_status());
            let learned = cold.hand_eye().expect("calibrated after converging");
            let got = learned.hand_from_camera();
            worst_deg = worst_deg.max(got.rotation.angle_to(&x.rotation).to_degrees());
            worst_mm = worst_mm.max((got.translation.vector - x.translation.vector).norm() * 1e3);
            dx.push(report);
            let mut warmed = AcrDx::with_hand_eye(cfg.clone(), learned);
            let report = job(&mut warmed, x, seed + WARM_SEED_OFFSET);
            assert!(report.converged, "warm, {angle} deg, seed {seed}: {}", report.stop_reason);
            warm.push(report);
        }
        let (d, dx, warm) = (summary(&d), summary(&dx), summary(&warm));
        eprintln!(
            "{angle:>5} deg | {:>13} | {:>14} | {:>12} | {worst_deg:.2} deg, {worst_mm:.0} mm",
            cell(&d),
            cell(&dx),
            cell(&warm)
        );
        assert!(dx.median <= 4 && dx.max <= 6, "{angle} deg: acr-dx median {} max {}", dx.median, dx.max);
        assert!(warm.median <= 2 && warm.max <= 4, "{angle} deg: warm median {} max {}", warm.median, warm.max);
        // Two or three motions of 3-10 degrees fix R_X to a couple of degrees but t_X only to
        // centimetres (measured at most 1.9 deg, 126 mm over 40 seeds): enough, since a lever-arm
        // error moves the camera by (rotation still to correct) x (error).
        assert!(worst_deg < 3.0 && worst_mm < 200.0, "{angle} deg: {worst_deg} deg, {worst_mm} mm");
    }
}

#[test]
fn a_profile_round_trips_into_a_warm_start() {
    let x = hand_eye(75.0, 3);
    let mut cold = AcrDx::new(StrategyConfig::default());
    assert!(job(&mut cold, x, 3).converged);
    let learned = cold.hand_eye().expect("calibrated");
    let path = std::env::temp_dir().join(format!("acr-hand-eye-loop-{}.json", std::process::id()));
    save_profile(&path, &learned).expect("saved");
    let loaded = load_profile(&path).expect("readable").expect("present");
    std::fs::remove_file(&path).expect("cleanup");
    let mut warm = AcrDx::with_hand_eye(StrategyConfig::default(), loaded);
    let report = job(&mut warm, x, 3 + WARM_SEED_OFFSET);
    assert!(report.converged && report.iterations <= 2, "{report:?}");
    let refined = warm.hand_eye().expect("still calibrated");
    // Every motion made a pair: the profile's count plus this job's.
    assert_eq!(refined.samples, learned.samples + report.iterations);
}

#[test]
fn a_contradicted_profile_is_dropped_and_x_relearned() {
    // The camera was remounted 40 degrees about another axis since the profile was saved.
    let x = hand_eye(30.0, 5);
    let stale = Isometry3::rotation(Vector3::new(0.0, 40_f64.to_radians(), 0.0)) * x;
    let profile = HandEyeEstimate {
        hand_from_camera: Pose::from_isometry(&stale),
        samples: 6,
        residual_rad: 5e-4,
        residual_m: 8e-4,
    };
    let mut dx = AcrDx::with_hand_eye(StrategyConfig::default(), profile);
    let report = job(&mut dx, x, 5);
    assert!(report.converged, "{}", report.stop_reason);
    let HandEyeStatus::Calibrated { estimate } = dx.hand_eye_status() else {
        panic!("relearned: {}", dx.hand_eye_status())
    };
    let error_deg = estimate.hand_from_camera().rotation.angle_to(&x.rotation).to_degrees();
    assert!(error_deg < 3.0, "relearned X is {error_deg} deg off");
    eprintln!("stale profile: converged in {} iterations, {}", report.iterations, dx.hand_eye_status());
}
