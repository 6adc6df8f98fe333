//! A rig with no transport: a simulated rig's camera and platform (the same state machines the
//! sim agent serves) and the estimator library, all called in-process: no Zenoh, no codec. The
//! baseline against which `acr bench overhead` measures what the transport adds.

use acr_protocol::sync::lock;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use acr_camera::Camera;
use acr_controller::{EstimateFailure, IoError, RigIo};
use acr_estimator::pipeline::estimate;
use acr_estimator::{Pipeline, Reference};
use acr_platform::{Platform, PlatformLimits};
use acr_protocol::{
    reference_hash, ControllerStatus, Estimate, EstimateError, EstimateErrorCode, Frame, Lease, LeaseOp, LeaseRequest,
    LeaseSecret, Method, MotionCommand, MotionResult, Pose, Prediction, RigId, Truth, MAX_LEASE_MS, PROTOCOL_VERSION,
};
use acr_sim::agent::{SimDriver, SimRig};
use acr_sim::{Rig, RigConfig};
use nalgebra::Isometry3;

/// One simulated rig and an estimator in this process. The estimator runs on the caller's thread.
pub struct LocalRig {
    rig: RigId,
    sim: Arc<Mutex<SimRig>>,
    camera: Camera<SimDriver>,
    platform: Platform<SimDriver>,
    estimator: Pipeline,
    /// The registered reference.
    reference: Option<Reference>,
    /// Wall time of each capture (render, noise, frame checks), milliseconds.
    render_ms: Vec<f64>,
}

impl LocalRig {
    /// The rig `rig` of `config` under `limits`, estimated with `estimator`.
    pub fn new(rig: &RigId, config: RigConfig, limits: PlatformLimits, estimator: Pipeline) -> anyhow::Result<Self> {
        let sim = Arc::new(Mutex::new(SimRig::new(Rig::new(config).map_err(|e| anyhow::anyhow!("rig {rig}: {e}"))?)));
        let camera = Camera::new(rig, SimDriver(sim.clone()));
        let platform = Platform::new(rig, SimDriver(sim.clone()), limits)?;
        Ok(LocalRig { rig: rig.clone(), sim, camera, platform, estimator, reference: None, render_ms: Vec::new() })
    }

    /// A frame after the platform's last motion, as `camera/capture` would serve it.
    pub fn frame(&mut self, with_depth: bool) -> anyhow::Result<Frame> {
        let start = Instant::now();
        let after = acr_camera::Acknowledged { motion: self.platform.last_motion(), at_ns: None };
        let frame = self.camera.capture(&after, with_depth)?;
        self.render_ms.push(start.elapsed().as_secs_f64() * 1e3);
        Ok(frame)
    }

    /// Register `frame`'s image as the job's reference; returns its hash and feature count.
    pub fn register(&mut self, frame: &Frame) -> Result<(String, usize), EstimateError> {
        let (reference, count) = Reference::register(&self.estimator, &frame.intrinsics, &frame.rgb)?;
        let hash = reference_hash(&frame.intrinsics, &frame.rgb);
        self.reference = Some(reference);
        Ok((hash, count))
    }

    /// Move the hand by `hand_motion` (`before_from_after`) with the next motion id, as a job of
    /// its own under a lease of its own (as `acr move`).
    pub fn move_hand(&mut self, hand_motion: &Isometry3<f64>) -> anyhow::Result<MotionResult> {
        let job = acr_protocol::random_id();
        let lease = self.platform.lease_at(&self.lease_request(LeaseOp::Acquire, job), Instant::now(), true)?;
        let secret = lease.secret.clone();
        let command = MotionCommand {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            id: lease.last_motion.checked_add(1).ok_or_else(|| anyhow::anyhow!("motion ids exhausted"))?,
            job,
            epoch: lease.epoch,
            hand_motion: Pose::from_isometry(hand_motion),
            secret: secret.clone(),
        };
        let result = self.platform.handle(&command);
        let release = LeaseRequest { secret, ..self.lease_request(LeaseOp::Release, job) };
        self.platform.lease_at(&release, Instant::now(), true)?;
        Ok(result)
    }

    fn lease_request(&self, op: LeaseOp, job: u64) -> LeaseRequest {
        LeaseRequest {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            op,
            job,
            holder: "this process".into(),
            ttl_ms: MAX_LEASE_MS,
            secret: LeaseSecret::default(),
        }
    }

    /// Ground truth relative to the registered reference, as `sim/truth` would answer it.
    pub fn truth(&self) -> Option<Truth> {
        let hash = &self.reference.as_ref()?.hash;
        lock(&self.sim).truth(&self.rig, hash).ok()
    }

    /// Wall time of every capture so far, milliseconds.
    pub fn render_ms(&self) -> &[f64] {
        &self.render_ms
    }
}

impl RigIo for LocalRig {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        let acked = self.platform.last_motion();
        if acked < after_motion {
            let detail = format!("motion {after_motion} not acknowledged by the platform (last is {acked})");
            return Err(IoError::Transport { operation: "capture", detail });
        }
        self.frame(true).map_err(|e| IoError::Transport { operation: "capture", detail: e.to_string() })
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        let Some(reference) = &self.reference else {
            let e = EstimateError::new(EstimateErrorCode::UnknownReference, "no reference registered");
            return Err(EstimateFailure::Estimator(e));
        };
        estimate(&self.estimator, reference, frame, method, prediction).map_err(EstimateFailure::Estimator)
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        // The holder is this process: its token lives as long as the rig.
        let req = self.lease_request(op, job);
        self.platform.lease_at(&req, Instant::now(), true).map_err(|e| IoError::Refused {
            operation: "lease",
            code: e.code,
            message: e.message,
        })
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        Ok(self.platform.handle(&command))
    }

    async fn report(&mut self, _status: &ControllerStatus) {}
}
