//! What the estimator agent checks of a request before it queues it: the key it came on (no
//! wildcard), the payload's size (before decoding), the decoding itself, the image's pixels
//! against the estimator's budget, and a reference's hash against its key. Every refusal carries
//! the code that says what was wrong.

use acr_protocol::keys::Key;
use acr_protocol::{
    decode, DecodeError, EstimateError, EstimateErrorCode, EstimateRequest, Message, ReferenceRegistration,
    ValidationError,
};
use serde::{Deserialize, Serialize};
use zenoh::query::Query;

/// Bytes a request may carry beyond its pixels (the other fields).
const ENVELOPE_BYTES: usize = 64 * 1024;
/// Bytes per pixel of a frame: RGB8 and u16 depth.
const FRAME_BYTES_PER_PIXEL: usize = 5;

/// How much an estimator takes on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Budget {
    /// Most pixels in one image (frame or reference): a larger one is `frame_too_large`.
    pub max_pixels: u64,
    /// Most bytes of requests waiting in the queue: one more is `busy`.
    pub max_queued_bytes: usize,
}

impl Default for Budget {
    /// 4096 x 4096 pixels; room for eight 1280x720 RGB-D requests.
    fn default() -> Self {
        Budget { max_pixels: 4096 * 4096, max_queued_bytes: 8 * 1280 * 720 * FRAME_BYTES_PER_PIXEL + ENVELOPE_BYTES }
    }
}

impl Budget {
    fn max_request_bytes(&self) -> usize {
        usize::try_from(self.max_pixels).unwrap_or(usize::MAX).saturating_mul(FRAME_BYTES_PER_PIXEL) + ENVELOPE_BYTES
    }

    fn check_pixels(&self, width: u32, height: u32) -> Result<(), EstimateError> {
        let pixels = u64::from(width) * u64::from(height);
        if pixels > self.max_pixels {
            return Err(EstimateError::new(
                EstimateErrorCode::FrameTooLarge,
                format!("a {width}x{height} image is over this estimator's {} pixels", self.max_pixels),
            ));
        }
        Ok(())
    }
}

/// A registration as the estimator may queue it, with its payload's size.
pub fn registration(query: &Query, budget: &Budget) -> Result<(ReferenceRegistration, usize), EstimateError> {
    let hash = match Key::parse(query.key_expr().as_str()) {
        Ok(Key::EstimatorReference { hash }) => hash,
        _ => {
            let message = format!("{} is not a reference key of its own (a wildcard?)", query.key_expr());
            return Err(EstimateError::new(EstimateErrorCode::WrongKey, message));
        }
    };
    let (reg, size) = decoded::<ReferenceRegistration>(query, budget)?;
    budget.check_pixels(reg.image.width, reg.image.height)?;
    if reg.hash != hash {
        let message = format!("the registration for {} came on the key of {hash}", reg.hash);
        return Err(EstimateError::new(EstimateErrorCode::HashMismatch, message));
    }
    Ok((reg, size))
}

/// An estimate request as the estimator may queue it, with its payload's size.
pub fn estimate(query: &Query, key: &Key, budget: &Budget) -> Result<(EstimateRequest, usize), EstimateError> {
    if query.key_expr().as_str() != key.expr() {
        let message = format!("estimates are served on {} only, not through {}", key.expr(), query.key_expr());
        return Err(EstimateError::new(EstimateErrorCode::WrongKey, message));
    }
    let (req, size) = decoded::<EstimateRequest>(query, budget)?;
    budget.check_pixels(req.frame.rgb.width, req.frame.rgb.height)?;
    Ok((req, size))
}

fn decoded<M: Message>(query: &Query, budget: &Budget) -> Result<(M, usize), EstimateError> {
    let Some(payload) = query.payload() else {
        return Err(EstimateError::new(EstimateErrorCode::Malformed, format!("{} with no payload", M::NAME)));
    };
    let size = payload.len();
    if size > budget.max_request_bytes() {
        let message = format!("a {} of {size} bytes is over this estimator's budget", M::NAME);
        return Err(EstimateError::new(EstimateErrorCode::FrameTooLarge, message));
    }
    let msg = decode::<M>(&payload.to_bytes()).map_err(|e| refusal(M::NAME, &e))?;
    Ok((msg, size))
}

/// The code for a request that did not decode, by what the decoder found.
pub fn refusal(what: &str, e: &DecodeError) -> EstimateError {
    let code = match e {
        DecodeError::UnknownVersion { .. } => EstimateErrorCode::UnsupportedVersion,
        // serde names the variants it knows when a method is not one of them.
        DecodeError::Malformed { detail, .. } if detail.contains("unknown variant") && detail.contains("epnp") => {
            EstimateErrorCode::UnknownMethod
        }
        DecodeError::Empty
        | DecodeError::Truncated
        | DecodeError::TrailingBytes { .. }
        | DecodeError::Malformed { .. } => EstimateErrorCode::Malformed,
        DecodeError::Invalid { source, .. } => match source {
            ValidationError::BadIntrinsics { .. }
            | ValidationError::PrincipalPointOutside { .. }
            | ValidationError::BadDistortion { .. } => EstimateErrorCode::BadIntrinsics,
            ValidationError::HashMismatch { .. } => EstimateErrorCode::HashMismatch,
            _ => EstimateErrorCode::InvalidFrame,
        },
    };
    EstimateError::new(code, format!("{what}: {e}"))
}
