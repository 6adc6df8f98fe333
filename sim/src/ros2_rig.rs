//! `acr sim --ros2`: a simulated rig that speaks ROS 2 instead of acr's keys, as a real RGB-D
//! camera on a ROS 2 arm would: it publishes the colour image (`rgb8`), the depth registered to
//! it (`16UC1`, millimetres) and camera_info at `fps`, the hand's TF (`base_frame` ->
//! `hand_frame`, the hand's true pose in its home frame) at `tf_hz`, and follows
//! `geometry_msgs/PoseStamped` goals on the goal topic like a Cartesian pose controller: it
//! moves there in `motion_time` (TF and images show it on the way) and lands with the sim's
//! execution error. Goals farther than `reach` from home are ignored (unreachable). It also serves
//! `sim/truth` for reports. Lines on stdin inject faults for tests and demos: `stall TOPIC`
//! stops publishing a topic (`color`, `depth`, `info` or `tf`), `resume TOPIC` starts it again.

use acr_protocol::sync::lock;
use std::io::BufRead;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_protocol::keys::AgentRole;
use acr_protocol::{reference_hash, AgentId, RigId};
use acr_ros2::drivers::arm::ArmSettings;
use acr_ros2::drivers::camera::CameraSettings;
use acr_ros2::drivers::image::{from_depth, from_intrinsics, from_rgb, to_intrinsics};
use acr_ros2::wire::msg::{CameraInfo, Header, Image, Pose, PoseStamped, RosMessage, TFMessage, TransformStamped};
use acr_ros2::{Node, NodeError, NodeName, Publisher, Qos, Received, Ros2Config, Subscription};
use nalgebra::Isometry3;
use tracing::{info, warn, Instrument};

use crate::agent::{serve_truth, Hand, SimRig};
use crate::Rig;

/// How the simulated ROS 2 rig behaves.
#[derive(Clone, Debug)]
pub struct Ros2RigOptions {
    /// The ROS 2 side: domain, distro, topics and frames.
    pub ros2: Ros2Config,
    /// Camera frames published per second.
    pub fps: f64,
    /// TF messages (`base_link -> tool0`) published per second.
    pub tf_hz: f64,
    /// How long the simulated arm takes to reach a goal.
    pub motion_time: Duration,
    /// Goals farther than this from home (metres) are ignored.
    pub reach_m: f64,
}

/// Topics publishing may be stopped on (fault injection).
#[derive(Default)]
struct Stalls {
    color: AtomicBool,
    depth: AtomicBool,
    info: AtomicBool,
    tf: AtomicBool,
}

impl Stalls {
    fn get(&self, name: &str) -> Option<&AtomicBool> {
        match name {
            "color" => Some(&self.color),
            "depth" => Some(&self.depth),
            "info" => Some(&self.info),
            "tf" => Some(&self.tf),
            _ => None,
        }
    }
}

/// A motion under way: from the hand pose it started at to the goal.
struct Moving {
    from: Isometry3<f64>,
    goal: Isometry3<f64>,
    start: Instant,
}

struct Arm {
    sim: Arc<Mutex<SimRig>>,
    moving: Option<Moving>,
    /// The last goal taken (a goal sent again while on the way or after landing is not a new one).
    last_goal: Option<Isometry3<f64>>,
    motion_time: Duration,
}

impl Arm {
    /// The hand now, landing a finished motion (with the sim's execution error).
    fn hand(&mut self) -> Isometry3<f64> {
        let mut sim = lock(&self.sim);
        if let Some(m) = &self.moving {
            let s = (m.start.elapsed().as_secs_f64() / self.motion_time.as_secs_f64().max(1e-9)).min(1.0);
            if s >= 1.0 {
                sim.rig.place_hand(m.from);
                sim.rig.execute(&(m.from.inverse() * m.goal));
                self.moving = None;
            } else {
                let t = m.from.translation.vector.lerp(&m.goal.translation.vector, s);
                let r = m.from.rotation.slerp(&m.goal.rotation, s);
                sim.rig.place_hand(Isometry3::from_parts(t.into(), r));
            }
        }
        sim.rig.home_from_hand()
    }

    fn take_goal(&mut self, goal: Isometry3<f64>, reach_m: f64) {
        let same = |a: &Isometry3<f64>| {
            (a.inverse() * goal).translation.vector.norm() < 1e-9 && (a.inverse() * goal).rotation.angle() < 1e-9
        };
        if self.last_goal.as_ref().is_some_and(same) {
            return;
        }
        self.last_goal = Some(goal);
        if goal.translation.vector.norm() > reach_m {
            warn!(distance_mm = goal.translation.vector.norm() * 1e3, "goal out of reach: ignored");
            return;
        }
        let from = self.hand();
        self.moving = Some(Moving { from, goal, start: Instant::now() });
    }
}

/// Serve `rig` as a ROS 2 camera and arm (and its `sim/truth` under `rig_id`) until the session
/// closes.
pub async fn serve(session: &zenoh::Session, rig_id: &RigId, rig: Rig, opts: Ros2RigOptions) -> anyhow::Result<()> {
    serve_rig(session, rig_id, rig, opts).instrument(tracing::error_span!("sim_ros2", rig = %rig_id)).await
}

async fn serve_rig(session: &zenoh::Session, rig_id: &RigId, rig: Rig, opts: Ros2RigOptions) -> anyhow::Result<()> {
    let camera_cfg = opts.ros2.camera()?;
    let arm_cfg = opts.ros2.arm()?;
    let graph = opts.ros2.graph()?;
    anyhow::ensure!(
        opts.fps > 0.0 && opts.tf_hz > 0.0 && opts.reach_m > 0.0,
        "fps, TF rate and reach must be above zero"
    );
    let sim = Arc::new(Mutex::new(SimRig::new(rig)));
    let node = Node::declare(session, &graph, NodeName::new("sim_rgbd_arm")?).await?;
    let camera = CameraTopics::declare(&node, &camera_cfg).await?;
    let tf = node.publisher::<TFMessage>(&arm_cfg.tf_topic, Qos::reliable(100)).await?;
    let arm =
        Arc::new(Mutex::new(Arm { sim: sim.clone(), moving: None, last_goal: None, motion_time: opts.motion_time }));
    let _goals = follow_goals(&node, &arm_cfg, arm.clone(), opts.reach_m).await?;
    let stalls = Arc::new(Stalls::default());
    read_faults(stalls.clone());
    let _sim_alive = acr_net::declare_sole(session, &[AgentRole::Sim], &AgentId::from(rig_id)).await?;
    info!(color = %camera_cfg.color_topic, goal = %arm_cfg.goal_topic, "sim ROS 2 rig up");
    tokio::try_join!(
        publish_tf(&tf, &arm, &stalls, &arm_cfg, opts.tf_hz),
        publish_camera(&camera, &arm, &sim, &stalls, opts.fps),
        serve_truth(session, rig_id, sim.clone(), Hand::Here)
    )?;
    Ok(())
}

/// The camera's three topics.
struct CameraTopics {
    color: Publisher<Image>,
    depth: Publisher<Image>,
    info: Publisher<CameraInfo>,
}

impl CameraTopics {
    async fn declare(node: &Node, cfg: &CameraSettings) -> Result<Self, NodeError> {
        Ok(CameraTopics {
            color: node.publisher::<Image>(&cfg.color_topic, Qos::SENSOR_DATA).await?,
            depth: node.publisher::<Image>(&cfg.depth_topic, Qos::SENSOR_DATA).await?,
            info: node.publisher::<CameraInfo>(&cfg.info_topic, Qos::SENSOR_DATA).await?,
        })
    }
}

/// Subscribe to the goal topic: each goal in the base frame is handed to the arm.
async fn follow_goals(
    node: &Node,
    cfg: &ArmSettings,
    arm: Arc<Mutex<Arm>>,
    reach_m: f64,
) -> Result<Subscription, NodeError> {
    let base = cfg.base_frame.clone();
    node.subscribe::<PoseStamped>(&cfg.goal_topic, Qos::reliable(10), move |r: Received| {
        match PoseStamped::decode(&r.payload) {
            Ok(goal) if goal.header.frame_id == base => match goal.pose.to_isometry() {
                Some(g) => lock(&arm).take_goal(g, reach_m),
                None => warn!("goal with a broken pose ignored"),
            },
            Ok(goal) => warn!(frame = %goal.header.frame_id, "goal not in the base frame: ignored"),
            Err(e) => warn!(error = %e, "unreadable goal ignored"),
        }
    })
    .await
}

/// Fault injection: a thread reading `stall TOPIC` and `resume TOPIC` lines from stdin.
fn read_faults(stalls: Arc<Stalls>) {
    let span = tracing::Span::current();
    std::thread::spawn(move || {
        let _in = span.enter();
        for line in std::io::stdin().lock().lines().map_while(Result::ok) {
            let mut words = line.split_whitespace();
            let (cmd, topic) = (words.next(), words.next().and_then(|t| stalls.get(t)));
            match (cmd, topic) {
                (Some("stall"), Some(flag)) => flag.store(true, Ordering::SeqCst),
                (Some("resume"), Some(flag)) => flag.store(false, Ordering::SeqCst),
                _ => warn!(%line, "fault commands are `stall|resume color|depth|info|tf`"),
            }
            info!(%line, "fault injection");
        }
    });
}

/// The hand's TF at `hz`, unless stalled.
async fn publish_tf(
    tf: &Publisher<TFMessage>,
    arm: &Mutex<Arm>,
    stalls: &Stalls,
    cfg: &ArmSettings,
    hz: f64,
) -> anyhow::Result<()> {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    loop {
        tick.tick().await;
        let hand = lock(arm).hand();
        if stalls.tf.load(Ordering::SeqCst) {
            continue;
        }
        let t = TransformStamped {
            header: Header::new(acr_protocol::now_ns(), cfg.base_frame.clone()),
            child_frame_id: cfg.hand_frame.clone(),
            transform: Pose::from_isometry(&hand),
        };
        tf.put(&TFMessage { transforms: vec![t] }).await?;
    }
}

/// Colour, depth (in millimetres) and camera_info at `fps` while anybody subscribes to an image,
/// each unless stalled.
async fn publish_camera(
    camera: &CameraTopics,
    arm: &Arc<Mutex<Arm>>,
    sim: &Arc<Mutex<SimRig>>,
    stalls: &Stalls,
    fps: f64,
) -> anyhow::Result<()> {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / fps));
    loop {
        tick.tick().await;
        if !camera.color.matched().await && !camera.depth.matched().await {
            continue;
        }
        let (arm, sim) = (arm.clone(), sim.clone());
        let frame = tokio::task::spawn_blocking(move || {
            let stamp_ns = acr_protocol::now_ns();
            lock(&arm).hand();
            let mut sim = lock(&sim);
            let (rgb, depth) = sim.rig.capture(true);
            let pose = sim.rig.world_from_camera();
            let k = sim.rig.intrinsics().clone();
            let scale = sim.rig.depth_scale();
            // What acr will make of it: the truth of this frame is keyed by that hash.
            let info = from_intrinsics(&k, Header::new(stamp_ns, "camera_color_optical_frame"));
            if let Ok(seen) = to_intrinsics(&info, "") {
                sim.remember(reference_hash(&seen, &rgb), pose);
            }
            (stamp_ns, rgb, depth, info, scale)
        })
        .await?;
        let (stamp_ns, rgb, depth_img, info, scale) = frame;
        let header = Header::new(stamp_ns, "camera_color_optical_frame");
        if !stalls.color.load(Ordering::SeqCst) {
            camera.color.put(&from_rgb(&rgb, header.clone())).await?;
        }
        if let (Some(d), false) = (depth_img, stalls.depth.load(Ordering::SeqCst)) {
            let mm: Vec<u16> = d.values().iter().map(|&v| (f64::from(v) * 1000.0 / scale).round() as u16).collect();
            let d = acr_protocol::DepthImage::from_values(d.width, d.height, 1000.0, &mm);
            camera.depth.put(&from_depth(&d, header.clone())).await?;
        }
        if !stalls.info.load(Ordering::SeqCst) {
            camera.info.put(&info).await?;
        }
    }
}
