//! The platform agent: serves `platform/move` for one rig and moves it for one job at a time.
//! The job holding the platform's lease ([`lease`]) may move it; every command carries that job
//! and the platform's epoch (new at every start), each id is executed at most once (a repeat with
//! other content is a conflict), and nothing past the platform's own limits (step, workspace,
//! rate: [`PlatformLimits`], whatever the controller asks) moves, each refusal with a typed
//! [`RefusalCode`]. Drivers of real hardware keep their state across restarts ([`persist`]).
//! The hardware (or the simulator) sits behind [`PlatformDriver`]. docs/safety.md.

pub mod agent;
pub mod exec;
pub mod lease;
mod limits;
pub mod persist;
mod refusal;

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::PathBuf;
use std::time::Instant;

use acr_protocol::{
    AgentError, ExecutionError, JobMotions, Lease, LeaseRequest, MotionCommand, MotionOutcome, MotionResult,
    PlatformState, Pose, RefusalCode, RigId, MAX_RETRY_AFTER_MS, PROTOCOL_VERSION,
};
use nalgebra::Isometry3;

pub use agent::serve;
pub use lease::LeaseBook;
pub use limits::{LimitsConfig, LimitsError, PlatformLimits, DEFAULT_MAX_RATE_HZ};
pub use persist::StateFileError;
pub use refusal::{MotionDriverError, Refusal};

/// How many executed commands are remembered to tell a repeat from a conflict; older ids are
/// refused as stale.
const REMEMBERED_IDS: usize = 1024;
/// How many jobs [`PlatformState::recent_jobs`] reports.
const RECENT_JOBS: usize = 16;

/// A motion platform: moves the hand by `before_from_after` in its own frame and settles.
pub trait PlatformDriver: Send {
    /// Move the hand by `hand_motion` (`before_from_after` in the hand frame) and return once it
    /// settled, with what the driver measured of it; `Err` says whether anything may have moved.
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<Executed, MotionDriverError>;
}

/// What a driver measured of a motion it executed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Executed {
    /// The goal against the pose reached, if the driver can see where the hand is.
    pub error: Option<ExecutionError>,
}

/// How a platform agent for hardware is set up: its limits, and where it keeps its state and its
/// motion log (both optional).
#[derive(Clone, Debug, Default)]
pub struct PlatformOptions {
    /// The limits no command may break.
    pub limits: PlatformLimits,
    /// See [`Platform::with_state_file`].
    pub state_file: Option<PathBuf>,
    /// See [`Platform::with_motion_log`].
    pub motion_log: Option<PathBuf>,
}

impl PlatformOptions {
    /// The platform these options describe, for `rig` behind `driver`.
    pub fn platform<D: PlatformDriver>(&self, rig: &RigId, driver: D) -> Result<Platform<D>, StartError> {
        let platform = match &self.state_file {
            Some(path) => Platform::with_state_file(rig, driver, self.limits.clone(), path.clone())?,
            None => Platform::new(rig, driver, self.limits.clone())?,
        };
        match &self.motion_log {
            Some(path) => platform
                .with_motion_log(path)
                .map_err(|source| StartError::MotionLog { path: path.display().to_string(), source }),
            None => Ok(platform),
        }
    }
}

/// A command that reached the driver and failed.
struct Spent {
    job: u64,
    hand_motion: Pose,
    outcome: MotionOutcome,
    reason: String,
}

/// What [`Platform::check`] allows.
enum Verdict {
    /// Execute this motion.
    Move(Isometry3<f64>),
    /// An executed id with the same content: acknowledged, nothing moves.
    Repeat,
    /// A spent id with the same content: its answer again.
    Spent(MotionOutcome, String),
}

/// A platform that cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A limit that cannot be enforced.
    #[error(transparent)]
    Limits(#[from] LimitsError),
    /// A state file that cannot be used.
    #[error(transparent)]
    StateFile(#[from] StateFileError),
    /// The motion log could not be opened.
    #[error("motion log {path}: {source}")]
    MotionLog {
        /// The log's path.
        path: String,
        /// Why not.
        source: std::io::Error,
    },
}

/// The platform's state machine, independent of the transport and of the clock (every command is
/// handled at an [`Instant`] the caller gives).
pub struct Platform<D> {
    rig: RigId,
    driver: D,
    limits: PlatformLimits,
    /// This start's epoch: commands planned against another are refused.
    epoch: u64,
    /// `home_from_hand` as commanded (the platform's odometry).
    odometry: Isometry3<f64>,
    last_motion: u64,
    /// When the last executed motion was accepted, for the rate limit.
    last_executed_at: Option<Instant>,
    /// Recent executed commands by id: their job and motion.
    executed: BTreeMap<u64, (u64, Pose)>,
    /// Ids that reached the driver and failed, with their job, motion and answer: never sent to
    /// the driver again.
    spent: BTreeMap<u64, Spent>,
    /// Jobs one of whose motions failed or ended unknown: they must end, and move nothing more.
    stopped_jobs: BTreeSet<u64>,
    motions_executed: u64,
    /// When `last_motion` was executed or spent, ns since the epoch.
    acknowledged_ns: Option<u64>,
    leases: LeaseBook,
    recent_jobs: VecDeque<JobMotions>,
    state_file: Option<PathBuf>,
    /// Set when the state file could not be written: nothing moves after it.
    state_file_failed: Option<String>,
    /// Where every executed motion is appended, for audits (`--motion-log`).
    motion_log: Option<std::fs::File>,
}

impl<D: PlatformDriver> Platform<D> {
    /// A platform starting at home with no history (the simulator, or hardware without a state file).
    pub fn new(rig: &RigId, driver: D, limits: PlatformLimits) -> Result<Self, LimitsError> {
        limits.validate()?;
        Ok(Platform {
            rig: rig.clone(),
            driver,
            limits,
            epoch: acr_protocol::random_id(),
            odometry: Isometry3::identity(),
            last_motion: 0,
            last_executed_at: None,
            executed: BTreeMap::new(),
            spent: BTreeMap::new(),
            stopped_jobs: BTreeSet::new(),
            motions_executed: 0,
            acknowledged_ns: None,
            leases: LeaseBook::default(),
            recent_jobs: VecDeque::new(),
            state_file: None,
            state_file_failed: None,
            motion_log: None,
        })
    }

    /// Append every executed motion to `path` from now on: one JSON line each (`stamp_ns`, `rig`,
    /// `epoch`, `job`, `id`, `hand_motion`), synced, so an audit sees what moved even after a crash.
    pub fn with_motion_log(mut self, path: &std::path::Path) -> std::io::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        self.motion_log = Some(std::fs::OpenOptions::new().create(true).append(true).open(path)?);
        Ok(self)
    }

    /// A platform that keeps its last motion id, recent commands and odometry in `path` across
    /// restarts (written after every executed motion; read back here if it exists).
    pub fn with_state_file(rig: &RigId, driver: D, limits: PlatformLimits, path: PathBuf) -> Result<Self, StartError> {
        let mut p = Platform::new(rig, driver, limits)?;
        if let Some(saved) = persist::load(&path, rig)? {
            p.last_motion = saved.last_motion;
            p.odometry = saved.odometry.to_isometry();
            p.executed = saved.executed.into_iter().map(|e| (e.id, (e.job, e.hand_motion))).collect();
        }
        p.state_file = Some(path);
        Ok(p)
    }

    /// The rig it moves.
    pub fn rig(&self) -> &RigId {
        &self.rig
    }

    /// This start's epoch.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The last id that reached the driver (0 = none).
    pub fn last_motion(&self) -> u64 {
        self.last_motion
    }

    /// The driver.
    pub fn driver(&self) -> &D {
        &self.driver
    }

    /// The limits it enforces.
    pub fn limits(&self) -> &PlatformLimits {
        &self.limits
    }

    /// The state now.
    pub fn state(&self) -> PlatformState {
        self.state_at(Instant::now())
    }

    /// The state at `now` (whose lease is in force then).
    pub fn state_at(&self, now: Instant) -> PlatformState {
        PlatformState {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            stamp_ns: acr_protocol::now_ns(),
            epoch: self.epoch,
            last_motion: self.last_motion,
            motions_executed: self.motions_executed,
            hand_pose: Pose::from_isometry(&self.odometry),
            acknowledged_ns: self.acknowledged_ns,
            lease: self.leases.holder(now),
            recent_jobs: self.recent_jobs.iter().cloned().collect(),
        }
    }

    /// Take, renew or release the lease at `now`; `token_alive` says whether the holder's
    /// liveliness token is there (for an acquisition).
    pub fn lease_at(&mut self, req: &LeaseRequest, now: Instant, token_alive: bool) -> Result<Lease, AgentError> {
        let held = self.leases.apply(req, now, token_alive)?;
        Ok(Lease {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            job: req.job,
            epoch: self.epoch,
            last_motion: self.last_motion,
            expires_in_ms: held.map_or(0, |h| u64::try_from(h.ttl.as_millis()).unwrap_or(u64::MAX)),
        })
    }

    /// The holder's token of `job`'s lease went away: the lease ends now. Whether it held one.
    pub fn token_gone(&mut self, job: u64) -> bool {
        self.leases.token_gone(job)
    }

    /// The rules, in order: epoch, a repeated id (acknowledged, answered again from memory when
    /// it was spent, or a conflict), whether any motion is safe at all, the job still allowed to
    /// move, lease, stale id, step, workspace (radius, angle, box), rate. A command that breaks a
    /// geometric limit is told so even when it also comes too soon (waiting would not help it).
    fn check(&self, cmd: &MotionCommand, now: Instant) -> Result<Verdict, Refusal> {
        if cmd.epoch != self.epoch {
            return Err(Refusal::Restarted { planned: cmd.epoch, now: self.epoch });
        }
        if let Some((job, motion)) = self.executed.get(&cmd.id) {
            if *job == cmd.job && *motion == cmd.hand_motion {
                return Ok(Verdict::Repeat);
            }
            return Err(Refusal::Conflict { id: cmd.id, job: *job });
        }
        if let Some(spent) = self.spent.get(&cmd.id) {
            if spent.job == cmd.job && spent.hand_motion == cmd.hand_motion {
                return Ok(Verdict::Spent(spent.outcome, spent.reason.clone()));
            }
            return Err(Refusal::Conflict { id: cmd.id, job: spent.job });
        }
        if let Some(e) = &self.state_file_failed {
            return Err(Refusal::StateFile(e.clone()));
        }
        if self.stopped_jobs.contains(&cmd.job) {
            return Err(Refusal::JobStopped { job: cmd.job });
        }
        match self.leases.current(now) {
            None => return Err(Refusal::NoLease),
            Some(h) if h.job != cmd.job => return Err(Refusal::Busy { holder: h.holder.clone(), job: h.job }),
            Some(_) => {}
        }
        if cmd.id <= self.last_motion {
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
        Ok(Verdict::Move(m))
    }

    /// Execute `cmd` now unless a rule says no.
    pub fn handle(&mut self, cmd: &MotionCommand) -> MotionResult {
        self.handle_at(cmd, Instant::now())
    }

    /// Execute `cmd`, received at `now`, unless a rule says no. An id that reached the driver
    /// and failed is spent: answered again from memory, never given to the driver twice, and its
    /// job moves nothing more.
    pub fn handle_at(&mut self, cmd: &MotionCommand, now: Instant) -> MotionResult {
        let mut execution_error = None;
        let mut retry_after_ms = None;
        let (outcome, refusal, reason) = match self.check(cmd, now) {
            Ok(Verdict::Repeat) => (MotionOutcome::AlreadyExecuted, None, String::new()),
            Ok(Verdict::Spent(outcome, reason)) => {
                let refusal = (outcome == MotionOutcome::Refused).then_some(RefusalCode::Driver);
                (outcome, refusal, format!("{reason} (id {} is spent: not sent to the driver again)", cmd.id))
            }
            Ok(Verdict::Move(m)) => match self.driver.execute(&m) {
                Ok(done) => {
                    execution_error = done.error;
                    self.executed_now(cmd, m, now);
                    (MotionOutcome::Executed, None, String::new())
                }
                Err(MotionDriverError::NotSent(why)) => (MotionOutcome::Refused, Some(RefusalCode::Driver), why),
                Err(e) => {
                    let (outcome, refusal, why) = match e {
                        MotionDriverError::Unknown(why) => (MotionOutcome::Unknown, None, why),
                        MotionDriverError::Failed(why) | MotionDriverError::NotSent(why) => {
                            (MotionOutcome::Refused, Some(RefusalCode::Driver), why)
                        }
                    };
                    self.spend(cmd, outcome, &why, now);
                    (outcome, refusal, why)
                }
            },
            Err(refusal) => {
                if let Refusal::RateExceeded { since_ms, min_ms, .. } = refusal {
                    retry_after_ms = Some(((min_ms - since_ms).max(0.0).ceil() as u64).min(MAX_RETRY_AFTER_MS));
                }
                (MotionOutcome::Refused, Some(refusal.code()), refusal.to_string())
            }
        };
        MotionResult {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            id: cmd.id,
            job: cmd.job,
            epoch: self.epoch,
            outcome,
            refusal,
            reason,
            state: self.state_at(now),
            execution_error,
            retry_after_ms,
        }
    }

    /// `cmd` reached the driver and failed: its id is spent and its job stops.
    fn spend(&mut self, cmd: &MotionCommand, outcome: MotionOutcome, reason: &str, now: Instant) {
        let spent = Spent { job: cmd.job, hand_motion: cmd.hand_motion, outcome, reason: reason.to_string() };
        self.spent.insert(cmd.id, spent);
        while self.spent.len() > REMEMBERED_IDS {
            self.spent.pop_first();
        }
        self.stopped_jobs.insert(cmd.job);
        while self.stopped_jobs.len() > REMEMBERED_IDS {
            self.stopped_jobs.pop_first();
        }
        self.consume(cmd.id, now);
        self.save_state();
    }

    /// `id` reached the driver at `now` (executed or spent): later ids count from it, and the
    /// rate limit from now.
    fn consume(&mut self, id: u64, now: Instant) {
        self.last_motion = self.last_motion.max(id);
        self.last_executed_at = Some(now);
        self.acknowledged_ns = Some(acr_protocol::now_ns());
    }

    fn executed_now(&mut self, cmd: &MotionCommand, m: Isometry3<f64>, now: Instant) {
        self.odometry *= m;
        self.consume(cmd.id, now);
        self.motions_executed = self.motions_executed.saturating_add(1);
        self.executed.insert(cmd.id, (cmd.job, cmd.hand_motion));
        while self.executed.len() > REMEMBERED_IDS {
            self.executed.pop_first();
        }
        self.leases.touch(cmd.job, now);
        match self.recent_jobs.iter_mut().find(|j| j.job == cmd.job) {
            Some(j) => {
                j.executed = j.executed.saturating_add(1);
                j.last_motion = cmd.id;
            }
            None => {
                self.recent_jobs.push_back(JobMotions { job: cmd.job, executed: 1, last_motion: cmd.id });
                while self.recent_jobs.len() > RECENT_JOBS {
                    self.recent_jobs.pop_front();
                }
            }
        }
        if let Some(log) = &mut self.motion_log {
            let line = serde_json::json!({
                "stamp_ns": acr_protocol::now_ns(),
                "rig": self.rig,
                "epoch": self.epoch,
                "job": cmd.job,
                "id": cmd.id,
                "hand_motion": cmd.hand_motion,
            });
            use std::io::Write;
            if let Err(e) = writeln!(log, "{line}").and_then(|()| log.sync_data()) {
                tracing::warn!(error = %e, "motion log not written");
            }
        }
        self.save_state();
    }

    /// Write the state file, if any: after every id that reached the driver, executed or spent,
    /// so that a restart never hands out an id the driver has already seen.
    fn save_state(&mut self) {
        if let Some(path) = &self.state_file {
            let saved = persist::Saved {
                rig: self.rig.clone(),
                last_motion: self.last_motion,
                odometry: Pose::from_isometry(&self.odometry),
                executed: self
                    .executed
                    .iter()
                    .map(|(&id, &(job, hand_motion))| persist::Executed { id, job, hand_motion })
                    .collect(),
            };
            if let Err(e) = persist::save(path, &saved) {
                self.state_file_failed = Some(format!("{}: {e}", path.display()));
            }
        }
    }
}

#[cfg(test)]
mod tests;
