//! Every Zenoh key expression of acr, built and parsed here and nowhere else.
//! All keys live under `acr/v1/`. Ids ([`RigId`], [`AgentId`]) are `[a-z0-9_-]{1,64}`, checked
//! once when they are made, so an id can never add a chunk, a wildcard (`*`) or a verbatim
//! marker (`$`) to a key and the key builders below cannot fail.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Prefix of every key; the `v1` is the key layout version (see docs/protocol.md).
pub const ROOT: &str = "acr/v1";
/// Longest rig or agent id, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// A key, id or hash that cannot be part of an acr key.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum KeyError {
    /// Not a valid [`RigId`].
    #[error("rig id {0:?} is not 1-64 characters of [a-z0-9_-]")]
    BadRigId(String),
    /// Not a valid [`AgentId`].
    #[error("agent id {0:?} is not 1-64 characters of [a-z0-9_-]")]
    BadAgentId(String),
    /// Not a reference hash.
    #[error("reference hash {0:?} is not 64 lowercase hex digits")]
    BadHash(String),
    /// A well-formed key expression that is not one of acr's.
    #[error("{0:?} is not an acr key")]
    Unknown(String),
}

fn valid_id(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= MAX_ID_LEN
        && s.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident, $error:ident) => {
        $(#[$doc])*
        #[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// The id, if `s` is 1-64 characters of `[a-z0-9_-]`.
            pub fn new(s: impl Into<String>) -> Result<Self, KeyError> {
                let s = s.into();
                if valid_id(&s) { Ok($name(s)) } else { Err(KeyError::$error(s)) }
            }

            /// An id from a literal in the code. Panics if the literal is not a valid id, which is
            /// a bug in the program, never a condition of its input.
            pub fn from_static(s: &'static str) -> Self {
                match Self::new(s) {
                    Ok(id) => id,
                    Err(e) => panic!("{e}"),
                }
            }

            /// The id as text.
            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl TryFrom<String> for $name {
            type Error = KeyError;
            fn try_from(s: String) -> Result<Self, KeyError> {
                Self::new(s)
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> String {
                id.0
            }
        }

        impl FromStr for $name {
            type Err = KeyError;
            fn from_str(s: &str) -> Result<Self, KeyError> {
                Self::new(s)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl PartialEq<str> for $name {
            fn eq(&self, other: &str) -> bool {
                self.0 == other
            }
        }

        impl PartialEq<&str> for $name {
            fn eq(&self, other: &&str) -> bool {
                self.0 == *other
            }
        }
    };
}

id_type! {
    /// The id of a rig (a camera on a platform): the `{rig}` chunk of every rig key.
    RigId, BadRigId
}

id_type! {
    /// The id an agent announces in its liveliness token: its rig's id for the agents of a rig,
    /// a name of its own for an estimator.
    AgentId, BadAgentId
}

impl From<&RigId> for AgentId {
    fn from(rig: &RigId) -> AgentId {
        AgentId(rig.0.clone())
    }
}

/// Check that `hash` is 64 lowercase hex digits (a [`crate::reference_hash`]).
pub fn validate_hash(hash: &str) -> Result<(), KeyError> {
    if hash.len() == 64 && hash.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
        Ok(())
    } else {
        Err(KeyError::BadHash(hash.to_string()))
    }
}

/// What an agent is, in its liveliness token `acr/v1/alive/{role}/{id}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AgentRole {
    /// Serves `sim/truth` (and, for `acr sim`, the camera and the platform too).
    Sim,
    /// Serves `camera/capture`.
    Camera,
    /// Serves `platform/move` and `platform/state`.
    Platform,
    /// Serves the estimator keys.
    Estimator,
    /// Runs a rig's jobs (`acr relocalize` while a job runs, or the `acr controller` daemon).
    Controller,
}

impl AgentRole {
    /// Every role, in the order tools list them.
    pub const ALL: [AgentRole; 5] =
        [AgentRole::Sim, AgentRole::Camera, AgentRole::Platform, AgentRole::Estimator, AgentRole::Controller];

    /// The role's chunk in liveliness keys.
    pub fn as_str(self) -> &'static str {
        match self {
            AgentRole::Sim => "sim",
            AgentRole::Camera => "camera",
            AgentRole::Platform => "platform",
            AgentRole::Estimator => "estimator",
            AgentRole::Controller => "controller",
        }
    }

    fn parse(s: &str) -> Option<AgentRole> {
        AgentRole::ALL.into_iter().find(|r| r.as_str() == s)
    }
}

impl fmt::Display for AgentRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A parsed acr key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Key {
    /// See [`camera_capture`].
    CameraCapture {
        /// The rig.
        rig: RigId,
    },
    /// See [`camera_frame`].
    CameraFrame {
        /// The rig.
        rig: RigId,
    },
    /// See [`platform_move`].
    PlatformMove {
        /// The rig.
        rig: RigId,
    },
    /// See [`platform_state`].
    PlatformState {
        /// The rig.
        rig: RigId,
    },
    /// See [`controller_status`].
    ControllerStatus {
        /// The rig.
        rig: RigId,
    },
    /// See [`controller_job`].
    ControllerJob {
        /// The rig.
        rig: RigId,
    },
    /// See [`platform_lease`].
    PlatformLease {
        /// The rig.
        rig: RigId,
    },
    /// See [`lease_token`].
    LeaseToken {
        /// The rig.
        rig: RigId,
        /// The job holding the lease.
        job: u64,
    },
    /// See [`sim_truth`].
    SimTruth {
        /// The rig.
        rig: RigId,
    },
    /// See [`sim_hand`].
    SimHand {
        /// The rig.
        rig: RigId,
    },
    /// See [`estimator_reference`].
    EstimatorReference {
        /// The reference's content hash.
        hash: String,
    },
    /// See [`estimator_estimate`].
    EstimatorEstimate,
    /// See [`estimator_status`].
    EstimatorStatus,
    /// See [`alive`].
    Alive {
        /// What the agent is.
        role: AgentRole,
        /// Its id.
        id: AgentId,
    },
}

impl Key {
    /// The key expression string.
    pub fn expr(&self) -> String {
        match self {
            Key::CameraCapture { rig } => format!("{ROOT}/rig/{rig}/camera/capture"),
            Key::CameraFrame { rig } => format!("{ROOT}/rig/{rig}/camera/frame"),
            Key::PlatformMove { rig } => format!("{ROOT}/rig/{rig}/platform/move"),
            Key::PlatformState { rig } => format!("{ROOT}/rig/{rig}/platform/state"),
            Key::ControllerStatus { rig } => format!("{ROOT}/rig/{rig}/controller/status"),
            Key::ControllerJob { rig } => format!("{ROOT}/rig/{rig}/controller/job"),
            Key::PlatformLease { rig } => format!("{ROOT}/rig/{rig}/platform/lease"),
            Key::LeaseToken { rig, job } => format!("{ROOT}/rig/{rig}/controller/lease/{job}"),
            Key::SimTruth { rig } => format!("{ROOT}/rig/{rig}/sim/truth"),
            Key::SimHand { rig } => format!("{ROOT}/rig/{rig}/sim/hand"),
            Key::EstimatorReference { hash } => format!("{ROOT}/estimator/reference/{hash}"),
            Key::EstimatorEstimate => format!("{ROOT}/estimator/estimate"),
            Key::EstimatorStatus => format!("{ROOT}/estimator/status"),
            Key::Alive { role, id } => format!("{ROOT}/alive/{role}/{id}"),
        }
    }

    /// The key an expression names, if it is one of acr's.
    pub fn parse(expr: &str) -> Result<Key, KeyError> {
        let unknown = || KeyError::Unknown(expr.to_string());
        let rest = expr.strip_prefix(ROOT).and_then(|r| r.strip_prefix('/')).ok_or_else(unknown)?;
        let parts: Vec<&str> = rest.split('/').collect();
        let rig = |r: &str| RigId::new(r);
        match parts.as_slice() {
            ["rig", r, "camera", "capture"] => Ok(Key::CameraCapture { rig: rig(r)? }),
            ["rig", r, "camera", "frame"] => Ok(Key::CameraFrame { rig: rig(r)? }),
            ["rig", r, "platform", "move"] => Ok(Key::PlatformMove { rig: rig(r)? }),
            ["rig", r, "platform", "state"] => Ok(Key::PlatformState { rig: rig(r)? }),
            ["rig", r, "controller", "status"] => Ok(Key::ControllerStatus { rig: rig(r)? }),
            ["rig", r, "controller", "job"] => Ok(Key::ControllerJob { rig: rig(r)? }),
            ["rig", r, "platform", "lease"] => Ok(Key::PlatformLease { rig: rig(r)? }),
            ["rig", r, "controller", "lease", job] => {
                let job = job.parse::<u64>().ok().filter(|j| (1..=crate::MAX_ID).contains(j)).ok_or_else(unknown)?;
                Ok(Key::LeaseToken { rig: rig(r)?, job })
            }
            ["rig", r, "sim", "truth"] => Ok(Key::SimTruth { rig: rig(r)? }),
            ["rig", r, "sim", "hand"] => Ok(Key::SimHand { rig: rig(r)? }),
            ["estimator", "reference", h] => estimator_reference(h),
            ["estimator", "estimate"] => Ok(Key::EstimatorEstimate),
            ["estimator", "status"] => Ok(Key::EstimatorStatus),
            ["alive", role, id] => Ok(alive(AgentRole::parse(role).ok_or_else(unknown)?, &AgentId::new(*id)?)),
            _ => Err(unknown()),
        }
    }

    /// The rig a rig key belongs to.
    pub fn rig(&self) -> Option<&RigId> {
        match self {
            Key::CameraCapture { rig }
            | Key::CameraFrame { rig }
            | Key::PlatformMove { rig }
            | Key::PlatformState { rig }
            | Key::ControllerStatus { rig }
            | Key::ControllerJob { rig }
            | Key::PlatformLease { rig }
            | Key::LeaseToken { rig, .. }
            | Key::SimTruth { rig }
            | Key::SimHand { rig } => Some(rig),
            Key::EstimatorReference { .. } | Key::EstimatorEstimate | Key::EstimatorStatus | Key::Alive { .. } => None,
        }
    }
}

macro_rules! rig_key {
    ($($(#[$doc:meta])+ $fn:ident => $variant:ident),* $(,)?) => {$(
        $(#[$doc])+
        pub fn $fn(rig: &RigId) -> Key {
            Key::$variant { rig: rig.clone() }
        }
    )*};
}

rig_key! {
    /// Queryable, camera agent or sim: [`crate::CaptureRequest`] -> [`crate::Frame`].
    camera_capture => CameraCapture,
    /// Publisher, camera agent or sim: every [`crate::Frame`] captured.
    camera_frame => CameraFrame,
    /// Queryable, platform agent or sim: [`crate::MotionCommand`] -> [`crate::MotionResult`].
    platform_move => PlatformMove,
    /// Publisher, platform agent or sim: [`crate::PlatformState`] after every motion; also a
    /// queryable answering [`crate::StateRequest`] with the current state.
    platform_state => PlatformState,
    /// Publisher, controller: [`crate::ControllerStatus`] per step; also a queryable, while a job
    /// runs, answering [`crate::StateRequest`] with the latest status.
    controller_status => ControllerStatus,
    /// Queryable, controller daemon: [`crate::JobRequest`] -> [`crate::JobResult`] when the job ends.
    controller_job => ControllerJob,
    /// Queryable, platform agent or sim: [`crate::LeaseRequest`] -> [`crate::Lease`] (who may move
    /// the rig; docs/safety.md).
    platform_lease => PlatformLease,
    /// Queryable, sim only: [`crate::TruthRequest`] -> [`crate::Truth`].
    sim_truth => SimTruth,
    /// Queryable, sim platform agent (`acr platform --driver sim`): [`crate::SimHandRequest`] ->
    /// [`crate::SimHand`], the true hand pose a sim camera renders from. Secret, like `sim/truth`.
    sim_hand => SimHand,
}

/// Liveliness token of a lease's holder, declared for as long as it holds the lease of `rig` for
/// `job`: the platform ends the lease as soon as the token goes away.
pub fn lease_token(rig: &RigId, job: u64) -> Key {
    Key::LeaseToken { rig: rig.clone(), job }
}

/// Wildcard over the lease tokens of one rig (what its platform watches).
pub fn lease_token_pattern(rig: &RigId) -> String {
    format!("{ROOT}/rig/{rig}/controller/lease/*")
}

/// Queryable, estimator: [`crate::ReferenceRegistration`] -> [`crate::ReferenceRegistered`].
pub fn estimator_reference(hash: &str) -> Result<Key, KeyError> {
    validate_hash(hash)?;
    Ok(Key::EstimatorReference { hash: hash.to_string() })
}

/// Queryable, estimator(s): [`crate::EstimateRequest`] -> [`crate::Estimate`] or, as an error
/// reply, [`crate::EstimateError`].
pub fn estimator_estimate() -> Key {
    Key::EstimatorEstimate
}

/// Queryable, every estimator: [`crate::EstimatorStatusRequest`] -> [`crate::EstimatorStatus`].
pub fn estimator_status() -> Key {
    Key::EstimatorStatus
}

/// Liveliness token of an agent.
pub fn alive(role: AgentRole, id: &AgentId) -> Key {
    Key::Alive { role, id: id.clone() }
}

/// Wildcard over the liveliness tokens of one role.
pub fn alive_role_pattern(role: AgentRole) -> String {
    format!("{ROOT}/alive/{role}/*")
}

/// Wildcard over every key of one rig (recorders, monitors).
pub fn rig_pattern(rig: &RigId) -> String {
    format!("{ROOT}/rig/{rig}/**")
}

/// The parts of a rig's keys, each owned by one agent: `acr/v1/rig/{rig}/{part}/...`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigPart {
    /// `camera/...`: the camera agent.
    Camera,
    /// `platform/...`: the platform agent.
    Platform,
    /// `controller/...`: the controller.
    Controller,
    /// `sim/...`: the simulator.
    Sim,
}

impl RigPart {
    /// The part's chunk in rig keys.
    pub fn as_str(self) -> &'static str {
        match self {
            RigPart::Camera => "camera",
            RigPart::Platform => "platform",
            RigPart::Controller => "controller",
            RigPart::Sim => "sim",
        }
    }
}

/// `acr/v1/rig/{rig}/{part}/**`: one agent's share of a rig's keys (used by access control).
pub fn rig_part_pattern(rig: &RigId, part: RigPart) -> String {
    format!("{ROOT}/rig/{rig}/{}/**", part.as_str())
}

/// `acr/v1/estimator/**`: every estimator key.
pub fn estimator_pattern() -> String {
    format!("{ROOT}/estimator/**")
}

/// `acr/v1/alive/**`: every liveliness token.
pub fn alive_pattern() -> String {
    format!("{ROOT}/alive/**")
}

/// `acr/v1/**`: every acr key.
pub fn all_pattern() -> String {
    format!("{ROOT}/**")
}
