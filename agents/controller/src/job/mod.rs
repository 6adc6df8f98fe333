//! The relocalization job loop: capture, estimate, decide, move, over any rig I/O ([`RigIo`]),
//! whether Zenoh agents or the in-process [`crate::model`]. It enforces the safety rules: no motion
//! without a fresh estimate, failures mean recapture (bounded), never a guess.

use std::time::Duration;

use acr_protocol::{
    now_ns, AgentErrorCode, ControllerStatus, Estimate, EstimateErrorCode, Frame, JobState, LeaseOp, LeaseSecret,
    Message, Method, MotionCommand, MotionOutcome, Pose, Prediction, RefusalCode, RigId, MAX_ID, PROTOCOL_VERSION,
};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use tracing::{debug, info, warn, Instrument};

/// Waits for the platform's rate limit in one motion's sending, at most: a platform that keeps
/// saying "later" still ends the job.
pub const MAX_RATE_WAITS: u32 = 20;
/// The longest `retry_after_ms` waited for without counting as a failed attempt, ms: a platform
/// slower than this is retried like any other failure.
pub const MAX_RATE_WAIT_MS: u64 = 2_000;
/// Added to the platform's `retry_after_ms`, so that the command does not arrive a hair early.
const RATE_MARGIN_MS: u64 = 2;

use crate::strategy::{Decision, Observation, StopReason, Strategy};

mod report;
mod rig_io;

pub use report::{IterationRecord, JobReport};
pub use rig_io::{EstimateFailure, IoError, RigIo};

/// Per-job settings of the loop (the strategy has its own, [`crate::StrategyConfig`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct JobConfig {
    /// The job's id (1..=[`MAX_ID`]): its lease and every motion it sends carry it.
    pub job: u64,
    /// Consecutive failed attempts (capture/estimate, or sending one motion) tolerated before
    /// giving up; the attempts are `max_retries + 1`.
    pub max_retries: u32,
    /// Pause before a retry, so a `Busy` estimator is not hammered.
    pub retry_delay_ms: u64,
    /// Send the estimator a prediction of each frame after a motion: the last metric estimate
    /// composed with the motion through the strategy's hand-eye guess (guided matching). Only a
    /// hint: the estimator checks what it finds, and the strategy sees only estimates.
    pub predict: bool,
}

impl Default for JobConfig {
    fn default() -> Self {
        JobConfig { job: 1, max_retries: 4, retry_delay_ms: 200, predict: true }
    }
}

impl JobConfig {
    /// Job `job` with the default retries.
    pub fn job(job: u64) -> Self {
        JobConfig { job, ..JobConfig::default() }
    }
}

/// Runs one relocalization job to its end; never panics on rig input and never sends a motion
/// except in answer to an estimate of a frame taken after the previous motion's acknowledgement.
/// Everything it logs (the rig I/O's included) is in a `job` span naming the rig and the job:
/// its own, unless the caller already runs it in one (acr-jobs' `relocalize` opens it before the
/// job's registration), so that no line names the job twice.
pub async fn run_job<I: RigIo>(io: &mut I, rig: &RigId, strategy: &mut dyn Strategy, cfg: &JobConfig) -> JobReport {
    if tracing::Span::current().metadata().is_some_and(|m| m.name() == "job") {
        return drive_job(io, rig, strategy, cfg).await;
    }
    let span = tracing::error_span!("job", rig = %rig, job = cfg.job);
    drive_job(io, rig, strategy, cfg).instrument(span).await
}

async fn drive_job<I: RigIo>(io: &mut I, rig: &RigId, strategy: &mut dyn Strategy, cfg: &JobConfig) -> JobReport {
    let mut job = Job::new(io, rig, strategy.name(), cfg);
    job.status(JobState::Starting, "job started".into()).await;
    let reason = match job.take_lease().await {
        Ok(()) => {
            let reason = job.drive(strategy).await;
            job.give_up_lease().await;
            reason
        }
        Err(reason) => (false, reason),
    };
    let mut report = job.finish(reason).await;
    report.hand_eye = strategy.hand_eye();
    report
}

struct Job<'a, I> {
    io: &'a mut I,
    cfg: &'a JobConfig,
    rig: RigId,
    strategy: &'static str,
    history: Vec<IterationRecord>,
    /// Motions acknowledged.
    iterations: u32,
    failed_attempts: u32,
    last_ack: u64,
    next_id: u64,
    /// The platform's epoch, from the lease: every motion carries it.
    epoch: u64,
    /// The lease's secret: every motion carries it too.
    secret: LeaseSecret,
    last_frame_seq: Option<u64>,
    last_estimate: Option<Pose>,
    bounds: Option<(f64, f64)>,
    last_motion: Option<Pose>,
    /// The hint for the next frame's estimate (after the motion it assumes was acknowledged).
    prediction: Option<Prediction>,
}

impl<'a, I: RigIo> Job<'a, I> {
    fn new(io: &'a mut I, rig: &RigId, strategy: &'static str, cfg: &'a JobConfig) -> Self {
        Job {
            io,
            cfg,
            rig: rig.clone(),
            strategy,
            history: Vec::new(),
            iterations: 0,
            failed_attempts: 0,
            last_ack: 0,
            next_id: 0,
            epoch: 0,
            secret: LeaseSecret::default(),
            last_frame_seq: None,
            last_estimate: None,
            bounds: None,
            last_motion: None,
            prediction: None,
        }
    }

    /// Takes the platform's lease: the job's first frame must follow the platform's last motion,
    /// and its motion ids continue after it.
    async fn take_lease(&mut self) -> Result<(), StopReason> {
        if !(1..=MAX_ID).contains(&self.cfg.job) {
            return Err(StopReason::InvalidJob { detail: format!("job id {} is not in 1..=2^53-1", self.cfg.job) });
        }
        let lease = self.io.lease(LeaseOp::Acquire, self.cfg.job).await.map_err(|e| match e {
            IoError::Refused { code: AgentErrorCode::RigBusy, message, .. } => StopReason::RigBusy { message },
            other => StopReason::LeaseRefused { reason: other.to_string() },
        })?;
        self.epoch = lease.epoch;
        self.secret = lease.secret.clone();
        self.last_ack = lease.last_motion;
        self.next_id = next_id(lease.last_motion)?;
        info!(epoch = lease.epoch, after = lease.last_motion, "lease taken");
        Ok(())
    }

    /// Gives the lease up at the end of the job (best effort: it also ends with the holder's token).
    async fn give_up_lease(&mut self) {
        if let Err(e) = self.io.lease(LeaseOp::Release, self.cfg.job).await {
            warn!(error = %e, "lease not released; it ends with its token");
        }
    }

    /// Runs iterations until a stop; the bool says whether it is a convergence.
    async fn drive(&mut self, strategy: &mut dyn Strategy) -> (bool, StopReason) {
        loop {
            let estimate = match self.fresh_estimate(strategy.method()).await {
                Ok(e) => e,
                Err(reason) => return (false, reason),
            };
            let decision = strategy.step(&Observation::from(&estimate));
            self.record(&estimate, &decision);
            match decision {
                Decision::Converged { reason } => return (true, reason),
                Decision::GiveUp { reason } => return (false, reason),
                Decision::Move { hand_motion, rotation_bound_rad, translation_bound_m } => {
                    self.bounds = Some((rotation_bound_rad, translation_bound_m));
                    let command = MotionCommand {
                        v: PROTOCOL_VERSION,
                        rig: self.rig.clone(),
                        id: self.next_id,
                        job: self.cfg.job,
                        epoch: self.epoch,
                        hand_motion: Pose::from_isometry(&hand_motion),
                        secret: self.secret.clone(),
                    };
                    self.last_motion = Some(command.hand_motion);
                    let command_motion = command.hand_motion;
                    self.prediction = None;
                    if let Err(reason) = self.execute(command).await {
                        return (false, reason);
                    }
                    if self.cfg.predict {
                        // From the motion as sent, so that a recording of the job reproduces it.
                        let sent = command_motion.to_isometry();
                        self.prediction = predict(&estimate, &sent, &strategy.hand_from_camera_guess());
                    }
                }
            }
        }
    }

    /// Captures and estimates until an estimate passes every freshness check, or the retries run out.
    async fn fresh_estimate(&mut self, method: Method) -> Result<Estimate, StopReason> {
        let attempts = self.cfg.max_retries + 1;
        let mut last_error = String::new();
        for attempt in 1..=attempts {
            if attempt > 1 {
                self.failed_attempts += 1;
                let message = format!("retrying ({attempt}/{attempts}) after: {last_error}");
                warn!(attempt, error = %last_error, "estimate attempt failed");
                self.status(JobState::Capturing, message).await;
                if self.cfg.retry_delay_ms > 0 {
                    tokio::time::sleep(Duration::from_millis(self.cfg.retry_delay_ms)).await;
                }
            } else {
                self.status(JobState::Capturing, format!("capturing after motion {}", self.last_ack)).await;
            }
            let frame = match self.io.capture(self.last_ack).await {
                Ok(frame) => frame,
                Err(e) => {
                    last_error = e.to_string();
                    continue;
                }
            };
            if let Err(e) = self.check_frame(&frame) {
                last_error = e;
                continue;
            }
            self.last_frame_seq = Some(frame.seq);
            self.status(JobState::Estimating, format!("estimating frame {} ({})", frame.seq, method.as_str())).await;
            let prediction = self.prediction.clone().filter(|_| method != Method::FivePoint);
            match self.io.estimate(&frame, method, prediction.as_ref()).await {
                Ok(estimate) => match check_estimate(&frame, method, &estimate) {
                    Ok(()) => return Ok(estimate),
                    Err(e) => last_error = e,
                },
                Err(EstimateFailure::Estimator(e)) if e.code == EstimateErrorCode::UnknownReference => {
                    return Err(StopReason::UnknownReference { message: e.message });
                }
                Err(e) => last_error = e.to_string(),
            }
        }
        Err(StopReason::EstimatesFailed { attempts, last_error })
    }

    /// A frame is fresh when it is this rig's, taken after the last acknowledged motion, and new.
    fn check_frame(&self, frame: &Frame) -> Result<(), String> {
        if frame.rig != self.rig {
            return Err(format!("frame from rig {:?}, expected {:?}", frame.rig, self.rig));
        }
        if frame.after_motion != self.last_ack {
            return Err(format!(
                "stale frame {}: taken after motion {}, expected {}",
                frame.seq, frame.after_motion, self.last_ack
            ));
        }
        match self.last_frame_seq {
            Some(seq) if frame.seq <= seq => Err(format!("frame {} is not newer than frame {seq}", frame.seq)),
            _ => Ok(()),
        }
    }

    /// Sends `command` until the platform answers for its id; a retry reuses the id, so a motion
    /// whose acknowledgement was lost is not executed twice. A refusal ends the job, except one
    /// for the platform's rate limit, which is sent again once the platform says the limit lets it
    /// through (`retry_after_ms`, up to [`MAX_RATE_WAIT_MS`]; else after the retry delay), without
    /// counting as an attempt ([`MAX_RATE_WAITS`] such waits at most).
    async fn execute(&mut self, command: MotionCommand) -> Result<(), StopReason> {
        let id = command.id;
        let attempts = self.cfg.max_retries + 1;
        let mut last_error = String::new();
        let mut rate_waits = 0;
        // Moves on a failure only: a wait for the rate limit sends the same attempt again.
        let mut attempt = 1;
        // Said once per attempt: a resend after a rate-limit wait is the same attempt (one
        // progress line per iteration, not one per resend).
        let mut reported = 0;
        while attempt <= attempts {
            if reported != attempt {
                let message = format!("motion {id}, attempt {attempt}/{attempts}");
                self.status(JobState::Moving, message).await;
                reported = attempt;
            }
            match self.io.execute(command.clone()).await {
                Ok(result) if result.id != id || result.job != command.job => {
                    last_error = format!(
                        "answer for motion {} of job {}, expected {id} of {}",
                        result.id, result.job, command.job
                    )
                }
                Ok(result) => match result.outcome {
                    MotionOutcome::Executed | MotionOutcome::AlreadyExecuted => {
                        self.last_ack = id;
                        self.next_id = next_id(id)?;
                        self.iterations = self.iterations.saturating_add(1);
                        if let Some(record) = self.history.last_mut() {
                            record.motion_id = Some(id);
                        }
                        info!(motion = id, outcome = ?result.outcome, "motion acknowledged");
                        return Ok(());
                    }
                    // Too soon after the previous motion: nothing moved, the same id may go again.
                    MotionOutcome::Refused if result.refusal == Some(RefusalCode::RateExceeded) => {
                        last_error = format!("refused (rate_exceeded): {}", result.reason);
                        let wait =
                            result.retry_after_ms.filter(|ms| *ms <= MAX_RATE_WAIT_MS && rate_waits < MAX_RATE_WAITS);
                        if let Some(ms) = wait {
                            // Nothing moved and nothing failed: wait as long as the limit says.
                            rate_waits += 1;
                            debug!(motion = id, wait_ms = ms, "rate limit: sending again when it allows");
                            tokio::time::sleep(Duration::from_millis(ms.saturating_add(RATE_MARGIN_MS))).await;
                            continue;
                        }
                    }
                    MotionOutcome::Refused => {
                        return Err(match result.refusal {
                            Some(RefusalCode::PlatformRestarted) => {
                                StopReason::PlatformRestarted { reason: result.reason }
                            }
                            Some(RefusalCode::RigBusy) => StopReason::RigBusy { message: result.reason },
                            Some(RefusalCode::NoLease) => StopReason::LeaseLost { reason: result.reason },
                            _ => StopReason::MotionRefused { id, reason: result.reason },
                        })
                    }
                    MotionOutcome::Unknown => {
                        return Err(StopReason::MotionOutcomeUnknown { id, reason: result.reason })
                    }
                },
                Err(e) => last_error = e.to_string(),
            }
            warn!(motion = id, attempt, error = %last_error, "motion not acknowledged");
            if attempt < attempts && self.cfg.retry_delay_ms > 0 {
                tokio::time::sleep(Duration::from_millis(self.cfg.retry_delay_ms)).await;
            }
            attempt += 1;
        }
        Err(StopReason::MotionUnacknowledged { id, attempts, last_error })
    }

    fn record(&mut self, e: &Estimate, decision: &Decision) {
        let pose = e.ref_from_cur.to_isometry();
        let (bounds, motion) = match decision {
            Decision::Move { hand_motion, rotation_bound_rad, translation_bound_m } => {
                (Some((*rotation_bound_rad, *translation_bound_m)), Some(hand_motion))
            }
            _ => (None, None),
        };
        let record = IterationRecord {
            iteration: self.history.len() as u32 + 1,
            frame_seq: e.frame_seq,
            after_motion: e.after_motion,
            afd_px: e.afd_px,
            inliers: e.inliers,
            estimated_rotation_deg: pose.rotation.angle().to_degrees(),
            estimated_translation_mm: e.metric.then(|| pose.translation.vector.norm() * 1e3),
            rotation_bound_deg: bounds.map(|(phi, _)| phi.to_degrees()),
            translation_bound_mm: bounds.map(|(_, tau)| tau * 1e3),
            motion_id: None,
            motion_angle_deg: motion.map(|m| m.rotation.angle().to_degrees()),
            motion_length_mm: motion.map(|m| m.translation.vector.norm() * 1e3),
            timings: e.timings,
            profile: e.profile,
            path: e.path,
            predicted: self.prediction.is_some() && e.method != Method::FivePoint,
            true_error_mm: None,
            true_error_deg: None,
        };
        info!(
            iter = record.iteration,
            afd_px = e.afd_px,
            rot_deg = record.estimated_rotation_deg,
            motion_mm = ?record.motion_length_mm,
            "iteration"
        );
        self.last_estimate = Some(e.ref_from_cur);
        self.history.push(record);
    }

    async fn status(&mut self, state: JobState, message: String) {
        let status = ControllerStatus {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            stamp_ns: now_ns(),
            job: self.cfg.job,
            strategy: self.strategy.to_string(),
            state,
            iteration: self.history.len() as u32,
            afd_px: self.final_afd(),
            estimate: self.last_estimate,
            rotation_bound_rad: self.bounds.map(|(phi, _)| phi),
            translation_bound_m: self.bounds.map(|(_, tau)| tau),
            motion: self.last_motion,
            message,
        };
        self.io.report(&status).await;
    }

    fn final_afd(&self) -> Option<f64> {
        self.history.last().map(|r| r.afd_px)
    }

    async fn finish(mut self, (converged, stop_reason): (bool, StopReason)) -> JobReport {
        let state = if converged { JobState::Converged } else { JobState::Failed };
        info!(converged, iterations = self.iterations, reason = %stop_reason, "job ended");
        self.status(state, stop_reason.to_string()).await;
        JobReport {
            final_afd_px: self.final_afd(),
            rig: self.rig,
            job: self.cfg.job,
            strategy: self.strategy.to_string(),
            converged,
            stop_reason,
            iterations: self.iterations,
            failed_attempts: self.failed_attempts,
            history: self.history,
            final_error_mm: None,
            final_error_deg: None,
            hand_eye: None,
            true_hand_from_camera: None,
        }
    }
}

/// Where the camera should be after `hand_motion` (`before_from_after`, hand frame), seen from
/// the reference: `ref_from_cur · X⁻¹ M X` with `X = hand_from_camera`, since the camera moves by
/// `X⁻¹ M X`. `None` for a non-metric estimate (a unit translation predicts nothing).
pub fn predict(
    estimate: &Estimate,
    hand_motion: &Isometry3<f64>,
    hand_from_camera: &Isometry3<f64>,
) -> Option<Prediction> {
    if !estimate.metric {
        return None;
    }
    let camera_motion = hand_from_camera.inverse() * hand_motion * hand_from_camera;
    let predicted = Pose::from_isometry(&(estimate.ref_from_cur.to_isometry() * camera_motion));
    predicted.validate().ok()?;
    Some(Prediction { reference: estimate.reference.clone(), ref_from_cur: predicted })
}

/// The id after `id`, if ids have not run out.
fn next_id(id: u64) -> Result<u64, StopReason> {
    id.checked_add(1).filter(|n| *n <= MAX_ID).ok_or(StopReason::IdsExhausted { last: id })
}

/// An estimate is usable when it is valid, by the method asked for, and of exactly this frame.
fn check_estimate(frame: &Frame, method: Method, estimate: &Estimate) -> Result<(), String> {
    estimate.validate().map_err(|e| format!("invalid estimate: {e}"))?;
    if estimate.method != method {
        return Err(format!("estimate by {}, expected {}", estimate.method.as_str(), method.as_str()));
    }
    if estimate.frame_seq != frame.seq || estimate.after_motion != frame.after_motion {
        return Err(format!(
            "stale estimate of frame {} after motion {}, expected frame {} after motion {}",
            estimate.frame_seq, estimate.after_motion, frame.seq, frame.after_motion
        ));
    }
    Ok(())
}
