//! `rig/{rig}/sim/...`: what only the simulator knows (ground truth, the true hand pose).

use serde::{Deserialize, Serialize};

use super::message;
use crate::keys::RigId;
use crate::pose::Pose;
use crate::ValidationError;

/// Ask the simulator for ground truth. Only the sim serves this; controllers use it for reports,
/// never to steer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// Hash ([`crate::reference_hash`]) of a frame the sim served: the pose it was taken from is the
    /// reference pose the truth is relative to.
    pub reference: String,
}

message!(TruthRequest, "TruthRequest", rig, |self| { Ok(()) });

/// Ground truth from the simulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The true current camera pose in the reference camera frame.
    pub ref_from_cur: Pose,
    /// The hidden hand-eye transform: the camera's pose in the hand frame.
    pub hand_from_camera: Pose,
}

message!(Truth, "Truth", rig, |self| {
    self.ref_from_cur.validate()?;
    self.hand_from_camera.validate()
});

/// Ask a simulated platform where its hand truly is (sim only: the camera of a split sim rig
/// renders from it, as a real camera bolted to the hand would see from there).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimHandRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
}

message!(SimHandRequest, "SimHandRequest", rig, |self| { Ok(()) });

/// The simulated platform's true hand pose and the motion it follows, read together (no motion
/// can execute between the two). Secret like [`Truth`]: never used to steer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimHand {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// Id of the last executed motion (0 = none yet).
    pub last_motion: u64,
    /// True `home_from_hand`: the hand's pose in the platform's home frame, every executed
    /// motion with its execution error (the odometry in [`PlatformState`](crate::PlatformState) has no error).
    pub home_from_hand: Pose,
    /// What the platform's sim rig was built from (scene, home, seed, hand-eye, size, noise), as
    /// text: a split sim camera built otherwise refuses to serve. Absent: not said (a platform
    /// that is not acr's sim); at most [`MAX_RIG_ARGUMENTS`] bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig_arguments: Option<String>,
}

/// Longest [`SimHand::rig_arguments`], bytes.
pub const MAX_RIG_ARGUMENTS: usize = 1024;

message!(SimHand, "SimHand", rig, |self| {
    if let Some(text) = &self.rig_arguments {
        if text.len() > MAX_RIG_ARGUMENTS {
            return Err(ValidationError::OutOfRange { field: "rig_arguments (bytes)", value: text.len() as f64 });
        }
    }
    self.home_from_hand.validate()
});
