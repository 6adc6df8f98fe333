//! The platform agent: serves `platform/move` for one rig, executes each motion id at most once,
//! refuses any motion past its own limits (step, workspace, rate: [`PlatformLimits`], whatever
//! the controller asks) with a typed [`RefusalCode`], and publishes `platform/state`. The hardware
//! (or the simulator) sits behind [`PlatformDriver`]. An id that reached the driver and failed
//! is spent: it is answered again from memory, never given to the driver twice.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use acr_protocol::{
    ExecutionError, MotionCommand, MotionOutcome, MotionResult, PlatformState, Pose, RefusalCode, RigId,
    PROTOCOL_VERSION,
};
use nalgebra::Isometry3;
use thiserror::Error;

/// How many executed ids are remembered for duplicate detection; older ids are refused as stale.
const REMEMBERED_IDS: usize = 1024;

/// A motion platform: moves the hand by `before_from_after` in its own frame and settles.
pub mod agent;
pub mod exec;
mod limits;

pub use agent::serve;
pub use limits::{LimitsConfig, LimitsError, PlatformLimits, DEFAULT_MAX_RATE_HZ};

pub trait PlatformDriver: Send {
    /// Move the hand by `hand_motion` (`before_from_after` in the hand frame) and return once it
    /// settled, with what the driver measured of it.
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<Executed, DriverError>;
}

/// What a driver measured of a motion it executed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Executed {
    /// The goal against the pose reached, if the driver can see where the hand is.
    pub error: Option<ExecutionError>,
}

/// A motion the driver did not execute, by what may have happened to the hand.
#[derive(Debug, Error, PartialEq)]
pub enum DriverError {
    /// Refused before anything reached the hardware: nothing moved, the id may be sent again.
    #[error("platform driver: {0}")]
    NotSent(String),
    /// Sent, and not completed (a goal not reached in time): the hand may have moved part of the
    /// way. Refused with the `driver` code; the id is spent.
    #[error("platform driver: {0}")]
    Failed(String),
    /// Sent, and the driver cannot tell what happened (it died or hung mid-move): the outcome
    /// is `unknown`; the id is spent.
    #[error("platform driver: outcome unknown: {0}")]
    Unknown(String),
}

/// Why a command was refused. Nothing moves on a refusal.
#[derive(Debug, Error, PartialEq)]
pub enum Refusal {
    #[error("motion id {id} is older than the last executed id {last} and was never executed")]
    StaleId { id: u64, last: u64 },
    #[error("step of {angle_deg:.2} deg / {length_mm:.1} mm exceeds the per-command limit of {max_deg:.2} deg / {max_mm:.1} mm")]
    StepTooLarge { angle_deg: f64, length_mm: f64, max_deg: f64, max_mm: f64 },
    #[error("motion would leave the workspace ({distance_mm:.1} mm, {angle_deg:.2} deg from home)")]
    OutsideWorkspace { distance_mm: f64, angle_deg: f64 },
    #[error("motion would leave the workspace box: {axis} = {position_mm:.1} mm from home, the box ends at ±{half_extent_mm:.1} mm")]
    OutsideBox { axis: char, position_mm: f64, half_extent_mm: f64 },
    #[error(
        "motion comes {since_ms:.0} ms after the previous one; the rate limit of {max_rate_hz} Hz needs {min_ms:.0} ms"
    )]
    RateExceeded { since_ms: f64, min_ms: f64, max_rate_hz: f64 },
}

impl Refusal {
    /// The code that travels in [`MotionResult::refusal`].
    pub fn code(&self) -> RefusalCode {
        match self {
            Refusal::StaleId { .. } => RefusalCode::StaleId,
            Refusal::StepTooLarge { .. } => RefusalCode::StepTooLarge,
            Refusal::OutsideWorkspace { .. } | Refusal::OutsideBox { .. } => RefusalCode::OutsideWorkspace,
            Refusal::RateExceeded { .. } => RefusalCode::RateExceeded,
        }
    }
}

/// The platform's state machine, independent of the transport and of the clock (every command is
/// handled at an [`Instant`] the caller gives).
pub struct Platform<D> {
    rig: RigId,
    driver: D,
    limits: PlatformLimits,
    /// `home_from_hand` as commanded (the platform's odometry).
    odometry: Isometry3<f64>,
    last_motion: u64,
    /// When the last executed motion was accepted, for the rate limit.
    last_executed_at: Option<Instant>,
    executed: BTreeSet<u64>,
    /// Ids that reached the driver and failed, with their answer: never sent to it again.
    spent: BTreeMap<u64, (MotionOutcome, String)>,
    motions_executed: u64,
    /// When `last_motion` was executed or spent, ns since the epoch.
    acknowledged_ns: Option<u64>,
}

impl<D: PlatformDriver> Platform<D> {
    pub fn new(rig: &RigId, driver: D, limits: PlatformLimits) -> Result<Self, LimitsError> {
        limits.validate()?;
        Ok(Platform {
            rig: rig.clone(),
            driver,
            limits,
            odometry: Isometry3::identity(),
            last_motion: 0,
            last_executed_at: None,
            executed: BTreeSet::new(),
            spent: BTreeMap::new(),
            motions_executed: 0,
            acknowledged_ns: None,
        })
    }

    pub fn rig(&self) -> &RigId {
        &self.rig
    }

    pub fn last_motion(&self) -> u64 {
        self.last_motion
    }

    pub fn driver(&self) -> &D {
        &self.driver
    }

    pub fn limits(&self) -> &PlatformLimits {
        &self.limits
    }

    pub fn state(&self) -> PlatformState {
        PlatformState {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            stamp_ns: acr_protocol::now_ns(),
            last_motion: self.last_motion,
            motions_executed: self.motions_executed,
            hand_pose: Pose::from_isometry(&self.odometry),
            acknowledged_ns: self.acknowledged_ns,
        }
    }

    /// The limits, in order: id, step, workspace (radius, angle, box), rate. A command that breaks
    /// a geometric limit is told so even when it also comes too soon (waiting would not help it).
    fn check(&self, cmd: &MotionCommand, now: Instant) -> Result<Isometry3<f64>, Refusal> {
        if cmd.id < self.last_motion {
            return Err(Refusal::StaleId { id: cmd.id, last: self.last_motion });
        }
        let m = cmd.hand_motion.to_isometry();
        let (angle, length) = (m.rotation.angle(), m.translation.vector.norm());
        if angle > self.limits.max_step_rad || length > self.limits.max_step_m {
            return Err(Refusal::StepTooLarge {
                angle_deg: angle.to_degrees(),
                length_mm: length * 1e3,
                max_deg: self.limits.max_step_rad.to_degrees(),
                max_mm: self.limits.max_step_m * 1e3,
            });
        }
        let after = self.odometry * m;
        let (distance, turned) = (after.translation.vector.norm(), after.rotation.angle());
        if distance > self.limits.workspace_radius_m || turned > self.limits.workspace_angle_rad {
            return Err(Refusal::OutsideWorkspace { distance_mm: distance * 1e3, angle_deg: turned.to_degrees() });
        }
        if let Some(half) = self.limits.workspace_box_m {
            for (i, axis) in ['x', 'y', 'z'].into_iter().enumerate() {
                let position = after.translation.vector[i];
                if position.abs() > half[i] {
                    return Err(Refusal::OutsideBox {
                        axis,
                        position_mm: position * 1e3,
                        half_extent_mm: half[i] * 1e3,
                    });
                }
            }
        }
        if let Some(previous) = self.last_executed_at {
            let (since, min) = (now.saturating_duration_since(previous), self.limits.min_interval());
            if since < min {
                return Err(Refusal::RateExceeded {
                    since_ms: since.as_secs_f64() * 1e3,
                    min_ms: min.as_secs_f64() * 1e3,
                    max_rate_hz: self.limits.max_rate_hz,
                });
            }
        }
        Ok(m)
    }

    /// Execute `cmd` now unless it repeats an executed id or breaks a limit.
    pub fn handle(&mut self, cmd: &MotionCommand) -> MotionResult {
        self.handle_at(cmd, Instant::now())
    }

    /// Execute `cmd`, received at `now`, unless it repeats an executed or spent id or breaks a
    /// limit.
    pub fn handle_at(&mut self, cmd: &MotionCommand, now: Instant) -> MotionResult {
        let mut execution_error = None;
        let (outcome, refusal, reason) = if self.executed.contains(&cmd.id) {
            (MotionOutcome::AlreadyExecuted, None, String::new())
        } else if let Some((outcome, reason)) = self.spent.get(&cmd.id) {
            let refusal = (*outcome == MotionOutcome::Refused).then_some(RefusalCode::Driver);
            (*outcome, refusal, format!("{reason} (id {} is spent: not sent to the driver again)", cmd.id))
        } else {
            match self.check(cmd, now) {
                Err(refusal) => (MotionOutcome::Refused, Some(refusal.code()), refusal.to_string()),
                Ok(m) => match self.driver.execute(&m) {
                    Ok(done) => {
                        execution_error = done.error;
                        self.odometry *= m;
                        self.motions_executed += 1;
                        self.executed.insert(cmd.id);
                        while self.executed.len() > REMEMBERED_IDS {
                            self.executed.pop_first();
                        }
                        self.consume(cmd.id, now);
                        (MotionOutcome::Executed, None, String::new())
                    }
                    Err(DriverError::NotSent(why)) => (MotionOutcome::Refused, Some(RefusalCode::Driver), why),
                    Err(e) => {
                        let (outcome, refusal, why) = match e {
                            DriverError::Unknown(why) => (MotionOutcome::Unknown, None, why),
                            DriverError::Failed(why) | DriverError::NotSent(why) => {
                                (MotionOutcome::Refused, Some(RefusalCode::Driver), why)
                            }
                        };
                        self.spent.insert(cmd.id, (outcome, why.clone()));
                        while self.spent.len() > REMEMBERED_IDS {
                            self.spent.pop_first();
                        }
                        self.consume(cmd.id, now);
                        (outcome, refusal, why)
                    }
                },
            }
        };
        MotionResult {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            id: cmd.id,
            outcome,
            refusal,
            reason,
            state: self.state(),
            execution_error,
        }
    }

    /// `id` reached the driver at `now` (executed or spent): later ids count from it, and the
    /// rate limit from now.
    fn consume(&mut self, id: u64, now: Instant) {
        self.last_motion = self.last_motion.max(id);
        self.last_executed_at = Some(now);
        self.acknowledged_ns = Some(acr_protocol::now_ns());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::time::Duration;

    #[derive(Default)]
    struct Recorder(Vec<Isometry3<f64>>);

    impl PlatformDriver for Recorder {
        fn execute(&mut self, m: &Isometry3<f64>) -> Result<Executed, DriverError> {
            self.0.push(*m);
            Ok(Executed::default())
        }
    }

    fn cmd(id: u64, rot_deg: f64, mm: f64) -> MotionCommand {
        MotionCommand {
            v: PROTOCOL_VERSION,
            rig: RigId::from_static("r1"),
            id,
            hand_motion: Pose::from_axis_angle(Vector3::z() * rot_deg.to_radians(), Vector3::x() * mm * 1e-3),
        }
    }

    #[test]
    fn a_repeated_id_moves_once() {
        let mut p = Platform::new(&RigId::from_static("r1"), Recorder::default(), PlatformLimits::default()).unwrap();
        let t = Instant::now();
        assert_eq!(p.handle_at(&cmd(1, 5.0, 10.0), t).outcome, MotionOutcome::Executed);
        // Repeated at once: a repeat is acknowledged, not rate-limited (it does not move).
        let again = p.handle_at(&cmd(1, 5.0, 10.0), t);
        assert_eq!((again.outcome, again.refusal), (MotionOutcome::AlreadyExecuted, None));
        assert_eq!(p.driver().0.len(), 1);
        assert_eq!(p.state().motions_executed, 1);
    }

    /// Each limit refuses with its own code, and a refusal reaches neither the driver nor the
    /// odometry nor the last motion id.
    #[test]
    fn every_refusal_has_its_code_and_nothing_moves() {
        let limits = PlatformLimits { workspace_box_m: Some([0.05, 0.05, 0.05]), ..PlatformLimits::default() };
        let mut p = Platform::new(&RigId::from_static("r1"), Recorder::default(), limits).unwrap();
        let t0 = Instant::now();
        let first = p.handle_at(&cmd(5, 1.0, 1.0), t0);
        assert_eq!((first.outcome, first.refusal, first.reason.as_str()), (MotionOutcome::Executed, None, ""));
        let later = t0 + Duration::from_secs(1);
        let cases = [
            (cmd(3, 1.0, 1.0), later, RefusalCode::StaleId, "older"),
            (cmd(6, 50.0, 0.0), later, RefusalCode::StepTooLarge, "per-command"),
            (cmd(7, 0.0, 600.0), later, RefusalCode::StepTooLarge, "per-command"),
            (cmd(8, 0.0, 60.0), later, RefusalCode::OutsideWorkspace, "box"),
            (cmd(9, 1.0, 1.0), t0 + Duration::from_millis(50), RefusalCode::RateExceeded, "rate"),
        ];
        for (c, at, code, words) in cases {
            let r = p.handle_at(&c, at);
            assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(code)), "id {}: {}", c.id, r.reason);
            assert!(r.reason.contains(words), "id {}: {}", c.id, r.reason);
            assert_eq!(r.state.last_motion, 5);
            assert_eq!(r.state.hand_pose, first.state.hand_pose, "odometry unchanged after id {}", c.id);
        }
        assert_eq!(p.driver().0.len(), 1, "no refusal reaches the driver");
        assert_eq!(p.state().motions_executed, 1);
    }

    #[test]
    fn a_failing_driver_is_a_driver_refusal() {
        struct Broken;
        impl PlatformDriver for Broken {
            fn execute(&mut self, _: &Isometry3<f64>) -> Result<Executed, DriverError> {
                Err(DriverError::NotSent("axis 3 fault".into()))
            }
        }
        let mut p = Platform::new(&RigId::from_static("r1"), Broken, PlatformLimits::default()).unwrap();
        let r = p.handle(&cmd(1, 1.0, 1.0));
        assert_eq!((r.outcome, r.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
        assert!(r.reason.contains("axis 3 fault"), "{}", r.reason);
        assert_eq!((p.last_motion(), p.state().motions_executed), (0, 0));
    }

    /// A motion that reached the driver and failed is spent: a repeat is answered from memory
    /// without calling the driver, an unknown outcome stays unknown, and the next id proceeds.
    #[test]
    fn a_failed_or_unknown_motion_is_never_sent_twice() {
        #[derive(Default)]
        struct Flaky(Vec<u64>, Vec<DriverError>);
        impl PlatformDriver for Flaky {
            fn execute(&mut self, m: &Isometry3<f64>) -> Result<Executed, DriverError> {
                self.0.push((m.translation.vector.x * 1e3).round() as u64);
                match self.1.pop() {
                    Some(e) => Err(e),
                    None => Ok(Executed::default()),
                }
            }
        }
        let faults = vec![DriverError::Unknown("child died".into()), DriverError::Failed("goal not reached".into())];
        let mut p =
            Platform::new(&RigId::from_static("r1"), Flaky(Vec::new(), faults), PlatformLimits::default()).unwrap();
        let t0 = Instant::now();
        let at = |s| t0 + Duration::from_secs(s);
        let failed = p.handle_at(&cmd(1, 0.0, 1.0), at(1));
        assert_eq!((failed.outcome, failed.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
        let again = p.handle_at(&cmd(1, 0.0, 1.0), at(2));
        assert_eq!((again.outcome, again.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
        assert!(again.reason.contains("goal not reached") && again.reason.contains("spent"), "{}", again.reason);
        let unknown = p.handle_at(&cmd(2, 0.0, 2.0), at(3));
        assert_eq!((unknown.outcome, unknown.refusal), (MotionOutcome::Unknown, None));
        assert_eq!(p.handle_at(&cmd(2, 0.0, 2.0), at(4)).outcome, MotionOutcome::Unknown);
        assert_eq!(p.handle_at(&cmd(3, 0.0, 3.0), at(5)).outcome, MotionOutcome::Executed);
        assert_eq!(p.driver().0, vec![1, 2, 3], "each id reached the driver once");
        let state = p.state();
        assert_eq!((state.last_motion, state.motions_executed), (3, 1), "spent ids count as consumed, not executed");
        assert!(state.acknowledged_ns.is_some());
    }

    /// The interval runs from the last *executed* motion: refusals do not restart it, and a
    /// motion exactly one interval later passes.
    #[test]
    fn rate_limit_counts_from_the_last_executed_motion() {
        let limits = PlatformLimits { max_rate_hz: 2.0, ..PlatformLimits::default() };
        let mut p = Platform::new(&RigId::from_static("r1"), Recorder::default(), limits).unwrap();
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        assert_eq!(p.handle_at(&cmd(1, 1.0, 1.0), at(0)).outcome, MotionOutcome::Executed);
        assert_eq!(p.handle_at(&cmd(2, 1.0, 1.0), at(300)).refusal, Some(RefusalCode::RateExceeded));
        assert_eq!(p.handle_at(&cmd(2, 1.0, 1.0), at(499)).refusal, Some(RefusalCode::RateExceeded));
        assert_eq!(
            p.handle_at(&cmd(2, 1.0, 1.0), at(500)).outcome,
            MotionOutcome::Executed,
            "the refused id may be sent again"
        );
        assert_eq!(p.handle_at(&cmd(3, 1.0, 1.0), at(900)).refusal, Some(RefusalCode::RateExceeded));
        assert_eq!(p.driver().0.len(), 2);
    }

    #[test]
    fn workspace_is_enforced_on_the_accumulated_pose() {
        let mut p = Platform::new(&RigId::from_static("r1"), Recorder::default(), PlatformLimits::default()).unwrap();
        let t0 = Instant::now();
        for id in 1..=2 {
            let at = t0 + Duration::from_secs(id);
            assert_eq!(p.handle_at(&cmd(id, 0.0, 400.0), at).outcome, MotionOutcome::Executed);
        }
        let third = p.handle_at(&cmd(3, 0.0, 400.0), t0 + Duration::from_secs(3));
        assert_eq!(third.refusal, Some(RefusalCode::OutsideWorkspace), "1.2 m from home is outside the 1 m workspace");
        assert!((third.state.hand_pose.translation[0] - 0.8).abs() < 1e-12);
    }

    /// The box is checked per axis on the accumulated pose: two 30 mm steps along x leave a
    /// 50 mm half extent, while the same path along a 100 mm axis stays inside.
    #[test]
    fn workspace_box_is_enforced_per_axis_on_the_accumulated_pose() {
        let limits = PlatformLimits { workspace_box_m: Some([0.05, 0.1, 0.1]), ..PlatformLimits::default() };
        let mut p = Platform::new(&RigId::from_static("r1"), Recorder::default(), limits).unwrap();
        let t0 = Instant::now();
        let step = |id: u64, v: Vector3<f64>| MotionCommand {
            v: PROTOCOL_VERSION,
            rig: RigId::from_static("r1"),
            id,
            hand_motion: Pose::from_axis_angle(Vector3::zeros(), v),
        };
        let at = |s| t0 + Duration::from_secs(s);
        assert_eq!(p.handle_at(&step(1, Vector3::x() * 0.03), at(1)).outcome, MotionOutcome::Executed);
        let out = p.handle_at(&step(2, Vector3::x() * 0.03), at(2));
        assert_eq!(out.refusal, Some(RefusalCode::OutsideWorkspace));
        assert!(out.reason.contains("x = 60.0 mm") && out.reason.contains("50.0 mm"), "{}", out.reason);
        assert_eq!(p.handle_at(&step(3, Vector3::y() * 0.06), at(3)).outcome, MotionOutcome::Executed);
        assert_eq!(
            p.handle_at(&step(4, -Vector3::y() * 0.17), at(4)).refusal,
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
        assert_eq!(
            (limits.workspace_radius_m, limits.workspace_angle_rad),
            (d.workspace_radius_m, d.workspace_angle_rad)
        );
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
}
