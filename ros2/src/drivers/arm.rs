//! `acr platform --driver ros2`: a ROS 2 arm as acr's platform driver. The hand pose comes from
//! TF (`/tf` and `/tf_static`: `base_from_hand`, base and hand frames from the rig
//! configuration); a motion `M` (`before_from_after` in the hand frame) becomes the goal
//! `base_from_goal = base_from_hand * M`, published as a `geometry_msgs/PoseStamped` in the base
//! frame (what Cartesian pose controllers and MoveIt Servo's pose command take), again every
//! [`REPUBLISH`] with a fresh stamp until the hand is there. The motion is acknowledged once TF
//! puts the hand within the tolerance of the goal for [`SETTLED_UPDATES`] updates in a row; the
//! remaining difference is the execution error reported. Nothing is published while TF is stale
//! (a refusal: nothing moved); a goal not reached in time is a failure (the hand may have moved).

use acr_protocol::sync::{lock, wait_timeout};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use acr_platform::{Executed, MotionDriverError, PlatformDriver};
use acr_protocol::ExecutionError;
use nalgebra::Isometry3;

use crate::drivers::tf::{Lookup, TfBuffer, TfError};
use crate::wire::msg::{Header, Pose, PoseStamped, RosMessage, TFMessage};
use crate::wire::node::{Node, NodeError, Publisher, Received, Subscription};
use crate::{Qos, TopicName};

/// The goal is sent again this often while the arm moves (a pose controller that joined late,
/// or one that wants a stream of targets, still gets it).
pub const REPUBLISH: Duration = Duration::from_millis(100);
/// TF updates in a row that must put the hand within the tolerance: a hand passing through the
/// goal is not a hand that has settled there.
pub const SETTLED_UPDATES: u32 = 3;

/// Where the arm's goals go and TF comes from, and when a motion is done.
#[derive(Clone, Debug)]
pub struct ArmSettings {
    /// Where hand goals are published (`geometry_msgs/PoseStamped` in the base frame).
    pub goal_topic: TopicName,
    /// The TF topic.
    pub tf_topic: TopicName,
    /// The static TF topic.
    pub tf_static_topic: TopicName,
    /// The arm's base frame: goals are in it.
    pub base_frame: String,
    /// The hand (tool) frame the camera is fixed to.
    pub hand_frame: String,
    /// The hand is at the goal within this distance, metres ...
    pub tolerance_m: f64,
    /// ... and this angle, radians.
    pub tolerance_rad: f64,
    /// A goal not reached within this is a failed motion.
    pub move_timeout: Duration,
    /// A TF link not received for this long is stale: no goal is published from it.
    pub tf_max_age: Duration,
}

impl ArmSettings {
    /// The goal topic unless configured.
    pub const DEFAULT_GOAL: &'static str = "/acr/hand_goal";
    /// The TF topic unless configured.
    pub const DEFAULT_TF: &'static str = "/tf";
    /// The static TF topic unless configured.
    pub const DEFAULT_TF_STATIC: &'static str = "/tf_static";
    /// The base frame unless configured (UR-style arms).
    pub const DEFAULT_BASE: &'static str = "base_link";
    /// The hand frame unless configured (UR-style arms).
    pub const DEFAULT_HAND: &'static str = "tool0";
    /// The distance tolerance unless configured, mm.
    pub const DEFAULT_TOLERANCE_MM: f64 = 1.0;
    /// The angle tolerance unless configured, degrees.
    pub const DEFAULT_TOLERANCE_DEG: f64 = 0.1;
    /// The move timeout unless configured.
    pub const DEFAULT_MOVE_TIMEOUT: Duration = Duration::from_secs(10);
    /// The TF staleness limit unless configured.
    pub const DEFAULT_TF_MAX_AGE: Duration = Duration::from_millis(500);
}

#[derive(Default)]
struct TfState {
    buffer: TfBuffer,
}

#[derive(Default)]
struct Shared {
    tf: Mutex<TfState>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, TfState> {
        lock(&self.tf)
    }
}

/// The driver: TF in, goals out.
pub struct RosArm {
    settings: ArmSettings,
    shared: Arc<Shared>,
    goal: Publisher<PoseStamped>,
    _subscriptions: Vec<Subscription>,
}

impl RosArm {
    /// Subscribe `node` to TF and static TF and declare the goal publisher.
    pub async fn connect(node: &Node, settings: ArmSettings) -> Result<RosArm, NodeError> {
        let shared = Arc::new(Shared::default());
        let feed = |is_static: bool| {
            let shared = shared.clone();
            move |r: Received| match TFMessage::decode(&r.payload) {
                Ok(msg) => {
                    let refused = shared.lock().buffer.insert(&msg, r.received_ns, is_static);
                    if refused > 0 {
                        tracing::warn!(refused, "TF transforms with non-finite numbers or empty frames ignored");
                    }
                    shared.changed.notify_all();
                }
                Err(e) => tracing::warn!(error = %e, "unreadable TF message dropped"),
            }
        };
        let subscriptions = vec![
            node.subscribe::<TFMessage>(&settings.tf_topic, Qos::reliable(100), feed(false)).await?,
            node.subscribe::<TFMessage>(&settings.tf_static_topic, Qos::TF_STATIC, feed(true)).await?,
        ];
        let goal = node.publisher::<PoseStamped>(&settings.goal_topic, Qos::reliable(10)).await?;
        Ok(RosArm { settings, shared, goal, _subscriptions: subscriptions })
    }

    /// The hand in the base frame now, if TF is fresh.
    pub fn hand(&self) -> Result<Lookup, TfError> {
        let s = &self.settings;
        self.shared.lock().buffer.lookup(&s.base_frame, &s.hand_frame, acr_protocol::now_ns(), s.tf_max_age)
    }

    /// Wait up to `timeout` for TF to give the hand pose (at start: TF may take a moment).
    pub fn wait_for_hand(&self, timeout: Duration) -> Result<Lookup, TfError> {
        let deadline = Instant::now() + timeout;
        let mut tf = self.shared.lock();
        loop {
            let s = &self.settings;
            let found = tf.buffer.lookup(&s.base_frame, &s.hand_frame, acr_protocol::now_ns(), s.tf_max_age);
            let left = deadline.saturating_duration_since(Instant::now());
            if found.is_ok() || left.is_zero() {
                return found;
            }
            tf = wait_timeout(&self.shared.changed, tf, left.min(REPUBLISH));
        }
    }

    fn publish_goal(&self, base_from_goal: &Isometry3<f64>) -> Result<(), NodeError> {
        let msg = PoseStamped {
            header: Header::new(acr_protocol::now_ns(), self.settings.base_frame.clone()),
            pose: Pose::from_isometry(base_from_goal),
        };
        self.goal.put_blocking(&msg)
    }

    /// Publish the goal and wait for the hand to settle there.
    pub fn move_to(&self, base_from_goal: &Isometry3<f64>) -> Result<ExecutionError, MotionDriverError> {
        let s = &self.settings;
        let sent_ns = acr_protocol::now_ns();
        self.publish_goal(base_from_goal).map_err(|e| MotionDriverError::NotSent(e.to_string()))?;
        let start = Instant::now();
        let deadline = start + s.move_timeout;
        let mut next_publish = start + REPUBLISH;
        let mut settled = 0u32;
        let mut last_seen: Option<(Lookup, ExecutionError)> = None;
        let mut last_update_ns = 0;
        let mut last_problem: Option<TfError> = None;
        let mut tf = self.shared.lock();
        loop {
            match tf.buffer.lookup(&s.base_frame, &s.hand_frame, acr_protocol::now_ns(), s.tf_max_age) {
                // Only TF received after the goal went out says where the hand went.
                Ok(hand) if hand.received_ns > sent_ns && hand.received_ns != last_update_ns => {
                    last_update_ns = hand.received_ns;
                    let off = base_from_goal.inverse() * hand.base_from_hand;
                    let error = ExecutionError {
                        translation_m: off.translation.vector.norm(),
                        rotation_rad: off.rotation.angle(),
                    };
                    let within = error.translation_m <= s.tolerance_m && error.rotation_rad <= s.tolerance_rad;
                    settled = if within { settled + 1 } else { 0 };
                    last_seen = Some((hand, error));
                    last_problem = None;
                    if settled >= SETTLED_UPDATES {
                        return Ok(error);
                    }
                }
                Ok(_) => {}
                Err(e) => last_problem = Some(e),
            }
            let now = Instant::now();
            if now >= deadline {
                let where_ = match (&last_seen, &last_problem) {
                    (_, Some(problem)) => format!("TF: {problem}"),
                    (Some((_, e)), None) => format!(
                        "the hand was last {:.2} mm, {:.3} deg from it (tolerance {:.2} mm, {:.3} deg)",
                        e.translation_m * 1e3,
                        e.rotation_rad.to_degrees(),
                        s.tolerance_m * 1e3,
                        s.tolerance_rad.to_degrees()
                    ),
                    (None, None) => "TF said nothing of the hand after the goal was sent".into(),
                };
                return Err(MotionDriverError::Failed(format!(
                    "goal on {} not reached within {:.1} s ({where_}); the hand may have moved part of the way",
                    self.goal.topic(),
                    s.move_timeout.as_secs_f64()
                )));
            }
            if now >= next_publish {
                drop(tf);
                if let Err(e) = self.publish_goal(base_from_goal) {
                    tracing::warn!(error = %e, "goal not republished");
                }
                next_publish = now + REPUBLISH;
                tf = self.shared.lock();
                continue;
            }
            let wait = deadline.min(next_publish).saturating_duration_since(now);
            tf = wait_timeout(&self.shared.changed, tf, wait);
        }
    }
}

impl PlatformDriver for RosArm {
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
        let hand = self.hand().map_err(|e| MotionDriverError::NotSent(format!("not moved: {e}")))?;
        let goal = hand.base_from_hand * hand_motion;
        let error = self.move_to(&goal)?;
        Ok(Executed { error: Some(error) })
    }
}
