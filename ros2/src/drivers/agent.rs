//! The camera and platform agents of a rig whose camera and arm live in a ROS 2 system: one ROS
//! node each (`acr_camera_<rig>`, `acr_platform_<rig>`, visible in `ros2 node list`), serving
//! acr's keys through [`acr_camera::serve`] and [`acr_platform::serve`].

use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_camera::{Camera, MotionAcks};
use acr_platform::{PlatformOptions, StartError};
use acr_protocol::keys::AgentRole;
use acr_protocol::{AgentId, RigId};
use thiserror::Error;
use tracing::Instrument;

use crate::drivers::arm::RosArm;
use crate::drivers::camera::RosCamera;
use crate::drivers::config::{ConfigError, Ros2Config};
use crate::wire::keys::NameError;
use crate::{Node, NodeError, NodeName};

/// Why an agent did not start, or stopped.
#[derive(Debug, Error)]
pub enum AgentError {
    /// The `[ros2]` settings are unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The node's name cannot be made from the rig id.
    #[error(transparent)]
    Name(#[from] NameError),
    /// Declaring the node, its subscriptions or publishers failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The task waiting for the hand's first TF pose panicked or was cancelled.
    #[error("waiting for TF")]
    TfWait(#[source] tokio::task::JoinError),
    /// The platform could not be made (its state file).
    #[error(transparent)]
    Platform(#[from] StartError),
    /// Declaring the agent's liveliness, or serving acr's keys, failed.
    #[error(transparent)]
    Serve(anyhow::Error),
}

/// How long the platform waits at start for TF to give the hand (it serves anyway: motions are
/// refused while TF is stale).
const TF_START_WAIT: Duration = Duration::from_secs(5);

/// Serve `camera/capture` of `rig` from the ROS 2 topics `config` names, learning acknowledged
/// motions from `acks`, until the session closes.
pub async fn serve_camera(
    session: &zenoh::Session,
    rig: &RigId,
    config: &Ros2Config,
    acks: impl MotionAcks,
) -> Result<(), AgentError> {
    async {
        let settings = config.camera()?;
        let node = Node::declare(session, &config.graph()?, NodeName::for_agent("acr_camera", rig.as_str())?).await?;
        let driver = RosCamera::subscribe(&node, settings.clone()).await?;
        tracing::info!(
            color = %settings.color_topic,
            depth = %settings.depth_topic,
            info = %settings.info_topic,
            "ROS 2 camera subscribed"
        );
        let _alive = acr_net::declare_sole(session, &[AgentRole::Camera], &AgentId::from(rig))
            .await
            .map_err(|e| AgentError::Serve(e.into()))?;
        acr_camera::serve(session, Arc::new(Mutex::new(Camera::new(rig, driver))), acks)
            .await
            .map_err(AgentError::Serve)
    }
    .instrument(tracing::error_span!("ros2_camera", rig = %rig))
    .await
}

/// Serve `platform/move` and `platform/state` of `rig` with the ROS 2 arm `config` names,
/// inside `limits`, until the session closes.
pub async fn serve_arm(
    session: &zenoh::Session,
    rig: &RigId,
    config: &Ros2Config,
    options: &PlatformOptions,
) -> Result<(), AgentError> {
    let span = tracing::error_span!("ros2_platform", rig = %rig);
    async {
        let settings = config.arm()?;
        let node = Node::declare(session, &config.graph()?, NodeName::for_agent("acr_platform", rig.as_str())?).await?;
        let arm = RosArm::connect(&node, settings.clone()).await?;
        let wait_span = tracing::Span::current();
        let arm = tokio::task::spawn_blocking(move || {
            let _in = wait_span.enter();
            match arm.wait_for_hand(TF_START_WAIT) {
                Ok(hand) => {
                    let t = hand.base_from_hand.translation.vector;
                    tracing::info!(x = t.x, y = t.y, z = t.z, "hand found in TF");
                }
                Err(e) => tracing::warn!(error = %e, "no hand pose in TF yet; motions are refused until there is"),
            }
            arm
        })
        .await
        .map_err(AgentError::TfWait)?;
        tracing::info!(
            goal = %settings.goal_topic,
            base = %settings.base_frame,
            hand = %settings.hand_frame,
            "ROS 2 arm connected"
        );
        let platform = options.platform(rig, arm)?;
        if let Some(arm) = platform.driver() {
            arm.set_limits(platform.limits().clone(), platform.state().hand_pose.to_isometry());
        }
        let platform = Arc::new(Mutex::new(platform));
        let _alive = acr_net::declare_sole(session, &[AgentRole::Platform], &AgentId::from(rig))
            .await
            .map_err(|e| AgentError::Serve(e.into()))?;
        acr_platform::serve(session, platform, |_| {}).await.map_err(AgentError::Serve)
    }
    .instrument(span)
    .await
}
