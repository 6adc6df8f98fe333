//! The rig: exact composition of motions without noise, odometry, bounded execution error,
//! reproducible captures, a split rig seeing what the whole one sees, depth noise, dropout and
//! quantisation.

use acr_sim::{quantise_depth, MotionNoise, NoiseConfig, Rig, RigConfig};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SMALL: (u32, u32) = (160, 120);

fn config(noise: NoiseConfig) -> RigConfig {
    RigConfig { width: SMALL.0, height: SMALL.1, noise, ..RigConfig::default() }
}

fn random_motion(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let t = Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
    let r = Vector3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
    Isometry3::new(t, r)
}

fn assert_close(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) {
    let d = a.inverse() * b;
    assert!(d.translation.vector.norm() < tol && d.rotation.angle() < tol, "{a} vs {b}");
}

/// Without noise the true pose is world_from_home * M1 * ... * Mn * X to rounding (1e-12: ten
/// products of unit quaternions and metre-scale translations lose a few ulps each).
#[test]
fn noise_free_motions_compose_exactly() {
    let mut rig = Rig::new(config(NoiseConfig::none())).expect("rig");
    let x = rig.hand_from_camera();
    assert_close(&rig.world_from_camera(), &rig.scene().default_world_from_camera(), 1e-12);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut product = Isometry3::identity();
    for _ in 0..10 {
        let m = random_motion(&mut rng);
        rig.execute(&m);
        product *= m;
    }
    assert_close(&rig.world_from_camera(), &(rig.world_from_home() * product * x), 1e-12);
    assert_close(&rig.home_from_hand_commanded(), &product, 1e-12);
    assert_close(&rig.home_from_hand(), &product, 1e-12);
}

/// Each motion's error `(before * M)^-1 * after` is at most `fraction` of |t| and of the angle,
/// plus the resolution floor (5 sigma of a 3-axis Gaussian: sqrt(3) * 5 sigma), and never zero.
#[test]
fn execution_error_stays_within_its_fraction() {
    let motion = MotionNoise::default();
    let noise = NoiseConfig { motion: Some(motion), ..NoiseConfig::none() };
    let mut rig = Rig::new(config(noise)).expect("rig");
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let floor = |sigma: f64| 5.0 * 3f64.sqrt() * sigma;
    for _ in 0..200 {
        let m = random_motion(&mut rng);
        let before = rig.home_from_hand();
        let odometry_before = rig.home_from_hand_commanded();
        rig.execute(&m);
        let err = (before * m).inverse() * rig.home_from_hand();
        let t_err = err.translation.vector.norm();
        let r_err = err.rotation.angle();
        assert!(t_err <= motion.fraction * m.translation.vector.norm() + floor(motion.translation_floor_m));
        assert!(r_err <= motion.fraction * m.rotation.angle() + floor(motion.rotation_floor_rad));
        assert!(t_err > 0.0 && r_err > 0.0);
        assert_close(&rig.home_from_hand_commanded(), &(odometry_before * m), 1e-12);
    }
}

#[test]
fn captures_are_reproducible_and_independent() {
    let mut a = Rig::new(config(NoiseConfig::default())).expect("rig");
    let mut b = Rig::new(config(NoiseConfig::default())).expect("rig");
    let (a1, b1) = (a.capture(true), b.capture(true));
    assert_eq!(a1, b1);
    let a2 = a.capture(true);
    assert_ne!(a1.0, a2.0, "image noise must differ between captures");
    let (rgb, depth) = a.capture(false);
    assert!(depth.is_none());
    assert_eq!(rgb.data.len(), (SMALL.0 * SMALL.1 * 3) as usize);
}

/// A split sim rig (`acr platform` + `acr camera`): one rig executes the motions (with their
/// errors), another of the same config is placed at the resulting true hand pose and captures.
/// Its frames are those of the whole rig (`acr sim`), bit for bit: same pose, same noise streams.
#[test]
fn a_camera_placed_at_the_platforms_true_hand_sees_what_the_whole_rig_sees() {
    let mut whole = Rig::new(config(NoiseConfig::default())).expect("rig");
    let mut platform = Rig::new(config(NoiseConfig::default())).expect("rig");
    let mut camera = Rig::new(config(NoiseConfig::default())).expect("rig");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..3 {
        let m = random_motion(&mut rng);
        whole.execute(&m);
        platform.execute(&m);
        camera.place_hand(platform.home_from_hand());
        assert_eq!(camera.world_from_camera(), whole.world_from_camera());
        assert_eq!(camera.capture(true), whole.capture(true));
    }
    assert_ne!(platform.home_from_hand(), platform.home_from_hand_commanded(), "execution errors were drawn");
}

/// Depth noise follows sigma = k z²: the measured deviation of (noisy - exact) / z² is within
/// 15 % of k (about 19 000 samples: the standard error of a deviation estimate is ~0.5 %, and
/// quantisation adds 0.06 mm rms).
#[test]
fn depth_noise_grows_with_depth_squared() {
    let k = acr_sim::DepthNoise::default().k_per_m;
    let exact = Rig::new(config(NoiseConfig::none())).expect("rig").capture(true).1.expect("depth");
    let noise = NoiseConfig { depth: Some(acr_sim::DepthNoise::default()), ..NoiseConfig::none() };
    let noisy = Rig::new(config(noise)).expect("rig").capture(true).1.expect("depth");
    let (e, n) = (exact.values(), noisy.values());
    let scaled: Vec<f64> = e
        .iter()
        .zip(&n)
        .filter(|(&a, &b)| a > 0 && b > 0)
        .map(|(&a, &b)| {
            let z = a as f64 / exact.scale;
            (b as f64 - a as f64) / exact.scale / (z * z)
        })
        .collect();
    let rms = (scaled.iter().map(|v| v * v).sum::<f64>() / scaled.len() as f64).sqrt();
    assert!((rms - k).abs() < 0.15 * k, "measured k = {rms}, configured {k}");
}

/// Dropout removes depth at discontinuities (a 4-neighbour more than 3% nearer or farther) and
/// on dark pixels, and nowhere else: judged against the same view without dropout, with a margin
/// of half a percent for the depth's 0.2 mm quantisation.
#[test]
fn dropout_marks_edges_missing() {
    let noise = NoiseConfig { dropout: Some(acr_sim::DepthDropout::default()), ..NoiseConfig::none() };
    let depth = Rig::new(config(noise)).expect("rig").capture(true).1.expect("depth");
    let (rgb, exact) = Rig::new(config(NoiseConfig::none())).expect("rig").capture(true);
    let exact = exact.expect("depth").values();
    let (w, h) = (SMALL.0 as usize, SMALL.1 as usize);
    let jump = |x: usize, y: usize| -> f64 {
        let z = exact[y * w + x] as f64;
        let mut worst: f64 = 0.0;
        for (nx, ny) in [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)] {
            if nx < w && ny < h {
                let n = exact[ny * w + nx] as f64;
                worst = worst.max(if n == 0.0 { f64::INFINITY } else { (z - n).abs() / z.min(n) });
            }
        }
        worst
    };
    let dark = |i: usize| {
        let p = &rgb.data[3 * i..3 * i + 3];
        let luma = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
        luma < 12.0 + 0.5
    };
    let values = depth.values();
    let (mut missing, mut edges) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let (i, j) = (y * w + x, jump(x, y));
            if values[i] == 0 {
                missing += 1;
                assert!(j > 0.025 || dark(i), "({x}, {y}) lost its depth: largest jump {j:.4}, not dark");
            }
            if j > 0.035 {
                edges += 1;
                assert_eq!(values[i], 0, "({x}, {y}) kept its depth across a {j:.3} jump");
            }
        }
    }
    assert!(edges > 0 && missing < w * h / 5, "{missing} of {} missing, {edges} edges", w * h);
}

#[test]
fn illumination_changes_only_after_the_first_capture() {
    let lit = NoiseConfig { illumination: Some(acr_sim::IlluminationChange::default()), ..NoiseConfig::none() };
    let mut plain = Rig::new(config(NoiseConfig::none())).expect("rig");
    let mut relit = Rig::new(config(lit)).expect("rig");
    assert_eq!(plain.capture(false).0, relit.capture(false).0);
    assert_ne!(plain.capture(false).0, relit.capture(false).0);
}

#[test]
fn quantisation_rounds_and_rejects() {
    assert_eq!(quantise_depth(0.0, 5000.0), 0);
    assert_eq!(quantise_depth(-1.0, 5000.0), 0);
    assert_eq!(quantise_depth(f64::NAN, 5000.0), 0);
    assert_eq!(quantise_depth(1.00009, 5000.0), 5000);
    assert_eq!(quantise_depth(1.00011, 5000.0), 5001);
    assert_eq!(quantise_depth(13.107, 5000.0), 65535);
    assert_eq!(quantise_depth(13.2, 5000.0), 0);
}

#[test]
fn bad_config_is_an_error() {
    assert!(Rig::new(RigConfig { depth_scale: 0.0, ..config(NoiseConfig::none()) }).is_err());
    assert!(Rig::new(RigConfig { supersampling: 0, ..config(NoiseConfig::none()) }).is_err());
    assert!(Rig::new(RigConfig { scene: "moon".into(), ..config(NoiseConfig::none()) }).is_err());
    assert!(Rig::new(RigConfig { width: 0, ..config(NoiseConfig::none()) }).is_err());
}
