//! `estimator/...`: reference registration and relative-pose estimates.

use serde::{Deserialize, Serialize};

use super::{check_finite, message};
use crate::camera::{Intrinsics, RgbImage};
use crate::pose::Pose;
use crate::{Frame, ValidationError, PROTOCOL_VERSION};

/// Register a reference image with an estimator. The key carries `hash`, which must equal
/// [`crate::reference_hash`] of `image` and `intrinsics`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRegistration {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The reference's content hash ([`crate::reference_hash`]).
    pub hash: String,
    /// Intrinsics of the camera that took the reference (may differ from the current camera's).
    pub intrinsics: Intrinsics,
    /// The reference image.
    pub image: RgbImage,
}

message!(ReferenceRegistration, "ReferenceRegistration", |self| {
    self.intrinsics.validate()?;
    self.image.validate()?;
    if (self.image.width, self.image.height) != (self.intrinsics.width, self.intrinsics.height) {
        return Err(ValidationError::SizeMismatch { what: "reference image vs intrinsics" });
    }
    let expected = crate::reference_hash(&self.intrinsics, &self.image);
    if self.hash != expected {
        return Err(ValidationError::HashMismatch { claimed: self.hash.clone(), expected });
    }
    Ok(())
});

/// The estimator's answer to a registration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRegistered {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// The reference's content hash ([`crate::reference_hash`]).
    pub hash: String,
    /// Keypoints with descriptors found in the reference.
    pub features: u32,
}

message!(ReferenceRegistered, "ReferenceRegistered", |self| { Ok(()) });

/// Relative-pose method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// ACR-D: 3D current points from depth, 2D reference points; metric translation.
    Epnp,
    /// ACR-B: essential matrix; translation is a unit direction only.
    FivePoint,
    /// ACR-H: homography, decomposed with scale from the median depth.
    Homography,
}

impl Method {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Epnp => "epnp",
            Method::FivePoint => "five-point",
            Method::Homography => "homography",
        }
    }
}

/// A method name that is none of [`Method`]'s.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
#[error("unknown method {0:?} (epnp, five-point, homography)")]
pub struct UnknownMethod(
    /// The name given.
    pub String,
);

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, UnknownMethod> {
        match s {
            "epnp" => Ok(Method::Epnp),
            "five-point" => Ok(Method::FivePoint),
            "homography" => Ok(Method::Homography),
            _ => Err(UnknownMethod(s.to_string())),
        }
    }
}

/// Ask for the pose of `frame` relative to a registered reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// Reference hash, as registered.
    pub reference: String,
    /// The method used or asked for.
    pub method: Method,
    /// The current frame.
    pub frame: Frame,
    /// Where the requester expects the frame to be, if it has a guess. A hint only: the estimator
    /// may use it to find correspondences faster (guided matching) but never returns it, and
    /// answers from the full pipeline whenever the guided result fails its checks. Absent in
    /// requests of older peers.
    #[serde(default)]
    pub prediction: Option<Prediction>,
}

message!(EstimateRequest, "EstimateRequest", |self| {
    self.frame.validate()?;
    if let Some(p) = &self.prediction {
        p.ref_from_cur.validate()?;
    }
    Ok(())
});

/// A predicted pose of a frame: typically the last estimate composed with the motion executed
/// since, through the controller's best guess of the hand-eye transform.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// The reference the pose is relative to; an estimator refuses a prediction whose reference
    /// is not the request's ([`EstimateErrorCode::PredictionMismatch`]).
    pub reference: String,
    /// Predicted `ref_from_cur` of the frame (as [`Estimate::ref_from_cur`]), metric.
    pub ref_from_cur: Pose,
}

/// The estimator settings an estimate was produced with (`acr estimator --profile`; `auto` tries
/// `default`, then `low-texture`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorProfile {
    /// SIFT, every keypoint up to 4000: the most accurate.
    Default,
    /// Many ORB keypoints with a low threshold and a looser ratio test, tight RANSAC thresholds:
    /// dull, blurred or strongly compressed images.
    LowTexture,
    /// 1000 ORB keypoints: a tenth of the time, less accurate.
    Fast,
}

impl EstimatorProfile {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::LowTexture => "low-texture",
            Self::Fast => "fast",
        }
    }
}

/// How the correspondences behind an estimate were found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatePath {
    /// Keypoints detected over the whole frame and matched against the reference's descriptors.
    Full,
    /// The reference's keypoints tracked into the frame from where the request's prediction puts
    /// them.
    Guided,
}

impl EstimatePath {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Full => "full",
            Self::Guided => "guided",
        }
    }
}

/// An attempt of one request that gave no pose, before the attempt that did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailedAttempt {
    /// The settings it ran with.
    pub profile: EstimatorProfile,
    /// The path it took.
    pub path: EstimatePath,
    /// Why it gave no pose.
    pub code: EstimateErrorCode,
    /// Why, for people.
    pub message: String,
}

/// Milliseconds spent per stage of one estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    /// Feature detection and description on the frame.
    pub detect_ms: f64,
    /// Matching against the reference.
    pub match_ms: f64,
    /// The robust solve (RANSAC).
    pub solve_ms: f64,
    /// Refinement on the inliers.
    pub refine_ms: f64,
    /// The whole estimate.
    pub total_ms: f64,
    /// Guided matching: predicting where the reference's keypoints are and tracking them (0 on
    /// the full path; absent from older estimators).
    #[serde(default)]
    pub track_ms: f64,
}

/// A successful relative-pose estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// Hash of the reference it is relative to.
    pub reference: String,
    /// The method used or asked for.
    pub method: Method,
    /// `seq` of the frame this estimate was computed from.
    pub frame_seq: u64,
    /// `after_motion` of that frame: the controller sends no motion from an older estimate.
    pub after_motion: u64,
    /// Maps current-camera coordinates into the reference camera (the current camera's pose in
    /// the reference frame). For `five-point` the translation is a unit direction.
    pub ref_from_cur: Pose,
    /// Whether `ref_from_cur.translation` is metric (false for `five-point`).
    pub metric: bool,
    /// Matches against the reference.
    pub matches: u32,
    /// Matches consistent with the pose.
    pub inliers: u32,
    /// `inliers / matches`.
    pub inlier_ratio: f64,
    /// RMS reprojection error of the inliers in the reference image, pixels.
    pub reprojection_rms_px: f64,
    /// Average feature displacement: mean pixel distance between matched inlier keypoints of
    /// the current and the reference image.
    pub afd_px: f64,
    /// Where the time went, summed over every attempt of the request.
    pub timings: StageTimings,
    /// The settings that produced the pose (absent from older estimators).
    #[serde(default)]
    pub profile: Option<EstimatorProfile>,
    /// The path that produced the pose (absent from older estimators).
    #[serde(default)]
    pub path: Option<EstimatePath>,
    /// Attempts of this request that gave no pose before this one, in order: a guided attempt
    /// whose result failed its checks, a profile that found too little (empty when the first
    /// attempt produced the pose).
    #[serde(default)]
    pub failed_attempts: Vec<FailedAttempt>,
}

message!(Estimate, "Estimate", |self| {
    self.ref_from_cur.validate()?;
    check_finite("inlier_ratio", self.inlier_ratio)?;
    check_finite("reprojection_rms_px", self.reprojection_rms_px)?;
    check_finite("afd_px", self.afd_px)?;
    let t = &self.timings;
    for v in [t.detect_ms, t.match_ms, t.solve_ms, t.refine_ms, t.total_ms, t.track_ms] {
        check_finite("timings", v)?;
    }
    Ok(())
});

/// Why an estimate could not be made. Never accompanied by a pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimateErrorCode {
    /// The frame or reference has too few features.
    TooFewFeatures,
    /// Too few features match the reference.
    TooFewMatches,
    /// Too few matches agree on one pose.
    TooFewInliers,
    /// The method needs depth and the frame has none (or too little where it matters).
    NoDepth,
    /// The correspondences fit no pose, or several.
    Degenerate,
    /// The estimator does not know the reference (register it again).
    UnknownReference,
    /// The request decoded, but its frame or image is invalid (sizes, lengths, non-finite numbers).
    InvalidFrame,
    /// The intrinsics are missing or unusable for this method.
    MissingIntrinsics,
    /// The intrinsics are invalid: non-finite or non-positive focal lengths, a principal point
    /// that does not fit the image, a distortion of an unknown length.
    BadIntrinsics,
    /// The request is in a protocol version this estimator does not speak.
    UnsupportedVersion,
    /// The payload is not a request of the expected type (not CBOR, a field missing or mistyped).
    Malformed,
    /// The request names a method this estimator does not know.
    UnknownMethod,
    /// A reference whose hash is not that of its content, or not the one in its key.
    HashMismatch,
    /// The frame or reference has more pixels than this estimator accepts (`--max-pixels`).
    FrameTooLarge,
    /// The query came through a wildcard or on a key this estimator does not serve as such.
    WrongKey,
    /// The estimator's queue is full; ask again later.
    Busy,
    /// The estimator failed on its own account.
    Internal,
    /// The request's prediction is relative to another reference than the request's.
    PredictionMismatch,
}

impl EstimateErrorCode {
    /// The name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::TooFewFeatures => "too_few_features",
            Self::TooFewMatches => "too_few_matches",
            Self::TooFewInliers => "too_few_inliers",
            Self::NoDepth => "no_depth",
            Self::Degenerate => "degenerate",
            Self::UnknownReference => "unknown_reference",
            Self::InvalidFrame => "invalid_frame",
            Self::MissingIntrinsics => "missing_intrinsics",
            Self::BadIntrinsics => "bad_intrinsics",
            Self::UnsupportedVersion => "unsupported_version",
            Self::Malformed => "malformed",
            Self::UnknownMethod => "unknown_method",
            Self::HashMismatch => "hash_mismatch",
            Self::FrameTooLarge => "frame_too_large",
            Self::WrongKey => "wrong_key",
            Self::Busy => "busy",
            Self::Internal => "internal",
            Self::PredictionMismatch => "prediction_mismatch",
        }
    }
}

/// A typed estimation failure, sent as the query's error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateError {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// What went wrong, for programs.
    pub code: EstimateErrorCode,
    /// What went wrong, for people.
    pub message: String,
    /// For the counting failures: how many were needed and how many were found.
    pub required: Option<u32>,
    /// How many were found.
    pub found: Option<u32>,
}

message!(EstimateError, "EstimateError", |self| { Ok(()) });

impl EstimateError {
    /// An error with this code and message.
    pub fn new(code: EstimateErrorCode, message: impl Into<String>) -> Self {
        EstimateError { v: PROTOCOL_VERSION, code, message: message.into(), required: None, found: None }
    }

    /// A counting failure: `found` of `what`, `required` needed.
    pub fn counted(code: EstimateErrorCode, required: usize, found: usize, what: &str) -> Self {
        EstimateError {
            v: PROTOCOL_VERSION,
            code,
            message: format!("{what}: found {found}, need at least {required}"),
            required: Some(required as u32),
            found: Some(found as u32),
        }
    }
}

impl std::fmt::Display for EstimateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.code.as_str(), self.message)
    }
}

impl std::error::Error for EstimateError {}

/// Ask every estimator how it is doing (`acr status`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorStatusRequest {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
}

message!(EstimatorStatusRequest, "EstimatorStatusRequest", |self| { Ok(()) });

/// One estimator's load, as it answers an [`EstimatorStatusRequest`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorStatus {
    /// Protocol version ([`crate::PROTOCOL_VERSION`]).
    pub v: u16,
    /// Its liveliness id.
    pub id: crate::AgentId,
    /// Worker threads.
    pub workers: u32,
    /// Requests that may wait beyond those being worked on.
    pub queue_capacity: u32,
    /// Requests waiting now.
    pub queued: u32,
    /// Requests being worked on now.
    pub working: u32,
    /// References in its cache.
    pub references: u32,
    /// Requests answered since it started (estimates and registrations, failures included).
    pub answered: u64,
}

message!(EstimatorStatus, "EstimatorStatus", |self| { Ok(()) });
