#[path = "../tests/common/mod.rs"]
mod common;
use acr_estimator::*;
use acr_protocol::Method;
use std::time::Instant;

fn run_fr1(name: &str, cfg: &EstimatorConfig, k: &acr_protocol::Intrinsics, frames: &[common::TumFrame]) {
    let t = Instant::now();
    let r = ReferenceFeatures::compute(cfg, k, &frames[0].frame.rgb).unwrap();
    let rt = t.elapsed().as_secs_f64()*1e3;
    let mut degs = vec![]; let mut mms = vec![]; let mut ms=0.0; let mut s = String::new();
    for f in &frames[1..] {
        match estimate(cfg, &r, &f.frame, Method::Epnp) {
            Ok(e) => { let (d, m) = common::pose_error(&e.ref_from_cur.to_isometry(), &common::truth(&frames[0], f));
                degs.push(d); mms.push(m); ms += e.timings.total_ms; s += &format!(" {:.2}/{:.1}({} {:.0}/{:.0}/{:.0}/{:.0})", d, m, e.inliers, e.timings.detect_ms, e.timings.match_ms, e.timings.solve_ms, e.timings.refine_ms); }
            Err(e) => { s += &format!(" ERR {}", e); degs.push(99.0); mms.push(999.0);}
        }
    }
    let mut d2 = degs.clone(); d2.sort_by(f64::total_cmp); let mut m2 = mms.clone(); m2.sort_by(f64::total_cmp);
    println!("{name:24} med {:.2}deg {:.1}mm worst {:.2} {:.1} | ref {:.0}ms est {:.0}ms | {} feats |{}", (d2[3]+d2[4])/2.0, (m2[3]+m2[4])/2.0, d2[7], m2[7], rt, ms/8.0, r.features.len(), s);
}

fn run_fr3(name: &str, cfg: &EstimatorConfig, frames: &[common::TumFrame]) {
    let mut ok = 0; let mut s = String::new(); let mut ms = 0.0;
    for i in 0..21 {
        let r = match ReferenceFeatures::compute(cfg, &frames[i].frame.intrinsics, &frames[i].frame.rgb) { Ok(r)=>r, Err(e)=>{ s+=&format!(" RERR {e}"); continue}};
        match estimate_with_inliers(cfg, &r, &frames[i+1].frame, Method::Epnp) {
            Ok((e, inl)) => { let sp = spread2(&inl.reference_px); let fp = estimate(cfg, &r, &frames[i+1].frame, Method::FivePoint).map(|f| (f.ref_from_cur.to_isometry().rotation.inverse() * e.ref_from_cur.to_isometry().rotation).angle().to_degrees()).unwrap_or(-1.0);
              s += &format!(" [{:.0},{:.0} 5p{:.1}]", sp.0, sp.1, fp); let (d, m) = common::pose_error(&e.ref_from_cur.to_isometry(), &common::truth(&frames[i], &frames[i+1]));
                if d <= 5.0 && m <= 100.0 { ok += 1 } else { s += "W!" }; ms += e.timings.total_ms; s += &format!(" {:.1}/{:.0}({}/{} {:.2})", d, m, e.inliers, e.matches, e.reprojection_rms_px); }
            Err(e) => { s += &format!(" E:{:?}", e.code); }
        }
    }
    let wrong = s.matches("W!").count();
    println!("fr3 {name:28} ok {ok}/21 wrong {wrong} {:.0}ms", ms/21.0);
}

fn spread2(p: &[[f64;2]]) -> (f64, f64) {
    let n = p.len() as f64; let mx = p.iter().map(|q| q[0]).sum::<f64>()/n; let my = p.iter().map(|q| q[1]).sum::<f64>()/n;
    let mut c = nalgebra::Matrix2::<f64>::zeros();
    for q in p { let d = nalgebra::Vector2::new(q[0]-mx, q[1]-my); c += d*d.transpose()/n; }
    let e = c.symmetric_eigenvalues(); (e.min().sqrt(), e.max().sqrt())
}
fn main() {
    let root = common::data_root().unwrap();
    let k = common::fr1_intrinsics();
    let fr1 = common::fr1_desk(&root, &k);
    let mut k0 = k.clone(); k0.distortion.clear();
    let fr1nd = common::fr1_desk(&root, &k0);
    let d = EstimatorConfig::default();
    let which = std::env::args().nth(1).unwrap_or_default();
    if which.contains('1') {
    run_fr1("default", &d, &k, &fr1);
    for (n, mu) in [(1000usize, false), (1500, false), (2000, false), (1500, true)] {
    run_fr1(&format!("orb{n} m{mu}"), &EstimatorConfig{detector: Detector::Orb{features:n}, mutual_check: mu, ..d.clone()}, &k, &fr1);
    }
    run_fr1("sift1000", &EstimatorConfig{detector: Detector::Sift{features:1000}, sift_contrast_threshold: 0.04, mutual_check: false, ..d.clone()}, &k, &fr1);
    }
    if which.contains('3') {
    let fr3 = common::fr3_cabinet(&root, 22);
    for mu in [true, false] { for f in [3u32, 5] { for r in [0.8, 0.85, 0.9] { for mi in [13usize, 15, 20] {
      let c = EstimatorConfig{orb_fast_threshold: f, ratio: r, mutual_check: mu, min_inliers: mi, min_matches: mi, ..EstimatorConfig::low_texture()};
      run_fr3(&format!("mu{mu} f{f} r{r} mi{mi}"), &c, &fr3);
    }}}}
    }
}
