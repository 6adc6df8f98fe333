//! `rig/{rig}/camera/...`: captures and the frames they answer with.

use serde::{Deserialize, Serialize};

use super::message;
use crate::camera::{DepthImage, Intrinsics, RgbImage};
use crate::keys::RigId;
use crate::ValidationError;

/// One RGB-D capture. Depth is registered to the RGB image (same size and intrinsics).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// Capture sequence number, per camera, from 1.
    pub seq: u64,
    /// Capture time, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Id of the last motion the platform had acknowledged when this frame was taken (0 = none).
    pub after_motion: u64,
    /// Intrinsics of the camera, for `rgb` and `depth` alike.
    pub intrinsics: Intrinsics,
    /// The colour image.
    pub rgb: RgbImage,
    /// Registered depth, or `None` for an RGB-only camera.
    pub depth: Option<DepthImage>,
}

message!(Frame, "Frame", rig, |self| {
    self.intrinsics.validate()?;
    self.rgb.validate()?;
    let (w, h) = (self.intrinsics.width, self.intrinsics.height);
    if (self.rgb.width, self.rgb.height) != (w, h) {
        return Err(ValidationError::SizeMismatch { what: "rgb vs intrinsics" });
    }
    if let Some(d) = &self.depth {
        d.validate()?;
        if (d.width, d.height) != (w, h) {
            return Err(ValidationError::SizeMismatch { what: "depth vs intrinsics" });
        }
    }
    Ok(())
});

/// Ask a camera for a frame taken after motion `after_motion` has been acknowledged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptureRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The rig this message is about; it must be the rig of the key it travels on.
    pub rig: RigId,
    /// The camera must not answer with a frame older than this motion's acknowledgement.
    pub after_motion: u64,
    /// Whether depth is wanted (a reference capture needs RGB only).
    pub with_depth: bool,
}

message!(CaptureRequest, "CaptureRequest", rig, |self| { Ok(()) });
