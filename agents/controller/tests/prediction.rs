//! The job's predictions (the hint each estimate request after a motion carries, for guided
//! matching), checked against the geometry model: none for the first frame, none when switched
//! off or for a non-metric method; otherwise the last estimate composed with the motion sent
//! through the strategy's hand-eye guess. With exact estimates and the true hand-eye transform
//! as the guess, that is exactly where the next frame is taken (to 1e-9: products of a few
//! unit-scale isometries), which pins the composition order `ref_from_cur · X⁻¹ M X`.

use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig, Noise};
use acr_controller::{
    run_job, strategy_by_name, AcrDx, EstimateFailure, HandEyeEstimate, IoError, JobConfig, RigIo, Strategy,
    StrategyConfig,
};
use acr_protocol::{
    ControllerStatus, Estimate, Frame, Lease, LeaseOp, Method, MotionCommand, MotionResult, Pose, Prediction,
};
use nalgebra::Isometry3;

const EXACT: f64 = 1e-9;

/// The model rig, remembering each estimate request's prediction with the camera's true pose.
struct Watching {
    inner: ModelRig,
    /// (prediction sent, true ref_from_cur at the frame).
    requests: Vec<(Option<Prediction>, Isometry3<f64>)>,
}

impl RigIo for Watching {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        self.inner.capture(after_motion).await
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        self.requests.push((prediction.cloned(), self.inner.model.ref_from_cur()));
        self.inner.estimate(frame, method, prediction).await
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        self.inner.lease(op, job).await
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        self.inner.execute(command).await
    }

    async fn report(&mut self, status: &ControllerStatus) {
        self.inner.report(status).await
    }
}

fn exact_model(x: Isometry3<f64>) -> GeometryModel {
    let cfg = ModelConfig { epnp_noise: Noise::NONE, five_point_noise: Noise::NONE, ..ModelConfig::new(x, 5) };
    GeometryModel::new(cfg, random_start(6))
}

fn run(
    model: GeometryModel,
    strategy: &mut dyn Strategy,
    cfg: &JobConfig,
) -> Vec<(Option<Prediction>, Isometry3<f64>)> {
    let rig = acr_protocol::RigId::from_static("model");
    let mut io = Watching { inner: ModelRig::new(&rig, model), requests: Vec::new() };
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let report = rt.block_on(run_job(&mut io, &rig, strategy, cfg));
    // At least one motion, so at least one request after a motion (exact estimates with the
    // true hand-eye transform converge after one).
    assert!(report.iterations >= 1 && io.requests.len() >= 2, "the job moved: {:?}", report.stop_reason);
    io.requests
}

#[test]
fn with_the_true_hand_eye_guess_the_prediction_is_where_the_next_frame_is_taken() {
    let x = hand_eye(30.0, 3);
    let known =
        HandEyeEstimate { hand_from_camera: Pose::from_isometry(&x), samples: 8, residual_rad: 0.0, residual_m: 0.0 };
    let mut strategy = AcrDx::with_hand_eye(StrategyConfig::default(), known);
    let requests = run(exact_model(x), &mut strategy, &JobConfig::default());
    assert!(requests[0].0.is_none(), "the first frame has nothing to be predicted from");
    for (i, (prediction, truth)) in requests.iter().enumerate().skip(1) {
        let p = prediction.as_ref().unwrap_or_else(|| panic!("request {i} after a motion carries a prediction"));
        assert_eq!(p.reference, "model", "relative to the reference of the estimate it came from");
        let d = truth.inverse() * p.ref_from_cur.to_isometry();
        assert!(d.translation.vector.norm() < EXACT && d.rotation.angle() < EXACT, "request {i}: off by {d:?}");
    }
}

/// ACR-D guesses the hand-eye transform as the identity: its prediction is the estimate composed
/// with the hand motion itself, off the truth by what the hidden 15 degrees do to the motion.
#[test]
fn acr_d_predicts_through_the_identity() {
    let x = hand_eye(15.0, 4);
    let mut strategy = strategy_by_name("acr-d", &StrategyConfig::default()).expect("acr-d");
    let requests = run(exact_model(x), strategy.as_mut(), &JobConfig::default());
    let (first, second) = (&requests[0], &requests[1]);
    assert!(first.0.is_none());
    // The first motion is the full correction, inverse(P) (its bounds are twice it): with the
    // identity as hand-eye guess the camera is predicted back at the reference.
    let p = second.0.as_ref().expect("a prediction").ref_from_cur.to_isometry();
    assert!(p.translation.vector.norm() < EXACT && p.rotation.angle() < EXACT, "{p:?}");
    assert!(second.1.rotation.angle() > 1e-3, "while the hidden hand-eye rotation put it elsewhere");
}

#[test]
fn no_prediction_when_switched_off_or_for_five_point() {
    let x = hand_eye(15.0, 4);
    let mut acr_d = strategy_by_name("acr-d", &StrategyConfig::default()).expect("acr-d");
    let off = JobConfig { predict: false, ..JobConfig::default() };
    assert!(run(exact_model(x), acr_d.as_mut(), &off).iter().all(|(p, _)| p.is_none()));
    let mut acr_b = strategy_by_name("acr-b", &StrategyConfig::default()).expect("acr-b");
    assert!(run(exact_model(x), acr_b.as_mut(), &JobConfig::default()).iter().all(|(p, _)| p.is_none()));
}
