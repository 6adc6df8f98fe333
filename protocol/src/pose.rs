//! Rigid transforms on the wire.
//!
//! A [`Pose`] named `b_from_a` maps coordinates expressed in frame `a` into frame `b`:
//! `p_b = b_from_a * p_a`. Equivalently it is the pose of frame `a` seen from frame `b`.
//! Chains read right to left by eye: `c_from_a = c_from_b * b_from_a`.
//! Translation in metres, rotation as a unit quaternion in `[x, y, z, w]` order (Hamilton).
//! Camera frames follow the OpenCV convention: x right, y down, z forward.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::ValidationError;

/// How far a wire quaternion's norm may stray from 1 before it is rejected. Encoders write
/// normalised f64 quaternions (error ~1e-16); 1e-6 leaves room for clients that compute in f32.
pub const UNIT_QUATERNION_TOLERANCE: f64 = 1e-6;

/// A rigid transform `b_from_a` (see the module docs for the convention).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation in metres: the origin of frame `a` expressed in frame `b`.
    pub translation: [f64; 3],
    /// Unit quaternion `[x, y, z, w]` rotating frame-`a` vectors into frame `b`.
    pub rotation_xyzw: [f64; 4],
}

impl Pose {
    /// No motion.
    pub const IDENTITY: Pose = Pose { translation: [0.0; 3], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] };

    /// The pose of a nalgebra isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let q = iso.rotation.quaternion();
        let t = iso.translation.vector;
        Pose { translation: [t.x, t.y, t.z], rotation_xyzw: [q.i, q.j, q.k, q.w] }
    }

    /// The transform as a nalgebra isometry (the quaternion is renormalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        let [tx, ty, tz] = self.translation;
        Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// From a rotation vector (axis * angle, radians) and a translation (metres).
    pub fn from_axis_angle(rotation_vector: Vector3<f64>, translation: Vector3<f64>) -> Self {
        Self::from_isometry(&Isometry3::new(translation, rotation_vector))
    }

    /// Rotation angle in radians, in [0, pi].
    pub fn angle(&self) -> f64 {
        self.to_isometry().rotation.angle()
    }

    /// Translation length in metres.
    pub fn distance(&self) -> f64 {
        Vector3::from(self.translation).norm()
    }

    /// Finite numbers and a unit quaternion.
    pub fn validate(&self) -> Result<(), ValidationError> {
        if !self.translation.iter().chain(&self.rotation_xyzw).all(|v| v.is_finite()) {
            return Err(ValidationError::NonFinite { field: "pose" });
        }
        let norm = self.rotation_xyzw.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(ValidationError::NonUnitQuaternion { norm });
        }
        Ok(())
    }
}

impl From<Isometry3<f64>> for Pose {
    fn from(iso: Isometry3<f64>) -> Self {
        Pose::from_isometry(&iso)
    }
}

impl From<&Pose> for Isometry3<f64> {
    fn from(p: &Pose) -> Self {
        p.to_isometry()
    }
}
