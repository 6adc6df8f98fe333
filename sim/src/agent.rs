//! The sim agent: plays camera and platform of simulated rigs over Zenoh (`camera/capture`,
//! `camera/frame`, `platform/move`, `platform/state`) and serves `sim/truth`, the only key that
//! reveals the hidden hand-eye transform or the true pose. [`serve_rig`] plays both in one process;
//! [`serve_platform`] and [`serve_camera`] split them, the platform telling the camera the true
//! hand pose on `sim/hand` (the stand-in for the camera being bolted to the hand).

use acr_protocol::sync::lock;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_camera::{AckError, Acknowledged, Camera, CameraDriver, Capture, MotionAcks};
use acr_net::{accept, query, reply, reply_err, MAX_SMALL_REQUEST_BYTES};
use acr_platform::{Platform, PlatformDriver, PlatformLimits};
use acr_protocol::keys::AgentRole;
use acr_protocol::{
    keys, reference_hash, AgentError, AgentErrorCode, AgentId, Pose, RigId, SimHand, SimHandRequest, Truth,
    TruthRequest, PROTOCOL_VERSION,
};
use nalgebra::Isometry3;
use tracing::{info, instrument};

use crate::{Rig, RigConfig};

/// How many captured poses the sim remembers for `sim/truth` (a job needs one: its reference).
const REMEMBERED_CAPTURES: usize = 256;

/// One simulated rig shared by its camera, platform and truth services.
pub struct SimRig {
    pub(crate) rig: Rig,
    /// (reference hash of a served frame, world_from_camera when it was taken), newest last.
    captures: VecDeque<(String, Isometry3<f64>)>,
}

impl SimRig {
    /// A shared rig that has served no frame yet.
    pub fn new(rig: Rig) -> Self {
        SimRig { rig, captures: VecDeque::new() }
    }

    /// Remember that the frame of `hash` was taken from `world_from_camera` (for `sim/truth`).
    pub(crate) fn remember(&mut self, hash: String, world_from_camera: Isometry3<f64>) {
        self.captures.push_back((hash, world_from_camera));
        while self.captures.len() > REMEMBERED_CAPTURES {
            self.captures.pop_front();
        }
    }

    /// Ground truth relative to the pose a served frame (named by its hash) was taken from.
    pub fn truth(&self, rig_id: &RigId, reference: &str) -> Result<Truth, AgentError> {
        self.truth_at(rig_id, reference, &self.rig.home_from_hand())
    }

    /// Ground truth as [`SimRig::truth`], for the hand at `home_from_hand` (a split camera asks its
    /// platform where the hand is now).
    pub fn truth_at(
        &self,
        rig_id: &RigId,
        reference: &str,
        home_from_hand: &Isometry3<f64>,
    ) -> Result<Truth, AgentError> {
        let (_, world_from_ref) = self.captures.iter().rev().find(|(h, _)| h == reference).ok_or_else(|| {
            AgentError::new(
                AgentErrorCode::UnknownReference,
                format!("no frame with hash {reference} was captured by this sim"),
            )
        })?;
        Ok(Truth {
            v: PROTOCOL_VERSION,
            rig: rig_id.clone(),
            ref_from_cur: Pose::from_isometry(
                &(world_from_ref.inverse() * self.rig.world_from_camera_at(home_from_hand)),
            ),
            hand_from_camera: Pose::from_isometry(&self.rig.hand_from_camera()),
        })
    }
}

/// The camera and platform drivers both act on the shared rig.
#[derive(Clone)]
pub struct SimDriver(pub Arc<Mutex<SimRig>>);

impl CameraDriver for SimDriver {
    fn capture(&mut self, _after: &Acknowledged, with_depth: bool) -> Result<Capture, acr_camera::CameraDriverError> {
        let mut sim = lock(&self.0);
        let (rgb, depth) = sim.rig.capture(with_depth);
        let intrinsics = sim.rig.intrinsics().clone();
        let pose = sim.rig.world_from_camera();
        sim.remember(reference_hash(&intrinsics, &rgb), pose);
        Ok(Capture { intrinsics, rgb, depth, stamp_ns: None })
    }
}

impl PlatformDriver for SimDriver {
    fn execute(
        &mut self,
        hand_motion: &Isometry3<f64>,
    ) -> Result<acr_platform::Executed, acr_platform::MotionDriverError> {
        lock(&self.0).rig.execute(hand_motion);
        Ok(acr_platform::Executed::default())
    }
}

/// Serve one rig's camera, platform and truth keys until the session closes; the camera learns
/// acknowledged motions from the platform in this process.
#[instrument(name = "sim", level = "error", skip_all, fields(rig = %rig_id))]
pub async fn serve_rig(
    session: &zenoh::Session,
    rig_id: &RigId,
    config: RigConfig,
    limits: PlatformLimits,
) -> anyhow::Result<()> {
    let rig = Rig::new(config).map_err(|e| anyhow::anyhow!("rig {rig_id}: {e}"))?;
    let shared = Arc::new(Mutex::new(SimRig::new(rig)));
    let driver = SimDriver(shared.clone());
    let camera = Arc::new(Mutex::new(Camera::new(rig_id, driver.clone())));
    let platform = Arc::new(Mutex::new(Platform::new(rig_id, driver, limits)?));
    let last_motion = Arc::new(AtomicU64::new(0));
    let acked = last_motion.clone();
    // One process plays the rig's camera and platform and answers sim/truth: it says all three.
    let id = AgentId::from(rig_id);
    let _tokens =
        acr_net::declare_sole(session, &[AgentRole::Sim, AgentRole::Camera, AgentRole::Platform], &id).await?;
    info!("sim rig up");
    tokio::try_join!(
        acr_camera::serve(session, camera, last_motion),
        acr_platform::serve(session, platform, move |id| acked.store(id, Ordering::SeqCst)),
        serve_truth(session, rig_id, shared, Hand::Here),
    )?;
    Ok(())
}

/// Serve the platform of a sim rig alone: `platform/move`, `platform/state`, and `sim/hand` for
/// its camera. It owns the true hand pose (execution errors drawn from the rig's seed as in
/// [`serve_rig`]); the rig's scene and camera are not used here.
#[instrument(name = "sim", level = "error", skip_all, fields(rig = %rig_id))]
pub async fn serve_platform(
    session: &zenoh::Session,
    rig_id: &RigId,
    rig: Rig,
    limits: PlatformLimits,
    motion_log: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let sim = Arc::new(Mutex::new(SimRig::new(rig)));
    let mut platform = Platform::new(rig_id, SimDriver(sim.clone()), limits)?;
    if let Some(path) = motion_log {
        platform = platform.with_motion_log(path).map_err(|e| anyhow::anyhow!("motion log {}: {e}", path.display()))?;
    }
    let turn = platform.turn();
    let platform = Arc::new(Mutex::new(platform));
    // Before anything is served: a second platform for the rig is refused, not raced.
    let _token = acr_net::declare_sole(session, &[AgentRole::Platform], &AgentId::from(rig_id)).await?;
    let hand_key = keys::sim_hand(rig_id);
    let hands = session.declare_queryable(hand_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    info!("sim platform up");
    let arguments = lock(&sim).rig.config().shared_arguments();
    let answer_hands = async {
        while let Ok(query) = hands.recv_async().await {
            let answer = match accept::<SimHandRequest>(&query, &hand_key, MAX_SMALL_REQUEST_BYTES) {
                Ok(_) => {
                    // In the platform's turn no motion is mid-way: id and pose belong together.
                    let _turn = turn.lock().await;
                    let last_motion = lock(&platform).last_motion();
                    let home_from_hand = lock(&sim).rig.home_from_hand();
                    Ok(SimHand {
                        v: PROTOCOL_VERSION,
                        rig: rig_id.clone(),
                        last_motion,
                        home_from_hand: Pose::from_isometry(&home_from_hand),
                        rig_arguments: Some(arguments.clone()),
                    })
                }
                Err(e) => Err(e),
            };
            answer_with(&query, answer).await;
        }
        anyhow::Ok(())
    };
    tokio::try_join!(acr_platform::serve(session, platform.clone(), |_| {}), answer_hands)?;
    Ok(())
}

/// Serve the camera of a sim rig alone, and its `sim/truth`: frames are rendered at the true hand
/// pose the rig's sim platform gives on `sim/hand`, which also says which motions it has executed.
#[instrument(name = "sim", level = "error", skip_all, fields(rig = %rig_id))]
pub async fn serve_camera(session: &zenoh::Session, rig_id: &RigId, rig: Rig) -> anyhow::Result<()> {
    let shared = Arc::new(Mutex::new(SimRig::new(rig)));
    let camera = Arc::new(Mutex::new(Camera::new(rig_id, SimDriver(shared.clone()))));
    let arguments = lock(&shared).rig.config().shared_arguments();
    let acks = SimHandAcks { session: session.clone(), rig: rig_id.clone(), sim: shared.clone(), arguments };
    // `sim` is the role that answers `sim/truth`: controllers look for it to report true errors.
    let _tokens = acr_net::declare_sole(session, &[AgentRole::Camera, AgentRole::Sim], &AgentId::from(rig_id)).await?;
    info!("sim camera up");
    tokio::try_join!(
        acr_camera::serve(session, camera, acks),
        serve_truth(session, rig_id, shared, Hand::AskPlatform),
    )?;
    Ok(())
}

/// The true hand pose and last executed motion of a sim rig's platform, from `sim/hand`.
pub async fn sim_hand(session: &zenoh::Session, rig_id: &RigId, timeout: Duration) -> Result<SimHand, AckError> {
    let key = keys::sim_hand(rig_id);
    let req = SimHandRequest { v: PROTOCOL_VERSION, rig: rig_id.clone() };
    match query::<_, SimHand, AgentError>(session, &key, &req, timeout).await {
        Ok(Ok(hand)) => Ok(hand),
        Ok(Err(e)) => Err(AckError(format!("the sim platform refused: {e}"))),
        Err(e) => Err(AckError(e.to_string())),
    }
}

/// A split sim camera's acknowledged motions: each `sim/hand` answer also places the camera's rig
/// at the true hand pose, so the next capture renders where the acknowledged motion left it.
/// A platform built from other rig arguments (scene, seed, hand-eye, ...) is refused: the frames
/// would not be the rig's.
struct SimHandAcks {
    session: zenoh::Session,
    rig: RigId,
    sim: Arc<Mutex<SimRig>>,
    /// This camera's [`crate::RigConfig::shared_arguments`].
    arguments: String,
}

impl MotionAcks for SimHandAcks {
    async fn last_motion(&self, timeout: Duration) -> Result<u64, AckError> {
        let hand = sim_hand(&self.session, &self.rig, timeout).await?;
        if let Some(theirs) = hand.rig_arguments.as_ref().filter(|t| **t != self.arguments) {
            let why = format!(
                "rig {}: the sim platform was built from other rig arguments than this camera: platform {theirs}; camera {}. Start both with the same --scene, --seed, --hand-eye-*, --width, --height and noise flags",
                self.rig, self.arguments
            );
            tracing::error!("{why}");
            return Err(AckError(why));
        }
        lock(&self.sim).rig.place_hand(hand.home_from_hand.to_isometry());
        Ok(hand.last_motion)
    }
}

/// Where `sim/truth` finds the current hand pose.
#[derive(Clone, Copy)]
pub(crate) enum Hand {
    /// In the served rig itself (the platform runs in this process).
    Here,
    /// On the rig's sim platform, asked on `sim/hand` for each answer (the camera's own copy is
    /// only as recent as its last capture).
    AskPlatform,
}

/// How long a truth answer may wait for the sim platform's hand pose.
const HAND_WAIT: Duration = Duration::from_secs(2);

pub(crate) async fn serve_truth(
    session: &zenoh::Session,
    rig_id: &RigId,
    sim: Arc<Mutex<SimRig>>,
    hand: Hand,
) -> anyhow::Result<()> {
    let truth_key = keys::sim_truth(rig_id);
    let queryable = session.declare_queryable(truth_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    while let Ok(query) = queryable.recv_async().await {
        let answer = match accept::<TruthRequest>(&query, &truth_key, MAX_SMALL_REQUEST_BYTES) {
            Ok(req) => match hand {
                Hand::Here => lock(&sim).truth(rig_id, &req.reference),
                Hand::AskPlatform => match sim_hand(session, rig_id, HAND_WAIT).await {
                    Ok(h) => lock(&sim).truth_at(rig_id, &req.reference, &h.home_from_hand.to_isometry()),
                    Err(e) => {
                        Err(AgentError::new(AgentErrorCode::NotAcknowledged, format!("truth needs the hand pose: {e}")))
                    }
                },
            },
            Err(e) => Err(e),
        };
        answer_with(&query, answer).await;
    }
    Ok(())
}

/// Reply with the answer or the error; a reply that cannot be sent is logged (the asker times out).
async fn answer_with<M: acr_protocol::Message>(query: &zenoh::query::Query, answer: Result<M, AgentError>) {
    let sent = match answer {
        Ok(m) => reply(query, &m).await,
        Err(e) => reply_err(query, &e).await,
    };
    if let Err(e) = sent {
        tracing::warn!(key = %query.key_expr(), error = %e, "reply not sent");
    }
}
