//! Input checks that turn bad frames, intrinsics and OpenCV failures into typed
//! [`EstimateError`]s, so nothing from outside reaches the numeric code unchecked.

use acr_protocol::{EstimateError, EstimateErrorCode, Frame, Intrinsics, Message, ValidationError};

/// Intrinsics that are not there (focal lengths both zero: what an uncalibrated ROS camera
/// publishes) are `MissingIntrinsics`; intrinsics that are there but unusable (non-finite or
/// negative numbers, a principal point outside the image's middle, a distortion of another
/// length) are `BadIntrinsics`, the code the decoder gives them too.
pub(crate) fn check_intrinsics(intrinsics: &Intrinsics) -> Result<(), EstimateError> {
    if intrinsics.fx == 0.0 && intrinsics.fy == 0.0 {
        return Err(EstimateError::new(
            EstimateErrorCode::MissingIntrinsics,
            "intrinsics: none (focal lengths are zero; calibrate the camera or pass --intrinsics)",
        ));
    }
    intrinsics.validate().map_err(|e| EstimateError::new(EstimateErrorCode::BadIntrinsics, format!("intrinsics: {e}")))
}

/// Validates a frame: intrinsics errors as [`check_intrinsics`] says, anything else `InvalidFrame`.
pub(crate) fn check_frame(frame: &Frame) -> Result<(), EstimateError> {
    check_intrinsics(&frame.intrinsics)?;
    frame.validate().map_err(|e| {
        let code = match e {
            ValidationError::BadIntrinsics { .. }
            | ValidationError::BadDistortion { .. }
            | ValidationError::PrincipalPointOutside { .. } => EstimateErrorCode::BadIntrinsics,
            _ => EstimateErrorCode::InvalidFrame,
        };
        EstimateError::new(code, format!("frame: {e}"))
    })
}

/// Maps an OpenCV error in `stage` to `Internal` (detection, matching: our inputs were valid).
pub(crate) fn internal(stage: &'static str) -> impl Fn(opencv::Error) -> EstimateError {
    move |e| EstimateError::new(EstimateErrorCode::Internal, format!("{stage}: {e}"))
}

/// Maps an OpenCV error in a geometric solver to `Degenerate` (it rejected the configuration).
pub(crate) fn degenerate(stage: &'static str) -> impl Fn(opencv::Error) -> EstimateError {
    move |e| EstimateError::new(EstimateErrorCode::Degenerate, format!("{stage}: {e}"))
}
