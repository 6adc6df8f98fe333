//! Input checks that turn bad frames, intrinsics and OpenCV failures into typed
//! [`EstimateError`]s, so nothing from outside reaches the numeric code unchecked.

use acr_protocol::{EstimateError, EstimateErrorCode, Frame, Intrinsics, Message, ValidationError};

/// Intrinsics problems are reported as `MissingIntrinsics`: the camera model is unusable.
pub(crate) fn check_intrinsics(intrinsics: &Intrinsics) -> Result<(), EstimateError> {
    intrinsics
        .validate()
        .map_err(|e| EstimateError::new(EstimateErrorCode::MissingIntrinsics, format!("intrinsics: {e}")))
}

/// Validates a frame: intrinsics errors become `MissingIntrinsics`, anything else `InvalidFrame`.
pub(crate) fn check_frame(frame: &Frame) -> Result<(), EstimateError> {
    check_intrinsics(&frame.intrinsics)?;
    frame.validate().map_err(|e| {
        let code = match e {
            ValidationError::BadIntrinsics { .. } | ValidationError::BadDistortion { .. } => {
                EstimateErrorCode::MissingIntrinsics
            }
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
