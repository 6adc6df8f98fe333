//! `geometry_msgs` and `tf2_msgs`: poses and transforms.
//!
//! Conventions: a [`TransformStamped`] from `header.frame_id` (the parent) to `child_frame_id`
//! holds the child frame's pose in the parent, so it maps child coordinates into the parent:
//! `parent_from_child` in acr's `b_from_a` naming. A [`PoseStamped`] is the pose of a body in
//! `header.frame_id`, so `frame_from_body`. Quaternions are `x, y, z, w` (Hamilton), metres.

use nalgebra::{Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion};

use super::{impl_message, ros_type, Header};
use crate::cdr::{CdrError, Reader, Writer};

/// `geometry_msgs/Vector3` (and `Point`, the same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Quaternion`, `x y z w`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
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
    pub position: Vector3,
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

    fn write(&self, w: &mut Writer) {
        let (p, q) = (self.position, self.orientation);
        for v in [p.x, p.y, p.z, q.x, q.y, q.z, q.w] {
            w.f64(v);
        }
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let [x, y, z, qx, qy, qz, qw] = r.f64_array::<7>("pose")?;
        Ok(Pose { position: Vector3 { x, y, z }, orientation: Quaternion { x: qx, y: qy, z: qz, w: qw } })
    }
}

/// `geometry_msgs/PoseStamped`: `frame_from_body`, `header.frame_id` being the frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

ros_type!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
);
impl_message!(PoseStamped);

impl PoseStamped {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        self.pose.write(w);
        Ok(())
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(PoseStamped { header: Header::read_fields(r)?, pose: Pose::read(r)? })
    }

    fn payload_hint(&self) -> usize {
        88 + self.header.frame_id.len()
    }
}

/// `geometry_msgs/TransformStamped`: `parent_from_child`, parent `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

ros_type!(
    TransformStamped,
    "geometry_msgs",
    "TransformStamped",
    "RIHS01_0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206"
);
impl_message!(TransformStamped);

impl TransformStamped {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        w.string("child_frame_id", &self.child_frame_id)?;
        self.transform.write(w);
        Ok(())
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(TransformStamped {
            header: Header::read_fields(r)?,
            child_frame_id: r.string("child_frame_id")?,
            transform: Pose::read(r)?,
        })
    }

    fn payload_hint(&self) -> usize {
        96 + self.header.frame_id.len() + self.child_frame_id.len()
    }
}

/// `tf2_msgs/TFMessage`: what `/tf` and `/tf_static` carry.
#[derive(Clone, Debug, Default, PartialEq)]
#[allow(clippy::upper_case_acronyms)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

ros_type!(
    TFMessage,
    "tf2_msgs",
    "TFMessage",
    "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
);
impl_message!(TFMessage);

/// The smallest CDR a TransformStamped can take: two empty strings and seven doubles.
const MIN_TRANSFORM_BYTES: usize = 8 + 5 + 5 + 56;

impl TFMessage {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        w.seq("transforms", &self.transforms, |w, t| t.write_fields(w))
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(TFMessage { transforms: r.seq("transforms", MIN_TRANSFORM_BYTES, TransformStamped::read_fields)? })
    }

    fn payload_hint(&self) -> usize {
        8 + self.transforms.iter().map(TransformStamped::payload_hint).sum::<usize>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{RosMessage, Time};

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
