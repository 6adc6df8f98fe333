//! A TF buffer: the latest transform of every child frame from `/tf` and `/tf_static`, and the
//! pose of one frame in another through the tree. A TF transform is `parent_from_child` (it
//! maps child coordinates into the parent), so the chain from `hand` up to `base` composes
//! `base_from_hand = base_from_a * a_from_b * ... * x_from_hand`.
//!
//! Every transform is validated when it arrives, and a refused one is never used: its numbers
//! finite, its quaternion normalised without overflow (scaled by its largest component first)
//! and within [`QUATERNION_NORM_TOLERANCE`] of unit as received (tf2's own rule), and a dynamic
//! link no farther from its previous accepted sample than [`MAX_LINEAR_SPEED_M_S`] and
//! [`MAX_ANGULAR_SPEED_RAD_S`] allow over the time between them (at least [`MIN_JUMP_WINDOW`]).

use std::collections::HashMap;
use std::time::Duration;

use nalgebra::{Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion};
use thiserror::Error;

use crate::wire::msg::{Pose, TFMessage, TransformStamped};

/// Frames between a hand and its base, at most (a loop in a broken tree stops here).
const MAX_DEPTH: usize = 64;
/// A received quaternion's norm must be within this of 1 (tf2 refuses the same; ROS writers
/// send f32-rounded unit quaternions, off by about 1e-7).
pub const QUATERNION_NORM_TOLERANCE: f64 = 0.01;
/// Fastest a dynamic link may move between two samples, metres per second ...
pub const MAX_LINEAR_SPEED_M_S: f64 = 1.0;
/// ... and radians per second.
pub const MAX_ANGULAR_SPEED_RAD_S: f64 = 3.0;
/// The time two samples are at least taken to be apart for the speed check (samples with equal
/// stamps, or delivered together, may still differ by 50 mm and 0.15 rad).
pub const MIN_JUMP_WINDOW: Duration = Duration::from_millis(50);

/// Transforms refused since the buffer began, by why.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Refused {
    /// An empty frame name, or a frame its own parent.
    pub frames: u64,
    /// A non-finite number.
    pub non_finite: u64,
    /// A quaternion that is zero, denormal or not of unit norm.
    pub quaternion: u64,
    /// A dynamic link that moved faster than an arm can.
    pub jump: u64,
}

impl Refused {
    /// All refusals.
    pub fn total(&self) -> u64 {
        self.frames + self.non_finite + self.quaternion + self.jump
    }
}

/// Why one transform was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refusal {
    Frames,
    NonFinite,
    Quaternion,
    Jump,
}

/// The transform as an isometry, if every number is finite and the quaternion is a unit one as
/// received. Normalisation divides by the largest component first: no square overflows or
/// underflows, so `(1e200, 0, 0, 0)` has norm 1e200 (refused), never an infinite one that would
/// normalise to `(0, 0, 0, 0)`.
fn checked_isometry(p: &Pose) -> Result<Isometry3<f64>, Refusal> {
    let (t, q) = (p.position, p.orientation);
    if ![t.x, t.y, t.z, q.x, q.y, q.z, q.w].iter().all(|v| v.is_finite()) {
        return Err(Refusal::NonFinite);
    }
    let largest = [q.x, q.y, q.z, q.w].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if largest < f64::MIN_POSITIVE {
        return Err(Refusal::Quaternion);
    }
    let scaled = NaQuaternion::new(q.w / largest, q.x / largest, q.y / largest, q.z / largest);
    let scaled_norm = scaled.norm(); // in [1, 2]
    if (largest * scaled_norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Refusal::Quaternion);
    }
    let unit = UnitQuaternion::new_unchecked(scaled / scaled_norm);
    if (unit.norm() - 1.0).abs() > 1e-6 {
        return Err(Refusal::Quaternion);
    }
    Ok(Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), unit))
}

/// Whether `next` (stamped `stamp_ns`, received `received_ns`) is farther from `prev` than an
/// arm moves in the time between them: the shorter of the stamps' and the arrivals' difference
/// (neither a forged stamp nor a late delivery widens it), at least [`MIN_JUMP_WINDOW`].
fn jumps(prev: &Link, next: &Isometry3<f64>, stamp_ns: u64, received_ns: u64) -> bool {
    let dt_ns = stamp_ns.saturating_sub(prev.stamp_ns).min(received_ns.saturating_sub(prev.received_ns));
    let dt = (dt_ns as f64 * 1e-9).max(MIN_JUMP_WINDOW.as_secs_f64());
    let d = prev.parent_from_child.inverse() * next;
    d.translation.vector.norm() > MAX_LINEAR_SPEED_M_S * dt || d.rotation.angle() > MAX_ANGULAR_SPEED_RAD_S * dt
}

/// Why TF gives no pose of one frame in another.
#[derive(Debug, Error, PartialEq)]
pub enum TfError {
    /// No transform names the frame as its child.
    #[error("TF has no transform to frame {frame:?} yet (nothing on /tf or /tf_static names it as a child)")]
    Unknown {
        /// The frame.
        frame: String,
    },
    /// The frame's tree does not reach the base.
    #[error("TF frame {hand:?} is not below {base:?}: its tree ends at {root:?}")]
    NoPath {
        /// The frame looked in.
        base: String,
        /// The frame looked up.
        hand: String,
        /// Where the hand's tree ends.
        root: String,
    },
    /// A dynamic link of the chain is older than allowed.
    #[error("TF {parent:?} -> {child:?} is stale: last received {age_ms} ms ago (at most {max_ms} ms)")]
    Stale {
        /// The link's parent frame.
        parent: String,
        /// The link's child frame.
        child: String,
        /// Since it was received, ms.
        age_ms: u64,
        /// The limit, ms.
        max_ms: u64,
    },
    /// A loop in the tree, or a chain too long to be real.
    #[error("TF tree has a loop or is deeper than {MAX_DEPTH} frames above {hand:?}")]
    TooDeep {
        /// The frame looked up.
        hand: String,
    },
}

#[derive(Clone, Debug)]
struct Link {
    parent: String,
    parent_from_child: Isometry3<f64>,
    stamp_ns: u64,
    received_ns: u64,
    is_static: bool,
}

/// `base_from_hand` and how recent it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lookup {
    /// The hand's pose in the base, through the chain.
    pub base_from_hand: Isometry3<f64>,
    /// The oldest header stamp among the dynamic links of the chain (ns since the epoch).
    pub stamp_ns: u64,
    /// The oldest arrival among the dynamic links (this machine's clock); `u64::MAX` when the
    /// whole chain is static.
    pub received_ns: u64,
}

/// The latest transform to every child frame.
#[derive(Clone, Debug, Default)]
pub struct TfBuffer {
    links: HashMap<String, Link>,
    refused: Refused,
}

impl TfBuffer {
    /// Take every transform of `msg`, received at `received_ns`; returns how many were refused
    /// (see the module's rules). A refused transform changes nothing.
    pub fn insert(&mut self, msg: &TFMessage, received_ns: u64, is_static: bool) -> usize {
        let mut refused = 0;
        for t in &msg.transforms {
            if let Err(why) = self.insert_one(t, received_ns, is_static) {
                refused += 1;
                let count = match why {
                    Refusal::Frames => &mut self.refused.frames,
                    Refusal::NonFinite => &mut self.refused.non_finite,
                    Refusal::Quaternion => &mut self.refused.quaternion,
                    Refusal::Jump => &mut self.refused.jump,
                };
                *count = count.saturating_add(1);
            }
        }
        refused
    }

    fn insert_one(&mut self, t: &TransformStamped, received_ns: u64, is_static: bool) -> Result<(), Refusal> {
        let (parent, child) = (t.header.frame_id.trim_start_matches('/'), t.child_frame_id.trim_start_matches('/'));
        if parent.is_empty() || child.is_empty() || parent == child {
            return Err(Refusal::Frames);
        }
        let iso = checked_isometry(&t.transform)?;
        let stamp_ns = t.header.stamp.as_ns();
        if let Some(prev) = self.links.get(child) {
            if !is_static && !prev.is_static && prev.parent == parent && jumps(prev, &iso, stamp_ns, received_ns) {
                return Err(Refusal::Jump);
            }
        }
        let link = Link { parent: parent.to_string(), parent_from_child: iso, stamp_ns, received_ns, is_static };
        self.links.insert(child.to_string(), link);
        Ok(())
    }

    /// Transforms refused so far, by why.
    pub fn refused(&self) -> Refused {
        self.refused
    }

    /// `base_from_hand` now (`now_ns`, this machine's clock); every dynamic link must have been
    /// received within `max_age`.
    pub fn lookup(&self, base: &str, hand: &str, now_ns: u64, max_age: Duration) -> Result<Lookup, TfError> {
        let max_ns = u64::try_from(max_age.as_nanos()).unwrap_or(u64::MAX);
        let mut base_from_frame = Isometry3::identity();
        let (mut stamp_ns, mut received_ns) = (u64::MAX, u64::MAX);
        let mut frame = hand.to_string();
        for _ in 0..MAX_DEPTH {
            if frame == base {
                let stamp_ns = if stamp_ns == u64::MAX { 0 } else { stamp_ns };
                return Ok(Lookup { base_from_hand: base_from_frame, stamp_ns, received_ns });
            }
            let Some(link) = self.links.get(&frame) else {
                return Err(if frame == hand {
                    TfError::Unknown { frame }
                } else {
                    TfError::NoPath { base: base.into(), hand: hand.into(), root: frame }
                });
            };
            if !link.is_static {
                let age = now_ns.saturating_sub(link.received_ns);
                if age > max_ns {
                    return Err(TfError::Stale {
                        parent: link.parent.clone(),
                        child: frame,
                        age_ms: age / 1_000_000,
                        max_ms: max_ns / 1_000_000,
                    });
                }
                stamp_ns = stamp_ns.min(link.stamp_ns);
                received_ns = received_ns.min(link.received_ns);
            }
            base_from_frame = link.parent_from_child * base_from_frame;
            frame = link.parent.clone();
        }
        Err(TfError::TooDeep { hand: hand.into() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::msg::{Header, Quaternion};
    use nalgebra::Vector3;

    fn tf(parent: &str, child: &str, iso: Isometry3<f64>) -> TransformStamped {
        TransformStamped {
            header: Header::new(5, parent),
            child_frame_id: child.into(),
            transform: Pose::from_isometry(&iso),
        }
    }

    #[test]
    fn the_chain_composes_parent_from_child_and_staleness_counts() {
        let base_from_link = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(0.0, 0.0, 0.3));
        let link_from_tool = Isometry3::new(Vector3::new(0.2, 0.0, 0.0), Vector3::new(0.1, 0.0, 0.0));
        let mut buf = TfBuffer::default();
        assert_eq!(
            buf.insert(&TFMessage { transforms: vec![tf("base_link", "link", base_from_link)] }, 1_000, false),
            0
        );
        assert_eq!(buf.insert(&TFMessage { transforms: vec![tf("/link", "tool0", link_from_tool)] }, 0, true), 0);
        let got = buf.lookup("base_link", "tool0", 1_000, Duration::from_millis(1)).unwrap();
        let want = base_from_link * link_from_tool;
        assert!((got.base_from_hand.inverse() * want).translation.vector.norm() < 1e-12);
        assert_eq!((got.stamp_ns, got.received_ns), (5, 1_000));
        let late = buf.lookup("base_link", "tool0", 3_000_000, Duration::from_millis(1));
        assert!(matches!(late, Err(TfError::Stale { ref child, .. }) if child == "link"), "{late:?}");
        assert!(matches!(buf.lookup("base_link", "camera", 0, Duration::MAX), Err(TfError::Unknown { .. })));
        assert!(
            matches!(buf.lookup("world", "tool0", 1_000, Duration::MAX), Err(TfError::NoPath { ref root, .. }) if root == "base_link")
        );
        let bad = TransformStamped {
            transform: Pose { orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 }, ..Pose::default() },
            ..tf("a", "b", Isometry3::identity())
        };
        assert_eq!(buf.insert(&TFMessage { transforms: vec![bad] }, 0, false), 1);
    }

    fn at(stamp_ms: u64, parent: &str, child: &str, pose: Pose) -> (TFMessage, u64) {
        let header = Header::new(stamp_ms * 1_000_000, parent);
        (
            TFMessage { transforms: vec![TransformStamped { header, child_frame_id: child.into(), transform: pose }] },
            stamp_ms * 1_000_000,
        )
    }

    fn quaternion(x: f64, y: f64, z: f64, w: f64) -> Pose {
        Pose { orientation: Quaternion { x, y, z, w }, ..Pose::default() }
    }

    #[test]
    fn a_huge_or_broken_quaternion_is_refused_never_zeroed() {
        let mut buf = TfBuffer::default();
        for (i, q) in [
            quaternion(1e200, 0.0, 0.0, 0.0),
            quaternion(0.0, 0.0, 0.0, f64::MAX),
            quaternion(1e-310, 0.0, 0.0, 0.0),
            quaternion(0.0, 0.0, 0.0, 0.5),
            quaternion(f64::NAN, 0.0, 0.0, 1.0),
            quaternion(0.0, 0.0, f64::INFINITY, 1.0),
        ]
        .into_iter()
        .enumerate()
        {
            let (msg, rx) = at(i as u64 * 100, "base_link", "tool0", q);
            assert_eq!(buf.insert(&msg, rx, false), 1, "{q:?}");
        }
        let mut nan = quaternion(0.0, 0.0, 0.0, 1.0);
        nan.position.x = f64::NAN;
        let (msg, rx) = at(700, "base_link", "tool0", nan);
        assert_eq!(buf.insert(&msg, rx, false), 1);
        assert!(matches!(buf.lookup("base_link", "tool0", rx, Duration::MAX), Err(TfError::Unknown { .. })));
        assert_eq!(buf.refused(), Refused { frames: 0, non_finite: 3, quaternion: 4, jump: 0 });
        // An f32-rounded unit quaternion is normalised, exactly unit.
        let h = std::f64::consts::FRAC_1_SQRT_2 as f32 as f64;
        let (msg, rx) = at(800, "base_link", "tool0", quaternion(h, 0.0, 0.0, h));
        assert_eq!(buf.insert(&msg, rx, false), 0);
        let q = buf.lookup("base_link", "tool0", rx, Duration::MAX).unwrap().base_from_hand.rotation;
        assert!((q.norm() - 1.0).abs() < 1e-15 && (q.angle() - std::f64::consts::PI / 2.0).abs() < 1e-6, "{q:?}");
    }

    #[test]
    fn a_link_faster_than_an_arm_is_refused_and_not_used() {
        let mut buf = TfBuffer::default();
        let pose = |x: f64| Pose::from_isometry(&Isometry3::translation(x, 0.0, 0.3));
        let hand = |buf: &TfBuffer| buf.lookup("base_link", "tool0", 0, Duration::MAX).unwrap().base_from_hand;
        let (msg, rx) = at(1_000, "base_link", "tool0", pose(0.2));
        assert_eq!(buf.insert(&msg, rx, false), 0);
        // 0.5 m in 100 ms is 5 m/s: refused, the last good sample stays.
        let (msg, rx) = at(1_100, "base_link", "tool0", pose(0.7));
        assert_eq!(buf.insert(&msg, rx, false), 1);
        assert_eq!(hand(&buf).translation.vector.x, 0.2);
        // 50 mm in 100 ms is 0.5 m/s: taken.
        let (msg, rx) = at(1_200, "base_link", "tool0", pose(0.25));
        assert_eq!(buf.insert(&msg, rx, false), 0);
        assert_eq!(hand(&buf).translation.vector.x, 0.25);
        // A stamp 10 s ahead does not widen the window: the arrival is 100 ms later.
        let (mut msg, rx) = at(1_300, "base_link", "tool0", pose(0.75));
        msg.transforms[0].header.stamp = Header::new(11_300_000_000, "").stamp;
        assert_eq!(buf.insert(&msg, rx, false), 1);
        // A turn of 1 rad in 200 ms (since the last good sample) is 5 rad/s: refused.
        let turned = Pose::from_isometry(&Isometry3::new(Vector3::new(0.25, 0.0, 0.3), Vector3::new(0.0, 0.0, 1.0)));
        let (msg, rx) = at(1_400, "base_link", "tool0", turned);
        assert_eq!(buf.insert(&msg, rx, false), 1);
        assert_eq!(buf.refused().jump, 3);
        assert_eq!(hand(&buf).rotation.angle(), 0.0);
    }
}
