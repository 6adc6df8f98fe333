//! Every message that crosses Zenoh. Each carries `v` (the protocol version) as its first field
//! and is validated on decode ([`crate::codec::decode`]). Units on the wire: metres, radians,
//! nanoseconds; people-facing millimetres and degrees appear only in tools' output.

use serde::{Deserialize, Serialize};

use crate::camera::{DepthImage, Intrinsics, RgbImage};
use crate::keys::validate_rig_id;
use crate::pose::Pose;
use crate::{ValidationError, PROTOCOL_VERSION};

/// Implemented by every wire message: lets the codec check version and content after decoding.
pub trait Message: Serialize + for<'de> Deserialize<'de> {
    /// Name used in errors and docs.
    const NAME: &'static str;
    fn version(&self) -> u16;
    /// Content checks beyond what the types enforce.
    fn validate(&self) -> Result<(), ValidationError>;
}

macro_rules! message {
    ($t:ty, $name:literal, |$s:ident| $body:block) => {
        impl Message for $t {
            const NAME: &'static str = $name;
            fn version(&self) -> u16 {
                self.v
            }
            fn validate(&$s) -> Result<(), ValidationError> $body
        }
    };
}

fn check_rig(rig: &str) -> Result<(), ValidationError> {
    validate_rig_id(rig).map_err(|_| ValidationError::BadRigId { rig: rig.to_string() })
}

fn check_finite(field: &'static str, v: f64) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite { field })
    }
}

/// One RGB-D capture. Depth is registered to the RGB image (same size and intrinsics).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub v: u16,
    pub rig: String,
    /// Capture sequence number, per camera, from 1.
    pub seq: u64,
    /// Capture time, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Id of the last motion the platform had acknowledged when this frame was taken (0 = none).
    pub after_motion: u64,
    pub intrinsics: Intrinsics,
    pub rgb: RgbImage,
    /// Registered depth, or `None` for an RGB-only camera.
    pub depth: Option<DepthImage>,
}

message!(Frame, "Frame", |self| {
    check_rig(&self.rig)?;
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
    pub v: u16,
    pub rig: String,
    /// The camera must not answer with a frame older than this motion's acknowledgement.
    pub after_motion: u64,
    /// Whether depth is wanted (a reference capture needs RGB only).
    pub with_depth: bool,
}

message!(CaptureRequest, "CaptureRequest", |self| { check_rig(&self.rig) });

/// A hand (platform) motion. `hand_motion` is `before_from_after`: the pose of the hand after
/// the motion expressed in the hand frame before it, so `world_from_hand' = world_from_hand *
/// hand_motion`. Ids are unique per rig and never reused: the platform executes an id once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionCommand {
    pub v: u16,
    pub rig: String,
    /// Non-zero, increasing per rig; a repeated id is acknowledged without moving again.
    pub id: u64,
    pub hand_motion: Pose,
}

message!(MotionCommand, "MotionCommand", |self| {
    check_rig(&self.rig)?;
    if self.id == 0 {
        return Err(ValidationError::ZeroMotionId);
    }
    self.hand_motion.validate()
});

/// What became of a motion command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionOutcome {
    /// Moved and settled.
    Executed,
    /// This id had already been executed; nothing moved this time.
    AlreadyExecuted,
    /// Refused (see `refusal` and `reason`); nothing moved.
    Refused,
}

/// Which of its limits made a platform refuse a motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefusalCode {
    /// The id is below the last executed one and was never executed.
    StaleId,
    /// The rotation or translation of this one command is over the per-command limit.
    StepTooLarge,
    /// The commanded pose after it would leave the workspace (radius, angle or box around home).
    OutsideWorkspace,
    /// It came sooner after the previous executed motion than the rate limit allows; the same
    /// command may be sent again later.
    RateExceeded,
    /// The driver (the hardware) failed to execute it.
    Driver,
}

impl RefusalCode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StaleId => "stale_id",
            Self::StepTooLarge => "step_too_large",
            Self::OutsideWorkspace => "outside_workspace",
            Self::RateExceeded => "rate_exceeded",
            Self::Driver => "driver",
        }
    }
}

/// The platform's answer to a [`MotionCommand`], sent once the motion has settled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionResult {
    pub v: u16,
    pub rig: String,
    pub id: u64,
    pub outcome: MotionOutcome,
    /// Which limit refused the motion: present exactly when `outcome` is `Refused`.
    pub refusal: Option<RefusalCode>,
    /// Why a motion was refused, for people; empty otherwise.
    pub reason: String,
    pub state: PlatformState,
}

message!(MotionResult, "MotionResult", |self| {
    check_rig(&self.rig)?;
    if (self.outcome == MotionOutcome::Refused) != self.refusal.is_some() {
        return Err(ValidationError::RefusalMismatch);
    }
    self.state.validate()
});

/// The platform as it knows itself: its own odometry, never the camera's true pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlatformState {
    pub v: u16,
    pub rig: String,
    pub stamp_ns: u64,
    /// Id of the last executed motion (0 = none yet).
    pub last_motion: u64,
    /// Number of motions executed since the platform started.
    pub motions_executed: u64,
    /// `home_from_hand` as commanded: the composition of every executed hand motion.
    pub hand_pose: Pose,
}

message!(PlatformState, "PlatformState", |self| {
    check_rig(&self.rig)?;
    self.hand_pose.validate()
});

/// Register a reference image with an estimator. The key carries `hash`, which must equal
/// [`crate::reference_hash`] of `image` and `intrinsics`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRegistration {
    pub v: u16,
    pub hash: String,
    /// Intrinsics of the camera that took the reference (may differ from the current camera's).
    pub intrinsics: Intrinsics,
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
    pub v: u16,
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
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Epnp => "epnp",
            Method::FivePoint => "five-point",
            Method::Homography => "homography",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "epnp" => Ok(Method::Epnp),
            "five-point" => Ok(Method::FivePoint),
            "homography" => Ok(Method::Homography),
            _ => Err(format!("unknown method {s:?} (epnp, five-point, homography)")),
        }
    }
}

/// Ask for the pose of `frame` relative to a registered reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateRequest {
    pub v: u16,
    /// Reference hash, as registered.
    pub reference: String,
    pub method: Method,
    pub frame: Frame,
}

message!(EstimateRequest, "EstimateRequest", |self| { self.frame.validate() });

/// Milliseconds spent per stage of one estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    pub detect_ms: f64,
    pub match_ms: f64,
    pub solve_ms: f64,
    pub refine_ms: f64,
    pub total_ms: f64,
}

/// A successful relative-pose estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub v: u16,
    pub reference: String,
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
    pub matches: u32,
    pub inliers: u32,
    pub inlier_ratio: f64,
    /// RMS reprojection error of the inliers in the reference image, pixels.
    pub reprojection_rms_px: f64,
    /// Average feature displacement: mean pixel distance between matched inlier keypoints of
    /// the current and the reference image.
    pub afd_px: f64,
    pub timings: StageTimings,
}

message!(Estimate, "Estimate", |self| {
    self.ref_from_cur.validate()?;
    check_finite("inlier_ratio", self.inlier_ratio)?;
    check_finite("reprojection_rms_px", self.reprojection_rms_px)?;
    check_finite("afd_px", self.afd_px)?;
    let t = &self.timings;
    for v in [t.detect_ms, t.match_ms, t.solve_ms, t.refine_ms, t.total_ms] {
        check_finite("timings", v)?;
    }
    Ok(())
});

/// Why an estimate could not be made. Never accompanied by a pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimateErrorCode {
    TooFewFeatures,
    TooFewMatches,
    TooFewInliers,
    NoDepth,
    Degenerate,
    UnknownReference,
    InvalidFrame,
    MissingIntrinsics,
    Busy,
    Internal,
}

impl EstimateErrorCode {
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
            Self::Busy => "busy",
            Self::Internal => "internal",
        }
    }
}

/// A typed estimation failure, sent as the query's error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateError {
    pub v: u16,
    pub code: EstimateErrorCode,
    pub message: String,
    /// For the counting failures: how many were needed and how many were found.
    pub required: Option<u32>,
    pub found: Option<u32>,
}

message!(EstimateError, "EstimateError", |self| { Ok(()) });

impl EstimateError {
    pub fn new(code: EstimateErrorCode, message: impl Into<String>) -> Self {
        EstimateError { v: PROTOCOL_VERSION, code, message: message.into(), required: None, found: None }
    }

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

/// Where a relocalization job stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Starting,
    WaitingForEstimator,
    Capturing,
    Estimating,
    Moving,
    Converged,
    Failed,
}

/// Published by the controller after every step of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerStatus {
    pub v: u16,
    pub rig: String,
    pub stamp_ns: u64,
    pub strategy: String,
    pub state: JobState,
    /// Iterations completed (estimates that led to a motion or to the stop).
    pub iteration: u32,
    pub afd_px: Option<f64>,
    /// Last estimate's `ref_from_cur`.
    pub estimate: Option<Pose>,
    /// Current bounds: rotation angle (radians) and translation length (metres).
    pub rotation_bound_rad: Option<f64>,
    pub translation_bound_m: Option<f64>,
    /// Last hand motion sent (`before_from_after`).
    pub motion: Option<Pose>,
    /// Human-readable detail: why it stopped, what it waits for.
    pub message: String,
}

message!(ControllerStatus, "ControllerStatus", |self| {
    check_rig(&self.rig)?;
    for p in self.estimate.iter().chain(&self.motion) {
        p.validate()?;
    }
    for v in [self.afd_px, self.rotation_bound_rad, self.translation_bound_m].into_iter().flatten() {
        check_finite("controller status", v)?;
    }
    Ok(())
});

/// Ask the simulator for ground truth. Only the sim serves this; controllers use it for reports,
/// never to steer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthRequest {
    pub v: u16,
    pub rig: String,
    /// Hash ([`crate::reference_hash`]) of a frame the sim served: the pose it was taken from is the
    /// reference pose the truth is relative to.
    pub reference: String,
}

message!(TruthRequest, "TruthRequest", |self| { check_rig(&self.rig) });

/// Ground truth from the simulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub v: u16,
    pub rig: String,
    /// The true current camera pose in the reference camera frame.
    pub ref_from_cur: Pose,
    /// The hidden hand-eye transform: the camera's pose in the hand frame.
    pub hand_from_camera: Pose,
}

message!(Truth, "Truth", |self| {
    check_rig(&self.rig)?;
    self.ref_from_cur.validate()?;
    self.hand_from_camera.validate()
});

/// Ask a simulated platform where its hand truly is (sim only: the camera of a split sim rig
/// renders from it, as a real camera bolted to the hand would see from there).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimHandRequest {
    pub v: u16,
    pub rig: String,
}

message!(SimHandRequest, "SimHandRequest", |self| { check_rig(&self.rig) });

/// The simulated platform's true hand pose and the motion it follows, read together (no motion
/// can execute between the two). Secret like [`Truth`]: never used to steer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimHand {
    pub v: u16,
    pub rig: String,
    /// Id of the last executed motion (0 = none yet).
    pub last_motion: u64,
    /// True `home_from_hand`: the hand's pose in the platform's home frame, every executed
    /// motion with its execution error (the odometry in [`PlatformState`] has no error).
    pub home_from_hand: Pose,
}

message!(SimHand, "SimHand", |self| {
    check_rig(&self.rig)?;
    self.home_from_hand.validate()
});

/// A camera, platform or sim request that could not be served (bad request, stale motion id,
/// unknown reference pose, driver failure). Sent as the query's error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentError {
    pub v: u16,
    pub message: String,
}

message!(AgentError, "AgentError", |self| { Ok(()) });

impl AgentError {
    pub fn new(message: impl Into<String>) -> Self {
        AgentError { v: PROTOCOL_VERSION, message: message.into() }
    }
}

impl std::fmt::Display for AgentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for AgentError {}

/// Ask a platform for its current [`PlatformState`] (answered on `platform/state`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateRequest {
    pub v: u16,
    pub rig: String,
}

message!(StateRequest, "StateRequest", |self| { check_rig(&self.rig) });

/// Ask a controller daemon to relocalize its rig toward a reference image. Answered when the job
/// ends (minutes): query with a long timeout and watch `controller/status` meanwhile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRequest {
    pub v: u16,
    pub rig: String,
    pub reference_intrinsics: Intrinsics,
    pub reference: RgbImage,
    /// `acr-d`, `acr-b`, `acr-h` or `acr-dx`.
    pub strategy: String,
    pub afd_threshold_px: f64,
    pub max_iterations: u32,
}

message!(JobRequest, "JobRequest", |self| {
    check_rig(&self.rig)?;
    self.reference_intrinsics.validate()?;
    self.reference.validate()?;
    if (self.reference.width, self.reference.height)
        != (self.reference_intrinsics.width, self.reference_intrinsics.height)
    {
        return Err(ValidationError::SizeMismatch { what: "reference image vs intrinsics" });
    }
    check_finite("afd_threshold_px", self.afd_threshold_px)
});

/// How a controller daemon's job ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub v: u16,
    pub rig: String,
    pub converged: bool,
    /// Why the job stopped, for people.
    pub stop_reason: String,
    pub iterations: u32,
    pub final_afd_px: Option<f64>,
    /// True final error, for simulated rigs.
    pub final_error_mm: Option<f64>,
    pub final_error_deg: Option<f64>,
    /// The controller's full report (per-iteration history) as JSON text, the same document
    /// `acr relocalize --json` writes.
    pub report_json: String,
}

message!(JobResult, "JobResult", |self| {
    check_rig(&self.rig)?;
    for v in [self.final_afd_px, self.final_error_mm, self.final_error_deg].into_iter().flatten() {
        check_finite("job result", v)?;
    }
    Ok(())
});
