//! Hand-eye calibration from the motions a job makes anyway. A commanded hand motion `M` and the
//! camera motion `C` it caused satisfy `M X = X C` with `X = hand_from_camera` (both motions
//! `before_from_after`); [`solve_hand_eye`] fits `X` by least squares and refuses degenerate sets.

use std::fmt;

use acr_protocol::Pose;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Fewest motion pairs a fit without a prior needs: one pair leaves `X` free about its axis.
pub const MIN_SAMPLES: usize = 2;

/// A prior enters a fit as three exact pairs rotating this far about the camera's axes, about
/// the size of the motions a job learns from (start offsets of 3-10 degrees)...
const PRIOR_SAMPLE_ANGLE_DEG: f64 = 5.0;
/// ...together weighted as this many pairs, however many it came from: a profile from a few
/// small motions is imprecise (t_X to centimetres), and a rig drifts, so this job's pairs dominate.
const PRIOR_WEIGHT: f64 = 1.0;

/// A learned hand-eye transform, as saved in a rig profile ([`crate::profile`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandEyeEstimate {
    /// `X`: the camera's pose in the hand frame.
    pub hand_from_camera: Pose,
    /// Motion pairs behind the fit, a prior's included.
    pub samples: u32,
    /// RMS over this job's pairs of the rotation (radians) and translation (metres) by which
    /// `M X` and `X C` disagree.
    pub residual_rad: f64,
    /// ... and translation (metres).
    pub residual_m: f64,
}

impl HandEyeEstimate {
    /// `X` as an isometry.
    pub fn hand_from_camera(&self) -> Isometry3<f64> {
        self.hand_from_camera.to_isometry()
    }
}

/// One motion and its effect: the hand motion sent and the camera motion the estimates before
/// and after it reveal (`inverse(P_i) * P_{i+1}` with `P = ref_from_cur`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionPair {
    /// `hand_before_from_hand_after`, as commanded (after bounding).
    pub hand: Isometry3<f64>,
    /// `cam_before_from_cam_after`, as estimated.
    pub camera: Isometry3<f64>,
}

/// When a set of pairs is rich and consistent enough to trust its fit.
#[derive(Clone, Debug, PartialEq)]
pub struct HandEyeLimits {
    /// Pairs rotating less than this carry no axis; a fit needs rotating pairs.
    pub min_rotation_rad: f64,
    /// Least second singular value of the stacked unit rotation axes of the rotating pairs:
    /// `sqrt(1 - |cos gamma|)` for two axes `gamma` apart, so 0.25 is about 20 degrees.
    pub min_axis_spread: f64,
    /// Largest RMS residuals accepted, rotation (radians) and translation (metres).
    pub max_residual_rad: f64,
    /// ... and translation (metres).
    pub max_residual_m: f64,
}

impl Default for HandEyeLimits {
    /// Estimates carry ~0.02 deg / 0.3 mm of noise, so a camera motion from two of them ~0.03 deg
    /// / 0.4 mm per axis. A 1 degree motion then fixes its axis to ~2 degrees; residuals of
    /// consistent pairs stay under 0.1 deg / 2 mm in the model, so 0.5 deg / 5 mm flags a camera
    /// that slipped, a platform that did not execute what it acknowledged, or a wrong prior.
    fn default() -> Self {
        HandEyeLimits {
            min_rotation_rad: 1_f64.to_radians(),
            min_axis_spread: 0.25,
            max_residual_rad: 0.5_f64.to_radians(),
            max_residual_m: 5e-3,
        }
    }
}

/// Why no fit was made or trusted.
#[derive(Clone, Debug, Error, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum HandEyeError {
    /// Too few motion pairs.
    #[error("{samples} motion pairs, at least {required} needed")]
    TooFewSamples {
        /// Pairs given.
        samples: usize,
        /// Pairs needed.
        required: usize,
    },
    /// No pair rotates enough to show an axis.
    #[error(
        "no motion rotates enough (largest {:.3} deg, need {:.3} deg): translations alone leave X unobservable",
        largest_rad.to_degrees(),
        min_rad.to_degrees()
    )]
    NoRotation {
        /// The largest rotation of a pair, radians.
        largest_rad: f64,
        /// The least rotation needed, radians.
        min_rad: f64,
    },
    /// The rotation axes are too close to parallel.
    #[error("rotation axes too close to parallel: spread {axis_spread:.3} < {min_axis_spread}")]
    ParallelAxes {
        /// The spread of the axes.
        axis_spread: f64,
        /// The least spread needed.
        min_axis_spread: f64,
    },
    /// The best fit leaves residuals above the limits.
    #[error(
        "pairs disagree with every X: residual {:.3} deg / {:.2} mm (limits {:.3} deg / {:.2} mm)",
        residual_rad.to_degrees(),
        residual_m * 1e3,
        max_residual_rad.to_degrees(),
        max_residual_m * 1e3
    )]
    Inconsistent {
        /// RMS rotation residual, radians.
        residual_rad: f64,
        /// RMS translation residual, metres.
        residual_m: f64,
        /// Largest rotation residual accepted, radians.
        max_residual_rad: f64,
        /// Largest translation residual accepted, metres.
        max_residual_m: f64,
    },
}

/// Least-squares `X` from `pairs` and a `prior` (weighted as `PRIOR_WEIGHT` pairs).
///
/// Rotation (Park–Martin): `log(R_M) = R_X log(R_C)`, solved for `R_X` by Kabsch's SVD over the
/// rotation vectors. Translation: `(R_M - I) t_X = R_X t_C - t_M`, stacked and solved by normal
/// equations. Without a prior the pairs must rotate about two distinct axes; a prior spans all
/// three, so with one the checks are skipped, and the residual check then rejects a prior the
/// pairs contradict.
pub fn solve_hand_eye(
    pairs: &[MotionPair],
    prior: Option<&HandEyeEstimate>,
    limits: &HandEyeLimits,
) -> Result<HandEyeEstimate, HandEyeError> {
    let axis_spread = match prior {
        Some(p) if pairs.is_empty() => return Ok(p.clone()),
        Some(_) => None,
        None => Some(check_excitation(pairs, limits)?),
    };
    let weighted: Vec<(MotionPair, f64)> =
        pairs.iter().map(|p| (*p, 1.0)).chain(prior.into_iter().flat_map(prior_pairs)).collect();
    let rotation = fit_rotation(&weighted);
    let translation = fit_translation(&weighted, &rotation).ok_or(HandEyeError::ParallelAxes {
        axis_spread: axis_spread.unwrap_or(0.0),
        min_axis_spread: limits.min_axis_spread,
    })?;
    let x = Isometry3::from_parts(Translation3::from(translation), rotation);
    let (residual_rad, residual_m) = residuals(pairs, &x);
    if residual_rad > limits.max_residual_rad || residual_m > limits.max_residual_m {
        return Err(HandEyeError::Inconsistent {
            residual_rad,
            residual_m,
            max_residual_rad: limits.max_residual_rad,
            max_residual_m: limits.max_residual_m,
        });
    }
    Ok(HandEyeEstimate {
        hand_from_camera: Pose::from_isometry(&x),
        samples: pairs.len() as u32 + prior.map_or(0, |p| p.samples),
        residual_rad,
        residual_m,
    })
}

/// The pairs' rotation axes span at least two directions; returns their spread.
fn check_excitation(pairs: &[MotionPair], limits: &HandEyeLimits) -> Result<f64, HandEyeError> {
    if pairs.len() < MIN_SAMPLES {
        return Err(HandEyeError::TooFewSamples { samples: pairs.len(), required: MIN_SAMPLES });
    }
    let rotations: Vec<Vector3<f64>> = pairs.iter().map(|p| p.hand.rotation.scaled_axis()).collect();
    let largest_rad = rotations.iter().map(|r| r.norm()).fold(0.0, f64::max);
    if largest_rad < limits.min_rotation_rad {
        return Err(HandEyeError::NoRotation { largest_rad, min_rad: limits.min_rotation_rad });
    }
    let axis_spread = axis_spread(rotations.iter().filter(|r| r.norm() >= limits.min_rotation_rad).copied());
    if axis_spread < limits.min_axis_spread {
        return Err(HandEyeError::ParallelAxes { axis_spread, min_axis_spread: limits.min_axis_spread });
    }
    Ok(axis_spread)
}

/// Second singular value of the stacked unit axes of `rotation_vectors` (sign-blind): 0 when
/// they are all parallel, `sqrt(1 - |cos gamma|)` for two axes `gamma` apart.
pub fn axis_spread(rotation_vectors: impl IntoIterator<Item = Vector3<f64>>) -> f64 {
    let scatter: Matrix3<f64> =
        rotation_vectors.into_iter().filter_map(|r| r.try_normalize(0.0)).map(|a| a * a.transpose()).sum();
    let mut eigenvalues: Vec<f64> = scatter.symmetric_eigenvalues().iter().copied().collect();
    eigenvalues.sort_by(|a, b| b.total_cmp(a));
    eigenvalues[1].max(0.0).sqrt()
}

/// Three exact pairs for the prior's `X`, rotating the camera about its axes, weighted so they
/// count as [`PRIOR_WEIGHT`] pairs together.
fn prior_pairs(prior: &HandEyeEstimate) -> impl Iterator<Item = (MotionPair, f64)> {
    let x = prior.hand_from_camera();
    let weight = PRIOR_WEIGHT / 3.0;
    let angle = PRIOR_SAMPLE_ANGLE_DEG.to_radians();
    [Vector3::x(), Vector3::y(), Vector3::z()].into_iter().map(move |axis| {
        let camera = Isometry3::rotation(axis * angle);
        (MotionPair { hand: x * camera * x.inverse(), camera }, weight)
    })
}

/// `R_X` maximising `sum w (log R_M)^T R_X (log R_C)` (Kabsch), a proper rotation even when the
/// axes span only a plane.
fn fit_rotation(pairs: &[(MotionPair, f64)]) -> UnitQuaternion<f64> {
    let h: Matrix3<f64> = pairs
        .iter()
        .map(|(p, w)| p.camera.rotation.scaled_axis() * p.hand.rotation.scaled_axis().transpose() * *w)
        .sum();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { unreachable!("svd(true, true) computes both factors") };
    // Singular values are sorted descending: flip the least significant direction if needed.
    let flip =
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, (v_t.transpose() * u.transpose()).determinant().signum()));
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(v_t.transpose() * flip * u.transpose()))
}

/// `t_X` solving `(R_M - I) t_X = R_X t_C - t_M` in the weighted least-squares sense; `None`
/// when the system is singular (no two distinct rotation axes).
fn fit_translation(pairs: &[(MotionPair, f64)], rotation: &UnitQuaternion<f64>) -> Option<Vector3<f64>> {
    let (normal, rhs) = pairs.iter().fold((Matrix3::zeros(), Vector3::zeros()), |(n, r), (p, w)| {
        let a = p.hand.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let b = rotation * p.camera.translation.vector - p.hand.translation.vector;
        (n + a.transpose() * a * *w, r + a.transpose() * b * *w)
    });
    normal.cholesky().map(|c| c.solve(&rhs))
}

/// RMS over the non-empty `pairs` of the rotation angle and translation length of `(X C)^-1 M X`.
fn residuals(pairs: &[MotionPair], x: &Isometry3<f64>) -> (f64, f64) {
    let (sum_rad, sum_m) = pairs.iter().fold((0.0, 0.0), |(sr, sm), p| {
        let error = (x * p.camera).inverse() * p.hand * x;
        (sr + error.rotation.angle().powi(2), sm + error.translation.vector.norm_squared())
    });
    let n = pairs.len() as f64;
    ((sum_rad / n).sqrt(), (sum_m / n).sqrt())
}

impl fmt::Display for HandEyeEstimate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.hand_from_camera();
        write!(
            f,
            "X rotates {:.2} deg, offset {:.1} mm, from {} pairs, residual {:.3} deg / {:.2} mm",
            x.rotation.angle().to_degrees(),
            x.translation.vector.norm() * 1e3,
            self.samples,
            self.residual_rad.to_degrees(),
            self.residual_m * 1e3
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal, UnitSphere};

    fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        Vector3::from(UnitSphere.sample(rng))
    }

    fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal) * sigma)
    }

    fn random_x(rng: &mut ChaCha8Rng, angle_deg: f64) -> Isometry3<f64> {
        Isometry3::new(unit(rng) * 0.09, unit(rng) * angle_deg.to_radians())
    }

    /// `n` pairs like a job's: camera motions of 3-10 degrees and 50-200 mm, the hand's from the
    /// true `x`, the camera's seen through estimate noise (per axis, as a difference of two estimates).
    fn pairs(rng: &mut ChaCha8Rng, x: &Isometry3<f64>, n: usize, noise: (f64, f64)) -> Vec<MotionPair> {
        (0..n)
            .map(|_| {
                let angle = rng.random_range(3.0_f64..10.0).to_radians();
                let length = rng.random_range(0.05..0.2);
                let camera = Isometry3::new(unit(rng) * length, unit(rng) * angle);
                let hand = x * camera * x.inverse();
                let seen = Isometry3::new(
                    camera.translation.vector + gaussian(rng, noise.1 * 2_f64.sqrt()),
                    camera.rotation.scaled_axis() + gaussian(rng, noise.0 * 2_f64.sqrt()),
                );
                MotionPair { hand, camera: seen }
            })
            .collect()
    }

    fn errors(fit: &HandEyeEstimate, x: &Isometry3<f64>) -> (f64, f64) {
        let got = fit.hand_from_camera();
        (got.rotation.angle_to(&x.rotation), (got.translation.vector - x.translation.vector).norm())
    }

    #[test]
    fn noise_free_pairs_give_x_exactly() {
        let limits = HandEyeLimits::default();
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let angle = rng.random_range(0.0..180.0);
            let x = random_x(&mut rng, angle);
            let n = 2 + seed as usize % 4;
            let fit = solve_hand_eye(&pairs(&mut rng, &x, n, (0.0, 0.0)), None, &limits).expect("well posed");
            let (rad, m) = errors(&fit, &x);
            assert!(rad < 1e-9 && m < 1e-9, "seed {seed}: {rad} rad, {m} m");
            assert!(fit.residual_rad < 1e-9 && fit.residual_m < 1e-9 && fit.samples == n as u32);
        }
    }

    #[test]
    fn noisy_pairs_give_x_within_what_the_noise_allows() {
        // 0.02 deg / 0.3 mm per estimate; 3-10 degree motions fix the rotation to a few tenths of
        // a degree, but the lever arm only to centimetres: t_X is divided by the rotation angle
        // (~0.1 rad). Measured over 200 seeds with 3 pairs: at most 1.33 deg and 86 mm; with 8,
        // 0.40 deg and 7 mm. Allow 1.5x.
        let noise = (0.02_f64.to_radians(), 0.3e-3);
        let limits = HandEyeLimits::default();
        for (n, max_deg, max_mm) in [(3, 2.0, 130.0), (8, 0.6, 11.0)] {
            let (mut worst_deg, mut worst_mm) = (0.0_f64, 0.0_f64);
            for seed in 0..200 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let angle = rng.random_range(0.0..180.0);
                let x = random_x(&mut rng, angle);
                let fit = solve_hand_eye(&pairs(&mut rng, &x, n, noise), None, &limits).expect("consistent");
                let (rad, m) = errors(&fit, &x);
                worst_deg = worst_deg.max(rad.to_degrees());
                worst_mm = worst_mm.max(m * 1e3);
            }
            eprintln!("{n} noisy pairs: worst {worst_deg:.3} deg, {worst_mm:.1} mm");
            assert!(worst_deg < max_deg && worst_mm < max_mm, "{n} pairs: {worst_deg} deg, {worst_mm} mm");
        }
    }

    #[test]
    fn degenerate_sets_are_refused_with_their_reason() {
        let limits = HandEyeLimits::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = random_x(&mut rng, 40.0);
        let pair = |camera: Isometry3<f64>| MotionPair { hand: x * camera * x.inverse(), camera };
        let one = [pair(Isometry3::new(Vector3::x() * 0.1, Vector3::y() * 0.1))];
        assert_eq!(
            solve_hand_eye(&one, None, &limits),
            Err(HandEyeError::TooFewSamples { samples: 1, required: MIN_SAMPLES })
        );
        let translations =
            [Vector3::x(), Vector3::y(), Vector3::z()].map(|t| pair(Isometry3::translation(t.x, t.y, t.z)));
        assert!(matches!(solve_hand_eye(&translations, None, &limits), Err(HandEyeError::NoRotation { .. })));
        // Same axis, both senses, different angles and translations: X is free about that axis.
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let parallel = [0.1, -0.05, 0.2].map(|a| pair(Isometry3::new(Vector3::new(a, 0.02, -a), axis * a)));
        let err = solve_hand_eye(&parallel, None, &limits).expect_err("parallel");
        assert!(matches!(err, HandEyeError::ParallelAxes { axis_spread, .. } if axis_spread < 1e-6), "{err:?}");
        // A rotating pair besides pure translations is still one axis.
        let mixed = [translations[0], parallel[0]];
        assert!(matches!(solve_hand_eye(&mixed, None, &limits), Err(HandEyeError::ParallelAxes { .. })));
    }

    #[test]
    fn pairs_from_two_different_rigs_are_inconsistent() {
        let limits = HandEyeLimits::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (x, other) = (random_x(&mut rng, 30.0), random_x(&mut rng, 60.0));
        let mut mixed = pairs(&mut rng, &x, 3, (0.0, 0.0));
        mixed.extend(pairs(&mut rng, &other, 3, (0.0, 0.0)));
        let err = solve_hand_eye(&mixed, None, &limits).expect_err("no single X");
        assert!(matches!(err, HandEyeError::Inconsistent { .. }), "{err:?}");
        assert!(err.to_string().contains("disagree"), "{err}");
    }

    #[test]
    fn a_prior_fills_in_what_one_pair_leaves_open_and_a_wrong_one_is_refused() {
        let limits = HandEyeLimits::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x = random_x(&mut rng, 70.0);
        let one = pairs(&mut rng, &x, 1, (0.0, 0.0));
        let estimate = |x: &Isometry3<f64>| HandEyeEstimate {
            hand_from_camera: Pose::from_isometry(x),
            samples: 3,
            residual_rad: 1e-4,
            residual_m: 1e-4,
        };
        // A prior 0.3 deg / 5 mm off, refined by one exact pair: consistent, and no worse.
        let near = Isometry3::new(Vector3::new(0.005, 0.0, 0.0), Vector3::z() * 0.3_f64.to_radians()) * x;
        let fit = solve_hand_eye(&one, Some(&estimate(&near)), &limits).expect("consistent prior");
        let (rad, m) = errors(&fit, &x);
        assert!(rad <= 0.3_f64.to_radians() + 1e-9 && m <= 5e-3 + 1e-9 && fit.samples == 4, "{rad} rad, {m} m");
        // With no new pair the prior is the fit.
        assert_eq!(solve_hand_eye(&[], Some(&estimate(&near)), &limits), Ok(estimate(&near)));
        // A prior 30 degrees off (the camera was remounted) contradicts two pairs.
        let remounted = Isometry3::rotation(Vector3::x() * 30_f64.to_radians()) * x;
        let two = pairs(&mut rng, &x, 2, (0.0, 0.0));
        let err = solve_hand_eye(&two, Some(&estimate(&remounted)), &limits).expect_err("stale prior");
        assert!(matches!(err, HandEyeError::Inconsistent { .. }), "{err:?}");
    }

    #[test]
    fn axis_spread_is_zero_for_parallel_axes_and_one_for_perpendicular() {
        let spread = |v: &[Vector3<f64>]| axis_spread(v.iter().copied());
        assert!(spread(&[Vector3::x(), -Vector3::x() * 3.0]) < 1e-12);
        assert!((spread(&[Vector3::x(), Vector3::y() * 0.1]) - 1.0).abs() < 1e-12);
        let gamma = 20_f64.to_radians();
        let tilted = Vector3::new(gamma.cos(), gamma.sin(), 0.0);
        assert!((spread(&[Vector3::x(), tilted]) - (1.0 - gamma.cos()).sqrt()).abs() < 1e-12);
        assert_eq!(spread(&[Vector3::zeros()]), 0.0);
    }
}
