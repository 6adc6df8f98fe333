//! End-to-end: `acr` processes talking over Zenoh on loopback (127.0.0.1 only, multicast scouting
//! off), each command bounded in time. The tests built on `acr demo` and `acr bench` run one
//! process whose rig, estimator and controller share an embedded Zenoh peer; the others run each
//! agent and tool as a process of its own. Bounds: ACR-D on the sim reaches AFD < 0.5 px; at the
//! default 640x480 / ~554 px focal length, 0.5 px at 1-2 m is 1-2 mm of camera motion, so a final
//! error under 2 mm / 0.1 degree is what convergence means here.

mod support;

use acr_protocol::{keys, PlatformState, StateRequest, PROTOCOL_VERSION};
use std::time::Duration;
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(240);
const QUICK: Duration = Duration::from_secs(60);
const MAX_FINAL_ERROR_MM: f64 = 2.0;
const MAX_FINAL_ERROR_DEG: f64 = 0.1;

#[test]
fn capture_move_relocalize_across_processes() {
    let port = free_port();
    let scratch = Scratch::new("workflow");
    let mut sim_args = args(&["sim", "--rig", "t1", "--scene", "shelf", "--seed", "4", "-l"]);
    sim_args.push(format!("tcp/127.0.0.1:{port}"));
    sim_args.push("--no-multicast-scouting".into());
    let _sim = Agent::start(&sim_args);
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-test"]), connect(port)].concat());

    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "t1", "--out", &reference]), connect(port)].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    assert!(std::path::Path::new(&scratch.path("ref.json")).exists(), "intrinsics sidecar written");

    let mv = args(&["move", "--rig", "t1", "--rotate-deg", "10", "--axis", "1,2,0", "--translate-mm", "60,-30,40"]);
    let out = run(&[mv, connect(port)].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));

    let summary = scratch.path("summary.json");
    let reloc = args(&["relocalize", "--rig", "t1", "--reference", &reference, "--json", &summary]);
    let out = run(&[reloc, connect(port)].concat(), JOB_LIMIT);
    assert!(out.status.success(), "relocalize: {}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("iter  1"), "a progress line per iteration:\n{stdout}");
    let s = json(&summary);
    assert_eq!(s["strategy"], "acr-d");
    assert_eq!(s["converged"], true);
    let iterations = s["iterations"].as_u64().unwrap();
    assert!((1..=8).contains(&iterations), "ACR-D took {iterations} iterations (paper: 4-7)");
    assert!(s["final_afd_px"].as_f64().unwrap() < 0.5);
    assert!(s["final_error_mm"].as_f64().unwrap() < MAX_FINAL_ERROR_MM, "{s}");
    assert!(s["final_error_deg"].as_f64().unwrap() < MAX_FINAL_ERROR_DEG, "{s}");
    // One record per estimate: each motion's, plus the last one that found AFD under threshold.
    assert_eq!(s["history"].as_array().unwrap().len() as u64, iterations + 1);
}

fn demo(hand_eye_deg: &str, scratch: &Scratch, extra: &[&str]) -> (std::process::Output, serde_json::Value) {
    let dir = scratch.path(hand_eye_deg);
    let mut a = args(&["demo", "--out", &dir, "--hand-eye-deg", hand_eye_deg]);
    a.extend(args(extra));
    let out = run(&a, JOB_LIMIT);
    let summary = json(&format!("{dir}/summary.json"));
    (out, summary)
}

/// The paper proves convergence for hand-eye rotations under 60 degrees; 0, 15 and 45 must converge.
#[test]
fn acr_d_converges_below_sixty_degrees_of_hand_eye_rotation() {
    let scratch = Scratch::new("hand-eye");
    // At 45 degrees each iteration only shrinks the error by sqrt(2(1 - cos 45)) = 0.77, so the
    // geometry model needs 14-26 iterations: allow 40.
    for deg in ["0", "15", "45"] {
        let (out, s) = demo(deg, &scratch, &["--max-iterations", "40"]);
        assert!(out.status.success(), "hand-eye {deg} deg: {}", describe(&out));
        assert_eq!(s["converged"], true, "hand-eye {deg}: {s}");
        assert!(s["final_error_mm"].as_f64().unwrap() < MAX_FINAL_ERROR_MM, "hand-eye {deg}: {s}");
        assert!(s["final_error_deg"].as_f64().unwrap() < MAX_FINAL_ERROR_DEG, "hand-eye {deg}: {s}");
    }
}

/// Past 60 degrees the loop diverges: the job must stop by itself and say so, with the camera not
/// driven away: the bounds shrink by 0.8 per iteration and divergence stops the job after a few
/// growing steps, so the camera ends within 3x its starting error (the geometry model of the loop
/// ends within 2x over 40 seeded episodes; a runaway platform would not stop at all).
#[test]
fn acr_d_refuses_cleanly_at_seventy_five_degrees() {
    let scratch = Scratch::new("hand-eye-75");
    let (out, s) = demo("75", &scratch, &[]);
    assert!(!out.status.success(), "a 75 degree hand-eye rotation cannot converge: {}", describe(&out));
    assert_eq!(s["converged"], false);
    // It stopped itself on divergence (AFD rising over the window), not by running out of
    // iterations or by an error.
    assert_eq!(s["stop_reason"]["kind"], "diverging", "{}", s["stop_reason"]);
    let first = &s["history"][0];
    let start_mm = first["true_error_mm"].as_f64().unwrap();
    let end_mm = s["final_error_mm"].as_f64().unwrap();
    assert!(end_mm <= start_mm * 3.0, "camera driven away: {start_mm:.1} mm -> {end_mm:.1} mm");
}

#[test]
fn sim_render_writes_a_view() {
    let scratch = Scratch::new("render");
    let dir = scratch.path("view");
    let out = run(&args(&["sim", "render", "--scene", "wall", "--seed", "2", "--no-noise", "--out", &dir]), QUICK);
    assert!(out.status.success(), "{}", describe(&out));
    let cam = json(&format!("{dir}/camera.json"));
    assert_eq!(cam["width"], 640);
    assert_eq!(cam["height"], 480);
    assert_eq!(cam["depth_scale"], 5000.0);
    assert_eq!(cam["world_from_camera"]["rotation_xyzw"].as_array().unwrap().len(), 4);
    for f in ["rgb.png", "depth.png"] {
        assert!(std::fs::metadata(format!("{dir}/{f}")).unwrap().len() > 1000, "{f}");
    }
}

#[test]
fn a_motion_past_the_limits_is_refused_and_nothing_moves() {
    let port = free_port();
    let mut sim_args = args(&["sim", "--rig", "t2", "-l"]);
    sim_args.push(format!("tcp/127.0.0.1:{port}"));
    sim_args.push("--no-multicast-scouting".into());
    let _sim = Agent::start(&sim_args);
    let client = Client::connect(port);
    let state = |client: &Client| {
        let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id("t2") };
        client.ask::<_, PlatformState>(&keys::platform_state(&rig_id("t2")), &req, QUICK).expect("a state")
    };
    let before = state(&client);
    let far = args(&["move", "--rig", "t2", "--translate-mm", "900,0,0"]);
    let out = run(&[far, connect(port)].concat(), QUICK);
    assert!(!out.status.success(), "a 900 mm step is over the 500 mm limit: {}", describe(&out));
    // Refused for the step, not for anything else (a lease, a rate, a stale epoch).
    assert!(String::from_utf8_lossy(&out.stderr).contains("refused (step_too_large)"), "{}", describe(&out));
    let after = state(&client);
    assert_eq!(after.motions_executed, before.motions_executed, "nothing was executed");
    assert_eq!(after.hand_pose, before.hand_pose, "the hand did not move");
    let bad_rig = args(&["move", "--rig", "T2/x", "--translate-mm", "1,0,0"]);
    let out = run(&[bad_rig, connect(port)].concat(), QUICK);
    assert!(!out.status.success(), "a rig id that would break a key is refused: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("rig id \"T2/x\""), "says why: {}", describe(&out));
}

/// A client speaking the protocol directly (as a client in another language would) gets typed
/// errors for garbage, an unknown reference and a frame without depth, and the estimator keeps
/// serving: a valid request after them is answered with an estimate.
#[test]
fn estimator_answers_bad_requests_with_typed_errors_and_keeps_serving() {
    use acr_net::{query, ZenohArgs};
    use acr_protocol::*;

    let port = free_port();
    let mut est = args(&["estimator", "--id", "e-bad", "-l"]);
    est.push(format!("tcp/127.0.0.1:{port}"));
    est.push("--no-multicast-scouting".into());
    let _estimator = Agent::start(&est);
    // Reference and current frame from an in-process sim rig, 2 degrees / 20 mm apart.
    let mut rig = acr_sim::Rig::new(acr_sim::RigConfig { seed: 3, ..Default::default() }).unwrap();
    let (rgb, _) = rig.capture(false);
    rig.execute(&nalgebra::Isometry3::new(
        nalgebra::Vector3::new(0.02, 0.0, 0.0),
        nalgebra::Vector3::y() * 2f64.to_radians(),
    ));
    let (cur_rgb, cur_depth) = rig.capture(true);
    let intrinsics = rig.intrinsics().clone();

    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let client = ZenohArgs {
            connect: connect(port)[1..2].to_vec(),
            no_multicast_scouting: true,
            mode: Some("client".into()),
            ..Default::default()
        };
        let session = client.open().await.unwrap();
        let timeout = Duration::from_secs(30);
        let estimate_key = keys::estimator_estimate();

        // Garbage bytes on the estimate key.
        let replies =
            session.get(estimate_key.expr()).payload(vec![0xde, 0xad, 0xbe, 0xef]).timeout(timeout).await.unwrap();
        let reply =
            tokio::time::timeout(timeout, replies.recv_async()).await.expect("a reply in time").expect("a reply");
        let err = reply.result().expect_err("garbage is refused");
        let err: EstimateError = decode(&err.payload().to_bytes()).expect("a typed error");
        assert_eq!(err.code, EstimateErrorCode::Malformed, "{err}");

        // A frame against a reference that was never registered.
        let frame = Frame {
            v: PROTOCOL_VERSION,
            rig: rig_id("x"),
            seq: 1,
            stamp_ns: 0,
            after_motion: 0,
            intrinsics: intrinsics.clone(),
            rgb: rgb.clone(),
            depth: None,
        };
        let unknown = EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: "0".repeat(64),
            method: Method::Epnp,
            frame: frame.clone(),
            prediction: None,
        };
        let r = query::<_, Estimate, EstimateError>(&session, &estimate_key, &unknown, timeout).await.unwrap();
        assert_eq!(r.unwrap_err().code, EstimateErrorCode::UnknownReference);

        // Register the view, then ask for EPnP on a frame without depth: no_depth, never a pose.
        let hash = reference_hash(&intrinsics, &rgb);
        let reg = ReferenceRegistration { v: PROTOCOL_VERSION, hash: hash.clone(), intrinsics, image: rgb };
        let r = query::<_, ReferenceRegistered, EstimateError>(
            &session,
            &keys::estimator_reference(&hash).unwrap(),
            &reg,
            timeout,
        )
        .await
        .unwrap();
        assert!(r.expect("registered").features > 100);
        let no_depth = EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: hash.clone(),
            method: Method::Epnp,
            frame: frame.clone(),
            prediction: None,
        };
        let r = query::<_, Estimate, EstimateError>(&session, &estimate_key, &no_depth, timeout).await.unwrap();
        assert_eq!(r.unwrap_err().code, EstimateErrorCode::NoDepth);

        // Still serving: a proper RGB-D frame gets an estimate.
        let good = Frame { seq: 2, rgb: cur_rgb, depth: cur_depth, ..frame };
        // A prediction made for another reference is refused, typed, whatever the frame.
        let foreign = Prediction { reference: "1".repeat(64), ref_from_cur: acr_protocol::Pose::IDENTITY };
        let ok = EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: hash,
            method: Method::Epnp,
            frame: good,
            prediction: None,
        };
        let mismatched = EstimateRequest { prediction: Some(foreign), ..ok.clone() };
        let r = query::<_, Estimate, EstimateError>(&session, &estimate_key, &mismatched, timeout).await.unwrap();
        assert_eq!(r.unwrap_err().code, EstimateErrorCode::PredictionMismatch);
        let e = query::<_, Estimate, EstimateError>(&session, &estimate_key, &ok, timeout)
            .await
            .unwrap()
            .expect("an estimate");
        assert!(e.inliers >= 20 && e.afd_px > 1.0, "a 2 degree / 20 mm move is seen: {e:?}");
        session.close().await.unwrap();
    });
}

/// acr-dx learns the hand-eye transform from its own motions: at 75 degrees, where ACR-D must
/// refuse, it converges (the geometry model needs 4-5 iterations; 8 leaves room for noise), and a
/// second job on the same rig, warm-started from the saved profile, needs fewer iterations.
#[test]
fn acr_dx_converges_at_seventy_five_degrees_and_its_profile_shortens_the_next_job() {
    let scratch = Scratch::new("acr-dx");
    let profiles = scratch.path("profiles");
    let run_job = |name: &str| {
        let dir = scratch.path(name);
        let a =
            args(&["demo", "--out", &dir, "--strategy", "acr-dx", "--hand-eye-deg", "75", "--profile-dir", &profiles]);
        let out = run(&a, JOB_LIMIT);
        assert!(out.status.success(), "{name}: {}", describe(&out));
        json(&format!("{dir}/summary.json"))
    };
    let cold = run_job("cold");
    assert_eq!(cold["converged"], true, "{cold}");
    let cold_iterations = cold["iterations"].as_u64().unwrap();
    assert!(cold_iterations <= 8, "acr-dx cold took {cold_iterations} iterations");
    assert!(cold["final_error_mm"].as_f64().unwrap() < MAX_FINAL_ERROR_MM, "{cold}");
    assert!(std::path::Path::new(&format!("{profiles}/rigs/demo/hand_eye.json")).exists(), "profile saved");
    let warm = run_job("warm");
    assert_eq!(warm["converged"], true, "{warm}");
    let warm_iterations = warm["iterations"].as_u64().unwrap();
    assert!(warm_iterations < cold_iterations, "warm start {warm_iterations} vs cold {cold_iterations}");
}

/// What helps a person on their first run: `--version` says which build this is, a missing
/// reference image points at `acr capture`, and the example rig configuration comes out of the
/// binary (a robot has no checkout) and is a valid rig configuration.
#[test]
fn the_cli_says_which_build_it_is_and_what_to_do_next() {
    let out = run(&args(&["--version"]), QUICK);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("full build"), "{}", describe(&out));

    let scratch = Scratch::new("no-reference");
    let missing = scratch.path("ref.png");
    let out = run(&args(&["relocalize", "--rig", "r1", "--reference", &missing]), QUICK);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("acr capture --rig RIG --out"), "suggests acr capture: {}", describe(&out));
    assert_eq!(err.matches("No such file").count(), 0, "the cause once, in words: {err}");

    let out = run(&args(&["ops", "rig-config"]), QUICK);
    assert!(out.status.success(), "{}", describe(&out));
    let file = scratch.path("rig.toml");
    std::fs::write(&file, &out.stdout).unwrap();
    acr_ops::rig_config::load(Some(std::path::Path::new(&file))).expect("the printed example is a valid rig config");
}

/// `acr bench` with the real estimator runs every strategy end to end (the baselines ACR-B and
/// ACR-H run nowhere else against the estimator): one small perturbation (5 degrees, 45 mm), each
/// strategy converges (AFD < 0.5 px within 30 iterations: the baselines' bisection and
/// homography steps need more than ACR-D's 4-7). ACR-D, acr-dx and ACR-B end within the e2e error
/// bounds; ACR-H's homography takes the desk for a plane, so its sub-pixel AFD leaves millimetres
/// (measured 5.7 mm, 0.29 deg): held to 10 mm and 0.5 deg.
#[test]
fn bench_runs_every_strategy_with_the_real_estimator() {
    let scratch = Scratch::new("bench-strategies");
    let suite = scratch.path("suite.toml");
    std::fs::write(
        &suite,
        "[[scenario]]\nscene = \"desk\"\nseed = 5\nrotate_deg = 5.0\naxis = [0.0, 1.0, 0.3]\ntranslate_mm = [30.0, -20.0, 25.0]\n",
    )
    .unwrap();
    let report = scratch.path("bench.json");
    let strategies = ["acr-d", "acr-dx", "acr-b", "acr-h"];
    let a = args(&["bench", "--suite", &suite, "--strategies", &strategies.join(","), "--max-iterations", "30"]);
    let out = run(&[a, args(&["--json", &report])].concat(), JOB_LIMIT);
    assert!(out.status.success(), "bench: {}", describe(&out));
    let episodes = json(&report)["episodes"].as_array().cloned().expect("episodes");
    let ran: Vec<&str> = episodes.iter().map(|e| e["strategy"].as_str().unwrap()).collect();
    assert_eq!(ran, strategies);
    for e in &episodes {
        assert_eq!(e["converged"], true, "{e}");
        assert!(e["final_afd_px"].as_f64().unwrap() < 0.5, "{e}");
        let (mm, deg) = if e["strategy"] == "acr-h" { (10.0, 0.5) } else { (MAX_FINAL_ERROR_MM, MAX_FINAL_ERROR_DEG) };
        assert!(e["final_error_mm"].as_f64().unwrap() < mm, "{e}");
        assert!(e["final_error_deg"].as_f64().unwrap() < deg, "{e}");
        assert!(!e["estimates"].as_array().unwrap().is_empty(), "the estimator answered: {e}");
    }
}
