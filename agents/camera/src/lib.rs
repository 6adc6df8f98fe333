//! The camera agent: serves `camera/capture` for one rig and publishes every frame on
//! `camera/frame`. A capture asked for "after motion N" is taken only once the platform has
//! acknowledged motion N, so no estimate is ever made from a frame older than the last motion.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_protocol::net::{publish, reply, reply_err, request};
use acr_protocol::{keys, AgentError, CaptureRequest, DepthImage, Frame, Intrinsics, RgbImage, PROTOCOL_VERSION};
use thiserror::Error;
use tracing::{info, warn};

/// How long a capture waits for the platform's acknowledgement of the motion it must follow.
pub const FRESHNESS_WAIT: Duration = Duration::from_secs(5);
const FRESHNESS_POLL: Duration = Duration::from_millis(10);

/// One capture from a driver: intrinsics, RGB and (if asked and available) registered depth.
pub struct Capture {
    pub intrinsics: Intrinsics,
    pub rgb: RgbImage,
    pub depth: Option<DepthImage>,
}

/// An RGB-D camera (or the simulator's renderer).
pub trait CameraDriver: Send {
    fn capture(&mut self, with_depth: bool) -> Result<Capture, DriverError>;
}

#[derive(Debug, Error)]
#[error("camera driver: {0}")]
pub struct DriverError(pub String);

/// Numbers frames and stamps them with the motion they follow.
pub struct Camera<D> {
    rig: String,
    driver: D,
    seq: u64,
}

impl<D: CameraDriver> Camera<D> {
    pub fn new(rig: &str, driver: D) -> anyhow::Result<Self> {
        keys::validate_rig_id(rig)?;
        Ok(Camera { rig: rig.to_string(), driver, seq: 0 })
    }

    pub fn rig(&self) -> &str {
        &self.rig
    }

    /// Capture a frame taken after motion `after_motion` (the caller guarantees it has settled).
    pub fn capture(&mut self, after_motion: u64, with_depth: bool) -> Result<Frame, DriverError> {
        let c = self.driver.capture(with_depth)?;
        self.seq += 1;
        let frame = Frame {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            seq: self.seq,
            stamp_ns: acr_protocol::now_ns(),
            after_motion,
            intrinsics: c.intrinsics,
            rgb: c.rgb,
            depth: c.depth,
        };
        use acr_protocol::Message;
        frame.validate().map_err(|e| DriverError(format!("driver produced an invalid frame: {e}")))?;
        Ok(frame)
    }
}

/// Serve captures for one camera until the session closes. `last_motion` is the id of the last
/// motion the platform acknowledged (kept current by whoever watches the platform).
pub async fn serve<D: CameraDriver + 'static>(
    session: &zenoh::Session,
    camera: Arc<Mutex<Camera<D>>>,
    last_motion: Arc<AtomicU64>,
) -> anyhow::Result<()> {
    let rig = lock(&camera).rig.clone();
    let capture_key = keys::camera_capture(&rig)?;
    let frame_key = keys::camera_frame(&rig)?;
    let queryable = session.declare_queryable(capture_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    info!(rig = %rig, key = %capture_key.expr(), "camera serving");
    while let Ok(query) = queryable.recv_async().await {
        let req = match request::<CaptureRequest>(&query) {
            Ok(r) if r.rig == rig => r,
            Ok(r) => {
                reply_err(&query, &AgentError::new(format!("capture for rig {:?} sent to rig {rig:?}", r.rig))).await?;
                continue;
            }
            Err(e) => {
                warn!(rig = %rig, error = %e, "malformed capture request");
                reply_err(&query, &AgentError::new(format!("malformed CaptureRequest: {e}"))).await?;
                continue;
            }
        };
        let deadline = Instant::now() + FRESHNESS_WAIT;
        while last_motion.load(Ordering::SeqCst) < req.after_motion && Instant::now() < deadline {
            tokio::time::sleep(FRESHNESS_POLL).await;
        }
        let acked = last_motion.load(Ordering::SeqCst);
        if acked < req.after_motion {
            let msg = format!("motion {} not acknowledged by the platform (last is {acked})", req.after_motion);
            reply_err(&query, &AgentError::new(msg)).await?;
            continue;
        }
        let cam = camera.clone();
        match tokio::task::spawn_blocking(move || lock(&cam).capture(acked, req.with_depth)).await? {
            Ok(frame) => {
                reply(&query, &frame).await?;
                publish(session, &frame_key, &frame).await?;
            }
            Err(e) => reply_err(&query, &AgentError::new(e.to_string())).await?,
        }
    }
    Ok(())
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
