//! Every Zenoh key expression of acr, built and parsed here and nowhere else.
//! All keys live under `acr/v1/`; a rig id is `[a-z0-9_-]{1,64}` so it can never add a chunk,
//! a wildcard (`*`) or a verbatim marker (`$`) to a key.

use thiserror::Error;

/// Prefix of every key; the `v1` is the key layout version (see docs/protocol.md).
pub const ROOT: &str = "acr/v1";
pub const MAX_RIG_ID_LEN: usize = 64;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum KeyError {
    #[error("rig id {0:?} is not 1-64 characters of [a-z0-9_-]")]
    BadRigId(String),
    #[error("reference hash {0:?} is not 64 lowercase hex digits")]
    BadHash(String),
    #[error("role or agent id {0:?} is not 1-64 characters of [a-z0-9_-]")]
    BadId(String),
    #[error("{0:?} is not an acr key")]
    Unknown(String),
}

fn valid_id(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= MAX_RIG_ID_LEN
        && s.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

pub fn validate_rig_id(rig: &str) -> Result<(), KeyError> {
    if valid_id(rig) {
        Ok(())
    } else {
        Err(KeyError::BadRigId(rig.to_string()))
    }
}

pub fn validate_hash(hash: &str) -> Result<(), KeyError> {
    if hash.len() == 64 && hash.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
        Ok(())
    } else {
        Err(KeyError::BadHash(hash.to_string()))
    }
}

/// A parsed acr key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Key {
    CameraCapture { rig: String },
    CameraFrame { rig: String },
    PlatformMove { rig: String },
    PlatformState { rig: String },
    ControllerStatus { rig: String },
    ControllerJob { rig: String },
    SimTruth { rig: String },
    SimHand { rig: String },
    EstimatorReference { hash: String },
    EstimatorEstimate,
    Alive { role: String, id: String },
}

impl Key {
    /// The key expression string. Ids are validated when the `Key` is made by [`Key::parse`]
    /// or the constructor functions below.
    pub fn expr(&self) -> String {
        match self {
            Key::CameraCapture { rig } => format!("{ROOT}/rig/{rig}/camera/capture"),
            Key::CameraFrame { rig } => format!("{ROOT}/rig/{rig}/camera/frame"),
            Key::PlatformMove { rig } => format!("{ROOT}/rig/{rig}/platform/move"),
            Key::PlatformState { rig } => format!("{ROOT}/rig/{rig}/platform/state"),
            Key::ControllerStatus { rig } => format!("{ROOT}/rig/{rig}/controller/status"),
            Key::ControllerJob { rig } => format!("{ROOT}/rig/{rig}/controller/job"),
            Key::SimTruth { rig } => format!("{ROOT}/rig/{rig}/sim/truth"),
            Key::SimHand { rig } => format!("{ROOT}/rig/{rig}/sim/hand"),
            Key::EstimatorReference { hash } => format!("{ROOT}/estimator/reference/{hash}"),
            Key::EstimatorEstimate => format!("{ROOT}/estimator/estimate"),
            Key::Alive { role, id } => format!("{ROOT}/alive/{role}/{id}"),
        }
    }

    pub fn parse(expr: &str) -> Result<Key, KeyError> {
        let unknown = || KeyError::Unknown(expr.to_string());
        let rest = expr.strip_prefix(ROOT).and_then(|r| r.strip_prefix('/')).ok_or_else(unknown)?;
        let parts: Vec<&str> = rest.split('/').collect();
        let rig = |r: &str| validate_rig_id(r).map(|_| r.to_string());
        match parts.as_slice() {
            ["rig", r, "camera", "capture"] => Ok(Key::CameraCapture { rig: rig(r)? }),
            ["rig", r, "camera", "frame"] => Ok(Key::CameraFrame { rig: rig(r)? }),
            ["rig", r, "platform", "move"] => Ok(Key::PlatformMove { rig: rig(r)? }),
            ["rig", r, "platform", "state"] => Ok(Key::PlatformState { rig: rig(r)? }),
            ["rig", r, "controller", "status"] => Ok(Key::ControllerStatus { rig: rig(r)? }),
            ["rig", r, "controller", "job"] => Ok(Key::ControllerJob { rig: rig(r)? }),
            ["rig", r, "sim", "truth"] => Ok(Key::SimTruth { rig: rig(r)? }),
            ["rig", r, "sim", "hand"] => Ok(Key::SimHand { rig: rig(r)? }),
            ["estimator", "reference", h] => {
                validate_hash(h)?;
                Ok(Key::EstimatorReference { hash: h.to_string() })
            }
            ["estimator", "estimate"] => Ok(Key::EstimatorEstimate),
            ["alive", role, id] => Ok(alive(role, id)?),
            _ => Err(unknown()),
        }
    }
}

macro_rules! rig_key {
    ($($(#[$doc:meta])+ $fn:ident => $variant:ident),* $(,)?) => {$(
        $(#[$doc])+
        pub fn $fn(rig: &str) -> Result<Key, KeyError> {
            validate_rig_id(rig)?;
            Ok(Key::$variant { rig: rig.to_string() })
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
    /// Publisher, controller: [`crate::ControllerStatus`] per step.
    controller_status => ControllerStatus,
    /// Queryable, controller daemon: [`crate::JobRequest`] -> [`crate::JobResult`] when the job ends.
    controller_job => ControllerJob,
    /// Queryable, sim only: [`crate::TruthRequest`] -> [`crate::Truth`].
    sim_truth => SimTruth,
    /// Queryable, sim platform agent (`acr platform --driver sim`): [`crate::SimHandRequest`] ->
    /// [`crate::SimHand`], the true hand pose a sim camera renders from. Secret, like `sim/truth`.
    sim_hand => SimHand,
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

/// Liveliness token of an agent: `role` is `sim` (serves `sim/truth`), `camera`, `platform`,
/// `estimator`, `controller`.
pub fn alive(role: &str, id: &str) -> Result<Key, KeyError> {
    for s in [role, id] {
        if !valid_id(s) {
            return Err(KeyError::BadId(s.to_string()));
        }
    }
    Ok(Key::Alive { role: role.to_string(), id: id.to_string() })
}

/// Wildcard over the liveliness tokens of one role.
pub fn alive_role_pattern(role: &str) -> Result<String, KeyError> {
    if !valid_id(role) {
        return Err(KeyError::BadId(role.to_string()));
    }
    Ok(format!("{ROOT}/alive/{role}/*"))
}

/// Wildcard over every key of one rig (recorders, monitors).
pub fn rig_pattern(rig: &str) -> Result<String, KeyError> {
    validate_rig_id(rig)?;
    Ok(format!("{ROOT}/rig/{rig}/**"))
}

/// The agents that own a part of a rig's keys: `acr/v1/rig/{rig}/{part}/...`.
pub const RIG_PARTS: [&str; 4] = ["camera", "platform", "controller", "sim"];

/// `acr/v1/rig/{rig}/{part}/**`: one agent's share of a rig's keys (used by access control).
pub fn rig_part_pattern(rig: &str, part: &str) -> Result<String, KeyError> {
    validate_rig_id(rig)?;
    if !RIG_PARTS.contains(&part) {
        return Err(KeyError::Unknown(format!("{ROOT}/rig/{rig}/{part}")));
    }
    Ok(format!("{ROOT}/rig/{rig}/{part}/**"))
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
