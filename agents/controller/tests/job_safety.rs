//! The job loop's safety rules, checked against the geometry model behind a fault-injecting
//! rig: stale or failed estimates never lead to a motion, retries are bounded, refusals end the
//! job (a rate-limit refusal is retried), and a lost acknowledgement is resent under the same id.

use std::collections::VecDeque;
use std::time::Duration;

use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig};
use acr_controller::{
    run_job, AcrD, EstimateFailure, IoError, JobConfig, JobReport, RigIo, StopReason, StrategyConfig,
};
use acr_protocol::{
    ControllerStatus, Estimate, EstimateError, EstimateErrorCode, Frame, JobState, Lease, LeaseOp, Method,
    MotionCommand, MotionOutcome, MotionResult, Prediction, RefusalCode,
};

fn rig_id() -> acr_protocol::RigId {
    acr_protocol::RigId::from_static("model")
}

/// Faults to inject, consumed in order.
#[derive(Default)]
struct Faults {
    /// The next captures report a motion id other than the platform's.
    stale_frames: u32,
    /// The next estimates claim to be after another motion than their frame.
    stale_estimates: u32,
    /// The next estimates fail with these.
    estimate_errors: VecDeque<EstimateFailure>,
    /// Every estimate fails with this.
    always_fail: Option<EstimateFailure>,
    /// Every motion is refused with this reason.
    refuse: Option<String>,
    /// The next motions are refused by the platform's rate limit (nothing moves).
    rate_limited: u32,
    /// The `retry_after_ms` of those refusals (5 ms unless set).
    retry_after_ms: Option<u64>,
    /// The next motions execute but their acknowledgement is lost.
    lost_acks: u32,
    /// The lease is refused with this.
    lease_refused: Option<IoError>,
    /// Every motion is answered with this outcome and code (a restart, an unknown outcome).
    answer: Option<(MotionOutcome, RefusalCode)>,
    /// The platform's last motion id before the job.
    last_motion: u64,
}

/// The model rig behind injected faults, checking on every motion that the estimate handed out
/// last was genuine and fresh and had not been used for a motion yet.
struct FaultyRig {
    inner: ModelRig,
    faults: Faults,
    captures: u32,
    /// Whether the last estimate returned was untampered and not yet followed by a motion.
    fresh_estimate_pending: bool,
    last_command: Option<u64>,
    /// Motions received without a fresh estimate before them (resends of one id excepted).
    violations: u32,
    /// Commands received, injected answers included.
    sent: u32,
    /// When each command arrived, by id.
    sent_at: Vec<(u64, std::time::Instant)>,
}

impl FaultyRig {
    fn new(faults: Faults) -> Self {
        let model = GeometryModel::new(ModelConfig::new(hand_eye(15.0, 11), 11), random_start(12));
        FaultyRig {
            inner: ModelRig::new(&rig_id(), model).with_last_motion(faults.last_motion),
            faults,
            captures: 0,
            fresh_estimate_pending: false,
            last_command: None,
            violations: 0,
            sent: 0,
            sent_at: Vec::new(),
        }
    }
}

impl RigIo for FaultyRig {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        self.captures += 1;
        let mut frame = self.inner.capture(after_motion).await?;
        if self.faults.stale_frames > 0 {
            self.faults.stale_frames -= 1;
            frame.after_motion = frame.after_motion.wrapping_sub(1);
        }
        Ok(frame)
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        self.fresh_estimate_pending = false;
        if let Some(e) = self.faults.always_fail.clone().or_else(|| self.faults.estimate_errors.pop_front()) {
            return Err(e);
        }
        let mut estimate = self.inner.estimate(frame, method, prediction).await?;
        if self.faults.stale_estimates > 0 {
            self.faults.stale_estimates -= 1;
            estimate.after_motion += 1;
        } else {
            self.fresh_estimate_pending = true;
        }
        Ok(estimate)
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        if let (Some(e), LeaseOp::Acquire) = (&self.faults.lease_refused, op) {
            return Err(e.clone());
        }
        self.inner.lease(op, job).await
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        let resend = self.last_command == Some(command.id);
        if !resend && !self.fresh_estimate_pending {
            self.violations += 1;
        }
        self.fresh_estimate_pending = false;
        self.last_command = Some(command.id);
        self.sent += 1;
        self.sent_at.push((command.id, std::time::Instant::now()));
        let retry_after_ms = self.faults.retry_after_ms.unwrap_or(5);
        let answer = |outcome, code, reason: &str| {
            let state = self.inner.platform_state();
            Ok(MotionResult {
                v: state.v,
                rig: state.rig.clone(),
                id: command.id,
                job: command.job,
                epoch: state.epoch,
                outcome,
                refusal: (outcome == MotionOutcome::Refused).then_some(code),
                reason: reason.to_string(),
                state,
                execution_error: None,
                retry_after_ms: (code == RefusalCode::RateExceeded).then_some(retry_after_ms),
            })
        };
        if let Some(reason) = &self.faults.refuse {
            return answer(MotionOutcome::Refused, RefusalCode::OutsideWorkspace, reason);
        }
        if let Some((outcome, code)) = self.faults.answer {
            return answer(outcome, code, "injected");
        }
        if self.faults.rate_limited > 0 {
            self.faults.rate_limited -= 1;
            return answer(MotionOutcome::Refused, RefusalCode::RateExceeded, "too soon");
        }
        let result = self.inner.execute(command).await?;
        if self.faults.lost_acks > 0 {
            self.faults.lost_acks -= 1;
            return Err(IoError::Timeout { operation: "execute", after_ms: 1000 });
        }
        Ok(result)
    }

    async fn report(&mut self, status: &ControllerStatus) {
        self.inner.report(status).await;
    }
}

fn job_config() -> JobConfig {
    JobConfig { retry_delay_ms: 0, ..JobConfig::job(5) }
}

fn run(rig: &mut FaultyRig, cfg: &JobConfig) -> JobReport {
    let mut strategy = AcrD::new(StrategyConfig::default());
    let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().expect("runtime");
    runtime.block_on(run_job(rig, &rig_id(), &mut strategy, cfg))
}

fn estimator_error(code: EstimateErrorCode) -> EstimateFailure {
    EstimateFailure::Estimator(EstimateError::new(code, "injected"))
}

/// Every recorded estimate was taken after the motion acknowledged just before it.
fn assert_chain(report: &JobReport, after_motion: u64) {
    let mut expected = after_motion;
    for r in &report.history {
        assert_eq!(r.after_motion, expected, "iteration {}", r.iteration);
        if let Some(id) = r.motion_id {
            expected = id;
        }
    }
}

#[test]
fn a_clean_job_converges_with_a_fresh_estimate_before_every_motion() {
    let mut rig = FaultyRig::new(Faults::default());
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    assert_eq!(rig.violations, 0);
    assert_eq!(report.failed_attempts, 0);
    assert_eq!(rig.inner.commands.len() as u32, report.iterations);
    assert_chain(&report, 0);
    let states: Vec<JobState> = rig.inner.statuses.iter().map(|s| s.state).collect();
    assert_eq!(states.first(), Some(&JobState::Starting));
    assert_eq!(states.last(), Some(&JobState::Converged));
    let moving: Vec<&ControllerStatus> = rig.inner.statuses.iter().filter(|s| s.state == JobState::Moving).collect();
    assert_eq!(moving.len() as u32, report.iterations);
    assert!(moving.iter().all(|s| s.motion.is_some() && s.estimate.is_some() && s.rotation_bound_rad.is_some()));
    let json = serde_json::to_value(&report).expect("report serializes");
    assert_eq!(json["stop_reason"]["kind"], "afd_below_threshold");
}

#[test]
fn stale_estimates_never_lead_to_a_motion() {
    let mut rig = FaultyRig::new(Faults { stale_estimates: 3, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    assert_eq!((rig.violations, report.failed_attempts), (0, 3));
    // Every one of them cost a recapture: one capture per recorded estimate plus the three.
    assert_eq!(rig.captures, report.history.len() as u32 + 3);
    assert_chain(&report, 0);
}

#[test]
fn stale_frames_are_recaptured() {
    let mut rig = FaultyRig::new(Faults { stale_frames: 2, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged);
    assert_eq!((rig.violations, report.failed_attempts), (0, 2));
    assert_chain(&report, 0);
}

#[test]
fn estimate_failures_lead_to_recapture_never_to_a_motion() {
    let errors = [
        estimator_error(EstimateErrorCode::TooFewInliers),
        EstimateFailure::Io(IoError::Timeout { operation: "estimate", after_ms: 500 }),
        estimator_error(EstimateErrorCode::Busy),
    ];
    let mut rig = FaultyRig::new(Faults { estimate_errors: errors.into(), ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged);
    assert_eq!((rig.violations, report.failed_attempts), (0, 3));
    assert_eq!(rig.captures, report.history.len() as u32 + 3);
}

#[test]
fn consecutive_failures_are_bounded_and_end_the_job_without_moving() {
    let cfg = JobConfig { max_retries: 2, ..job_config() };
    let mut rig = FaultyRig::new(Faults {
        always_fail: Some(estimator_error(EstimateErrorCode::TooFewInliers)),
        ..Faults::default()
    });
    let report = run(&mut rig, &cfg);
    assert!(!report.converged);
    assert!(
        matches!(&report.stop_reason, StopReason::EstimatesFailed { attempts: 3, last_error } if last_error.contains("too_few_inliers")),
        "{:?}",
        report.stop_reason
    );
    assert_eq!(rig.captures, 3, "max_retries + 1 attempts");
    assert!(rig.inner.commands.is_empty());
    assert_eq!(rig.inner.statuses.last().map(|s| s.state), Some(JobState::Failed));
}

#[test]
fn unknown_reference_is_surfaced_distinctly() {
    let mut rig = FaultyRig::new(Faults {
        always_fail: Some(estimator_error(EstimateErrorCode::UnknownReference)),
        ..Faults::default()
    });
    let report = run(&mut rig, &job_config());
    assert!(matches!(report.stop_reason, StopReason::UnknownReference { .. }), "{:?}", report.stop_reason);
    assert_eq!(rig.captures, 1, "no blind retries against an estimator that lost the reference");
    assert!(rig.inner.commands.is_empty());
}

#[test]
fn a_refused_motion_ends_the_job_with_the_reason() {
    let mut rig = FaultyRig::new(Faults { refuse: Some("outside the workspace".into()), ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert_eq!(report.stop_reason, StopReason::MotionRefused { id: 1, reason: "outside the workspace".into() });
    assert_eq!(rig.last_command, Some(1), "one command was sent");
    assert_eq!((rig.inner.platform_state().motions_executed, report.iterations), (0, 0));
    assert_eq!(rig.inner.statuses.last().map(|s| s.state), Some(JobState::Failed));
}

/// The rate limit refuses without moving, so the same command goes again after the retry delay.
#[test]
fn a_rate_limited_motion_is_resent_under_the_same_id() {
    let mut rig = FaultyRig::new(Faults { rate_limited: 2, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    let ids: Vec<u64> = rig.inner.commands.iter().map(|c| c.id).collect();
    assert_eq!(ids.iter().filter(|&&id| id == 1).count(), 1, "motion 1 reached the platform once: {ids:?}");
    assert_eq!(rig.inner.platform_state().motions_executed, u64::from(report.iterations));
    assert_eq!(rig.violations, 0);
}

/// How often motion `id` was sent, and whether any of its sends was a new attempt (the job's
/// status says "attempt 2/..." only for an attempt counted as failed, never for a rate wait).
fn sends_and_second_attempt(rig: &FaultyRig, id: u64) -> (usize, bool) {
    let sends = rig.sent_at.iter().filter(|(i, _)| *i == id).count();
    let again = rig.inner.statuses.iter().any(|s| s.message.starts_with(&format!("motion {id}, attempt 2/")));
    (sends, again)
}

/// The platform says how long its rate limit wants (5 ms here): waiting that long is not a
/// failure, so more refusals than the job has attempts (5) still end in a converged job, with
/// every motion id executed once, no attempt counted as failed, and each resend at least the
/// asked 5 ms after the refusal before it (a resend at once would be no wait at all).
#[test]
fn rate_limit_waits_do_not_use_up_the_attempts() {
    let mut rig = FaultyRig::new(Faults { rate_limited: 12, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    assert_eq!(rig.inner.platform_state().motions_executed, u64::from(report.iterations));
    assert_eq!(report.failed_attempts, 0);
    assert_eq!(rig.violations, 0);
    assert_eq!(sends_and_second_attempt(&rig, 1), (13, false), "12 waits, then the motion; no attempt failed");
    let first: Vec<std::time::Instant> = rig.sent_at.iter().filter(|(id, _)| *id == 1).map(|(_, t)| *t).collect();
    for pair in first.windows(2) {
        let gap = pair[1] - pair[0];
        assert!(gap >= Duration::from_millis(5), "a resend {gap:?} after its refusal, under the 5 ms asked");
    }
}

/// A platform that keeps saying "later" still ends the job: 20 waits at most (`MAX_RATE_WAITS`)
/// per motion, then the refusal counts as a failed attempt. 21 refusals: the 21st is one failed
/// attempt and the next attempt moves; refusals without end: the job stops unacknowledged after
/// the 20 waits and its 5 attempts.
#[test]
fn rate_limit_waits_are_bounded_in_number() {
    assert_eq!(acr_controller::job::MAX_RATE_WAITS, 20, "the bound this test counts against");
    let mut rig = FaultyRig::new(Faults { rate_limited: 21, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    assert_eq!(sends_and_second_attempt(&rig, 1), (22, true), "20 waits, one failed attempt, then the motion");
    assert_eq!(rig.violations, 0);

    let mut rig = FaultyRig::new(Faults { rate_limited: u32::MAX, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    match &report.stop_reason {
        StopReason::MotionUnacknowledged { id: 1, attempts: 5, last_error } => {
            assert!(last_error.contains("rate_exceeded"), "{last_error}")
        }
        other => panic!("a rate limit without end stops the job unacknowledged, not {other:?}"),
    }
    assert_eq!(sends_and_second_attempt(&rig, 1).0, 20 + 5, "20 waits, then the 5 attempts");
    assert_eq!(rig.inner.platform_state().motions_executed, 0);
}

/// A `retry_after_ms` over `MAX_RATE_WAIT_MS` (2 s; 3 s here) is not waited for: the refusal
/// counts as a failed attempt and the next one goes after the job's retry delay (0 here), so a
/// platform asking for long waits uses up attempts instead of stalling the job.
#[test]
fn a_rate_limit_wait_over_two_seconds_is_a_failed_attempt() {
    assert_eq!(acr_controller::job::MAX_RATE_WAIT_MS, 2_000, "the bound this test goes past");
    let mut rig = FaultyRig::new(Faults { rate_limited: 1, retry_after_ms: Some(3_000), ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    assert_eq!(sends_and_second_attempt(&rig, 1), (2, true), "one failed attempt, then the motion");

    let mut rig = FaultyRig::new(Faults { rate_limited: u32::MAX, retry_after_ms: Some(3_000), ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(
        matches!(report.stop_reason, StopReason::MotionUnacknowledged { id: 1, attempts: 5, .. }),
        "{:?}",
        report.stop_reason
    );
    assert_eq!(sends_and_second_attempt(&rig, 1).0, 5, "5 attempts, no wait among them");
}

#[test]
fn a_lost_acknowledgement_is_resent_under_the_same_id_and_counts_once() {
    let mut rig = FaultyRig::new(Faults { lost_acks: 1, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert!(report.converged, "{:?}", report.stop_reason);
    let ids: Vec<u64> = rig.inner.commands.iter().map(|c| c.id).collect();
    // The first motion executed, its answer was lost, the resend was acknowledged as AlreadyExecuted.
    assert_eq!(&ids[..2], &[1, 1]);
    assert_eq!(rig.inner.platform_state().motions_executed as u32, report.iterations);
    assert_eq!(rig.violations, 0);
    assert_chain(&report, 0);
}

/// A job's motion ids continue after the platform's last one, as its lease says; every command
/// carries the job and the lease's epoch; the lease is released at the end.
#[test]
fn motion_ids_continue_after_the_lease_and_carry_job_and_epoch() {
    let mut rig = FaultyRig::new(Faults::default());
    let first = run(&mut rig, &job_config());
    let last = rig.inner.platform_state().last_motion;
    assert_eq!(last, first.iterations as u64);
    assert_eq!(rig.inner.lease_holder, None, "the first job released its lease");
    // Nudge the camera off the reference so a second job has work to do.
    rig.inner.model.apply_hand_motion(&random_start(99));
    let second = run(&mut rig, &JobConfig { retry_delay_ms: 0, ..JobConfig::job(6) });
    assert!(second.converged, "{:?}", second.stop_reason);
    let later: Vec<&MotionCommand> = rig.inner.commands.iter().skip(first.iterations as usize).collect();
    let ids: Vec<u64> = later.iter().map(|c| c.id).collect();
    let expected: Vec<u64> = (last + 1..).take(ids.len()).collect();
    assert_eq!(ids, expected);
    assert!(later.iter().all(|c| c.job == 6 && c.epoch == acr_controller::model::MODEL_EPOCH));
    assert_chain(&second, last);
}

#[test]
fn a_job_id_out_of_range_is_rejected_before_anything() {
    for job in [0, acr_protocol::MAX_ID + 1] {
        let mut rig = FaultyRig::new(Faults::default());
        let report = run(&mut rig, &JobConfig { job, ..job_config() });
        assert!(matches!(report.stop_reason, StopReason::InvalidJob { .. }), "{job}: {:?}", report.stop_reason);
        assert_eq!((rig.captures, rig.inner.commands.len()), (0, 0));
    }
}

/// Another job holds the rig: this one ends at once, saying who holds it, with no capture and no
/// motion.
#[test]
fn a_busy_rig_ends_the_job_before_anything() {
    let busy = IoError::Refused {
        operation: "lease",
        code: acr_protocol::AgentErrorCode::RigBusy,
        message: "the rig is held by job 41".into(),
    };
    let mut rig = FaultyRig::new(Faults { lease_refused: Some(busy), ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert_eq!(report.stop_reason, StopReason::RigBusy { message: "the rig is held by job 41".into() });
    assert!(report.stop_reason.to_string().contains("job 41"), "{}", report.stop_reason);
    assert_eq!((rig.captures, rig.inner.commands.len()), (0, 0));
}

/// A platform that restarted, or cannot tell whether it moved, ends the job at once: the command
/// is not sent again.
#[test]
fn a_restarted_platform_or_an_unknown_outcome_ends_the_job_without_a_resend() {
    for (outcome, code) in [
        (MotionOutcome::Refused, RefusalCode::PlatformRestarted),
        (MotionOutcome::Unknown, RefusalCode::Driver),
        (MotionOutcome::Refused, RefusalCode::RigBusy),
    ] {
        let mut rig = FaultyRig::new(Faults { answer: Some((outcome, code)), ..Faults::default() });
        let report = run(&mut rig, &job_config());
        let expected = match code {
            RefusalCode::PlatformRestarted => matches!(report.stop_reason, StopReason::PlatformRestarted { .. }),
            RefusalCode::RigBusy => matches!(report.stop_reason, StopReason::RigBusy { .. }),
            _ => matches!(report.stop_reason, StopReason::MotionOutcomeUnknown { id: 1, .. }),
        };
        assert!(expected, "{code:?}: {:?}", report.stop_reason);
        assert_eq!(rig.sent, 1, "{code:?}: sent once, never again");
        assert_eq!(report.iterations, 0);
    }
}

/// Ids at the end of their range: the job stops when they run out, and nothing overflows.
#[test]
fn ids_that_run_out_end_the_job_without_overflow() {
    let mut rig = FaultyRig::new(Faults { last_motion: acr_protocol::MAX_ID, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert_eq!(report.stop_reason, StopReason::IdsExhausted { last: acr_protocol::MAX_ID });
    assert!(rig.inner.commands.is_empty());
    let mut rig = FaultyRig::new(Faults { last_motion: acr_protocol::MAX_ID - 1, ..Faults::default() });
    let report = run(&mut rig, &job_config());
    assert_eq!(report.stop_reason, StopReason::IdsExhausted { last: acr_protocol::MAX_ID });
    assert_eq!(rig.inner.commands.iter().map(|c| c.id).collect::<Vec<_>>(), vec![acr_protocol::MAX_ID]);
}

#[test]
fn the_job_future_is_send_for_a_send_rig() {
    fn assert_send<T: Send>(_: &T) {}
    let mut rig = FaultyRig::new(Faults::default());
    let mut strategy = AcrD::new(StrategyConfig::default());
    let cfg = job_config();
    let rig_id = rig_id();
    let job = run_job(&mut rig, &rig_id, &mut strategy, &cfg);
    assert_send(&job);
}

#[tokio::test]
async fn runs_under_a_tokio_current_thread_runtime() {
    let mut rig = FaultyRig::new(Faults {
        estimate_errors: [estimator_error(EstimateErrorCode::Busy)].into(),
        ..Faults::default()
    });
    let mut strategy = AcrD::new(StrategyConfig::default());
    // A real (short) retry delay goes through tokio's timer.
    let cfg = JobConfig { retry_delay_ms: 5, ..JobConfig::job(5) };
    let report = run_job(&mut rig, &rig_id(), &mut strategy, &cfg).await;
    assert!(report.converged && report.failed_attempts == 1);
}
