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
use std::sync::Arc;
use std::time::Instant;

use acr_protocol::{
    AgentError, ExecutionError, JobMotions, Lease, LeaseRequest, MotionCommand, MotionOutcome, MotionResult,
    PlatformState, Pose, RefusalCode, RigId, MAX_ID_STEP, MAX_RETRY_AFTER_MS, PROTOCOL_VERSION,
};
use nalgebra::Isometry3;

pub use agent::{serve, LEASES_IN_FLIGHT, MOTIONS_IN_FLIGHT};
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

/// A command answered without the driver.
enum Answer {
    /// See [`Verdict::Repeat`].
    Repeat,
    /// See [`Verdict::Spent`].
    Spent(MotionOutcome, String),
    /// Refused.
    Refused(Refusal),
}

/// A motion begun by [`Platform::begin_at`]: the command, and the driver to execute it with.
pub struct Moving<D> {
    cmd: MotionCommand,
    motion: Isometry3<f64>,
    driver: D,
}

impl<D: PlatformDriver> Moving<D> {
    /// Run the driver (blocking until the hand settled or the driver gave up).
    pub fn execute(&mut self) -> Result<Executed, MotionDriverError> {
        self.driver.execute(&self.motion)
    }

    /// The command being executed.
    pub fn command(&self) -> &MotionCommand {
        &self.cmd
    }
}

/// What [`Platform::begin_at`] decided.
pub enum Step<D> {
    /// Answered without the driver.
    Answer(MotionResult),
    /// To execute, then [`Platform::finish_at`].
    Move(Moving<D>),
}

/// A verdict split into the motion to execute or the answer without the driver.
fn split(verdict: Result<Verdict, Refusal>) -> Result<Isometry3<f64>, Answer> {
    match verdict {
        Ok(Verdict::Move(m)) => Ok(m),
        Ok(Verdict::Repeat) => Err(Answer::Repeat),
        Ok(Verdict::Spent(outcome, reason)) => Err(Answer::Spent(outcome, reason)),
        Err(refusal) => Err(Answer::Refused(refusal)),
    }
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
    /// Out of the platform while a motion executes ([`Moving`]).
    driver: Option<D>,
    /// Set when the driver panicked mid-motion: nothing moves after it.
    driver_lost: Option<String>,
    /// One motion at a time: see [`Platform::turn`].
    turn: Arc<tokio::sync::Mutex<()>>,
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
            driver: Some(driver),
            driver_lost: None,
            turn: Arc::default(),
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

    /// The driver; none while a motion executes (or once it panicked mid-motion).
    pub fn driver(&self) -> Option<&D> {
        self.driver.as_ref()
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

    /// Whether `req` needs the holder's token seen before [`Platform::lease_at`] decides it, or
    /// its refusal at once (see [`LeaseBook::needs_token`]).
    pub fn lease_needs_token(&self, req: &LeaseRequest, now: Instant) -> Result<bool, AgentError> {
        self.leases.needs_token(req, now)
    }

    /// Take, renew or release the lease at `now`; `token_alive` says whether the holder's
    /// liveliness token is there (for a new acquisition). The answer carries the lease's secret:
    /// it goes to the requester alone.
    pub fn lease_at(&mut self, req: &LeaseRequest, now: Instant, token_alive: bool) -> Result<Lease, AgentError> {
        let held = self.leases.apply(req, now, token_alive)?;
        Ok(Lease {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            job: req.job,
            epoch: self.epoch,
            last_motion: self.last_motion,
            expires_in_ms: held.as_ref().map_or(0, |h| u64::try_from(h.ttl.as_millis()).unwrap_or(u64::MAX)),
            secret: held.map(|h| h.secret).unwrap_or_default(),
        })
    }

    /// The holder's token of `job`'s lease went away: the lease ends now. Whether it held one.
    pub fn token_gone(&mut self, job: u64) -> bool {
        self.leases.token_gone(job)
    }

    /// The rules, in order: epoch, a repeated id (acknowledged, answered again from memory when
    /// it was spent, or a conflict), whether any motion is safe at all, the job still allowed to
    /// move, lease (its job and its secret), stale id, id step, step, workspace (radius, angle, box), rate. A command that breaks a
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
        if let Some(why) = &self.driver_lost {
            return Err(Refusal::DriverLost(why.clone()));
        }
        if self.stopped_jobs.contains(&cmd.job) {
            return Err(Refusal::JobStopped { job: cmd.job });
        }
        match self.leases.current(now) {
            None => return Err(Refusal::NoLease),
            Some(h) if h.job != cmd.job => return Err(Refusal::Busy { holder: h.holder.clone(), job: h.job }),
            Some(h) if !h.secret.matches(&cmd.secret) => return Err(Refusal::NotHolder { job: cmd.job }),
            Some(_) => {}
        }
        if cmd.id <= self.last_motion {
            return Err(Refusal::StaleId { id: cmd.id, last: self.last_motion });
        }
        if cmd.id - self.last_motion > MAX_ID_STEP {
            return Err(Refusal::IdTooFar { id: cmd.id, last: self.last_motion, max_step: MAX_ID_STEP });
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
    /// job moves nothing more. The driver runs under `&mut self`; the agent runs it outside the
    /// platform's lock instead ([`Platform::begin_at`]).
    pub fn handle_at(&mut self, cmd: &MotionCommand, now: Instant) -> MotionResult {
        match self.begin_at(cmd, now) {
            Step::Answer(result) => result,
            Step::Move(mut moving) => {
                let done = moving.execute();
                self.finish_at(moving, done, now)
            }
        }
    }

    /// The answer to `cmd` at `now` if it needs no driver (a refusal, a repeat, a spent id):
    /// what the agent answers at once, even while another motion runs. `None`: it would move.
    pub fn answer_at(&self, cmd: &MotionCommand, now: Instant) -> Option<MotionResult> {
        split(self.check(cmd, now)).err().map(|answer| self.answer(cmd, answer, now))
    }

    /// Check `cmd` at `now`: its answer, or the motion to execute with the driver taken out of
    /// the platform until [`Platform::finish_at`] (or [`Platform::driver_lost`]) gives it back.
    /// Motions are begun one at a time ([`Platform::turn`]).
    pub fn begin_at(&mut self, cmd: &MotionCommand, now: Instant) -> Step<D> {
        match (split(self.check(cmd, now)), self.driver.take()) {
            (Ok(motion), Some(driver)) => Step::Move(Moving { cmd: cmd.clone(), motion, driver }),
            // Only if a caller begins a second motion without waiting for its turn.
            (Ok(_), None) => Step::Answer(self.answer(cmd, Answer::Refused(Refusal::DriverBusy), now)),
            (Err(answer), driver) => {
                self.driver = driver;
                Step::Answer(self.answer(cmd, answer, now))
            }
        }
    }

    /// The driver's answer to a begun motion: the driver goes back, and the id is executed or spent.
    pub fn finish_at(
        &mut self,
        moving: Moving<D>,
        done: Result<Executed, MotionDriverError>,
        now: Instant,
    ) -> MotionResult {
        let Moving { cmd, motion, driver } = moving;
        self.driver = Some(driver);
        let (outcome, refusal, reason, execution_error) = match done {
            Ok(done) => {
                self.executed_now(&cmd, motion, now);
                (MotionOutcome::Executed, None, String::new(), done.error)
            }
            Err(MotionDriverError::NotSent(why)) => (MotionOutcome::Refused, Some(RefusalCode::Driver), why, None),
            Err(e) => {
                let (outcome, refusal, why) = match e {
                    MotionDriverError::Unknown(why) => (MotionOutcome::Unknown, None, why),
                    MotionDriverError::Failed(why) | MotionDriverError::NotSent(why) => {
                        (MotionOutcome::Refused, Some(RefusalCode::Driver), why)
                    }
                };
                self.spend(&cmd, outcome, &why, now);
                (outcome, refusal, why, None)
            }
        };
        self.result(&cmd, outcome, refusal, reason, execution_error, None, now)
    }

    /// The driver of a begun motion panicked: nobody knows where the hand is. The id is spent
    /// (`unknown`), its job stops, and nothing moves until the platform restarts.
    pub fn driver_lost(&mut self, cmd: &MotionCommand, why: String, now: Instant) -> MotionResult {
        self.spend(cmd, MotionOutcome::Unknown, &why, now);
        self.driver_lost = Some(why.clone());
        self.result(cmd, MotionOutcome::Unknown, None, why, None, None, now)
    }

    /// Whose turn it is to begin a motion: the agent holds it from [`Platform::begin_at`] to
    /// [`Platform::finish_at`], and so does anyone who needs the driver and the platform's
    /// counters to agree (the simulator's `sim/hand`).
    pub fn turn(&self) -> Arc<tokio::sync::Mutex<()>> {
        self.turn.clone()
    }

    /// The answer to a command that did not reach the driver.
    fn answer(&self, cmd: &MotionCommand, answer: Answer, now: Instant) -> MotionResult {
        let (outcome, refusal, reason, retry_after_ms) = match answer {
            Answer::Repeat => (MotionOutcome::AlreadyExecuted, None, String::new(), None),
            Answer::Spent(outcome, reason) => {
                let refusal = (outcome == MotionOutcome::Refused).then_some(RefusalCode::Driver);
                (outcome, refusal, format!("{reason} (id {} is spent: not sent to the driver again)", cmd.id), None)
            }
            Answer::Refused(refusal) => {
                let retry = match refusal {
                    Refusal::RateExceeded { since_ms, min_ms, .. } => {
                        Some(((min_ms - since_ms).max(0.0).ceil() as u64).min(MAX_RETRY_AFTER_MS))
                    }
                    _ => None,
                };
                (MotionOutcome::Refused, Some(refusal.code()), refusal.to_string(), retry)
            }
        };
        self.result(cmd, outcome, refusal, reason, None, retry_after_ms, now)
    }

    #[allow(clippy::too_many_arguments)]
    fn result(
        &self,
        cmd: &MotionCommand,
        outcome: MotionOutcome,
        refusal: Option<RefusalCode>,
        reason: String,
        execution_error: Option<ExecutionError>,
        retry_after_ms: Option<u64>,
        now: Instant,
    ) -> MotionResult {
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
