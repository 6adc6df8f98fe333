//! Unit tests of the platform's rules: leases, epochs, ids, limits, the state file.

use super::*;
use acr_protocol::{LeaseOp, LeaseSecret, RefusalCode, MAX_LEASE_MS};
use nalgebra::Vector3;
use std::time::Duration;

#[derive(Default)]
struct Recorder(Vec<Isometry3<f64>>);

impl PlatformDriver for Recorder {
    fn execute(&mut self, m: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
        self.0.push(*m);
        Ok(Executed::default())
    }
}

/// The job every test's lease is held for.
const JOB: u64 = 7;

fn rig() -> RigId {
    RigId::from_static("r1")
}

fn lease_request(op: LeaseOp, job: u64) -> LeaseRequest {
    LeaseRequest {
        v: PROTOCOL_VERSION,
        rig: rig(),
        op,
        job,
        holder: format!("test job {job}"),
        ttl_ms: MAX_LEASE_MS,
        secret: LeaseSecret::default(),
    }
}

/// What a lease's holder sends: its requests carry the secret of the lease its job holds (if
/// it holds one). A stranger's requests go to `handle_at` and `lease_at` as they are.
trait AsHolder {
    fn move_at(&mut self, cmd: &MotionCommand, now: Instant) -> MotionResult;
    fn lease_as(&mut self, req: &LeaseRequest, now: Instant, token_alive: bool) -> Result<Lease, AgentError>;
}

impl<D: PlatformDriver> AsHolder for Platform<D> {
    fn move_at(&mut self, cmd: &MotionCommand, now: Instant) -> MotionResult {
        let secret = self.secret_of(cmd.job, now);
        self.handle_at(&MotionCommand { secret, ..cmd.clone() }, now)
    }

    fn lease_as(&mut self, req: &LeaseRequest, now: Instant, token_alive: bool) -> Result<Lease, AgentError> {
        let secret = self.secret_of(req.job, now);
        self.lease_at(&LeaseRequest { secret, ..req.clone() }, now, token_alive)
    }
}

impl<D> Platform<D> {
    /// The secret of the lease `job` holds at `now` (empty if it holds none).
    fn secret_of(&self, job: u64, now: Instant) -> LeaseSecret {
        self.leases.current(now).filter(|h| h.job == job).map(|h| h.secret.clone()).unwrap_or_default()
    }
}

/// A platform whose lease job [`JOB`] holds from `t0`.
fn leased<D: PlatformDriver>(driver: D, limits: PlatformLimits, t0: Instant) -> Platform<D> {
    let mut p = Platform::new(&rig(), driver, limits).unwrap();
    p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    p
}

/// A command of job [`JOB`] planned against `epoch`.
fn cmd_of(epoch: u64, id: u64, rot_deg: f64, mm: f64) -> MotionCommand {
    MotionCommand {
        v: PROTOCOL_VERSION,
        rig: rig(),
        id,
        job: JOB,
        epoch,
        hand_motion: Pose::from_axis_angle(Vector3::z() * rot_deg.to_radians(), Vector3::x() * mm * 1e-3),
        secret: LeaseSecret::default(),
    }
}

#[test]
fn a_repeated_id_moves_once() {
    let t = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t);
    let e = p.epoch();
    assert_eq!(p.move_at(&cmd_of(e, 1, 5.0, 10.0), t).outcome, MotionOutcome::Executed);
    // Repeated at once: a repeat is acknowledged, not rate-limited (it does not move).
    let again = p.move_at(&cmd_of(e, 1, 5.0, 10.0), t);
    assert_eq!((again.outcome, again.refusal), (MotionOutcome::AlreadyExecuted, None));
    assert_eq!(p.driver().unwrap().0.len(), 1);
    assert_eq!(p.state().motions_executed, 1);
}

/// Each limit refuses with its own code, and a refusal reaches neither the driver nor the
/// odometry nor the last motion id.
#[test]
fn every_refusal_has_its_code_and_nothing_moves() {
    let limits = PlatformLimits { workspace_box_m: Some([0.05, 0.05, 0.05]), ..PlatformLimits::default() };
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), limits, t0);
    let e = p.epoch();
    let first = p.move_at(&cmd_of(e, 5, 1.0, 1.0), t0);
    assert_eq!((first.outcome, first.refusal, first.reason.as_str()), (MotionOutcome::Executed, None, ""));
    let later = t0 + Duration::from_secs(1);
    let cases = [
        (cmd_of(e, 3, 1.0, 1.0), later, RefusalCode::StaleId, "older"),
        (cmd_of(e, 6, 50.0, 0.0), later, RefusalCode::StepTooLarge, "per-command"),
        (cmd_of(e, 7, 0.0, 600.0), later, RefusalCode::StepTooLarge, "per-command"),
        (cmd_of(e, 8, 0.0, 60.0), later, RefusalCode::OutsideWorkspace, "box"),
        (cmd_of(e, 9, 1.0, 1.0), t0 + Duration::from_millis(50), RefusalCode::RateExceeded, "rate"),
    ];
    for (c, at, code, words) in cases {
        let r = p.move_at(&c, at);
        assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(code)), "id {}: {}", c.id, r.reason);
        assert!(r.reason.contains(words), "id {}: {}", c.id, r.reason);
        assert_eq!(r.state.last_motion, 5);
        assert_eq!(r.state.hand_pose, first.state.hand_pose, "odometry unchanged after id {}", c.id);
    }
    assert_eq!(p.driver().unwrap().0.len(), 1, "no refusal reaches the driver");
    assert_eq!(p.state().motions_executed, 1);
}

#[test]
fn a_failing_driver_is_a_driver_refusal() {
    struct Broken;
    impl PlatformDriver for Broken {
        fn execute(&mut self, _: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
            Err(MotionDriverError::NotSent("axis 3 fault".into()))
        }
    }
    let t0 = Instant::now();
    let mut p = leased(Broken, PlatformLimits::default(), t0);
    let r = p.move_at(&cmd_of(p.epoch(), 1, 1.0, 1.0), t0);
    assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
    assert!(r.reason.contains("axis 3 fault"), "{}", r.reason);
    assert_eq!((p.last_motion(), p.state().motions_executed), (0, 0));
}

/// The interval runs from the last *executed* motion: refusals do not restart it, and a
/// motion exactly one interval later passes.
#[test]
fn rate_limit_counts_from_the_last_executed_motion() {
    let limits = PlatformLimits { max_rate_hz: 2.0, ..PlatformLimits::default() };
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), limits, t0);
    let e = p.epoch();
    let at = |ms| t0 + Duration::from_millis(ms);
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), at(0)).outcome, MotionOutcome::Executed);
    assert_eq!(p.move_at(&cmd_of(e, 2, 1.0, 1.0), at(300)).refusal, Some(RefusalCode::RateExceeded));
    assert_eq!(p.move_at(&cmd_of(e, 2, 1.0, 1.0), at(499)).refusal, Some(RefusalCode::RateExceeded));
    assert_eq!(
        p.move_at(&cmd_of(e, 2, 1.0, 1.0), at(500)).outcome,
        MotionOutcome::Executed,
        "the refused id may be sent again"
    );
    assert_eq!(p.move_at(&cmd_of(e, 3, 1.0, 1.0), at(900)).refusal, Some(RefusalCode::RateExceeded));
    assert_eq!(p.driver().unwrap().0.len(), 2);
}

#[test]
fn workspace_is_enforced_on_the_accumulated_pose() {
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    for id in 1..=2 {
        let at = t0 + Duration::from_secs(id);
        assert_eq!(p.move_at(&cmd_of(e, id, 0.0, 400.0), at).outcome, MotionOutcome::Executed);
    }
    let third = p.move_at(&cmd_of(e, 3, 0.0, 400.0), t0 + Duration::from_secs(3));
    assert_eq!(third.refusal, Some(RefusalCode::OutsideWorkspace), "1.2 m from home is outside the 1 m workspace");
    assert!((third.state.hand_pose.translation[0] - 0.8).abs() < 1e-12);
}

/// The box is checked per axis on the accumulated pose: two 30 mm steps along x leave a
/// 50 mm half extent, while the same path along a 100 mm axis stays inside.
#[test]
fn workspace_box_is_enforced_per_axis_on_the_accumulated_pose() {
    let limits = PlatformLimits { workspace_box_m: Some([0.05, 0.1, 0.1]), ..PlatformLimits::default() };
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), limits, t0);
    let e = p.epoch();
    let step = |id: u64, v: Vector3<f64>| MotionCommand {
        hand_motion: Pose::from_axis_angle(Vector3::zeros(), v),
        ..cmd_of(e, id, 0.0, 0.0)
    };
    let at = |s| t0 + Duration::from_secs(s);
    assert_eq!(p.move_at(&step(1, Vector3::x() * 0.03), at(1)).outcome, MotionOutcome::Executed);
    let out = p.move_at(&step(2, Vector3::x() * 0.03), at(2));
    assert_eq!(out.refusal, Some(RefusalCode::OutsideWorkspace));
    assert!(out.reason.contains("x = 60.0 mm") && out.reason.contains("50.0 mm"), "{}", out.reason);
    assert_eq!(p.move_at(&step(3, Vector3::y() * 0.06), at(3)).outcome, MotionOutcome::Executed);
    assert_eq!(
        p.move_at(&step(4, -Vector3::y() * 0.17), at(4)).refusal,
        Some(RefusalCode::OutsideWorkspace),
        "-110 mm on y"
    );
    assert_eq!(p.state().hand_pose.translation, [0.03, 0.06, 0.0]);
}

#[test]
fn limits_from_people_units() {
    let cfg = LimitsConfig {
        max_step_deg: Some(10.0),
        max_step_mm: Some(100.0),
        workspace_box_mm: Some([20.0, 30.0, 40.0]),
        max_rate_hz: Some(4.0),
        ..LimitsConfig::default()
    };
    let limits = cfg.limits().unwrap();
    assert!((limits.max_step_rad - 10f64.to_radians()).abs() < 1e-15);
    assert!((limits.max_step_m - 0.1).abs() < 1e-15);
    assert_eq!(limits.workspace_box_m, Some([0.02, 0.03, 0.04]));
    assert_eq!(limits.min_interval(), Duration::from_millis(250));
    let d = PlatformLimits::default();
    assert_eq!((limits.workspace_radius_m, limits.workspace_angle_rad), (d.workspace_radius_m, d.workspace_angle_rad));
    assert_eq!(LimitsConfig::default().limits().unwrap(), d, "an empty section keeps the defaults");
}

#[test]
fn limits_that_cannot_hold_are_refused() {
    let bad = [
        (LimitsConfig { max_step_deg: Some(0.0), ..Default::default() }, "max_step_deg"),
        (LimitsConfig { max_step_mm: Some(-5.0), ..Default::default() }, "max_step_mm"),
        (LimitsConfig { workspace_radius_mm: Some(f64::NAN), ..Default::default() }, "workspace_radius_mm"),
        (LimitsConfig { workspace_angle_deg: Some(f64::INFINITY), ..Default::default() }, "workspace_angle_deg"),
        (LimitsConfig { workspace_box_mm: Some([10.0, 0.0, 10.0]), ..Default::default() }, "workspace_box_mm[y]"),
        (LimitsConfig { max_rate_hz: Some(-1.0), ..Default::default() }, "max_rate_hz"),
    ];
    for (cfg, field) in bad {
        assert_eq!(cfg.limits().unwrap_err().field, field);
    }
    let zero_rate = PlatformLimits { max_rate_hz: 0.0, ..PlatformLimits::default() };
    assert!(
        Platform::new(&RigId::from_static("r1"), Recorder::default(), zero_rate).is_err(),
        "a platform never runs with a broken limit"
    );
}

/// One job at a time: while job 7 holds the lease, another job can neither take it nor move the
/// rig, and the refusal names the holder; a motion with no lease at all is refused too.
#[test]
fn only_the_lease_holder_moves_the_rig() {
    let t0 = Instant::now();
    let mut p = Platform::new(&rig(), Recorder::default(), PlatformLimits::default()).unwrap();
    let e = p.epoch();
    let no_lease = p.move_at(&cmd_of(e, 1, 1.0, 1.0), t0);
    assert_eq!(no_lease.refusal, Some(RefusalCode::NoLease), "{}", no_lease.reason);
    p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    let other = p.lease_as(&lease_request(LeaseOp::Acquire, 8), t0, true).unwrap_err();
    assert_eq!(other.code, acr_protocol::AgentErrorCode::RigBusy);
    assert!(other.message.contains("test job 7") && other.message.contains("job 7"), "{other}");
    let intruder = MotionCommand { job: 8, ..cmd_of(e, 1, 1.0, 1.0) };
    let r = p.move_at(&intruder, t0);
    assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(RefusalCode::RigBusy)));
    assert!(r.reason.contains("test job 7"), "{}", r.reason);
    assert_eq!(r.state.lease.as_ref().map(|l| l.job), Some(JOB));
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), t0).outcome, MotionOutcome::Executed);
    assert_eq!(p.driver().unwrap().0.len(), 1, "only the holder's motion reached the driver");
    // The holder may ask again (a retry of its own acquisition) without losing anything.
    assert_eq!(p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap().last_motion, 1);
    assert_eq!(p.state_at(t0).recent_jobs, vec![JobMotions { job: JOB, executed: 1, last_motion: 1 }]);
}

/// The job id is a name that every PlatformState shows, not a credential: a request naming the
/// holder's job without the lease's secret moves nothing, and cannot renew, release or take the
/// lease; each acquisition draws a new secret, and a released lease's answer has none.
#[test]
fn a_stranger_with_the_holders_job_id_moves_and_keeps_nothing() {
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    let secret = p.secret_of(JOB, t0);
    assert_eq!(secret.as_str().len(), acr_protocol::LEASE_SECRET_LEN);
    let state = acr_protocol::encode(&p.state_at(t0));
    assert!(!state.windows(32).any(|w| w == secret.as_str().as_bytes()), "the state does not carry it");
    for guess in [LeaseSecret::default(), LeaseSecret::from_bytes([0; 16])] {
        let r = p.handle_at(&MotionCommand { secret: guess.clone(), ..cmd_of(e, 1, 1.0, 1.0) }, t0);
        assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(RefusalCode::NotHolder)), "{}", r.reason);
        for op in [LeaseOp::Renew, LeaseOp::Release, LeaseOp::Acquire] {
            let req = LeaseRequest { secret: guess.clone(), ..lease_request(op, JOB) };
            let refused = p.lease_at(&req, t0, true).unwrap_err();
            assert_eq!(refused.code, acr_protocol::AgentErrorCode::NotHolder, "{op:?}: {}", refused.message);
        }
    }
    assert!(p.driver().unwrap().0.is_empty(), "no stranger's motion reached the driver");
    assert_eq!(p.secret_of(JOB, t0), secret, "the lease is the holder's still");
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), t0).outcome, MotionOutcome::Executed, "the holder moves");
    let again = p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    assert_eq!(again.secret, secret, "the holder's repeated acquisition keeps its secret");
    let released = p.lease_as(&lease_request(LeaseOp::Release, JOB), t0, true).unwrap();
    assert!(released.secret.is_empty(), "a released lease has no secret");
    let next = p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    assert!(!next.secret.is_empty() && next.secret != secret, "each grant draws a new secret");
}

/// Ids advance by at most [`MAX_ID_STEP`] a motion: one command with id 2^53 - 1 used to spend
/// the whole id space of the rig (every later motion "ids exhausted", across restarts).
#[test]
fn an_id_jump_cannot_use_up_the_ids() {
    let t0 = Instant::now();
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    for id in [acr_protocol::MAX_ID, MAX_ID_STEP + 1] {
        let r = p.move_at(&cmd_of(e, id, 0.0, 1.0), t0);
        assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(RefusalCode::IdTooFar)), "{id}: {}", r.reason);
    }
    assert_eq!(p.last_motion(), 0, "a refused jump spends nothing");
    assert_eq!(
        p.move_at(&cmd_of(e, MAX_ID_STEP, 0.0, 1.0), at(0)).outcome,
        MotionOutcome::Executed,
        "the largest step"
    );
    let next = p.move_at(&cmd_of(e, 2 * MAX_ID_STEP + 1, 0.0, 1.0), at(1000));
    assert_eq!(next.refusal, Some(RefusalCode::IdTooFar), "counted from the last id");
    assert_eq!(p.move_at(&cmd_of(e, MAX_ID_STEP + 1, 0.0, 1.0), at(1000)).outcome, MotionOutcome::Executed);
}

/// A driver lost mid-motion (the agent saw it panic) spends the id as `unknown`, and nothing is
/// begun after it, for any job; the platform still answers.
#[test]
fn nothing_moves_after_the_driver_was_lost() {
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    let cmd = MotionCommand { secret: p.secret_of(JOB, t0), ..cmd_of(e, 1, 0.0, 1.0) };
    let Step::Move(moving) = p.begin_at(&cmd, t0) else { panic!("the motion begins") };
    assert!(p.driver().is_none(), "the driver is out of the platform while it moves");
    let busy = p.begin_at(&MotionCommand { id: 2, ..cmd.clone() }, t0);
    assert!(matches!(busy, Step::Answer(ref r) if r.refusal == Some(RefusalCode::Driver)), "one motion at a time");
    drop(moving); // what a panic on the driver's thread leaves
    let lost = p.driver_lost(&cmd, "the driver panicked".into(), t0);
    assert_eq!(lost.outcome, MotionOutcome::Unknown);
    assert_eq!(p.move_at(&cmd, t0).outcome, MotionOutcome::Unknown, "the id is spent");
    p.lease_as(&lease_request(LeaseOp::Release, JOB), t0, true).unwrap();
    p.lease_as(&lease_request(LeaseOp::Acquire, 8), t0, true).unwrap();
    let later = t0 + Duration::from_secs(1);
    let other = p.move_at(&MotionCommand { job: 8, ..cmd_of(e, 2, 0.0, 1.0) }, later);
    assert_eq!((other.outcome, other.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)), "{}", other.reason);
    assert!(p.driver().is_none() && p.answer_at(&MotionCommand { job: 8, ..cmd_of(e, 2, 0.0, 1.0) }, later).is_some());
}

/// A lease ends with its release, with its holder's token, and with its expiry; after each the
/// old job's motions are refused and another job may take the rig.
#[test]
fn a_lease_ends_by_release_token_or_expiry() {
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    p.lease_as(&lease_request(LeaseOp::Release, JOB), t0, true).unwrap();
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), t0).refusal, Some(RefusalCode::NoLease), "released");
    let missing = p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, false).unwrap_err();
    assert_eq!(missing.code, acr_protocol::AgentErrorCode::TokenMissing, "no lease without the holder's token");

    p.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    assert!(p.token_gone(JOB));
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), t0).refusal, Some(RefusalCode::NoLease), "token gone");

    let short = LeaseRequest { ttl_ms: 1000, ..lease_request(LeaseOp::Acquire, JOB) };
    p.lease_as(&short, t0, true).unwrap();
    let t1 = t0 + Duration::from_millis(999);
    assert_eq!(p.move_at(&cmd_of(e, 1, 1.0, 1.0), t1).outcome, MotionOutcome::Executed, "still held");
    // The motion renewed it: a full time to live from t1.
    let t2 = t1 + Duration::from_millis(999);
    assert_eq!(p.move_at(&cmd_of(e, 2, 1.0, 1.0), t2).outcome, MotionOutcome::Executed, "renewed by the motion");
    let t3 = t2 + Duration::from_millis(1000);
    assert_eq!(p.move_at(&cmd_of(e, 3, 1.0, 1.0), t3).refusal, Some(RefusalCode::NoLease), "expired");
    let renew = p.lease_as(&lease_request(LeaseOp::Renew, JOB), t3, true).unwrap_err();
    assert_eq!(renew.code, acr_protocol::AgentErrorCode::NotHolder, "an expired lease is not renewed");
    p.lease_as(&lease_request(LeaseOp::Acquire, 8), t3, true).unwrap();
    assert_eq!(p.state_at(t3).lease.map(|l| l.job), Some(8), "another job takes the rig once it is free");
}

/// A repeat of an executed id with the same content is acknowledged; with other content (motion
/// or job) it is a conflict, not `already_executed`; a command planned against another epoch is
/// refused as `platform_restarted`.
#[test]
fn repeats_conflicts_and_epochs() {
    let t0 = Instant::now();
    let mut p = leased(Recorder::default(), PlatformLimits::default(), t0);
    let e = p.epoch();
    assert_eq!(p.move_at(&cmd_of(e, 1, 2.0, 5.0), t0).outcome, MotionOutcome::Executed);
    assert_eq!(p.move_at(&cmd_of(e, 1, 2.0, 5.0), t0).outcome, MotionOutcome::AlreadyExecuted);
    let other_motion = p.move_at(&cmd_of(e, 1, 2.0, 6.0), t0);
    assert_eq!((other_motion.outcome, other_motion.refusal), (MotionOutcome::Refused, Some(RefusalCode::Conflict)));
    let other_job = p.move_at(&MotionCommand { job: 9, ..cmd_of(e, 1, 2.0, 5.0) }, t0);
    assert_eq!(other_job.refusal, Some(RefusalCode::Conflict));
    let old_epoch = p.move_at(&cmd_of(e.wrapping_add(1), 2, 1.0, 1.0), t0 + Duration::from_secs(1));
    assert_eq!(old_epoch.refusal, Some(RefusalCode::PlatformRestarted), "{}", old_epoch.reason);
    assert_eq!(old_epoch.epoch, e, "the result carries the platform's own epoch");
    assert_eq!(p.driver().unwrap().0.len(), 1);
}

/// A motion that reached the driver and failed is spent: a repeat is answered from memory
/// without calling the driver, an unknown outcome stays unknown, and the job that sent it moves
/// nothing more; the next job (a new lease) moves again.
#[test]
fn a_failed_or_unknown_motion_is_never_sent_twice_and_stops_its_job() {
    #[derive(Default)]
    struct Flaky(Vec<u64>, Vec<MotionDriverError>);
    impl PlatformDriver for Flaky {
        fn execute(&mut self, m: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
            self.0.push((m.translation.vector.x * 1e3).round() as u64);
            match self.1.pop() {
                Some(e) => Err(e),
                None => Ok(Executed::default()),
            }
        }
    }
    let faults =
        vec![MotionDriverError::Unknown("child died".into()), MotionDriverError::Failed("goal not reached".into())];
    let t0 = Instant::now();
    let mut p = leased(Flaky(Vec::new(), faults), PlatformLimits::default(), t0);
    let e = p.epoch();
    let at = |s| t0 + Duration::from_secs(s);
    let failed = p.move_at(&cmd_of(e, 1, 0.0, 1.0), at(1));
    assert_eq!((failed.outcome, failed.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
    let again = p.move_at(&cmd_of(e, 1, 0.0, 1.0), at(2));
    assert_eq!((again.outcome, again.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
    assert!(again.reason.contains("goal not reached") && again.reason.contains("spent"), "{}", again.reason);
    let stopped = p.move_at(&cmd_of(e, 2, 0.0, 2.0), at(3));
    assert_eq!(stopped.refusal, Some(RefusalCode::Driver), "job {JOB} must end: {}", stopped.reason);
    assert!(stopped.reason.contains("must end"), "{}", stopped.reason);

    // A new job: its unknown outcome is unknown again when repeated, and stops that job too.
    p.lease_as(&lease_request(LeaseOp::Release, JOB), at(4), true).unwrap();
    p.lease_as(&lease_request(LeaseOp::Acquire, 8), at(4), true).unwrap();
    let next = |id, mm| MotionCommand { job: 8, ..cmd_of(e, id, 0.0, mm) };
    let unknown = p.move_at(&next(2, 2.0), at(5));
    assert_eq!((unknown.outcome, unknown.refusal), (MotionOutcome::Unknown, None));
    assert_eq!(p.move_at(&next(2, 2.0), at(6)).outcome, MotionOutcome::Unknown);
    assert_eq!(p.move_at(&next(3, 3.0), at(7)).refusal, Some(RefusalCode::Driver));
    p.lease_as(&lease_request(LeaseOp::Release, 8), at(8), true).unwrap();
    p.lease_as(&lease_request(LeaseOp::Acquire, 9), at(8), true).unwrap();
    let ok = p.move_at(&MotionCommand { job: 9, ..cmd_of(e, 3, 0.0, 3.0) }, at(9));
    assert_eq!(ok.outcome, MotionOutcome::Executed, "{}", ok.reason);
    assert_eq!(p.driver().unwrap().0, vec![1, 2, 3], "each id reached the driver once");
    let state = p.state_at(at(9));
    assert_eq!((state.last_motion, state.motions_executed), (3, 1), "spent ids count as consumed, not executed");
    assert!(state.acknowledged_ns.is_some());
}

/// With a state file the last id, the recent commands and the odometry survive a restart: the
/// new start has a new epoch (so the old commands are refused as planned against the old one),
/// an old id under the new epoch is stale or a repeat, never executed again, and the workspace
/// is still measured from the old home.
#[test]
fn a_state_file_keeps_ids_and_home_across_restarts() {
    let dir = std::env::temp_dir().join(format!("acr-platform-state-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("r1.json");
    let limits = PlatformLimits { workspace_radius_m: 0.5, ..PlatformLimits::default() };
    let t0 = Instant::now();
    let mut first = Platform::with_state_file(&rig(), Recorder::default(), limits.clone(), path.clone()).unwrap();
    first.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    let e1 = first.epoch();
    for id in 1..=2 {
        let r = first.move_at(&cmd_of(e1, id, 0.0, 200.0), t0 + Duration::from_secs(id));
        assert_eq!(r.outcome, MotionOutcome::Executed, "{}", r.reason);
    }
    drop(first);

    let mut again = Platform::with_state_file(&rig(), Recorder::default(), limits, path.clone()).unwrap();
    let e2 = again.epoch();
    assert_ne!(e1, e2, "a new start, a new epoch");
    assert_eq!(again.last_motion(), 2);
    again.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    let replayed = again.move_at(&cmd_of(e1, 2, 0.0, 200.0), t0 + Duration::from_secs(10));
    assert_eq!(replayed.refusal, Some(RefusalCode::PlatformRestarted), "a captured old command");
    assert_eq!(again.move_at(&cmd_of(e2, 2, 0.0, 200.0), t0).outcome, MotionOutcome::AlreadyExecuted);
    assert_eq!(again.move_at(&cmd_of(e2, 1, 0.0, 1.0), t0).refusal, Some(RefusalCode::Conflict));
    let far = again.move_at(&cmd_of(e2, 3, 0.0, 200.0), t0 + Duration::from_secs(11));
    assert_eq!(far.refusal, Some(RefusalCode::OutsideWorkspace), "600 mm from the saved home: {}", far.reason);
    assert!(again.driver().unwrap().0.is_empty(), "nothing moved after the restart");

    let other =
        Platform::with_state_file(&RigId::from_static("r2"), Recorder::default(), PlatformLimits::default(), path);
    assert!(matches!(other, Err(StartError::StateFile(StateFileError::OtherRig { .. }))), "another rig's file");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An id spent by a failed or unknown motion is saved like an executed one: after a restart the
/// next job starts after it, so the driver never sees that id again for another motion.
#[test]
fn a_spent_id_survives_a_restart() {
    struct Lost;
    impl PlatformDriver for Lost {
        fn execute(&mut self, _: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
            Err(MotionDriverError::Unknown("connection lost mid-motion".into()))
        }
    }
    let dir = std::env::temp_dir().join(format!("acr-platform-spent-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("r1.json");
    let t0 = Instant::now();
    let mut first = Platform::with_state_file(&rig(), Lost, PlatformLimits::default(), path.clone()).unwrap();
    first.lease_as(&lease_request(LeaseOp::Acquire, JOB), t0, true).unwrap();
    let r = first.move_at(&cmd_of(first.epoch(), 1, 0.0, 10.0), t0);
    assert_eq!(r.outcome, MotionOutcome::Unknown, "{}", r.reason);
    drop(first);
    let again = Platform::with_state_file(&rig(), Recorder::default(), PlatformLimits::default(), path).unwrap();
    assert_eq!(again.last_motion(), 1, "the spent id counts after the restart");
    std::fs::remove_dir_all(&dir).unwrap();
}
