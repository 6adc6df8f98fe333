//! `acr platform --driver ros2`: a ROS 2 arm as acr's platform driver. The hand pose comes from
//! TF (`/tf` and `/tf_static`: `base_from_hand`, base and hand frames from the rig
//! configuration); a motion `M` (`before_from_after` in the hand frame) becomes the goal
//! `base_from_goal = base_from_hand * M`, published as a `geometry_msgs/PoseStamped` in the base
//! frame (what Cartesian pose controllers and MoveIt Servo's pose command take), again every
//! [`REPUBLISH`] with a fresh stamp until the hand is there. The motion is acknowledged once TF
//! puts the hand within the tolerance of the goal for [`SETTLED_UPDATES`] updates in a row; the
//! remaining difference is the execution error reported. Nothing is published while TF is stale
//! (a refusal: nothing moved); a goal not reached in time is a failure (the hand may have moved).
//!
//! TF is validated as it arrives ([`tf`](crate::drivers::tf)), and the goal itself is checked
//! before it is published ([`guard`]): against the hand where the last acknowledged motion left
//! it (the settled pose; at start, the first valid TF), so a TF that moved without a motion, a
//! step beyond the platform's limit or a goal outside its workspace sends nothing
//! ([`MotionDriverError::NotSent`]). The goal republished is the one checked.

use acr_protocol::sync::{lock, wait_timeout};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use acr_platform::{Executed, MotionDriverError, PlatformDriver};
use acr_protocol::ExecutionError;
use nalgebra::Isometry3;

use acr_platform::PlatformLimits;

use crate::drivers::tf::{Lookup, TfBuffer, TfError};

pub mod guard;
use crate::wire::msg::{Header, Pose, PoseStamped, RosMessage, TFMessage};
use crate::wire::node::{Node, NodeError, Publisher, Received, Subscription};
use crate::{Qos, TopicName};
use guard::Guard;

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
    guard: Guard,
}

impl TfState {
    /// The goal of `hand_motion` from the hand now, checked (nothing is published otherwise).
    fn plan(
        &mut self,
        s: &ArmSettings,
        now_ns: u64,
        motion: &Isometry3<f64>,
    ) -> Result<Isometry3<f64>, MotionDriverError> {
        self.plan_in(&s.base_frame, &s.hand_frame, s.tf_max_age, now_ns, motion)
    }

    fn plan_in(
        &mut self,
        base: &str,
        hand: &str,
        max_age: Duration,
        now_ns: u64,
        hand_motion: &Isometry3<f64>,
    ) -> Result<Isometry3<f64>, MotionDriverError> {
        let hand = self.buffer.lookup(base, hand, now_ns, max_age);
        let hand = hand.map_err(|e| MotionDriverError::NotSent(format!("not moved: {e}")))?;
        let goal = self.guard.goal(&hand.base_from_hand, hand_motion);
        goal.map_err(|why| MotionDriverError::NotSent(format!("not moved: {why}")))
    }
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
                    let mut tf = shared.lock();
                    let before = tf.buffer.refused().total();
                    tf.buffer.insert(&msg, r.received_ns, is_static);
                    let counts = tf.buffer.refused();
                    drop(tf);
                    // Logged at the 1st, 2nd, 4th, 8th ... refusal: a broken publisher is told
                    // of, with counts, without a line per message.
                    let total = counts.total();
                    if total.checked_ilog2() != before.checked_ilog2() {
                        tracing::warn!(
                            total,
                            non_finite = counts.non_finite,
                            quaternion = counts.quaternion,
                            jump = counts.jump,
                            frames = counts.frames,
                            "TF transforms refused (non-finite, not a unit quaternion, faster than an arm, or empty frames): not used"
                        );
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

    /// The limits every goal is checked against, and the hand's pose in the platform's home
    /// when the agent started (`home_from_hand`, the platform's odometry: the workspace is about
    /// home). Until told, the default limits about the hand's first TF pose.
    pub fn set_limits(&self, limits: PlatformLimits, home_from_hand: Isometry3<f64>) {
        self.shared.lock().guard.set_limits(limits, home_from_hand);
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
            if let Ok(hand) = &found {
                tf.guard.anchor(&hand.base_from_hand);
            }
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

    /// Publish the goal, if the limits allow it from the settled pose, and wait for the hand to
    /// settle there.
    pub fn move_to(&self, base_from_goal: &Isometry3<f64>) -> Result<ExecutionError, MotionDriverError> {
        let s = &self.settings;
        {
            let mut tf = self.shared.lock();
            if let Ok(hand) = tf.buffer.lookup(&s.base_frame, &s.hand_frame, acr_protocol::now_ns(), s.tf_max_age) {
                tf.guard.anchor(&hand.base_from_hand);
            }
            tf.guard.check(base_from_goal).map_err(|why| MotionDriverError::NotSent(format!("not moved: {why}")))?;
        }
        let sent_ns = acr_protocol::now_ns();
        self.publish_goal(base_from_goal).map_err(|e| MotionDriverError::NotSent(e.to_string()))?;
        let start = Instant::now();
        let deadline = start + s.move_timeout;
        let mut next_publish = start + REPUBLISH;
        let mut settled = 0u32;
        let mut last_seen: Option<(Isometry3<f64>, ExecutionError)> = None;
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
                    last_seen = Some((hand.base_from_hand, error));
                    last_problem = None;
                    if settled >= SETTLED_UPDATES {
                        tf.guard.settled_at(&hand.base_from_hand);
                        return Ok(error);
                    }
                }
                Ok(_) => {}
                Err(e) => last_problem = Some(e),
            }
            let now = Instant::now();
            if now >= deadline {
                // The hand may be anywhere on the way: the next goal is checked from where
                // validated TF last put it.
                if let Some((hand, _)) = &last_seen {
                    tf.guard.settled_at(hand);
                }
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
        let goal = self.shared.lock().plan(&self.settings, acr_protocol::now_ns(), hand_motion)?;
        let error = self.move_to(&goal)?;
        Ok(Executed { error: Some(error) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::msg::{Quaternion, TransformStamped};
    use nalgebra::Vector3;

    const MS: u64 = 1_000_000;

    fn feed(tf: &mut TfState, at_ms: u64, pose: Pose) {
        let t = TransformStamped {
            header: Header::new(at_ms * MS, "base_link"),
            child_frame_id: "tool0".into(),
            transform: pose,
        };
        tf.buffer.insert(&TFMessage { transforms: vec![t] }, at_ms * MS, false);
    }

    /// What `execute` would publish for `motion` at `at_ms`, if anything.
    fn plan(tf: &mut TfState, at_ms: u64, motion: &Isometry3<f64>) -> Result<Isometry3<f64>, MotionDriverError> {
        tf.plan_in("base_link", "tool0", Duration::from_millis(500), at_ms * MS, motion)
    }

    fn start() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.4, 0.0, 0.3), Vector3::new(3.0, 0.0, 0.0))
    }

    #[test]
    fn tf_off_in_nine_of_ten_messages_publishes_no_goal_off() {
        // 10 ms apart, the off samples jump faster than an arm: TF refuses them. 100 ms apart,
        // some pass TF's speed check: the goal check refuses what they would give.
        for spacing_ms in [10, 100] {
            let mut tf = TfState::default();
            feed(&mut tf, 1_000, Pose::from_isometry(&start()));
            tf.guard.anchor(&start());
            let off = Pose::from_isometry(&(Isometry3::translation(0.5, 0.0, 0.0) * start()));
            let mm = Isometry3::translation(0.001, 0.0, 0.0);
            let (mut published, mut refused) = (Vec::new(), 0);
            for i in 1..=100u64 {
                let at = 1_000 + i * spacing_ms;
                feed(&mut tf, at, if i % 10 == 0 { Pose::from_isometry(&start()) } else { off });
                match plan(&mut tf, at, &mm) {
                    Ok(goal) => published.push(goal),
                    Err(MotionDriverError::NotSent(_)) => refused += 1,
                    Err(e) => panic!("{e}"),
                }
            }
            assert!(!published.is_empty(), "good samples still give goals ({refused} refused)");
            for goal in &published {
                let from_intended = (start() * mm).inverse() * goal;
                assert!(from_intended.translation.vector.norm() < 1e-9, "{spacing_ms} ms: a goal off: {goal:?}");
            }
            let jumps = tf.buffer.refused().jump;
            assert!(jumps > 0, "{spacing_ms} ms: {} published, {refused} refused", published.len());
        }
    }

    #[test]
    fn a_broken_quaternion_or_nan_in_tf_gives_no_goal() {
        for pose in [
            Pose { orientation: Quaternion { x: 1e200, y: 0.0, z: 0.0, w: 0.0 }, ..Pose::default() },
            Pose { position: crate::wire::msg::Vector3 { x: f64::NAN, y: 0.0, z: 0.0 }, ..Pose::default() },
        ] {
            let mut tf = TfState::default();
            feed(&mut tf, 1_000, pose);
            let refused = plan(&mut tf, 1_000, &Isometry3::identity());
            assert!(
                matches!(&refused, Err(MotionDriverError::NotSent(why)) if why.contains("no transform")),
                "{refused:?}"
            );
            // After a good sample, the broken one is refused and the good one used.
            let mut tf = TfState::default();
            feed(&mut tf, 1_000, Pose::from_isometry(&start()));
            feed(&mut tf, 1_010, pose);
            let goal = plan(&mut tf, 1_010, &Isometry3::identity()).unwrap();
            assert!(
                (goal.rotation.quaternion().norm() - 1.0).abs() < 1e-12
                    && (start().inverse() * goal).rotation.angle() < 1e-12
            );
        }
    }

    #[test]
    fn a_goal_beyond_the_step_limit_is_not_sent() {
        let mut tf = TfState::default();
        tf.guard
            .set_limits(acr_platform::PlatformLimits { max_step_m: 0.01, ..Default::default() }, Isometry3::identity());
        feed(&mut tf, 1_000, Pose::from_isometry(&start()));
        let refused = plan(&mut tf, 1_000, &Isometry3::translation(0.0, 0.02, 0.0));
        assert!(matches!(&refused, Err(MotionDriverError::NotSent(why)) if why.contains("step limit")), "{refused:?}");
        assert!(plan(&mut tf, 1_000, &Isometry3::translation(0.0, 0.01, 0.0)).is_ok());
    }
}
