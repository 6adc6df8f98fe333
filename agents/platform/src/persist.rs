//! A platform's state file (`acr platform --state-file`, for drivers of real hardware): the last
//! executed motion id, the recent executed commands and the odometry, kept across restarts so a
//! replayed old command stays refused and the workspace stays centred where the operator homed
//! the platform. Written atomically after every executed motion.

use std::path::Path;

use acr_protocol::{Pose, RigId};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One executed command as remembered: enough to tell a repeat from a conflict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Executed {
    /// The motion id.
    pub id: u64,
    /// The job that sent it.
    pub job: u64,
    /// The motion, `before_from_after` in the hand frame.
    pub hand_motion: Pose,
}

/// What the state file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Saved {
    /// The rig whose state it is: another rig's file is refused.
    pub rig: RigId,
    /// The last id that reached the driver (executed or spent).
    pub last_motion: u64,
    /// `home_from_hand` as commanded.
    pub odometry: Pose,
    /// The most recent executed commands, oldest first.
    pub executed: Vec<Executed>,
}

/// A state file that cannot be used: the platform does not start on it.
#[derive(Debug, Error)]
pub enum StateFileError {
    /// The file could not be read.
    #[error("platform state file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why not.
        source: std::io::Error,
    },
    /// The file is not a state file.
    #[error("platform state file {path} is corrupt: {detail}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong with it.
        detail: String,
    },
    /// The file is another rig's.
    #[error("platform state file {path} belongs to rig {found}, not {expected}")]
    OtherRig {
        /// The file.
        path: String,
        /// The rig it names.
        found: RigId,
        /// The rig of this platform.
        expected: RigId,
    },
}

/// The saved state at `path` for `rig`, or `None` when there is no file yet.
pub fn load(path: &Path, rig: &RigId) -> Result<Option<Saved>, StateFileError> {
    let name = path.display().to_string();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(StateFileError::Io { path: name, source }),
    };
    let saved: Saved = serde_json::from_slice(&bytes)
        .map_err(|e| StateFileError::Corrupt { path: name.clone(), detail: e.to_string() })?;
    if &saved.rig != rig {
        return Err(StateFileError::OtherRig { path: name, found: saved.rig, expected: rig.clone() });
    }
    let poses = std::iter::once(&saved.odometry).chain(saved.executed.iter().map(|e| &e.hand_motion));
    if let Some(e) = poses.filter_map(|p| p.validate().err()).next() {
        return Err(StateFileError::Corrupt { path: name, detail: e.to_string() });
    }
    Ok(Some(saved))
}

/// Write `saved` to `path` atomically.
pub fn save(path: &Path, saved: &Saved) -> std::io::Result<()> {
    let mut text = serde_json::to_vec_pretty(saved).map_err(std::io::Error::other)?;
    text.push(b'\n');
    acr_protocol::files::write_atomic(path, &text)
}
