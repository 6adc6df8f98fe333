//! A pure-geometry model of the relocalization loop, for tests and benchmarks: a camera at
//! `ref_from_cur` behind a hidden hand-eye transform, estimates equal to the truth plus Gaussian
//! noise, AFD from random scene points through a 640x480 pinhole, and an in-memory [`RigIo`].

use acr_protocol::{
    now_ns, ControllerStatus, DepthImage, Estimate, EstimateError, EstimateErrorCode, Frame, Intrinsics, Lease,
    LeaseHolder, LeaseOp, Method, MotionCommand, MotionOutcome, MotionResult, PlatformState, Pose, Prediction,
    RgbImage, RigId, StageTimings, MAX_LEASE_MS, PROTOCOL_VERSION,
};
use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, UnitSphere};

use crate::job::{EstimateFailure, IoError, JobReport, RigIo};
use crate::strategy::Observation;

/// Width of the model camera's images, pixels.
pub const WIDTH: u32 = 640;
/// Height of the model camera's images, pixels.
pub const HEIGHT: u32 = 480;
/// 60 degrees horizontal field of view at 640 pixels: 320 / tan(30 deg).
pub const FOCAL_PX: f64 = 554.256;
/// Scene points lie at least this far from the reference camera (metres) ...
pub const SCENE_NEAR_M: f64 = 1.0;
/// ... and at most this far (metres).
pub const SCENE_FAR_M: f64 = 2.5;
/// How many scene points there are.
pub const SCENE_POINTS: usize = 200;
/// Fewer scene points than this in view and the model's estimator fails (`TooFewInliers`).
pub const MIN_VISIBLE_POINTS: usize = 20;
/// Hand-eye translation of the paper's virtual experiments, `t_X = [5, 5, 5]` (UE4 centimetres).
pub const HAND_EYE_TRANSLATION_M: f64 = 0.05;
/// Start offsets of [`random_start`]: rotation angle and translation length ranges.
pub const START_ROTATION_DEG: (f64, f64) = (3.0, 10.0);
/// ... and metres.
pub const START_TRANSLATION_M: (f64, f64) = (0.05, 0.20);
/// Depth scale of the model's (empty) depth images: millimetres.
const DEPTH_SCALE: f64 = 1000.0;

/// Per-axis standard deviations added to a true pose: rotation vector (radians), translation (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Of each rotation vector component, radians.
    pub rotation_rad: f64,
    /// Of each translation component, metres.
    pub translation_m: f64,
}

impl Noise {
    /// No noise: estimates are the truth.
    pub const NONE: Noise = Noise { rotation_rad: 0.0, translation_m: 0.0 };
}

/// The hidden rig and its estimator's accuracy per method.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelConfig {
    /// The camera's pose in the hand frame (`X`), unknown to the controller.
    pub hand_from_camera: Isometry3<f64>,
    /// EPnP + refinement: 0.02 deg / 0.3 mm, an assumed order for 640x480 scenes at 1-2.5 m.
    pub epnp_noise: Noise,
    /// Five-point: noise added to the true translation before it is normalised to a direction.
    pub five_point_noise: Noise,
    /// Homography on a non-planar scene: its decomposition mixes rotation with translation and
    /// the median depth is a crude scale, so it is assumed an order worse than EPnP.
    pub homography_noise: Noise,
    /// Seed of the scene and the noise.
    pub seed: u64,
}

impl ModelConfig {
    /// A rig with hand-eye transform `hand_from_camera`, the default noise, seeded with `seed`.
    pub fn new(hand_from_camera: Isometry3<f64>, seed: u64) -> Self {
        let epnp = Noise { rotation_rad: 0.02_f64.to_radians(), translation_m: 0.3e-3 };
        ModelConfig {
            hand_from_camera,
            epnp_noise: epnp,
            five_point_noise: epnp,
            homography_noise: Noise { rotation_rad: 0.2_f64.to_radians(), translation_m: 3e-3 },
            seed,
        }
    }
}

/// A hand-eye transform rotated by `angle_deg` about a random axis (from `seed`), translated by
/// [`HAND_EYE_TRANSLATION_M`] along each axis.
pub fn hand_eye(angle_deg: f64, seed: u64) -> Isometry3<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let axis = random_unit(&mut rng);
    Isometry3::new(Vector3::repeat(HAND_EYE_TRANSLATION_M), axis * angle_deg.to_radians())
}

/// A random start pose `ref_from_cur` within [`START_ROTATION_DEG`] and [`START_TRANSLATION_M`].
pub fn random_start(seed: u64) -> Isometry3<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let angle = rng.random_range(START_ROTATION_DEG.0..START_ROTATION_DEG.1).to_radians();
    let length = rng.random_range(START_TRANSLATION_M.0..START_TRANSLATION_M.1);
    Isometry3::new(random_unit(&mut rng) * length, random_unit(&mut rng) * angle)
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::from(UnitSphere.sample(rng))
}

fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal) * sigma)
}

/// The camera, its scene and its noisy estimator.
#[derive(Clone, Debug)]
pub struct GeometryModel {
    ref_from_cur: Isometry3<f64>,
    hand_from_camera: Isometry3<f64>,
    /// Scene points in the reference camera frame, all in its view.
    scene: Vec<Point3<f64>>,
    cfg: ModelConfig,
    rng: ChaCha8Rng,
}

impl GeometryModel {
    /// A model of `cfg` whose camera starts at `ref_from_cur` from the reference.
    pub fn new(cfg: ModelConfig, ref_from_cur: Isometry3<f64>) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let scene = (0..SCENE_POINTS)
            .map(|_| {
                let u = rng.random_range(0.0..WIDTH as f64);
                let v = rng.random_range(0.0..HEIGHT as f64);
                let z = rng.random_range(SCENE_NEAR_M..SCENE_FAR_M);
                Point3::new((u - cx()) / FOCAL_PX * z, (v - cy()) / FOCAL_PX * z, z)
            })
            .collect();
        GeometryModel { ref_from_cur, hand_from_camera: cfg.hand_from_camera, scene, cfg, rng }
    }

    /// The true current camera pose in the reference camera.
    pub fn ref_from_cur(&self) -> Isometry3<f64> {
        self.ref_from_cur
    }

    /// Distance of the camera from the reference pose, millimetres.
    pub fn error_mm(&self) -> f64 {
        self.ref_from_cur.translation.vector.norm() * 1e3
    }

    /// Rotation of the camera away from the reference pose, degrees.
    pub fn error_deg(&self) -> f64 {
        self.ref_from_cur.rotation.angle().to_degrees()
    }

    /// The hand moves by `hand_motion` (`before_from_after`, hand frame); the camera, rigidly
    /// attached by `X = hand_from_camera`, moves by `X^-1 * hand_motion * X` in its own frame.
    pub fn apply_hand_motion(&mut self, hand_motion: &Isometry3<f64>) {
        let x = self.hand_from_camera;
        self.ref_from_cur = self.ref_from_cur * x.inverse() * hand_motion * x;
    }

    /// Mean pixel distance between each visible scene point's projection in the current and the
    /// reference image, with the number of points in view; `None` below [`MIN_VISIBLE_POINTS`].
    pub fn afd_px(&self) -> Option<(f64, usize)> {
        let cur_from_ref = self.ref_from_cur.inverse();
        let (sum, count) = self
            .scene
            .iter()
            .filter_map(|p| Some((project(&(cur_from_ref * p))? - project(p)?).norm()))
            .fold((0.0, 0usize), |(s, n), d| (s + d, n + 1));
        (count >= MIN_VISIBLE_POINTS).then(|| (sum / count as f64, count))
    }

    /// What the estimator would say by `method`: the true pose plus the method's noise (the
    /// translation a unit direction for five-point), with the true AFD.
    pub fn observe(&mut self, method: Method) -> Result<Observation, EstimateError> {
        let (afd_px, visible) = self
            .afd_px()
            .ok_or_else(|| EstimateError::new(EstimateErrorCode::TooFewInliers, "too few scene points in view"))?;
        let noise = match method {
            Method::Epnp => self.cfg.epnp_noise,
            Method::FivePoint => self.cfg.five_point_noise,
            Method::Homography => self.cfg.homography_noise,
        };
        let true_rotation = self.ref_from_cur.rotation.scaled_axis();
        let rotation = true_rotation + gaussian(&mut self.rng, noise.rotation_rad);
        let mut translation = self.ref_from_cur.translation.vector + gaussian(&mut self.rng, noise.translation_m);
        let metric = method != Method::FivePoint;
        if !metric {
            translation = translation.try_normalize(0.0).ok_or_else(|| {
                EstimateError::new(EstimateErrorCode::Degenerate, "no translation to take a direction of")
            })?;
        }
        Ok(Observation { ref_from_cur: Isometry3::new(translation, rotation), metric, afd_px, inliers: visible as u32 })
    }
}

fn cx() -> f64 {
    WIDTH as f64 / 2.0
}

fn cy() -> f64 {
    HEIGHT as f64 / 2.0
}

/// Pixel of a camera-frame point, if in front of the camera and inside the image.
fn project(p: &Point3<f64>) -> Option<Vector2<f64>> {
    if p.z <= 0.0 {
        return None;
    }
    let u = FOCAL_PX * p.x / p.z + cx();
    let v = FOCAL_PX * p.y / p.z + cy();
    ((0.0..WIDTH as f64).contains(&u) && (0.0..HEIGHT as f64).contains(&v)).then(|| Vector2::new(u, v))
}

/// The model as a rig: an instant camera, an estimator that answers from the geometry, a
/// platform that executes each motion id once. Statuses are kept for inspection.
#[derive(Debug)]
pub struct ModelRig {
    /// The geometry behind it.
    pub model: GeometryModel,
    /// Every status the job reported, in order.
    pub statuses: Vec<ControllerStatus>,
    /// Every motion command received, including repeats.
    pub commands: Vec<MotionCommand>,
    rig: RigId,
    seq: u64,
    last_motion: u64,
    motions_executed: u64,
    home_from_hand: Isometry3<f64>,
    /// True pose at each frame taken, by sequence number.
    frame_truth: Vec<(u64, Isometry3<f64>)>,
    /// The job holding the model platform's lease (the model grants it to any job).
    pub lease_holder: Option<u64>,
}

/// The model platform's epoch: it never restarts.
pub const MODEL_EPOCH: u64 = 1;

impl ModelRig {
    /// `rig` with `model` as its camera, estimator and platform.
    pub fn new(rig: &RigId, model: GeometryModel) -> Self {
        ModelRig {
            model,
            statuses: Vec::new(),
            commands: Vec::new(),
            rig: rig.clone(),
            seq: 0,
            last_motion: 0,
            motions_executed: 0,
            home_from_hand: Isometry3::identity(),
            frame_truth: Vec::new(),
            lease_holder: None,
        }
    }

    /// The model platform as if it had executed motions up to `id` before (to test jobs that start
    /// late in the id range).
    pub fn with_last_motion(mut self, id: u64) -> Self {
        self.last_motion = id;
        self
    }

    /// Fills the report's ground-truth fields: per iteration from the frame it estimated, final
    /// from the camera's pose now.
    pub fn fill_truth(&self, report: &mut JobReport) {
        for record in &mut report.history {
            if let Some((_, pose)) = self.frame_truth.iter().find(|(seq, _)| *seq == record.frame_seq) {
                record.true_error_mm = Some(pose.translation.vector.norm() * 1e3);
                record.true_error_deg = Some(pose.rotation.angle().to_degrees());
            }
        }
        report.final_error_mm = Some(self.model.error_mm());
        report.final_error_deg = Some(self.model.error_deg());
    }

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx: FOCAL_PX,
            fy: FOCAL_PX,
            cx: cx(),
            cy: cy(),
            width: WIDTH,
            height: HEIGHT,
            distortion: Vec::new(),
        }
    }

    /// The platform's own view: last motion id, motions executed, commanded hand pose.
    pub fn platform_state(&self) -> PlatformState {
        PlatformState {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            stamp_ns: now_ns(),
            epoch: MODEL_EPOCH,
            last_motion: self.last_motion,
            motions_executed: self.motions_executed,
            hand_pose: Pose::from_isometry(&self.home_from_hand),
            acknowledged_ns: None,
            lease: self.lease_holder.map(|job| LeaseHolder { job, holder: "model".into() }),
            recent_jobs: Vec::new(),
        }
    }
}

impl RigIo for ModelRig {
    /// Frames carry blank images (the model estimates from geometry, not pixels). Motions settle
    /// instantly, so a frame after an unexecuted motion can never come: timeout.
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        if after_motion > self.last_motion {
            return Err(IoError::Timeout { operation: "capture", after_ms: 0 });
        }
        self.seq += 1;
        self.frame_truth.push((self.seq, self.model.ref_from_cur()));
        let pixels = (WIDTH * HEIGHT) as usize;
        Ok(Frame {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            seq: self.seq,
            stamp_ns: now_ns(),
            after_motion: self.last_motion,
            intrinsics: Self::intrinsics(),
            rgb: RgbImage { width: WIDTH, height: HEIGHT, data: vec![0; pixels * RgbImage::CHANNELS] },
            depth: Some(DepthImage::from_values(WIDTH, HEIGHT, DEPTH_SCALE, &vec![0; pixels])),
        })
    }

    /// Only the latest frame can be estimated: the model knows the present pose, not the past.
    /// The model estimates from geometry: a prediction changes nothing.
    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        _prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        if frame.seq != self.seq || frame.after_motion != self.last_motion {
            let message = format!("the model estimates only its latest frame {}", self.seq);
            return Err(EstimateFailure::Estimator(EstimateError::new(EstimateErrorCode::InvalidFrame, message)));
        }
        let obs = self.model.observe(method).map_err(EstimateFailure::Estimator)?;
        Ok(Estimate {
            v: PROTOCOL_VERSION,
            reference: "model".into(),
            method,
            frame_seq: frame.seq,
            after_motion: frame.after_motion,
            ref_from_cur: Pose::from_isometry(&obs.ref_from_cur),
            metric: obs.metric,
            matches: obs.inliers,
            inliers: obs.inliers,
            inlier_ratio: 1.0,
            reprojection_rms_px: 0.0,
            afd_px: obs.afd_px,
            timings: StageTimings::default(),
            profile: None,
            path: None,
            failed_attempts: Vec::new(),
        })
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        self.lease_holder = match op {
            LeaseOp::Acquire | LeaseOp::Renew => Some(job),
            LeaseOp::Release => None,
        };
        Ok(Lease {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            job,
            epoch: MODEL_EPOCH,
            last_motion: self.last_motion,
            expires_in_ms: if op == LeaseOp::Release { 0 } else { MAX_LEASE_MS },
            // The model has one client, the job under test: there is nobody to tell apart.
            secret: acr_protocol::LeaseSecret::default(),
        })
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        self.commands.push(command.clone());
        let outcome = if command.id <= self.last_motion {
            MotionOutcome::AlreadyExecuted
        } else {
            let motion = command.hand_motion.to_isometry();
            self.model.apply_hand_motion(&motion);
            self.home_from_hand *= motion;
            self.last_motion = command.id;
            self.motions_executed += 1;
            MotionOutcome::Executed
        };
        Ok(MotionResult {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            id: command.id,
            job: command.job,
            epoch: MODEL_EPOCH,
            outcome,
            refusal: None,
            reason: String::new(),
            state: self.platform_state(),
            execution_error: None,
            retry_after_ms: None,
        })
    }

    async fn report(&mut self, status: &ControllerStatus) {
        self.statuses.push(status.clone());
    }
}
