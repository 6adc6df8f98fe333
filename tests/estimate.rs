//! `acr estimate`, as a user runs it on their own frames, with no tuning flags, on real RGB-D
//! data against ground truth: frames of the TUM RGB-D benchmark (Sturm, Engelhard, Endres,
//! Burgard, Cremers, "A Benchmark for the Evaluation of RGB-D SLAM Systems", IROS 2012; TUM,
//! Creative Commons Attribution) in ../shared/data/tum. Missing data fails under CI=true.
//!
//! Bounds: fr1_desk 0->1..8 median <= 0.6 deg / 8 mm and worst <= 1.5 deg / 25 mm (the
//! estimator's own targets, agents/estimator/tests/tum.rs); fr3_cabinet keyframes, consecutive
//! pairs 5-17 degrees apart on strongly compressed images whose ground truth is good to 1-3 cm:
//! at least 20 of 21 within 5 deg / 100 mm, and every other pair a typed error (never a wrong
//! pose).

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

mod support;

use std::time::Duration;

use acr_testdata::{parse_pose as pose, root as data_root};
use nalgebra::Isometry3;
use support::*;

const LIMIT: Duration = Duration::from_secs(120);
const FR1: &str = "517.3,516.5,318.6,255.3";
const FR1_DISTORTION: &str = "0.2624,-0.9531,-0.0054,0.0026,1.1633";
const FR3: &str = "535.4,539.2,320.1,247.6";
/// The error codes an estimate may fail with on a real frame that is valid.
const TYPED: [&str; 5] = ["too_few_features", "too_few_matches", "too_few_inliers", "no_depth", "degenerate"];

/// (rotation deg, translation mm) of an `acr estimate` line's pose against the truth.
fn error(line: &serde_json::Value, truth: &Isometry3<f64>) -> (f64, f64) {
    let t: Vec<f64> =
        line["ref_from_cur"]["translation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let q: Vec<f64> =
        line["ref_from_cur"]["rotation_xyzw"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let estimate = pose(&[t[0], t[1], t[2], q[0], q[1], q[2], q[3]]);
    let d = truth.inverse() * estimate;
    (d.rotation.angle().to_degrees(), (estimate.translation.vector - truth.translation.vector).norm() * 1e3)
}

fn lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

fn median(v: &[f64]) -> f64 {
    acr_bench::median(v.to_vec())
}

#[test]
fn acr_estimate_on_fr1_desk_meets_the_accuracy_targets() {
    let Some(root) = data_root() else { return };
    let captures = acr_testdata::fr1_desk(&root);
    let files: Vec<(String, String)> =
        captures.iter().map(|c| (c.rgb.display().to_string(), c.depth.display().to_string())).collect();
    let gt: Vec<Isometry3<f64>> = captures.iter().map(|c| c.world_from_camera).collect();
    assert_eq!((files.len(), gt.len()), (9, 9));
    let mut a = args(&["estimate", "--reference", &files[0].0, "--intrinsics", FR1, "--distortion", FR1_DISTORTION]);
    for (rgb, depth) in &files[1..] {
        a.extend(args(&["--rgb", rgb, "--depth", depth]));
    }
    let out = run(&a, LIMIT);
    assert!(out.status.success(), "every frame estimated: {}", describe(&out));
    let lines = lines(&out);
    assert_eq!(lines.len(), 8);
    let (mut deg, mut mm) = (Vec::new(), Vec::new());
    for (k, line) in lines.iter().enumerate() {
        assert_eq!(line["ok"], true, "0->{}: {line}", k + 1);
        assert_eq!((line["profile"].as_str(), line["path"].as_str()), (Some("default"), Some("full")), "{line}");
        let (d, m) = error(line, &(gt[0].inverse() * gt[k + 1]));
        println!("0->{}: {d:.2} deg {m:.1} mm", k + 1);
        deg.push(d);
        mm.push(m);
    }
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!("median {:.2} deg {:.1} mm, worst {:.2} deg {:.1} mm", median(&deg), median(&mm), worst(&deg), worst(&mm));
    assert!(median(&deg) <= 0.6 && median(&mm) <= 8.0, "median {:.2} deg {:.1} mm", median(&deg), median(&mm));
    assert!(worst(&deg) <= 1.5 && worst(&mm) <= 25.0, "worst {:.2} deg {:.1} mm", worst(&deg), worst(&mm));
}

/// Intrinsics that are there but unusable (NaN, a negative focal length) are `bad_intrinsics`;
/// an all-zero camera matrix (an uncalibrated camera) is `missing_intrinsics`, with the fix.
#[test]
fn bad_and_missing_intrinsics_are_told_apart() {
    let Some(root) = data_root() else { return };
    let captures = acr_testdata::fr1_desk(&root);
    let (reference, frame) = (&captures[0], &captures[1]);
    let cases = [
        ("nan,516.5,318.6,255.3", "bad_intrinsics"),
        ("-517.3,516.5,318.6,255.3", "bad_intrinsics"),
        ("0,0,318.6,255.3", "missing_intrinsics"),
    ];
    for (intrinsics, code) in cases {
        let k = format!("--intrinsics={intrinsics}");
        let a = args(&[
            "estimate",
            "--reference",
            &reference.rgb.display().to_string(),
            "--rgb",
            &frame.rgb.display().to_string(),
            "--depth",
            &frame.depth.display().to_string(),
            &k,
        ]);
        let out = run(&a, LIMIT);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(code), "{intrinsics}: expected {code}: {}", describe(&out));
    }
}

#[test]
fn acr_estimate_on_fr3_cabinet_estimates_twenty_of_twenty_one_pairs_without_flags() {
    const PAIRS: usize = 21;
    let Some(root) = data_root() else { return };
    let captures = acr_testdata::fr3_cabinet(&root, PAIRS + 1);
    assert_eq!(captures.len(), PAIRS + 1);
    let gt: Vec<Isometry3<f64>> = captures.iter().map(|c| c.world_from_camera).collect();
    let rgb = |i: usize| captures[i].rgb.display().to_string();
    let depth = |i: usize| captures[i].depth.display().to_string();
    let mut within = 0;
    for i in 0..PAIRS {
        let a = args(&[
            "estimate",
            "--reference",
            &rgb(i),
            "--rgb",
            &rgb(i + 1),
            "--depth",
            &depth(i + 1),
            "--intrinsics",
            FR3,
        ]);
        let out = run(&a, LIMIT);
        let lines = lines(&out);
        assert_eq!(lines.len(), 1, "{i}->{}: {}", i + 1, describe(&out));
        let line = &lines[0];
        if line["ok"] == true {
            assert!(out.status.success());
            let (deg, mm) = error(line, &(gt[i].inverse() * gt[i + 1]));
            println!("{i}->{}: {deg:.2} deg {mm:.1} mm by {}", i + 1, line["profile"]);
            assert!(deg <= 5.0 && mm <= 100.0, "{i}->{}: a wrong pose, {deg:.2} deg {mm:.1} mm: {line}", i + 1);
            within += 1;
        } else {
            assert_eq!(out.status.code(), Some(1), "a failed frame exits 1");
            let code = line["error"].as_str().unwrap_or_default();
            assert!(TYPED.contains(&code), "{i}->{}: untyped failure {line}", i + 1);
            println!("{i}->{}: {code}", i + 1);
        }
    }
    println!("{within} of {PAIRS} within 5 deg / 100 mm");
    assert!(within >= 20, "only {within} of {PAIRS}");
}
