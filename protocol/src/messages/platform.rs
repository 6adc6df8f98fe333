//! `rig/{rig}/platform/...`: leases (who may move the rig), motion commands, their results and
//! the platform's state.
//!
//! A rig moves for one job at a time: the job's holder takes the platform's lease
//! ([`LeaseRequest`] on `platform/lease`), declares the liveliness token
//! [`crate::keys::lease_token`] for as long as it holds it, and sends every [`MotionCommand`]
//! under the lease's job id, its secret ([`LeaseSecret`], given to the acquirer alone) and the
//! platform's epoch. The platform refuses a motion from anyone else (`rig_busy`, or `not_holder`
//! under the right job without its secret), a motion planned against an earlier start of the
//! platform (`platform_restarted`), and a repeated id with other content (`conflict`).

use serde::{Deserialize, Serialize};

use super::message;
use crate::keys::RigId;
use crate::pose::Pose;
use crate::ValidationError;

/// Largest motion or job id: 2^53 - 1, the largest integer every JSON reader keeps exactly.
pub const MAX_ID: u64 = (1 << 53) - 1;

/// Largest step from the last id that reached the platform's driver to a new one: ids advance one
/// by one, so a client cannot use up the id space with one jump (2^53 / 2^20 = 2^33 motions).
pub const MAX_ID_STEP: u64 = 1 << 20;

/// The secret of a lease: 32 lowercase hex digits (128 random bits) that the platform returns to
/// the acquirer alone ([`Lease::secret`]; never in [`PlatformState`]). Every motion, renewal,
/// release and repeated acquisition under the lease carries it: the job id, which anyone reading
/// `platform/state` sees, is a name, not a credential. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LeaseSecret(String);

/// Hex digits of a [`LeaseSecret`].
pub const LEASE_SECRET_LEN: usize = 32;

impl LeaseSecret {
    /// A secret from 16 random bytes (the platform draws them from the operating system).
    pub fn from_bytes(bytes: [u8; 16]) -> Self {
        LeaseSecret(bytes.iter().map(|b| format!("{b:02x}")).collect())
    }

    /// The secret as it travels, for clients that build messages by hand.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether `other` is this secret, in time independent of where they differ.
    pub fn matches(&self, other: &LeaseSecret) -> bool {
        let (a, b) = (self.0.as_bytes(), other.0.as_bytes());
        a.len() == b.len() && !a.is_empty() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }

    /// No secret (a released lease's answer, or a first acquisition).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    fn validate(&self, field: &'static str, required: bool) -> Result<(), ValidationError> {
        let well_formed =
            self.0.len() == LEASE_SECRET_LEN && self.0.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
        if (self.0.is_empty() && !required) || well_formed {
            return Ok(());
        }
        Err(ValidationError::BadSecret { field })
    }
}

impl std::fmt::Debug for LeaseSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_empty() { "LeaseSecret(none)" } else { "LeaseSecret(..)" })
    }
}

impl From<String> for LeaseSecret {
    fn from(s: String) -> Self {
        LeaseSecret(s)
    }
}

fn check_id(field: &'static str, id: u64) -> Result<(), ValidationError> {
    match id {
        0 if field == "id" => Err(ValidationError::ZeroMotionId),
        0 => Err(ValidationError::IdOutOfRange { field, id }),
        id if id > MAX_ID => Err(ValidationError::IdOutOfRange { field, id }),
        _ => Ok(()),
    }
}

/// A hand (platform) motion. `hand_motion` is `before_from_after`: the pose of the hand after
/// the motion expressed in the hand frame before it, so `world_from_hand' = world_from_hand *
/// hand_motion`. Ids are unique per rig and never reused: the platform executes an id once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionCommand {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// 1..=[`MAX_ID`], increasing per rig; the same id with the same content is acknowledged
    /// without moving again, with other content refused as a conflict.
    pub id: u64,
    /// The job whose lease this motion is sent under (1..=[`MAX_ID`]).
    pub job: u64,
    /// The platform epoch the motion was planned against ([`PlatformState::epoch`]).
    pub epoch: u64,
    /// The motion, `before_from_after` in the hand frame.
    pub hand_motion: Pose,
    /// The secret of the job's lease ([`Lease::secret`]).
    pub secret: LeaseSecret,
}

message!(MotionCommand, "MotionCommand", rig, |self| {
    check_id("id", self.id)?;
    check_id("job", self.job)?;
    self.secret.validate("secret", true)?;
    self.hand_motion.validate()
});

/// What became of a motion command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionOutcome {
    /// Moved and settled.
    Executed,
    /// This id had already been executed with the same content; nothing moved this time.
    AlreadyExecuted,
    /// Refused (see `refusal` and `reason`); nothing moved.
    Refused,
    /// The driver cannot say whether the hand moved (a driver process died or hung mid-move;
    /// see `reason`). The id is spent: the platform never executes it, and the job that sent it
    /// ends here and moves nothing more.
    Unknown,
}

/// Why a platform refused a motion. Nothing moved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefusalCode {
    /// The id is below the last executed one and was never executed.
    StaleId,
    /// The id was executed with other content (another job, epoch or motion).
    Conflict,
    /// The id is more than [`MAX_ID_STEP`] after the last one that reached the driver.
    IdTooFar,
    /// The command names the lease's job without the lease's secret: only its acquirer moves.
    NotHolder,
    /// Another job holds the rig's lease (the reason names it).
    RigBusy,
    /// Nobody holds the rig's lease: take one before moving.
    NoLease,
    /// The command was planned against an earlier start of the platform (another epoch).
    PlatformRestarted,
    /// The rotation or translation of this one command is over the per-command limit.
    StepTooLarge,
    /// The commanded pose after it would leave the workspace (radius, angle or box around home).
    OutsideWorkspace,
    /// It came sooner after the previous executed motion than the rate limit allows; the same
    /// command may be sent again later.
    RateExceeded,
    /// The driver (the hardware) failed to execute it, and nothing moved.
    Driver,
}

impl RefusalCode {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StaleId => "stale_id",
            Self::Conflict => "conflict",
            Self::IdTooFar => "id_too_far",
            Self::NotHolder => "not_holder",
            Self::RigBusy => "rig_busy",
            Self::NoLease => "no_lease",
            Self::PlatformRestarted => "platform_restarted",
            Self::StepTooLarge => "step_too_large",
            Self::OutsideWorkspace => "outside_workspace",
            Self::RateExceeded => "rate_exceeded",
            Self::Driver => "driver",
        }
    }
}

/// The platform's answer to a [`MotionCommand`], sent once the motion has settled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionResult {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The motion id.
    pub id: u64,
    /// The job the command was sent under.
    pub job: u64,
    /// The platform's epoch (which may differ from the command's: see `platform_restarted`).
    pub epoch: u64,
    /// What became of it.
    pub outcome: MotionOutcome,
    /// Why the motion was refused: present exactly when `outcome` is `Refused`.
    pub refusal: Option<RefusalCode>,
    /// Why a motion was refused, for people; empty otherwise.
    pub reason: String,
    /// The platform's state after it.
    pub state: PlatformState,
    /// How far the hand ended from the goal, when the driver measures it (ROS 2 arms: the goal
    /// against the hand pose TF reports once the motion settled); absent otherwise.
    #[serde(default)]
    pub execution_error: Option<ExecutionError>,
    /// With a `rate_exceeded` refusal: how long until the rate limit lets the same command
    /// through, ms (the controller waits that long, not a fixed retry delay); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retry_after_ms: Option<u64>,
}

/// Longest [`MotionResult::retry_after_ms`]: a minute (a rate limit of 1/60 Hz).
pub const MAX_RETRY_AFTER_MS: u64 = 60_000;

message!(MotionResult, "MotionResult", rig, |self| {
    if self.retry_after_ms.is_some_and(|ms| ms > MAX_RETRY_AFTER_MS) {
        return Err(ValidationError::OutOfRange {
            field: "retry_after_ms",
            value: self.retry_after_ms.unwrap_or_default() as f64,
        });
    }
    if (self.outcome == MotionOutcome::Refused) != self.refusal.is_some() {
        return Err(ValidationError::RefusalMismatch);
    }
    if let Some(e) = &self.execution_error {
        super::check_finite("execution_error.translation_m", e.translation_m)?;
        super::check_finite("execution_error.rotation_rad", e.rotation_rad)?;
    }
    self.state.validate()
});

/// Motions one job made, as the platform counts them.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobMotions {
    /// The job.
    pub job: u64,
    /// Motions executed under it.
    pub executed: u64,
    /// Its last executed motion id (0 = none).
    pub last_motion: u64,
}

/// Who holds a rig's lease.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LeaseHolder {
    /// The job the lease is held for.
    pub job: u64,
    /// Who holds it, for people (e.g. `acr relocalize on host, pid 1234`).
    pub holder: String,
}

/// The hand's pose reached against the goal: `goal_from_reached`'s translation length and
/// rotation angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExecutionError {
    /// Metres.
    pub translation_m: f64,
    /// Radians.
    pub rotation_rad: f64,
}

/// The platform as it knows itself: its own odometry, never the camera's true pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlatformState {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// When this was written, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Drawn anew at every start of the platform agent: a command planned against another epoch
    /// is refused.
    pub epoch: u64,
    /// Id of the last executed motion (0 = none yet); kept across restarts by drivers with a
    /// state file.
    pub last_motion: u64,
    /// Number of motions executed since the platform started.
    pub motions_executed: u64,
    /// `home_from_hand` as commanded: the composition of every executed hand motion.
    pub hand_pose: Pose,
    /// When `last_motion` was acknowledged (it settled), nanoseconds since the Unix epoch on the
    /// platform's clock; absent before the first motion and from platforms that do not say. A
    /// camera counts its settle time from here.
    #[serde(default)]
    pub acknowledged_ns: Option<u64>,
    /// The lease, if someone holds it now.
    pub lease: Option<LeaseHolder>,
    /// The motions of the most recent jobs since this start, newest last.
    pub recent_jobs: Vec<JobMotions>,
}

message!(PlatformState, "PlatformState", rig, |self| { self.hand_pose.validate() });

/// Ask for a current state: a platform's [`PlatformState`] on `platform/state`, or a running
/// job's latest [`crate::ControllerStatus`] on `controller/status`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
}

message!(StateRequest, "StateRequest", rig, |self| { Ok(()) });

/// What a [`LeaseRequest`] asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LeaseOp {
    /// Take the lease for `job` (granted again, same secret, to a request carrying the secret
    /// while the job holds it).
    Acquire,
    /// Extend the lease `job` holds by `ttl_ms` from now (with its secret).
    Renew,
    /// Give it up: the job has ended (with its secret).
    Release,
}

/// Take, renew or give up a rig's lease, on `platform/lease`. Answered with a [`Lease`], or an
/// [`crate::AgentError`] (`rig_busy` when another job holds it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeaseRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// What to do.
    pub op: LeaseOp,
    /// The job (1..=[`MAX_ID`]), chosen by whoever runs it.
    pub job: u64,
    /// Who asks, for people.
    pub holder: String,
    /// How long the lease lasts without a renewal or a motion, milliseconds; at most
    /// [`MAX_LEASE_MS`]. It also ends as soon as the holder's token
    /// ([`crate::keys::lease_token`]) goes away.
    pub ttl_ms: u64,
    /// The lease's secret: empty for a first acquisition, required for everything after it.
    #[serde(default, skip_serializing_if = "LeaseSecret::is_empty")]
    pub secret: LeaseSecret,
}

/// Longest lease without a renewal: one minute.
pub const MAX_LEASE_MS: u64 = 60_000;

/// Longest `holder` a lease request may name: it is echoed in every [`PlatformState`].
pub const MAX_HOLDER_BYTES: usize = 256;

message!(LeaseRequest, "LeaseRequest", rig, |self| {
    check_id("job", self.job)?;
    if self.ttl_ms == 0 || self.ttl_ms > MAX_LEASE_MS {
        return Err(ValidationError::CountOutOfRange { field: "ttl_ms", value: self.ttl_ms, max: MAX_LEASE_MS });
    }
    if self.holder.len() > MAX_HOLDER_BYTES {
        return Err(ValidationError::TooLong { field: "holder", len: self.holder.len(), max: MAX_HOLDER_BYTES });
    }
    self.secret.validate("secret", self.op != LeaseOp::Acquire)
});

/// A lease granted, renewed or released.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lease {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The job it is held for.
    pub job: u64,
    /// The platform's epoch: every motion under this lease carries it.
    pub epoch: u64,
    /// The platform's last executed motion: the job's motion ids continue after it.
    pub last_motion: u64,
    /// Milliseconds until it expires unless renewed (0 once released).
    pub expires_in_ms: u64,
    /// The lease's secret, answered to its acquirer only (empty once released): every motion,
    /// renewal and release under the lease carries it. Keep it out of logs.
    pub secret: LeaseSecret,
}

message!(Lease, "Lease", rig, |self| {
    check_id("job", self.job)?;
    self.secret.validate("secret", false)
});
