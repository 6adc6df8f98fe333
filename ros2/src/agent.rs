//! The camera and platform agents of a rig whose camera and arm live in a ROS 2 system: one ROS
//! node each (`acr_camera_<rig>`, `acr_platform_<rig>`, visible in `ros2 node list`), serving
//! acr's keys through [`acr_camera::serve`] and [`acr_platform::serve`].

use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_camera::{Camera, MotionAcks};
use acr_platform::PlatformOptions;
use acr_protocol::keys::AgentRole;
use acr_protocol::{AgentId, RigId};
use anyhow::Context;

use crate::arm::RosArm;
use crate::camera::RosCamera;
use crate::config::Ros2Config;
use crate::{Node, NodeName};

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
) -> anyhow::Result<()> {
    let settings = config.camera()?;
    let node = Node::declare(session, &config.graph()?, NodeName::for_agent("acr_camera", rig.as_str())?).await?;
    let driver = RosCamera::subscribe(&node, settings.clone()).await?;
    tracing::info!(
        rig = %rig,
        color = %settings.color_topic,
        depth = %settings.depth_topic,
        info = %settings.info_topic,
        "ROS 2 camera subscribed"
    );
    let _alive = acr_net::declare_sole(session, &[AgentRole::Camera], &AgentId::from(rig)).await?;
    acr_camera::serve(session, Arc::new(Mutex::new(Camera::new(rig, driver))), acks).await
}

/// Serve `platform/move` and `platform/state` of `rig` with the ROS 2 arm `config` names,
/// inside `limits`, until the session closes.
pub async fn serve_arm(
    session: &zenoh::Session,
    rig: &RigId,
    config: &Ros2Config,
    options: &PlatformOptions,
) -> anyhow::Result<()> {
    let settings = config.arm()?;
    let node = Node::declare(session, &config.graph()?, NodeName::for_agent("acr_platform", rig.as_str())?).await?;
    let arm = RosArm::connect(&node, settings.clone()).await?;
    let arm = tokio::task::spawn_blocking(move || {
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
    .context("waiting for TF")?;
    tracing::info!(
        rig = %rig,
        goal = %settings.goal_topic,
        base = %settings.base_frame,
        hand = %settings.hand_frame,
        "ROS 2 arm connected"
    );
    let platform = Arc::new(Mutex::new(options.platform(rig, arm)?));
    let _alive = acr_net::declare_sole(session, &[AgentRole::Platform], &AgentId::from(rig)).await?;
    acr_platform::serve(session, platform, |_| {}).await
}
