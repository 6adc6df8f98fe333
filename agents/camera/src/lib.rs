//! The camera agent: serves `camera/capture` for one rig and publishes every frame on
//! `camera/frame` while anyone subscribes to it. A capture asked for "after motion N" is taken
//! only once the platform has acknowledged motion N, so no estimate is ever made from a frame
//! older than the last motion.
//! Where acknowledgements come from is a [`MotionAcks`]: the platform in the same process, the
//! platform's `platform/state` over the network, or none at all.

pub mod replay;

use acr_protocol::sync::lock;
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_net::{accept, query, reply, reply_err, Feed, MAX_SMALL_REQUEST_BYTES};
use acr_protocol::{
    keys, AgentError, AgentErrorCode, CaptureRequest, DepthImage, Frame, Intrinsics, PlatformState, RgbImage, RigId,
    StateRequest, PROTOCOL_VERSION,
};
use thiserror::Error;
use tracing::{info, warn, Instrument};

/// How long a capture waits for the platform's acknowledgement of the motion it must follow.
pub const FRESHNESS_WAIT: Duration = Duration::from_secs(5);
const FRESHNESS_POLL: Duration = Duration::from_millis(10);

/// One capture from a driver: intrinsics, RGB and (if asked and available) registered depth.
pub struct Capture {
    /// The camera's intrinsics for these images.
    pub intrinsics: Intrinsics,
    /// The colour image.
    pub rgb: RgbImage,
    /// The depth image registered to it, if asked for and available.
    pub depth: Option<DepthImage>,
    /// When the images were taken (ns since the epoch), if the driver knows; else the frame is
    /// stamped with the time of the capture call.
    pub stamp_ns: Option<u64>,
}

/// The acknowledgement a capture must follow: motion `motion` (0 = none), acknowledged at
/// `at_ns` (ns since the epoch, platform clock) when known.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Acknowledged {
    /// The motion id (0 = none).
    pub motion: u64,
    /// When it was acknowledged, ns since the epoch (platform clock), if known.
    pub at_ns: Option<u64>,
}

/// An RGB-D camera (or the simulator's renderer).
pub trait CameraDriver: Send {
    /// Images taken after `after` (a live camera waits for them: the platform has settled when
    /// this is called, but frames already in flight were exposed before).
    fn capture(&mut self, after: &Acknowledged, with_depth: bool) -> Result<Capture, CameraDriverError>;
}

/// A capture the camera driver could not make (nothing moves on the camera's side: the request is
/// answered with [`CameraDriverError::code`]).
#[derive(Debug, Error)]
pub enum CameraDriverError {
    /// The camera (or the renderer) failed.
    #[error("camera driver: {0}")]
    Failed(String),
    /// A replay driver has served every frame it had.
    #[error("camera driver: {0}")]
    Exhausted(String),
}

impl CameraDriverError {
    /// The code a requester is told.
    pub fn code(&self) -> AgentErrorCode {
        match self {
            CameraDriverError::Failed(_) => AgentErrorCode::Driver,
            CameraDriverError::Exhausted(_) => AgentErrorCode::Exhausted,
        }
    }
}

/// The acknowledged motions could not be learnt (the platform is unreachable or refused to say).
#[derive(Debug, Error)]
#[error("acknowledged motions: {0}")]
pub struct AckError(pub String);

/// Where the camera learns the id of the last motion the platform acknowledged.
pub trait MotionAcks: Send + Sync + 'static {
    /// The last acknowledged motion id (0 = none), taking at most `timeout` to find out.
    fn last_motion(&self, timeout: Duration) -> impl Future<Output = Result<u64, AckError>> + Send;

    /// The last acknowledged motion and, if the source says, when it was acknowledged.
    fn last_ack(&self, timeout: Duration) -> impl Future<Output = Result<Acknowledged, AckError>> + Send {
        async move { Ok(Acknowledged { motion: self.last_motion(timeout).await?, at_ns: None }) }
    }

    /// Whether the answer can still grow. A camera without a platform never sees a motion, so a
    /// capture after one is refused at once instead of after [`FRESHNESS_WAIT`].
    fn can_advance(&self) -> bool {
        true
    }
}

/// In-process: the platform of the same process stores each executed id here (`acr sim`).
impl MotionAcks for Arc<AtomicU64> {
    async fn last_motion(&self, _timeout: Duration) -> Result<u64, AckError> {
        Ok(self.load(Ordering::SeqCst))
    }
}

/// No platform at all (a replayed recording on its own): no motion is ever acknowledged, frames
/// are stamped `after_motion` 0 and a capture after any motion is refused.
pub struct NoPlatform;

impl MotionAcks for NoPlatform {
    async fn last_motion(&self, _timeout: Duration) -> Result<u64, AckError> {
        Ok(0)
    }

    fn can_advance(&self) -> bool {
        false
    }
}

/// Over the network: the platform agent's `platform/state` queryable (its `last_motion`).
pub struct PlatformStateAcks {
    session: zenoh::Session,
    key: keys::Key,
    request: StateRequest,
}

impl PlatformStateAcks {
    /// Ask `rig`'s platform over `session`.
    pub fn new(session: zenoh::Session, rig: &RigId) -> Self {
        let key = keys::platform_state(rig);
        PlatformStateAcks { session, key, request: StateRequest { v: PROTOCOL_VERSION, rig: rig.clone() } }
    }
}

impl PlatformStateAcks {
    async fn state(&self, timeout: Duration) -> Result<PlatformState, AckError> {
        match query::<_, PlatformState, AgentError>(&self.session, &self.key, &self.request, timeout).await {
            Ok(Ok(state)) => Ok(state),
            Ok(Err(e)) => Err(AckError(format!("the platform refused a state request: {e}"))),
            Err(e) => Err(AckError(e.to_string())),
        }
    }
}

impl MotionAcks for PlatformStateAcks {
    async fn last_motion(&self, timeout: Duration) -> Result<u64, AckError> {
        Ok(self.state(timeout).await?.last_motion)
    }

    async fn last_ack(&self, timeout: Duration) -> Result<Acknowledged, AckError> {
        let state = self.state(timeout).await?;
        Ok(Acknowledged { motion: state.last_motion, at_ns: state.acknowledged_ns })
    }
}

/// Numbers frames and stamps them with the motion they follow.
pub struct Camera<D> {
    rig: RigId,
    driver: D,
    seq: u64,
}

impl<D: CameraDriver> Camera<D> {
    /// `rig`'s camera behind `driver`; its first frame is number 1.
    pub fn new(rig: &RigId, driver: D) -> Self {
        Camera { rig: rig.clone(), driver, seq: 0 }
    }

    /// The rig it is the camera of.
    pub fn rig(&self) -> &RigId {
        &self.rig
    }

    /// Capture a frame taken after acknowledgement `after` (the caller guarantees it happened).
    pub fn capture(&mut self, after: &Acknowledged, with_depth: bool) -> Result<Frame, CameraDriverError> {
        let c = self.driver.capture(after, with_depth)?;
        self.seq += 1;
        let frame = Frame {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            seq: self.seq,
            stamp_ns: c.stamp_ns.unwrap_or_else(acr_protocol::now_ns),
            after_motion: after.motion,
            intrinsics: c.intrinsics,
            rgb: c.rgb,
            depth: c.depth,
        };
        use acr_protocol::Message;
        frame.validate().map_err(|e| CameraDriverError::Failed(format!("driver produced an invalid frame: {e}")))?;
        Ok(frame)
    }
}

/// Serve captures for one camera until the session closes, learning acknowledged motions from
/// `acks`. Each capture waits for its motion on its own, so a request after a motion that never
/// comes holds up nobody else; the driver captures one frame at a time, and the acknowledgement a
/// frame is stamped with is the last one `acks` gave before the driver captured it. Everything it
/// logs is in a `camera` span naming the rig.
pub async fn serve<D: CameraDriver + 'static, A: MotionAcks>(
    session: &zenoh::Session,
    camera: Arc<Mutex<Camera<D>>>,
    acks: A,
) -> anyhow::Result<()> {
    let rig = lock(&camera).rig.clone();
    let span = tracing::error_span!("camera", rig = %rig);
    serve_rig(session, camera, acks, &rig).instrument(span).await
}

async fn serve_rig<D: CameraDriver + 'static, A: MotionAcks>(
    session: &zenoh::Session,
    camera: Arc<Mutex<Camera<D>>>,
    acks: A,
    rig: &RigId,
) -> anyhow::Result<()> {
    let capture_key = keys::camera_capture(rig);
    // Frames go to monitors and recorders only while one subscribes.
    let frames = Arc::new(Feed::declare(session, &keys::camera_frame(rig)).await?);
    let queryable = session.declare_queryable(capture_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let acks = Arc::new(acks);
    let mut captures = tokio::task::JoinSet::new();
    info!(key = %capture_key.expr(), "camera serving");
    loop {
        let query = tokio::select! {
            q = queryable.recv_async() => match q { Ok(q) => q, Err(_) => break },
            // Reap finished captures so the set stays small.
            Some(_) = captures.join_next(), if !captures.is_empty() => continue,
        };
        let (camera, acks, frames, key) = (camera.clone(), acks.clone(), frames.clone(), capture_key.clone());
        let capture = async move { serve_capture(query, &key, camera, acks.as_ref(), &frames).await };
        captures.spawn(capture.in_current_span());
    }
    Ok(())
}

/// Why a capture is refused: its code and words.
type Refusal = (AgentErrorCode, String);

async fn serve_capture<D: CameraDriver + 'static, A: MotionAcks>(
    query: zenoh::query::Query,
    key: &keys::Key,
    camera: Arc<Mutex<Camera<D>>>,
    acks: &A,
    frames: &Feed,
) {
    let req = match accept::<CaptureRequest>(&query, key, MAX_SMALL_REQUEST_BYTES) {
        Ok(r) => r,
        Err(e) => {
            warn!(key = %query.key_expr(), code = e.code.as_str(), error = %e.message, "capture request refused");
            return answer_err(&query, &e).await;
        }
    };
    let acked = match acknowledged(acks, req.after_motion).await {
        Ok(acked) => acked,
        Err((code, msg)) => return answer_err(&query, &AgentError::new(code, msg)).await,
    };
    let span = tracing::Span::current();
    let captured =
        tokio::task::spawn_blocking(move || span.in_scope(|| lock(&camera).capture(&acked, req.with_depth))).await;
    match captured {
        Ok(Ok(frame)) => {
            if let Err(e) = reply(&query, &frame).await {
                warn!(error = %e, "frame not sent");
            }
            match frames.publish(&frame).await {
                Ok(sent) => tracing::debug!(seq = frame.seq, sent, "frame publication"),
                Err(e) => warn!(error = %e, "frame not published"),
            }
        }
        Ok(Err(e)) => answer_err(&query, &AgentError::new(e.code(), e.to_string())).await,
        Err(e) => {
            answer_err(&query, &AgentError::new(AgentErrorCode::Driver, format!("camera driver panicked: {e}"))).await
        }
    }
}

async fn answer_err(query: &zenoh::query::Query, e: &AgentError) {
    if let Err(e) = reply_err(query, e).await {
        warn!(error = %e, "error reply not sent");
    }
}

/// The last acknowledgement once its motion is at least `wanted`, waiting up to
/// [`FRESHNESS_WAIT`]; else why not. When the source does not say when a motion was
/// acknowledged, the time it was learnt stands in (later than the truth: a settle time counted
/// from it is never too short).
async fn acknowledged<A: MotionAcks>(acks: &A, wanted: u64) -> Result<Acknowledged, Refusal> {
    let deadline = Instant::now() + FRESHNESS_WAIT;
    let mut said = false;
    loop {
        // A query is always given at least one poll interval, so the last one can still answer.
        let left = deadline.saturating_duration_since(Instant::now()).max(FRESHNESS_POLL);
        let ack = acks
            .last_ack(left)
            .await
            .map_err(|e| (AgentErrorCode::NotAcknowledged, format!("motion {wanted} not confirmed: {e}")))?;
        let acked = ack.motion;
        if acked >= wanted {
            let at_ns = ack.at_ns.or_else(|| (acked > 0).then(acr_protocol::now_ns));
            return Ok(Acknowledged { motion: acked, at_ns });
        }
        if !acks.can_advance() {
            return Err((
                AgentErrorCode::NoPlatform,
                format!("motion {wanted} cannot be acknowledged: this camera has no platform (frames follow motion {acked})"),
            ));
        }
        if Instant::now() >= deadline {
            return Err((
                AgentErrorCode::NotAcknowledged,
                format!("motion {wanted} not acknowledged by the platform (last is {acked})"),
            ));
        }
        if !said {
            tracing::debug!(wanted, acked, "capture waits for its motion");
            said = true;
        }
        tokio::time::sleep(FRESHNESS_POLL).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Unreachable;

    impl MotionAcks for Unreachable {
        async fn last_motion(&self, _timeout: Duration) -> Result<u64, AckError> {
            Err(AckError("no agent answered".into()))
        }
    }

    #[tokio::test]
    async fn a_capture_waits_for_nothing_once_its_motion_is_acknowledged() {
        let acks = Arc::new(AtomicU64::new(3));
        let before = acr_protocol::now_ns();
        let got = acknowledged(&acks, 2).await.unwrap();
        assert_eq!(got.motion, 3, "stamped with the latest acknowledgement");
        assert!(got.at_ns.unwrap() >= before, "an unknown acknowledgement time is the time it was learnt");
        assert_eq!(acknowledged(&acks, 3).await.unwrap().motion, 3);
    }

    #[tokio::test]
    async fn without_a_platform_only_motion_zero_is_served() {
        assert_eq!(acknowledged(&NoPlatform, 0).await, Ok(Acknowledged { motion: 0, at_ns: None }));
        let (code, err) = acknowledged(&NoPlatform, 1).await.unwrap_err();
        assert_eq!(code, AgentErrorCode::NoPlatform);
        assert!(err.contains("no platform"), "{err}");
    }

    #[tokio::test]
    async fn an_unreachable_platform_is_an_error_not_a_stale_frame() {
        let (code, err) = acknowledged(&Unreachable, 0).await.unwrap_err();
        assert_eq!(code, AgentErrorCode::NotAcknowledged);
        assert!(err.contains("not confirmed") && err.contains("no agent answered"), "{err}");
    }
}
