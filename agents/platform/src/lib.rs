//! The platform agent: serves `platform/move` for one rig, executes each motion id at most once,
//! refuses any motion past its own limits (whatever the controller asks), and publishes
//! `platform/state`. The hardware (or the simulator) sits behind [`PlatformDriver`].

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use acr_protocol::net::{publish, reply, reply_err, request};
use acr_protocol::{
    keys, AgentError, MotionCommand, MotionOutcome, MotionResult, PlatformState, Pose, StateRequest, PROTOCOL_VERSION,
};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use tracing::{info, warn};

/// How many executed ids are remembered for duplicate detection; older ids are refused as stale.
const REMEMBERED_IDS: usize = 1024;

/// A motion platform: moves the hand by `before_from_after` in its own frame and settles.
pub trait PlatformDriver: Send {
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<(), DriverError>;
}

#[derive(Debug, Error)]
#[error("platform driver: {0}")]
pub struct DriverError(pub String);

/// Limits the platform enforces on every command. Defaults suit a bench-top 6-DoF stage.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlatformLimits {
    /// Largest rotation of one command, radians.
    pub max_step_rad: f64,
    /// Largest translation of one command, metres.
    pub max_step_m: f64,
    /// Workspace: the hand must stay within this distance of home, metres ...
    pub workspace_radius_m: f64,
    /// ... and within this rotation of home, radians.
    pub workspace_angle_rad: f64,
}

impl Default for PlatformLimits {
    fn default() -> Self {
        PlatformLimits {
            max_step_rad: 45f64.to_radians(),
            max_step_m: 0.5,
            workspace_radius_m: 1.0,
            workspace_angle_rad: 90f64.to_radians(),
        }
    }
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
    #[error("{0}")]
    Driver(String),
}

/// The platform's state machine, independent of the transport.
pub struct Platform<D> {
    rig: String,
    driver: D,
    limits: PlatformLimits,
    /// `home_from_hand` as commanded (the platform's odometry).
    odometry: Isometry3<f64>,
    last_motion: u64,
    executed: BTreeSet<u64>,
    motions_executed: u64,
}

impl<D: PlatformDriver> Platform<D> {
    pub fn new(rig: &str, driver: D, limits: PlatformLimits) -> anyhow::Result<Self> {
        keys::validate_rig_id(rig)?;
        Ok(Platform {
            rig: rig.to_string(),
            driver,
            limits,
            odometry: Isometry3::identity(),
            last_motion: 0,
            executed: BTreeSet::new(),
            motions_executed: 0,
        })
    }

    pub fn last_motion(&self) -> u64 {
        self.last_motion
    }

    pub fn driver(&self) -> &D {
        &self.driver
    }

    pub fn state(&self) -> PlatformState {
        PlatformState {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            stamp_ns: acr_protocol::now_ns(),
            last_motion: self.last_motion,
            motions_executed: self.motions_executed,
            hand_pose: Pose::from_isometry(&self.odometry),
        }
    }

    fn check(&self, cmd: &MotionCommand) -> Result<Isometry3<f64>, Refusal> {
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
        Ok(m)
    }

    /// Execute `cmd` unless it repeats an executed id or breaks a limit.
    pub fn handle(&mut self, cmd: &MotionCommand) -> MotionResult {
        let (outcome, reason) = if self.executed.contains(&cmd.id) {
            (MotionOutcome::AlreadyExecuted, String::new())
        } else {
            match self.check(cmd).and_then(|m| {
                self.driver.execute(&m).map_err(|e| Refusal::Driver(e.to_string()))?;
                Ok(m)
            }) {
                Ok(m) => {
                    self.odometry *= m;
                    self.last_motion = cmd.id;
                    self.motions_executed += 1;
                    self.executed.insert(cmd.id);
                    while self.executed.len() > REMEMBERED_IDS {
                        self.executed.pop_first();
                    }
                    (MotionOutcome::Executed, String::new())
                }
                Err(refusal) => (MotionOutcome::Refused, refusal.to_string()),
            }
        };
        MotionResult { v: PROTOCOL_VERSION, rig: self.rig.clone(), id: cmd.id, outcome, reason, state: self.state() }
    }
}

/// Serve `platform/move` and `platform/state` (queryable and publisher) until the session closes.
/// `on_executed` is told each newly executed motion id (the camera uses it for freshness).
pub async fn serve<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: impl Fn(u64) + Send + 'static,
) -> anyhow::Result<()> {
    let rig = lock(&platform).rig.clone();
    let move_key = keys::platform_move(&rig)?;
    let state_key = keys::platform_state(&rig)?;
    let moves = session.declare_queryable(move_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let states = session.declare_queryable(state_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    info!(rig = %rig, key = %move_key.expr(), "platform serving");
    loop {
        let query = tokio::select! {
            q = moves.recv_async() => match q { Ok(q) => q, Err(_) => break },
            q = states.recv_async() => match q {
                Ok(q) => {
                    match request::<StateRequest>(&q) {
                        Ok(_) => { let s = lock(&platform).state(); reply(&q, &s).await? }
                        Err(e) => reply_err(&q, &AgentError::new(format!("malformed StateRequest: {e}"))).await?,
                    }
                    continue;
                }
                Err(_) => break,
            },
        };
        let cmd: MotionCommand = match request(&query) {
            Ok(cmd) => cmd,
            Err(e) => {
                warn!(rig = %rig, error = %e, "malformed motion command");
                reply_err(&query, &AgentError::new(format!("malformed MotionCommand: {e}"))).await?;
                continue;
            }
        };
        if cmd.rig != rig {
            reply_err(&query, &AgentError::new(format!("command for rig {:?} sent to rig {rig:?}", cmd.rig))).await?;
            continue;
        }
        let platform = platform.clone();
        let result = tokio::task::spawn_blocking(move || lock(&platform).handle(&cmd)).await?;
        match result.outcome {
            MotionOutcome::Executed => {
                info!(rig = %rig, id = result.id, "motion executed");
                on_executed(result.id);
            }
            MotionOutcome::AlreadyExecuted => info!(rig = %rig, id = result.id, "repeated motion id: not moved again"),
            MotionOutcome::Refused => warn!(rig = %rig, id = result.id, reason = %result.reason, "motion refused"),
        }
        reply(&query, &result).await?;
        publish(session, &state_key, &result.state).await?;
    }
    Ok(())
}

/// A poisoned lock means a driver panicked mid-motion; the state is still the last consistent one.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[derive(Default)]
    struct Recorder(Vec<Isometry3<f64>>);

    impl PlatformDriver for Recorder {
        fn execute(&mut self, m: &Isometry3<f64>) -> Result<(), DriverError> {
            self.0.push(*m);
            Ok(())
        }
    }

    fn cmd(id: u64, rot_deg: f64, mm: f64) -> MotionCommand {
        MotionCommand {
            v: PROTOCOL_VERSION,
            rig: "r1".into(),
            id,
            hand_motion: Pose::from_axis_angle(Vector3::z() * rot_deg.to_radians(), Vector3::x() * mm * 1e-3),
        }
    }

    #[test]
    fn a_repeated_id_moves_once() {
        let mut p = Platform::new("r1", Recorder::default(), PlatformLimits::default()).unwrap();
        assert_eq!(p.handle(&cmd(1, 5.0, 10.0)).outcome, MotionOutcome::Executed);
        assert_eq!(p.handle(&cmd(1, 5.0, 10.0)).outcome, MotionOutcome::AlreadyExecuted);
        assert_eq!(p.driver().0.len(), 1);
        assert_eq!(p.state().motions_executed, 1);
    }

    #[test]
    fn stale_and_oversized_commands_never_move() {
        let mut p = Platform::new("r1", Recorder::default(), PlatformLimits::default()).unwrap();
        assert_eq!(p.handle(&cmd(5, 1.0, 1.0)).outcome, MotionOutcome::Executed);
        let stale = p.handle(&cmd(3, 1.0, 1.0));
        assert_eq!(stale.outcome, MotionOutcome::Refused);
        assert!(stale.reason.contains("older"), "{}", stale.reason);
        assert_eq!(p.handle(&cmd(6, 50.0, 0.0)).outcome, MotionOutcome::Refused);
        assert_eq!(p.handle(&cmd(7, 0.0, 600.0)).outcome, MotionOutcome::Refused);
        assert_eq!(p.driver().0.len(), 1, "refusals reach the driver");
        assert_eq!(p.last_motion(), 5);
    }

    #[test]
    fn workspace_is_enforced_on_the_accumulated_pose() {
        let mut p = Platform::new("r1", Recorder::default(), PlatformLimits::default()).unwrap();
        for id in 1..=2 {
            assert_eq!(p.handle(&cmd(id, 0.0, 400.0)).outcome, MotionOutcome::Executed);
        }
        let third = p.handle(&cmd(3, 0.0, 400.0));
        assert_eq!(third.outcome, MotionOutcome::Refused, "1.2 m from home is outside the 1 m workspace");
        assert!((third.state.hand_pose.translation[0] - 0.8).abs() < 1e-12);
    }
}
