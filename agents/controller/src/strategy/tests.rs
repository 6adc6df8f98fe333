//! Unit tests of the strategies and their shared rules.

use super::*;

/// Exact arithmetic on f64 bounds: products of a few factors agree to ~1e-15 relative.
const EXACT: f64 = 1e-12;

fn obs(rotation_vector: Vector3<f64>, translation: Vector3<f64>, afd_px: f64) -> Observation {
    Observation { ref_from_cur: Isometry3::new(translation, rotation_vector), metric: true, afd_px, inliers: 100 }
}

/// An estimate `ref_from_cur` whose correction `inverse(P_A)` is (rotation_vector, translation).
fn obs_correction(rotation_vector: Vector3<f64>, translation: Vector3<f64>, afd_px: f64) -> Observation {
    Observation {
        ref_from_cur: Isometry3::new(translation, rotation_vector).inverse(),
        metric: true,
        afd_px,
        inliers: 100,
    }
}

fn bounds(d: &Decision) -> (f64, f64) {
    match d {
        Decision::Move { rotation_bound_rad, translation_bound_m, .. } => (*rotation_bound_rad, *translation_bound_m),
        other => panic!("expected a move, got {other:?}"),
    }
}

fn motion(d: &Decision) -> Isometry3<f64> {
    match d {
        Decision::Move { hand_motion, .. } => *hand_motion,
        other => panic!("expected a move, got {other:?}"),
    }
}

#[test]
fn acr_d_first_bounds_are_twice_the_first_estimate_and_the_first_motion_is_unclipped() {
    let theta0 = 4_f64.to_radians();
    let t0 = 0.05;
    let o = obs(Vector3::new(0.0, theta0, 0.0), Vector3::new(t0, 0.0, 0.0), 10.0);
    let mut d = AcrD::new(StrategyConfig::default());
    let first = d.step(&o);
    let (phi, tau) = bounds(&first);
    assert!((phi - 2.0 * theta0).abs() < EXACT && (tau - 2.0 * t0).abs() < EXACT);
    // Bounds at twice the estimate leave the first motion whole: exactly inverse(P_A).
    let m = motion(&first) * o.ref_from_cur;
    assert!(m.translation.vector.norm() < EXACT && m.rotation.angle() < EXACT);
}

#[test]
fn acr_d_bounds_shrink_by_lambda_per_iteration_down_to_the_floors() {
    let cfg = StrategyConfig { max_iterations: 100, divergence_window: 100, ..StrategyConfig::default() };
    let o = obs(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.2), 10.0);
    let (phi0, tau0) = (0.2, 0.4);
    let mut d = AcrD::new(cfg.clone());
    for k in 0..60 {
        let (phi, tau) = bounds(&d.step(&o));
        let expect_phi = (phi0 * cfg.lambda.powi(k)).max(cfg.phi_min_rad);
        let expect_tau = (tau0 * cfg.lambda.powi(k)).max(cfg.tau_min_m);
        assert!((phi - expect_phi).abs() <= EXACT * phi0, "phi at {k}: {phi} vs {expect_phi}");
        assert!((tau - expect_tau).abs() <= EXACT * tau0, "tau at {k}: {tau} vs {expect_tau}");
    }
    // 0.2 rad * 0.8^59 ~ 4e-7 rad is far under the 1.7e-4 rad floor: both floors were reached.
    let (phi, tau) = bounds(&d.step(&o));
    assert_eq!((phi, tau), (cfg.phi_min_rad, cfg.tau_min_m));
}

#[test]
fn clipping_keeps_axis_and_direction() {
    let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
    let dir = Vector3::new(-0.3, 0.4, 1.2).normalize();
    let m = Isometry3::new(dir * 0.2, axis * 20_f64.to_radians());
    let (phi, tau) = (5_f64.to_radians(), 0.01);
    let c = clip_motion(&m, phi, tau);
    assert!((c.rotation.angle() - phi).abs() < EXACT);
    assert!((c.translation.vector.norm() - tau).abs() < EXACT);
    assert!((c.rotation.scaled_axis().normalize().dot(&axis) - 1.0).abs() < EXACT);
    assert!((c.translation.vector.normalize().dot(&dir) - 1.0).abs() < EXACT);
    // Within the bounds nothing changes.
    let small = clip_motion(&c, 1.0, 1.0);
    assert!((small.translation.vector - c.translation.vector).norm() < EXACT);
    assert!(small.rotation.angle_to(&c.rotation) < EXACT);
}

#[test]
fn afd_under_threshold_converges() {
    let mut d = AcrD::new(StrategyConfig::default());
    let got = d.step(&obs(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.01, 0.0, 0.0), 0.49));
    assert!(matches!(got, Decision::Converged { reason: StopReason::AfdBelowThreshold { .. } }), "{got:?}");
}

#[test]
fn estimate_below_resolution_converges() {
    let cfg = StrategyConfig::default();
    let mut d = AcrD::new(cfg.clone());
    let tiny = obs(
        Vector3::new(0.0, 0.0, cfg.resolution_rotation_rad * 0.9),
        Vector3::new(cfg.resolution_translation_m * 0.9, 0.0, 0.0),
        2.0,
    );
    let got = d.step(&tiny);
    assert!(matches!(got, Decision::Converged { reason: StopReason::BelowResolution { .. } }), "{got:?}");
    // Only the rotation under the resolution is not enough.
    let mut d = AcrD::new(cfg.clone());
    let half = obs(Vector3::zeros(), Vector3::new(cfg.resolution_translation_m * 2.0, 0.0, 0.0), 2.0);
    assert!(matches!(d.step(&half), Decision::Move { .. }));
}

#[test]
fn max_iterations_gives_up_after_exactly_that_many_motions() {
    let cfg = StrategyConfig { max_iterations: 7, ..StrategyConfig::default() };
    let mut d = AcrD::new(cfg);
    let o = obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 0.03, 0.0), 5.0);
    for _ in 0..7 {
        assert!(matches!(d.step(&o), Decision::Move { .. }));
    }
    assert_eq!(d.step(&o), Decision::GiveUp { reason: StopReason::MaxIterations { iterations: 7 } });
}

#[test]
fn rising_afd_gives_up_after_the_divergence_window() {
    let o = |afd| obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 0.03, 0.0), afd);
    let mut d = AcrD::new(StrategyConfig::default());
    for afd in [4.0, 5.0, 6.0] {
        assert!(matches!(d.step(&o(afd)), Decision::Move { .. }), "rises so far < 3 at {afd}");
    }
    let got = d.step(&o(7.0));
    assert_eq!(got, Decision::GiveUp { reason: StopReason::Diverging { rises: 3, afd_px: 7.0 } });
    // A dip resets the count: 4 5 6 5.5 6 7 has at most two rises in a row.
    let mut d = AcrD::new(StrategyConfig::default());
    for afd in [4.0, 5.0, 6.0, 5.5, 6.0, 7.0] {
        assert!(matches!(d.step(&o(afd)), Decision::Move { .. }), "at {afd}");
    }
}

#[test]
fn acr_d_refuses_a_direction_only_estimate() {
    let mut o = obs(Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), 5.0);
    o.metric = false;
    assert_eq!(AcrD::new(StrategyConfig::default()).step(&o), Decision::GiveUp { reason: StopReason::NotMetric });
}

#[test]
fn acr_b_halves_step_on_direction_flip_and_angle_bound_on_axis_flip() {
    let cfg = StrategyConfig::default();
    let mut b = AcrB::new(cfg.clone());
    let x = Vector3::x();
    let z = Vector3::z();
    let big = 20_f64.to_radians();
    // First: full step along the direction, rotation clipped to the 5 degree bound.
    let first = b.step(&obs_correction(z * big, x, 10.0));
    let m = motion(&first);
    assert!((m.translation.vector - x * cfg.initial_step_m).norm() < EXACT);
    assert!((m.rotation.angle() - cfg.initial_angle_bound_rad).abs() < EXACT);
    // Same direction and axis: nothing halves.
    assert_eq!(bounds(&b.step(&obs_correction(z * big, x, 9.0))), (cfg.initial_angle_bound_rad, cfg.initial_step_m));
    // Translation flips, axis does not: only S halves.
    let (phi, s) = bounds(&b.step(&obs_correction(z * big, -x, 8.0)));
    assert_eq!((phi, s), (cfg.initial_angle_bound_rad, cfg.initial_step_m / 2.0));
    // Axis flips, translation does not: only the angle bound halves.
    let (phi, s) = bounds(&b.step(&obs_correction(-z * big, -x, 7.0)));
    assert_eq!((phi, s), (cfg.initial_angle_bound_rad / 2.0, cfg.initial_step_m / 2.0));
    // A small rotation inside the bound is applied whole.
    let small = 0.5_f64.to_radians();
    let m = motion(&b.step(&obs_correction(-z * small, -x, 6.0)));
    assert!((m.rotation.angle() - small).abs() < EXACT);
}

#[test]
fn acr_b_stops_when_step_and_angle_bound_are_below_resolution() {
    let cfg = StrategyConfig { max_iterations: 100, divergence_window: 100, ..StrategyConfig::default() };
    let mut b = AcrB::new(cfg.clone());
    let mut sign = 1.0;
    // Alternate direction and axis every iteration: both halve each time after the first.
    // 30 mm / 2^10 < 0.05 mm and 5 deg / 2^10 < 0.005 deg, so the 11th observation stops.
    for i in 0..11 {
        let d = b.step(&obs_correction(Vector3::z() * 0.1 * sign, Vector3::x() * sign, 5.0));
        sign = -sign;
        if i < 10 {
            assert!(matches!(d, Decision::Move { .. }), "iteration {i}: {d:?}");
        } else {
            assert!(matches!(d, Decision::GiveUp { reason: StopReason::StepsExhausted { .. } }), "{d:?}");
        }
    }
}

#[test]
fn acr_h_applies_a_fixed_fraction_of_the_correction() {
    let cfg = StrategyConfig::default();
    let mut h = AcrH::new(cfg.clone());
    let rv = Vector3::new(0.0, 0.1, 0.0);
    let t = Vector3::new(0.02, 0.0, 0.04);
    for afd in [9.0, 8.0] {
        let m = motion(&h.step(&obs_correction(rv, t, afd)));
        assert!((m.rotation.scaled_axis() - rv * cfg.homography_gain).norm() < EXACT);
        assert!((m.translation.vector - t * cfg.homography_gain).norm() < EXACT);
    }
}

#[test]
fn strategies_by_name_need_their_methods() {
    let cfg = StrategyConfig::default();
    for (name, method) in
        [("acr-d", Method::Epnp), ("acr-dx", Method::Epnp), ("acr-b", Method::FivePoint), ("acr-h", Method::Homography)]
    {
        let s = strategy_by_name(name, &cfg).expect("known strategy");
        assert_eq!((s.name(), s.method()), (name, method));
    }
    assert!(matches!(strategy_by_name("acr-x", &cfg), Err(StrategyError::Unknown { .. })));
    let bad = StrategyConfig { lambda: 1.0, ..cfg };
    assert!(matches!(strategy_by_name("acr-d", &bad), Err(StrategyError::InvalidConfig { field: "lambda", .. })));
}

#[test]
fn decisions_serialize_with_tagged_reasons() {
    let d = Decision::GiveUp { reason: StopReason::MaxIterations { iterations: 30 } };
    let json = serde_json::to_value(&d).expect("serializable");
    assert_eq!(
        json,
        serde_json::json!({"decision": "give_up", "reason": {"kind": "max_iterations", "iterations": 30}})
    );
    let m = Decision::Move { hand_motion: Isometry3::identity(), rotation_bound_rad: 0.1, translation_bound_m: 0.2 };
    let json = serde_json::to_value(&m).expect("serializable");
    assert_eq!(json["hand_motion"]["rotation_xyzw"], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    let cfg: StrategyConfig = serde_json::from_str(r#"{"lambda": 0.7}"#).expect("partial config");
    assert_eq!((cfg.lambda, cfg.max_iterations), (0.7, 30));
}
