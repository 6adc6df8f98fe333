//! What [`crate::Message::validate`] refuses in a message that decoded.

use thiserror::Error;

use crate::camera::MAX_IMAGE_SIDE;

/// Content checks made on every decoded message.
#[derive(Debug, Error, PartialEq)]
pub enum ValidationError {
    /// An image side is zero or too large.
    #[error("image size {width}x{height} is zero or over {max} pixels a side", max = MAX_IMAGE_SIDE)]
    BadSize {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// A pixel buffer's length does not match its size.
    #[error("{field} holds {actual} bytes, expected {expected} (width * height * bytes per pixel)")]
    BadImageLength {
        /// Which buffer.
        field: &'static str,
        /// Bytes its size calls for.
        expected: usize,
        /// Bytes it holds.
        actual: usize,
    },
    /// An intrinsic parameter is not finite, or a focal length not positive.
    #[error("intrinsic {field} = {value} must be finite (and positive for focal lengths)")]
    BadIntrinsics {
        /// Which parameter.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A principal point far from the image's centre: intrinsics of another image size.
    #[error(
        "principal point ({cx}, {cy}) is outside the middle half of a {width}x{height} image: intrinsics of another image size?"
    )]
    PrincipalPointOutside {
        /// Principal point x, pixels.
        cx: f64,
        /// Principal point y, pixels.
        cy: f64,
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
    },
    /// The distortion has a number of coefficients OpenCV does not know.
    #[error("distortion has {len} coefficients; expected 0, 4, 5 or 8")]
    BadDistortion {
        /// Coefficients given.
        len: usize,
    },
    /// A depth scale that is not finite and positive.
    #[error("depth scale {scale} must be finite and positive (units per metre)")]
    BadDepthScale {
        /// The scale given.
        scale: f64,
    },
    /// Two images or an image and its intrinsics disagree in size.
    #[error("image sizes disagree: {what}")]
    SizeMismatch {
        /// Which two.
        what: &'static str,
    },
    /// A number that must be finite is not.
    #[error("non-finite number in {field}")]
    NonFinite {
        /// Where.
        field: &'static str,
    },
    /// A rotation quaternion that is not of unit length.
    #[error("quaternion norm {norm} is not 1")]
    NonUnitQuaternion {
        /// Its norm.
        norm: f64,
    },
    /// Motion id 0, which means "no motion".
    #[error("motion id 0 is reserved for 'no motion'")]
    ZeroMotionId,
    /// An id of 0 (where it means nothing) or above 2^53 - 1 ([`crate::messages::platform::MAX_ID`]).
    #[error("{field} {id} is out of range (1 to 2^53 - 1)")]
    IdOutOfRange {
        /// Which id.
        field: &'static str,
        /// Its value.
        id: u64,
    },
    /// A number outside the range its field allows.
    #[error("{field} = {value} is out of range")]
    OutOfRange {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A whole number outside the range its field allows.
    #[error("{field} = {value} is out of range (1..={max})")]
    CountOutOfRange {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: u64,
        /// The largest value allowed.
        max: u64,
    },
    /// A text longer than its field allows.
    #[error("{field} is {len} bytes long, over the {max} allowed")]
    TooLong {
        /// Which field.
        field: &'static str,
        /// Its length in bytes.
        len: usize,
        /// The most allowed.
        max: usize,
    },
    /// A lease secret that is not 32 lowercase hex digits (or is missing where it is required).
    #[error("{field} is not a lease secret (32 lowercase hex digits)")]
    BadSecret {
        /// Which field.
        field: &'static str,
    },
    /// A refused motion result without a refusal code, or a code on another outcome.
    #[error("a motion result carries a refusal code if and only if its outcome is refused")]
    RefusalMismatch,
    /// A reference whose hash is not that of its content.
    #[error("reference hash {claimed:?} does not match the content ({expected})")]
    HashMismatch {
        /// The hash the message claims.
        claimed: String,
        /// The hash of its content.
        expected: String,
    },
}
