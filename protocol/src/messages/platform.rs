//! `rig/{rig}/platform/...`: motion commands, their results and the platform's state.

use serde::{Deserialize, Serialize};

use super::message;
use crate::keys::RigId;
use crate::pose::Pose;
use crate::ValidationError;

/// A hand (platform) motion. `hand_motion` is `before_from_after`: the pose of the hand after
/// the motion expressed in the hand frame before it, so `world_from_hand' = world_from_hand *
/// hand_motion`. Ids are unique per rig and never reused: the platform executes an id once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionCommand {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// Non-zero, increasing per rig; a repeated id is acknowledged without moving again.
    pub id: u64,
    /// The motion, `before_from_after` in the hand frame.
    pub hand_motion: Pose,
}

message!(MotionCommand, "MotionCommand", |self| {
    if self.id == 0 {
        return Err(ValidationError::ZeroMotionId);
    }
    self.hand_motion.validate()
});

/// What became of a motion command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionOutcome {
    /// Moved and settled.
    Executed,
    /// This id had already been executed; nothing moved this time.
    AlreadyExecuted,
    /// Refused (see `refusal` and `reason`); nothing moved.
    Refused,
    /// The driver cannot say whether the hand moved (a driver process died or hung mid-move;
    /// see `reason`). The id is spent: the platform never executes it, and a job ends here.
    Unknown,
}

/// Which of its limits made a platform refuse a motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefusalCode {
    /// The id is below the last executed one and was never executed.
    StaleId,
    /// The rotation or translation of this one command is over the per-command limit.
    StepTooLarge,
    /// The commanded pose after it would leave the workspace (radius, angle or box around home).
    OutsideWorkspace,
    /// It came sooner after the previous executed motion than the rate limit allows; the same
    /// command may be sent again later.
    RateExceeded,
    /// The driver (the hardware) failed to execute it.
    Driver,
}

impl RefusalCode {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StaleId => "stale_id",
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
    /// What became of it.
    pub outcome: MotionOutcome,
    /// Which limit refused the motion: present exactly when `outcome` is `Refused`.
    pub refusal: Option<RefusalCode>,
    /// Why a motion was refused, for people; empty otherwise.
    pub reason: String,
    /// The platform's state after it.
    pub state: PlatformState,
    /// How far the hand ended from the goal, when the driver measures it (ROS 2 arms: the goal
    /// against the hand pose TF reports once the motion settled); absent otherwise.
    #[serde(default)]
    pub execution_error: Option<ExecutionError>,
}

message!(MotionResult, "MotionResult", |self| {
    if (self.outcome == MotionOutcome::Refused) != self.refusal.is_some() {
        return Err(ValidationError::RefusalMismatch);
    }
    if let Some(e) = &self.execution_error {
        super::check_finite("execution_error.translation_m", e.translation_m)?;
        super::check_finite("execution_error.rotation_rad", e.rotation_rad)?;
    }
    self.state.validate()
});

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
    /// Id of the last executed motion (0 = none yet).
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
}

message!(PlatformState, "PlatformState", |self| { self.hand_pose.validate() });

/// Ask a platform for its current [`PlatformState`] (answered on `platform/state`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
}

message!(StateRequest, "StateRequest", |self| { Ok(()) });
