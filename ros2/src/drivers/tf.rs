//! A TF buffer: the latest transform of every child frame from `/tf` and `/tf_static`, and the
//! pose of one frame in another through the tree. A TF transform is `parent_from_child` (it
//! maps child coordinates into the parent), so the chain from `hand` up to `base` composes
//! `base_from_hand = base_from_a * a_from_b * ... * x_from_hand`.

use std::collections::HashMap;
use std::time::Duration;

use nalgebra::Isometry3;
use thiserror::Error;

use crate::wire::msg::TFMessage;

/// Frames between a hand and its base, at most (a loop in a broken tree stops here).
const MAX_DEPTH: usize = 64;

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
}

impl TfBuffer {
    /// Take every transform of `msg`, received at `received_ns`; returns how many were refused
    /// (non-finite numbers, a zero quaternion, an empty frame name).
    pub fn insert(&mut self, msg: &TFMessage, received_ns: u64, is_static: bool) -> usize {
        let mut refused = 0;
        for t in &msg.transforms {
            let (parent, child) = (t.header.frame_id.trim_start_matches('/'), t.child_frame_id.trim_start_matches('/'));
            match t.transform.to_isometry() {
                Some(iso) if !parent.is_empty() && !child.is_empty() && parent != child => {
                    let link = Link {
                        parent: parent.to_string(),
                        parent_from_child: iso,
                        stamp_ns: t.header.stamp.as_ns(),
                        received_ns,
                        is_static,
                    };
                    self.links.insert(child.to_string(), link);
                }
                _ => refused += 1,
            }
        }
        refused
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
    use crate::wire::msg::{Header, Pose, TransformStamped};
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
            transform: Pose {
                orientation: crate::wire::msg::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 },
                ..Pose::default()
            },
            ..tf("a", "b", Isometry3::identity())
        };
        assert_eq!(buf.insert(&TFMessage { transforms: vec![bad] }, 0, false), 1);
    }
}
