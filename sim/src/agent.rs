//! The sim agent: plays camera and platform of one or more simulated rigs over Zenoh
//! (`camera/capture`, `camera/frame`, `platform/move`, `platform/state`) and serves
//! `sim/truth`, the only key that reveals the hidden hand-eye transform or the true pose.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use acr_camera::{Camera, CameraDriver, Capture};
use acr_platform::{Platform, PlatformDriver, PlatformLimits};
use acr_protocol::net::{reply, reply_err, request};
use acr_protocol::{keys, reference_hash, AgentError, Pose, Truth, TruthRequest, PROTOCOL_VERSION};
use nalgebra::Isometry3;
use tracing::info;

use crate::{Rig, RigConfig};

/// How many captured poses the sim remembers for `sim/truth` (a job needs one: its reference).
const REMEMBERED_CAPTURES: usize = 256;

/// One simulated rig shared by its camera, platform and truth services.
pub struct SimRig {
    rig: Rig,
    /// (reference hash of a served frame, world_from_camera when it was taken), newest last.
    captures: VecDeque<(String, Isometry3<f64>)>,
}

impl SimRig {
    pub fn new(rig: Rig) -> Self {
        SimRig { rig, captures: VecDeque::new() }
    }

    /// Ground truth relative to the pose a served frame (named by its hash) was taken from.
    pub fn truth(&self, rig_id: &str, reference: &str) -> Result<Truth, AgentError> {
        let (_, world_from_ref) = self
            .captures
            .iter()
            .rev()
            .find(|(h, _)| h == reference)
            .ok_or_else(|| AgentError::new(format!("no frame with hash {reference} was captured by this sim")))?;
        Ok(Truth {
            v: PROTOCOL_VERSION,
            rig: rig_id.to_string(),
            ref_from_cur: Pose::from_isometry(&(world_from_ref.inverse() * self.rig.world_from_camera())),
            hand_from_camera: Pose::from_isometry(&self.rig.hand_from_camera()),
        })
    }
}

/// The camera and platform drivers both act on the shared rig.
#[derive(Clone)]
pub struct SimDriver(pub Arc<Mutex<SimRig>>);

impl CameraDriver for SimDriver {
    fn capture(&mut self, with_depth: bool) -> Result<Capture, acr_camera::DriverError> {
        let mut sim = lock(&self.0);
        let (rgb, depth) = sim.rig.capture(with_depth);
        let intrinsics = sim.rig.intrinsics().clone();
        let pose = sim.rig.world_from_camera();
        sim.captures.push_back((reference_hash(&intrinsics, &rgb), pose));
        while sim.captures.len() > REMEMBERED_CAPTURES {
            sim.captures.pop_front();
        }
        Ok(Capture { intrinsics, rgb, depth })
    }
}

impl PlatformDriver for SimDriver {
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<(), acr_platform::DriverError> {
        lock(&self.0).rig.execute(hand_motion);
        Ok(())
    }
}

/// Serve one rig's camera, platform and truth keys until the session closes.
pub async fn serve_rig(session: &zenoh::Session, rig_id: &str, config: RigConfig, limits: PlatformLimits) -> anyhow::Result<()> {
    let rig = Rig::new(config).map_err(|e| anyhow::anyhow!("rig {rig_id}: {e}"))?;
    let shared = Arc::new(Mutex::new(SimRig::new(rig)));
    let driver = SimDriver(shared.clone());
    let camera = Arc::new(Mutex::new(Camera::new(rig_id, driver.clone())?));
    let platform = Arc::new(Mutex::new(Platform::new(rig_id, driver, limits)?));
    let last_motion = Arc::new(AtomicU64::new(0));
    let acked = last_motion.clone();
    let truth_key = keys::sim_truth(rig_id)?;
    let truth_queryable = session.declare_queryable(truth_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let _token = acr_protocol::net::declare_alive(session, "sim", rig_id).await?;
    info!(rig = rig_id, "sim rig up");
    let truth = async {
        while let Ok(query) = truth_queryable.recv_async().await {
            let answer = match request::<TruthRequest>(&query) {
                Ok(req) => lock(&shared).truth(rig_id, &req.reference),
                Err(e) => Err(AgentError::new(format!("malformed TruthRequest: {e}"))),
            };
            match answer {
                Ok(t) => reply(&query, &t).await?,
                Err(e) => reply_err(&query, &e).await?,
            }
        }
        anyhow::Ok(())
    };
    tokio::try_join!(
        acr_camera::serve(session, camera, last_motion),
        acr_platform::serve(session, platform, move |id| acked.store(id, Ordering::SeqCst)),
        truth,
    )?;
    Ok(())
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
