//! EPnP on simulator renders against the renderer's ground truth. Bounds: noise off, the only
//! errors are depth quantisation (0.1 mm at 5000 units/m) and the renderer's sub-pixel faithfulness
//! (2x2 supersampling, < 0.5 px), averaged over hundreds of inliers: 0.05 deg and 0.5 mm. With the
//! default noise (image sigma 1.5, depth sigma 1 mm at 1 m growing with z^2, dropout), the error
//! grows with the depth noise over ~1-2 m scenes: 0.2 deg and 2 mm.
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

use acr_estimator::{estimate, EstimatorConfig, ReferenceFeatures};
use acr_protocol::{Frame, Method, PROTOCOL_VERSION};
use acr_sim::{NoiseConfig, Rig, RigConfig};
use nalgebra::{Isometry3, Vector3};

const NOISE_OFF_DEG: f64 = 0.05;
const NOISE_OFF_MM: f64 = 0.5;
const NOISE_ON_DEG: f64 = 0.2;
const NOISE_ON_MM: f64 = 2.0;

/// Estimate after `motion` on a fresh rig; returns (rotation error deg, translation error mm).
fn error_after(scene: &str, seed: u64, noise: NoiseConfig, motion: Isometry3<f64>) -> (f64, f64) {
    let mut rig = Rig::new(RigConfig { scene: scene.into(), seed, noise, ..RigConfig::default() }).unwrap();
    let world_from_ref = rig.world_from_camera();
    let (reference, _) = rig.capture(false);
    rig.execute(&motion);
    let (rgb, depth) = rig.capture(true);
    let truth = world_from_ref.inverse() * rig.world_from_camera();
    let intrinsics = rig.intrinsics().clone();
    let config = EstimatorConfig::default();
    let features = ReferenceFeatures::compute(&config, &intrinsics, &reference).unwrap();
    let frame = Frame {
        v: PROTOCOL_VERSION,
        rig: acr_protocol::RigId::from_static("s"),
        seq: 2,
        stamp_ns: 0,
        after_motion: 1,
        intrinsics,
        rgb,
        depth,
    };
    let e = estimate(&config, &features, &frame, Method::Epnp).unwrap_or_else(|e| panic!("{scene}: {e}"));
    let err = truth.inverse() * e.ref_from_cur.to_isometry();
    (err.rotation.angle().to_degrees(), err.translation.vector.norm() * 1e3)
}

fn motions() -> Vec<Isometry3<f64>> {
    vec![
        Isometry3::new(Vector3::new(0.03, -0.02, 0.04), Vector3::new(0.02, 0.08, -0.03)),
        Isometry3::new(Vector3::new(-0.06, 0.03, -0.05), Vector3::new(-0.1, 0.05, 0.12)),
    ]
}

#[test]
fn epnp_recovers_sim_poses_without_noise() {
    for (i, scene) in ["desk", "shelf", "wall"].iter().enumerate() {
        for m in motions() {
            let (deg, mm) = error_after(scene, 20 + i as u64, NoiseConfig::none(), m);
            println!("{scene} noise off: {deg:.4} deg {mm:.3} mm");
            assert!(deg < NOISE_OFF_DEG && mm < NOISE_OFF_MM, "{scene}: {deg:.4} deg {mm:.3} mm");
        }
    }
}

#[test]
fn epnp_recovers_sim_poses_with_default_noise() {
    for (i, scene) in ["desk", "shelf", "wall"].iter().enumerate() {
        for m in motions() {
            let (deg, mm) = error_after(scene, 30 + i as u64, NoiseConfig::default(), m);
            println!("{scene} default noise: {deg:.4} deg {mm:.3} mm");
            assert!(deg < NOISE_ON_DEG && mm < NOISE_ON_MM, "{scene}: {deg:.4} deg {mm:.3} mm");
        }
    }
}
