//! scratch
use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig};
use acr_controller::{run_job, AcrDx, JobConfig, JobReport, Strategy, StrategyConfig, AcrD};

fn episode(strategy: &mut dyn Strategy, angle: f64, seed: u64) -> JobReport { ep(strategy, angle, seed, seed) }
fn ep(strategy: &mut dyn Strategy, angle: f64, seed: u64, start: u64) -> JobReport {
    let model = GeometryModel::new(ModelConfig::new(hand_eye(angle, seed), start), random_start(start + 1000));
    let mut rig = ModelRig::new("model", model);
    let job = JobConfig { retry_delay_ms: 0, ..JobConfig::after(0) };
    let rt = tokio::runtime::Builder::new_current_thread().build().unwrap();
    let mut r = rt.block_on(run_job(&mut rig, "model", strategy, &job));
    rig.fill_truth(&mut r);
    r
}

#[test]
fn scratch() {
    for angle in [0.0, 15.0, 30.0, 45.0, 59.0, 75.0, 90.0] {
        let mut d = vec![]; let mut dx = vec![]; let mut warm = vec![]; let mut fails = vec![];
        for seed in 0..40 {
            let mut s = AcrD::new(StrategyConfig::default());
            let r = episode(&mut s, angle, seed);
            d.push(if r.converged { r.iterations } else { 99 });
            let mut s = AcrDx::new(StrategyConfig::default());
            let r = episode(&mut s, angle, seed);
            dx.push(if r.converged { r.iterations } else { 99 });
            if r.iterations >= 6 { eprintln!("{angle} seed {seed}: {:?}", r.history.iter().map(|h| (h.afd_px, h.true_error_deg.unwrap(), h.true_error_mm.unwrap())).collect::<Vec<_>>()); eprintln!("   {}", s.hand_eye_status()); }
            if !r.converged { fails.push((seed, r.stop_reason.to_string(), s.hand_eye_status().to_string())); }
            if let Some(est) = s.hand_eye() {
                let xt = hand_eye(angle, seed); let xe = est.hand_from_camera();
                let (er, et) = (xt.rotation.angle_to(&xe.rotation).to_degrees(), (xt.translation.vector - xe.translation.vector).norm()*1e3);
                if er > 0.3 || et > 5.0 { eprintln!("BADX {angle} {seed}: {er:.3} deg {et:.1} mm {est} iters {}", r.iterations); }
                let mut w = AcrDx::with_hand_eye(StrategyConfig::default(), est);
                let r = ep(&mut w, angle, seed, seed + 500);
                warm.push(if r.converged { r.iterations } else { 99 });
                if r.iterations >= 4 { eprintln!("WARM {angle} seed {seed}: {:?}", r.history.iter().map(|h| (h.afd_px, h.true_error_deg.unwrap(), h.true_error_mm.unwrap())).collect::<Vec<_>>()); eprintln!("   {}", w.hand_eye_status()); }
            } else { warm.push(98); }
        }
        for v in [&mut d, &mut dx, &mut warm] { v.sort(); }
        eprintln!("{angle}: d {:?}\n    dx {:?}\n    warm {:?}", d, dx, warm);
        for f in fails.iter().take(3) { eprintln!("   fail {f:?}"); }
    }
}
