//! The closed loop on real photographs: two episodes of bench/suites/tum_fr1_desk.toml (scenes
//! from TUM RGB-D freiburg1_desk: Sturm, Engelhard, Endres, Burgard, Cremers, IROS 2012; CC BY;
//! read from ../shared/data/tum) run with no transport (`LocalRig`: the sim rig and the
//! estimator library in this process), against the targets of the suite: ACR-D within 7
//! iterations, acr-dx within 4, true final error within 2 mm and 0.1 deg, final AFD within 0.5
//! px. The whole suite and its table: docs/bench.md. Fails when the data is missing and CI=true.

use std::path::{Path, PathBuf};

use acr_bench::lab::local_rig::LocalRig;
use acr_bench::suite::{read_suite, Scenario};
use acr_controller::{run_job, strategy_by_name, JobConfig, JobReport, StrategyConfig};
use acr_estimator::Pipeline;
use acr_jobs::error_of;
use acr_platform::PlatformLimits;
use acr_protocol::{MotionOutcome, RigId};

/// The targets: true final error and AFD at the end.
const MAX_ERROR_MM: f64 = 2.0;
const MAX_ERROR_DEG: f64 = 0.1;
const MAX_AFD_PX: f64 = 0.5;

/// The suite, or `None` (the test skips) when the data folder is missing, unless CI=true, where
/// the test fails.
fn suite() -> Option<Vec<Scenario>> {
    acr_testdata::root()?;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let file: PathBuf = root.join("suites/tum_fr1_desk.toml");
    Some(read_suite(&file).expect("suite file"))
}

/// One episode: reference at home, the scenario's start, the strategy to its end; the report and
/// the true final error (mm, deg).
async fn episode(scenario: &Scenario, strategy: &str) -> (JobReport, f64, f64) {
    let id = RigId::from_static("tum");
    let config = scenario.rig_config().expect("rig config");
    let mut rig = LocalRig::new(&id, config, PlatformLimits::default(), Pipeline::default()).expect("rig");
    let reference = rig.frame(false).expect("reference");
    rig.register(&reference).expect("register the reference");
    let moved = rig.move_hand(&scenario.perturbation().hand_motion().expect("start")).expect("move");
    assert_eq!(moved.outcome, MotionOutcome::Executed, "{}", moved.reason);
    let mut strategy = strategy_by_name(strategy, &StrategyConfig::default()).expect("strategy");
    let report = run_job(&mut rig, &id, strategy.as_mut(), &JobConfig::job(acr_protocol::random_id())).await;
    let (mm, deg) = error_of(&rig.truth().expect("truth").ref_from_cur);
    (report, mm, deg)
}

async fn check(scenario: &Scenario, strategy: &str, max_iterations: u32) {
    let (report, mm, deg) = episode(scenario, strategy).await;
    let afd = report.final_afd_px.unwrap_or(f64::INFINITY);
    eprintln!(
        "{} seed {} {strategy}: {} iterations, AFD {afd:.3} px, {mm:.3} mm, {deg:.4} deg",
        scenario.scene, scenario.seed, report.iterations
    );
    assert!(report.converged, "{strategy}: {:?}", report.stop_reason);
    assert!(report.iterations <= max_iterations, "{strategy}: {} iterations", report.iterations);
    assert!(
        afd <= MAX_AFD_PX && mm <= MAX_ERROR_MM && deg <= MAX_ERROR_DEG,
        "{strategy}: {afd} px, {mm} mm, {deg} deg"
    );
}

/// ACR-D on the nine fused frames, from 0.8 of the way to frame 8's pose (7.2 deg, 87 mm).
#[tokio::test]
async fn acr_d_relocalizes_on_the_fused_fr1_desk_scene() {
    let Some(suite) = suite() else { return };
    let scenario = suite.iter().find(|s| s.scene.ends_with("fr1_desk_0-8.toml") && s.seed == 10).expect("scenario");
    check(scenario, "acr-d", 7).await;
}

/// acr-dx on frame 0 alone, from an 8 deg / 96 mm orbit.
#[tokio::test]
async fn acr_dx_relocalizes_on_the_fr1_desk_frame_0_scene() {
    let Some(suite) = suite() else { return };
    let scenario = suite.iter().find(|s| s.scene.ends_with("fr1_desk_0.toml") && s.seed == 4).expect("scenario");
    check(scenario, "acr-dx", 4).await;
}
