//! The errors of acr-jobs' public functions, one enum per kind of work, so that callers can tell
//! a missing reference from a refused motion; a job itself ([`crate::relocalize`]) fails with
//! `anyhow`, its reasons being many and only ever shown.

use std::path::PathBuf;

use acr_controller::IoError;
use acr_protocol::{AgentError, RigId};

/// A reference image and its intrinsics file ([`crate::read_reference`], [`crate::write_reference`]).
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// There is no reference image at `path`.
    #[error(
        "no reference image {}: take one where the camera is now with `acr capture --rig RIG --out {}`",
        path.display(),
        path.display()
    )]
    Missing {
        /// The reference image asked for.
        path: PathBuf,
    },
    /// The image did not read or write.
    #[error(transparent)]
    Png(#[from] acr_protocol::png::PngError),
    /// The reference's folder could not be made.
    #[error("creating {}", path.display())]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The intrinsics file could not be read or written.
    #[error("{} {}", if *writing { "writing" } else { "reading" }, path.display())]
    Sidecar {
        /// The intrinsics file.
        path: PathBuf,
        /// Whether it was being written (else read).
        writing: bool,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The intrinsics file holds no intrinsics, or they do not encode.
    #[error("intrinsics {}", path.display())]
    Intrinsics {
        /// The intrinsics file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

/// A hand motion given in people's units that is no motion ([`crate::hand_motion`]).
#[derive(Debug, thiserror::Error)]
pub enum HandMotionError {
    /// The rotation axis is zero or not finite.
    #[error("rotation axis must be a non-zero vector")]
    Axis,
    /// An angle or a translation is not a finite number.
    #[error("rotation and translation must be finite numbers")]
    NotFinite,
}

/// What a rig's agents refused or did not answer ([`crate::capture_frame`],
/// [`crate::platform_state`], [`crate::send_motion`]).
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The query went unanswered or did not reach the rig.
    #[error(transparent)]
    Query(#[from] acr_net::QueryError),
    /// The rig's camera answered with an error.
    #[error("camera of rig {rig}: {error}")]
    Camera {
        /// The rig.
        rig: RigId,
        /// Its camera's answer.
        error: AgentError,
    },
    /// The rig's platform answered with an error.
    #[error("platform of rig {rig}: {error}")]
    Platform {
        /// The rig.
        rig: RigId,
        /// Its platform's answer.
        error: AgentError,
    },
    /// The rig's lease was not granted (a job holds it: `rig_busy`), or not asked.
    #[error("platform of rig {rig}: {error}")]
    Lease {
        /// The rig.
        rig: RigId,
        /// Why.
        error: IoError,
    },
    /// The platform has executed the last motion id there is.
    #[error("platform of rig {rig}: motion ids are exhausted after {last}")]
    MotionIdsExhausted {
        /// The rig.
        rig: RigId,
        /// Its last motion id.
        last: u64,
    },
}

/// A job that could not be handed to a controller daemon ([`crate::daemon::hand_over`]):
/// nothing of it ran.
#[derive(Debug, thiserror::Error)]
pub enum HandOverError {
    /// No controller daemon is alive for the rig.
    #[error("no controller daemon is alive for rig {rig}: start one with `acr controller --rig {rig}`")]
    NoDaemon {
        /// The rig.
        rig: RigId,
    },
    /// The daemon's liveliness token could not be watched.
    #[error("watching the daemon's token {token}: {detail}")]
    Watch {
        /// The token's key expression.
        token: String,
        /// What Zenoh said.
        detail: String,
    },
}

/// A JSON file not written ([`crate::write_json`]).
#[derive(Debug, thiserror::Error)]
pub enum WriteJsonError {
    /// The value does not encode as JSON.
    #[error(transparent)]
    Encode(#[from] serde_json::Error),
    /// The file could not be written.
    #[error("writing {}: {error}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
}
