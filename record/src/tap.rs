//! A [`RigIo`] that passes everything through to another one and watches the job go by: each
//! request and answer is recorded when a [`Recorder`] is given, and the first and latest frames
//! and the estimates acted on are kept for the report pictures.

use acr_controller::{EstimateFailure, IoError, RigIo};
use acr_protocol::{
    keys, CaptureRequest, ControllerStatus, Estimate, Frame, JobState, Lease, LeaseOp, Method, MotionCommand,
    MotionResult, Pose, Prediction, RgbImage, RigId, PROTOCOL_VERSION,
};

use crate::{Recorder, Role};

/// `inner`, watched: see the module's documentation.
pub struct Tap<I> {
    /// The rig I/O passed through to.
    pub inner: I,
    rig: RigId,
    recorder: Option<Recorder>,
    /// The job's first frame.
    pub first_frame: Option<RgbImage>,
    /// The job's latest frame.
    pub last_frame: Option<RgbImage>,
    /// `ref_from_cur` of each estimate the strategy acted on, in order.
    pub estimates: Vec<Pose>,
}

impl<I: RigIo + Send> Tap<I> {
    /// Watch `inner`, the I/O of `rig`, recording into `recorder` if given.
    pub fn new(inner: I, rig: &RigId, recorder: Option<Recorder>) -> Self {
        Tap { inner, rig: rig.clone(), recorder, first_frame: None, last_frame: None, estimates: Vec::new() }
    }

    fn record<M: acr_protocol::Message>(&self, key: keys::Key, role: Role, msg: &M) {
        if let Some(recorder) = &self.recorder {
            recorder.message(&key, role, msg);
        }
    }
}

impl<I: RigIo + Send> RigIo for Tap<I> {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        let key = || keys::camera_capture(&self.rig);
        let request = CaptureRequest { v: PROTOCOL_VERSION, rig: self.rig.clone(), after_motion, with_depth: true };
        self.record(key(), Role::Request, &request);
        let frame = self.inner.capture(after_motion).await?;
        self.record(key(), Role::Reply, &frame);
        if self.first_frame.is_none() {
            self.first_frame = Some(frame.rgb.clone());
        }
        self.last_frame = Some(frame.rgb.clone());
        Ok(frame)
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        // The request is the frame just recorded plus the reference hash and the method, which the
        // reply repeats, and the prediction, which the previous estimate and the motion recorded
        // since give again: it is not recorded a second time.
        let answer = self.inner.estimate(frame, method, prediction).await;
        match &answer {
            Ok(estimate) => self.record(keys::estimator_estimate(), Role::Reply, estimate),
            Err(EstimateFailure::Estimator(error)) => self.record(keys::estimator_estimate(), Role::Error, error),
            Err(EstimateFailure::Io(_)) => {}
        }
        answer
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        // The request holds the holder's name, which the inner I/O makes: only the answer is kept.
        let lease = self.inner.lease(op, job).await?;
        self.record(keys::platform_lease(&self.rig), Role::Reply, &lease);
        Ok(lease)
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        let key = || keys::platform_move(&self.rig);
        self.record(key(), Role::Request, &command);
        let result = self.inner.execute(command).await?;
        self.record(key(), Role::Reply, &result);
        Ok(result)
    }

    async fn report(&mut self, status: &ControllerStatus) {
        self.record(keys::controller_status(&self.rig), Role::Publication, status);
        if let (JobState::Moving | JobState::Converged, Some(pose)) = (status.state, status.estimate) {
            if self.estimates.last() != Some(&pose) {
                self.estimates.push(pose);
            }
        }
        self.inner.report(status).await
    }
}
