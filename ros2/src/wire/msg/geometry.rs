//! `geometry_msgs` and `tf2_msgs`: poses and transforms.
//!
//! Conventions: a [`TransformStamped`] from `header.frame_id` (the parent) to `child_frame_id`
//! holds the child frame's pose in the parent, so it maps child coordinates into the parent:
//! `parent_from_child` in acr's `b_from_a` naming. A [`PoseStamped`] is the pose of a body in
//! `header.frame_id`, so `frame_from_body`. Quaternions are `x, y, z, w` (Hamilton), metres.

use nalgebra::{Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion};

use super::{cdr_struct, impl_message, Header};
use crate::wire::cdr::{CdrError, Field, Reader, Writer};

/// `geometry_msgs/Vector3` (and `Point`, the same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vector3 {
    /// Metres (or any unit, for a plain vector).
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Metres.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`, `x y z w`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    /// The `i` component.
    pub x: f64,
    /// The `j` component.
    pub y: f64,
    /// The `k` component.
    pub z: f64,
    /// The real part.
    pub w: f64,
}

impl Default for Quaternion {
    /// The `.msg` default: the identity rotation.
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/Pose`: position (a `Point`) and orientation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Where the body's origin is.
    pub position: Vector3,
    /// How the body is turned.
    pub orientation: Quaternion,
}

/// `geometry_msgs/Transform`: translation and rotation (the same layout as [`Pose`]).
pub type Transform = Pose;

impl Pose {
    /// `b_from_a` as a ROS pose of `a` in `b` (or a transform from `b` to child `a`).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Pose {
            position: Vector3 { x: t.x, y: t.y, z: t.z },
            orientation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
        }
    }

    /// The isometry, or `None` when a number is not finite or the quaternion is (near) zero;
    /// the quaternion is normalised (ROS writers send f32-rounded ones).
    pub fn to_isometry(&self) -> Option<Isometry3<f64>> {
        let (p, q) = (self.position, self.orientation);
        if ![p.x, p.y, p.z, q.x, q.y, q.z, q.w].iter().all(|v| v.is_finite()) {
            return None;
        }
        let rotation = UnitQuaternion::try_new(NaQuaternion::new(q.w, q.x, q.y, q.z), 1e-6)?;
        Some(Isometry3::from_parts(Translation3::new(p.x, p.y, p.z), rotation))
    }
}

/// Seven doubles, `x y z qx qy qz qw`, named `pose` in errors (both directions destructure the
/// whole struct, so a field cannot be left out of one).
impl Field for Pose {
    const MIN_BYTES: usize = 7 * 8;

    fn put(&self, w: &mut Writer, field: &'static str) -> Result<(), CdrError> {
        let Pose { position: Vector3 { x, y, z }, orientation: Quaternion { x: qx, y: qy, z: qz, w: qw } } = *self;
        [x, y, z, qx, qy, qz, qw].put(w, field)
    }

    fn get(r: &mut Reader<'_>, _field: &'static str) -> Result<Self, CdrError> {
        let [x, y, z, qx, qy, qz, qw] = <[f64; 7]>::get(r, "pose")?;
        Ok(Pose { position: Vector3 { x, y, z }, orientation: Quaternion { x: qx, y: qy, z: qz, w: qw } })
    }
}

cdr_struct! {
    /// `geometry_msgs/PoseStamped`: `frame_from_body`, `header.frame_id` being the frame.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct PoseStamped {
        /// When, and the frame the pose is in.
        pub header: Header,
        /// The body's pose in `header.frame_id`.
        pub pose: Pose,
    }
}

impl_message!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    |m| 88 + m.header.frame_id.len()
);

cdr_struct! {
    /// `geometry_msgs/TransformStamped`: `parent_from_child`, parent `header.frame_id`.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct TransformStamped {
        /// When, and the parent frame.
        pub header: Header,
        /// The child frame.
        pub child_frame_id: String,
        /// The child frame's pose in the parent.
        pub transform: Transform,
    }
}

impl_message!(
    TransformStamped,
    "geometry_msgs",
    "TransformStamped",
    "RIHS01_0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206",
    |m| m.payload_hint()
);

impl TransformStamped {
    fn payload_hint(&self) -> usize {
        96 + self.header.frame_id.len() + self.child_frame_id.len()
    }
}

cdr_struct! {
    /// `tf2_msgs/TFMessage`: what `/tf` and `/tf_static` carry.
    #[derive(Clone, Debug, Default, PartialEq)]
    #[allow(clippy::upper_case_acronyms)]
    pub struct TFMessage {
        /// The transforms, each from its parent to its child.
        pub transforms: Vec<TransformStamped>,
    }
}

impl_message!(
    TFMessage,
    "tf2_msgs",
    "TFMessage",
    "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    |m| 8 + m.transforms.iter().map(TransformStamped::payload_hint).sum::<usize>()
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::msg::{RosMessage, Time};

    fn map_to_base() -> TransformStamped {
        TransformStamped {
            header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "map".into() },
            child_frame_id: "base".into(),
            transform: Pose { position: Vector3 { x: 1.0, y: 2.0, z: 3.0 }, orientation: Quaternion::default() },
        }
    }

    /// 92 bytes each, as the research note lays them out (7 pad bytes in the transform, 3 in the
    /// TF message, whose count shifts the strings by 4).
    #[test]
    fn transform_golden_layout() {
        let t = map_to_base().encode().unwrap();
        assert_eq!(t.len(), 92);
        assert_eq!(&t[4 + 25..4 + 32], &[0; 7]);
        assert_eq!(&t[4 + 32..4 + 40], &1.0f64.to_le_bytes());
        let tf = TFMessage { transforms: vec![map_to_base()] }.encode().unwrap();
        assert_eq!(tf.len(), 92);
        assert_eq!(&tf[4..8], &[1, 0, 0, 0]);
        assert_eq!(TFMessage::decode(&tf).unwrap().transforms, vec![map_to_base()]);
    }

    /// The smallest TransformStamped, what a TF message's count is checked against: two empty
    /// strings and seven doubles after the stamp.
    #[test]
    fn minimum_sizes_add_up_from_the_fields() {
        assert_eq!(<TransformStamped as Field>::MIN_BYTES, 8 + 5 + 5 + 56);
        assert_eq!(<TFMessage as Field>::MIN_BYTES, 4);
    }

    #[test]
    fn isometries_round_trip_and_bad_quaternions_are_refused() {
        let iso = Isometry3::new(nalgebra::Vector3::new(0.1, -0.2, 0.3), nalgebra::Vector3::new(0.2, 0.1, -0.4));
        let back = Pose::from_isometry(&iso).to_isometry().unwrap();
        assert!((back.inverse() * iso).translation.vector.norm() < 1e-12);
        let zero = Pose { orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 }, ..Pose::default() };
        assert!(zero.to_isometry().is_none());
        let nan = Pose { position: Vector3 { x: f64::NAN, y: 0.0, z: 0.0 }, ..Pose::default() };
        assert!(nan.to_isometry().is_none());
    }
}
