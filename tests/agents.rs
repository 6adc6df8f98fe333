//! Camera and platform as their own processes (`acr camera`, `acr platform`) over Zenoh on loopback
//! (127.0.0.1 only, multicast scouting off), and the platform limits of a rig configuration file.
//! Every command is bounded in time; every agent is killed when its test ends.

mod support;

use std::time::Duration;

use acr_protocol::*;
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(240);
const QUICK: Duration = Duration::from_secs(60);
const ANSWER: Duration = Duration::from_secs(20);
/// As in e2e.rs: ACR-D stops at AFD < 0.5 px, which at 640x480 (~554 px focal length) and 1-2 m
/// is 1-2 mm of camera motion; a split rig renders from the same true pose, so the same bound.
const MAX_FINAL_ERROR_MM: f64 = 2.0;
const MAX_FINAL_ERROR_DEG: f64 = 0.1;

fn state(client: &Client, rig: &str) -> PlatformState {
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id(rig) };
    client.ask(&keys::platform_state(&rig_id(rig)), &req, ANSWER).expect("a platform state")
}

/// zenohd, the sim rig split in two processes (platform owning the true hand pose, camera
/// rendering from it), an estimator, and the capture / move / relocalize tools: ACR-D converges,
/// the true error (the camera's own `sim/truth`, from the platform's true hand pose) is under the
/// e2e bound, and the platform executed every motion id once: the perturbation plus one per
/// iteration. Both agents exit 0 on SIGINT / SIGTERM.
#[test]
fn split_sim_camera_and_platform_relocalize_through_zenohd() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let rig_args = args(&["--rig", "s1", "--driver", "sim", "--scene", "shelf", "--seed", "4"]);
    let mut platform = Watched::start(&[args(&["platform"]), rig_args.clone(), z.clone()].concat());
    let mut camera = Watched::start(&[args(&["camera"]), rig_args, z.clone()].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-split"]), z.clone()].concat());
    let scratch = Scratch::new("split");

    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "s1", "--out", &reference]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "s1", "--rotate-deg", "10", "--axis", "1,2,0", "--translate-mm", "60,-30,40"]);
    let out = run(&[mv, z.clone()].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));

    let summary = scratch.path("summary.json");
    let reloc = args(&["relocalize", "--rig", "s1", "--reference", &reference, "--json", &summary]);
    let out = run(&[reloc, z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "relocalize: {}", describe(&out));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    let iterations = s["iterations"].as_u64().unwrap();
    assert!((1..=8).contains(&iterations), "ACR-D took {iterations} iterations (paper: 4-7)");
    assert!(
        s["final_error_mm"].as_f64().expect("true error from the split camera's sim/truth") < MAX_FINAL_ERROR_MM,
        "{s}"
    );
    assert!(s["final_error_deg"].as_f64().unwrap() < MAX_FINAL_ERROR_DEG, "{s}");

    let client = Client::connect(port);
    let st = state(&client, "s1");
    assert_eq!(st.motions_executed, 1 + iterations, "each motion id executed once: {st:?}");
    assert_eq!(st.last_motion, 1 + iterations, "{st:?}");
    // The platform owns the true pose: the odometry plus every motion's execution error.
    let req = SimHandRequest { v: PROTOCOL_VERSION, rig: rig_id("s1") };
    let hand: SimHand = client.ask(&keys::sim_hand(&rig_id("s1")), &req, ANSWER).expect("sim/hand");
    assert_eq!(hand.last_motion, st.last_motion);
    let slip = st.hand_pose.to_isometry().inverse() * hand.home_from_hand.to_isometry();
    assert!(slip.translation.vector.norm() > 0.0, "motion noise is on: the true pose is not the odometry");

    // Both agents shut down cleanly on a signal.
    platform.signal("INT");
    camera.signal("TERM");
    for (name, agent) in [("platform", &mut platform), ("camera", &mut camera)] {
        let (status, _) = agent.wait(QUICK);
        assert!(status.success(), "{name} exits 0 on a signal: {status:?}");
    }
}

/// Frames of one rig in a recording, in recorded order (read with the project's reader).
fn recorded_frames(file: &str, rig: &str) -> Vec<Frame> {
    let contents = acr_record::read(std::path::Path::new(file)).expect("a readable recording");
    acr_record::camera_frames(&contents, &rig_id(rig)).expect("recorded frames")
}

/// A demo recording served by `acr camera --driver replay --no-platform`: each capture gets the
/// next recorded frame's pixels, depth and intrinsics, in order, with a fresh seq and stamped
/// after motion 0; a capture after a motion is refused (no platform acknowledges any) without
/// using up a frame; once every frame is served the camera says the recording is exhausted. Served
/// again with a platform (through zenohd), frames carry the motion the platform acknowledged.
#[test]
fn replay_camera_serves_the_recorded_frames_in_order_then_reports_exhaustion() {
    let scratch = Scratch::new("replay-camera");
    let file = scratch.path("demo.mcap");
    let out = run(&args(&["demo", "--out", &scratch.path("demo"), "--record", &file]), JOB_LIMIT);
    assert!(out.status.success(), "demo: {}", describe(&out));
    let recorded = recorded_frames(&file, "demo");
    assert!(recorded.len() >= 2, "a demo job captures a frame per estimate: {}", recorded.len());

    let port = free_port();
    let camera = args(&["camera", "--rig", "demo", "--driver", "replay", "--recording", &file, "--no-platform"]);
    let _camera = Agent::start(&[camera, listen(port)].concat());
    let client = Client::connect(port);
    let key = keys::camera_capture(&rig_id("demo"));
    let capture = |after_motion| {
        let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("demo"), after_motion, with_depth: true };
        client.ask::<_, Frame>(&key, &req, ANSWER)
    };

    let refused = capture(1).expect_err("no platform: motion 1 is never acknowledged");
    assert!(refused.message.contains("no platform"), "{refused}");
    // `acr capture` takes a reference from it: with no platform alive there is no motion to wait for.
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "demo", "--out", &reference]), connect(port)].concat(), QUICK);
    assert!(out.status.success(), "capture from a --no-platform camera: {}", describe(&out));
    let png = image::open(&reference).expect("ref.png").to_rgb8();
    assert_eq!(png.as_raw(), &recorded[0].rgb.data, "the reference is the first recorded frame");
    for (i, want) in recorded.iter().enumerate().skip(1) {
        let got = capture(0).unwrap_or_else(|e| panic!("frame {i}: {e}"));
        assert_eq!(got.seq, i as u64 + 1, "a fresh seq per served frame");
        assert_eq!(got.after_motion, 0);
        assert_eq!(got.rgb, want.rgb, "frame {i}: the recorded pixels");
        assert_eq!(got.depth, want.depth, "frame {i}: the recorded depth");
        assert_eq!(got.intrinsics, want.intrinsics);
    }
    let exhausted = capture(0).expect_err("every recorded frame has been served");
    assert!(exhausted.message.contains("exhausted"), "{exhausted}");

    // With a platform, frames are stamped with the motion its `platform/state` acknowledges.
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _platform = Agent::start(&[args(&["platform", "--rig", "demo", "--driver", "sim"]), z.clone()].concat());
    let camera = args(&["camera", "--rig", "demo", "--driver", "replay", "--recording", &file]);
    let _camera = Agent::start(&[camera, z].concat());
    let client = Client::connect(port);
    let capture = |after_motion| {
        let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("demo"), after_motion, with_depth: true };
        client.ask::<_, Frame>(&key, &req, ANSWER).expect("a replayed frame")
    };
    let first = capture(0);
    assert_eq!((first.after_motion, &first.rgb), (0, &recorded[0].rgb));
    let (lease, _keeper) = client.lease("demo", 1);
    let cmd = command(&lease, 1, Pose::IDENTITY);
    let moved: MotionResult = client.ask(&keys::platform_move(&rig_id("demo")), &cmd, ANSWER).expect("a motion result");
    assert_eq!(moved.outcome, MotionOutcome::Executed);
    let second = capture(1);
    assert_eq!((second.seq, second.after_motion, &second.rgb), (2, 1, &recorded[1].rgb));
}

/// A rig configuration with a 50 mm workspace box and a rate limit of 0.005 Hz (one executed
/// motion per 200 s, longer than this whole test can take within its command limits, so the
/// window cannot pass between the first move and the third): a move past the box is refused as
/// `outside_workspace`, a move inside it but too soon as `rate_exceeded`, and neither changes the
/// platform's odometry. A file with an impossible limit or an unknown field stops `acr platform`
/// before it serves anything.
#[test]
fn limits_from_a_rig_config_refuse_with_typed_codes_and_nothing_moves() {
    let scratch = Scratch::new("limits");
    let config = scratch.path("rig.toml");
    std::fs::write(&config, "[limits]\nworkspace_box_mm = [50, 50, 50]\nmax_rate_hz = 0.005\n").unwrap();
    let port = free_port();
    let _sim = Agent::start(&[args(&["sim", "--rig", "l1", "--rig-config", &config]), listen(port)].concat());
    let mv = |mm: &str| run(&[args(&["move", "--rig", "l1", "--translate-mm", mm]), connect(port)].concat(), QUICK);

    let out = mv("30,0,0");
    assert!(out.status.success(), "inside the box: {}", describe(&out));
    let client = Client::connect(port);
    let moved = state(&client, "l1");
    assert_eq!((moved.last_motion, moved.motions_executed), (1, 1));

    let out = mv("30,0,0");
    assert!(!out.status.success(), "60 mm on x is past the 50 mm box: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("refused (outside_workspace)"), "{}", describe(&out));
    let after = state(&client, "l1");
    assert_eq!(after.hand_pose, moved.hand_pose, "odometry unchanged by a refusal");
    assert_eq!((after.last_motion, after.motions_executed), (1, 1));

    let out = mv("-10,0,0");
    assert!(!out.status.success(), "a second executed motion within 200 s: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("refused (rate_exceeded)"), "{}", describe(&out));
    let after = state(&client, "l1");
    assert_eq!(after.hand_pose, moved.hand_pose, "odometry unchanged by a refusal");
    assert_eq!((after.last_motion, after.motions_executed), (1, 1));

    for (name, text, field) in [
        ("zero.toml", "[limits]\nmax_rate_hz = 0\n", "max_rate_hz"),
        ("typo.toml", "[limits]\nmax_step_cm = 3\n", "max_step_cm"),
    ] {
        let bad = scratch.path(name);
        std::fs::write(&bad, text).unwrap();
        let out = run(
            &[args(&["platform", "--rig", "l2", "--driver", "sim", "--rig-config", &bad]), listen(free_port())]
                .concat(),
            QUICK,
        );
        assert!(!out.status.success(), "{name}: {}", describe(&out));
        assert!(String::from_utf8_lossy(&out.stderr).contains(field), "{name}: {}", describe(&out));
    }
}

/// `acr status` through zenohd, run as a person would: a sim rig and a controller daemon, a job
/// handed to the daemon before any estimator is up (so it waits, a state that lasts until the
/// estimator comes), then the estimator. The table shows the rig's camera, platform and sim, the
/// job waiting, the estimator with the workers and queue it was started with, and afterwards the
/// daemon idle and the motions the job made.
#[test]
fn status_shows_rigs_jobs_and_estimators() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sim = Agent::start(&[args(&["sim", "--rig", "st1", "--scene", "wall", "--seed", "3"]), z.clone()].concat());
    let _daemon = Agent::start(&[args(&["controller", "--rig", "st1"]), z.clone()].concat());
    let scratch = Scratch::new("status");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "st1", "--out", &reference]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "st1", "--rotate-deg", "6", "--axis", "0,1,0", "--translate-mm", "30,0,20"]);
    assert!(run(&[mv, z.clone()].concat(), QUICK).status.success());
    let status = || {
        let out = run(&[args(&["status"]), z.clone()].concat(), QUICK);
        assert!(out.status.success(), "status: {}", describe(&out));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let rig_row = |table: &str| table.lines().find(|l| l.starts_with("st1 ")).map(str::to_string);
    let wait_for = |what: &str, ok: &dyn Fn(&str) -> bool| {
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            let table = status();
            if ok(&table) {
                return table;
            }
            assert!(std::time::Instant::now() < deadline, "status never showed {what}:\n{table}");
        }
    };

    let table = wait_for("the rig and an idle daemon", &|t| rig_row(t).is_some_and(|r| r.contains("no job running")));
    let row = rig_row(&table).unwrap();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(&cols[..4], ["st1", "up", "up", "up"], "camera, platform and sim up: {row}");
    assert_eq!(cols[4], "1", "one motion executed (the move): {row}");

    let mut job = Watched::start(
        &[args(&["relocalize", "--rig", "st1", "--reference", &reference, "--via-controller"]), z.clone()].concat(),
    );
    wait_for("the job waiting for an estimator", &|t| {
        rig_row(t).is_some_and(|r| r.contains("acr-d: waiting for an estimator"))
    });
    let _estimator =
        Agent::start(&[args(&["estimator", "--id", "e-status", "--workers", "1", "--queue", "3"]), z.clone()].concat());
    let table = wait_for("the estimator", &|t| t.lines().any(|l| l.starts_with("e-status ")));
    let row = table.lines().find(|l| l.starts_with("e-status ")).unwrap();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(&cols[1..3], ["1", "3"], "workers and queue as started: {row}");

    let (code, lines) = job.wait(JOB_LIMIT);
    assert!(code.success(), "the job converged: {lines:?}");
    let table = wait_for("the daemon idle again", &|t| rig_row(t).is_some_and(|r| r.contains("no job running")));
    let motions: u64 = rig_row(&table).unwrap().split_whitespace().nth(4).unwrap().parse().unwrap();
    assert!(motions > 1, "the job moved the rig: {table}");
}

/// A second agent for a rig role a live agent already serves is refused, naming the rig, the
/// role and the token, after waiting out the Zenoh lease (the token of an agent that just stopped
/// would have gone by then); once the first agent has stopped, the same command starts.
#[test]
fn a_second_agent_for_a_rig_is_refused_and_starts_once_the_first_is_gone() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let mut sim = Watched::start_log(&[args(&["sim", "--rig", "d1"]), z.clone()].concat());
    sim.wait_for("sim rig up", QUICK);
    let platform = [args(&["platform", "--rig", "d1", "--driver", "sim"]), z.clone()].concat();
    let out = run(&platform, QUICK);
    assert!(!out.status.success(), "a second platform for d1 started: {}", describe(&out));
    let text = describe(&out);
    assert!(text.contains("rig d1 already has a live platform agent") && text.contains("alive/platform/d1"), "{text}");
    sim.signal("TERM");
    let (status, _) = sim.wait(QUICK);
    assert!(status.success(), "sim: {status}");
    let second = Watched::start_log(&platform);
    second.wait_for("sim platform up", QUICK);
}

/// A split sim camera whose platform was built from other rig arguments (here another seed, so
/// other motion errors and textures) serves no frame: the capture is refused saying what both
/// were built from, instead of a job on a rig that is not one.
#[test]
fn a_split_camera_refuses_a_platform_built_from_other_arguments() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let rig = |seed: &str| args(&["--rig", "m1", "--driver", "sim", "--scene", "desk", "--seed", seed]);
    let platform = Watched::start_log(&[args(&["platform"]), rig("4"), z.clone()].concat());
    platform.wait_for("sim platform up", QUICK);
    let camera = Watched::start_log(&[args(&["camera"]), rig("5"), z.clone()].concat());
    camera.wait_for("sim camera up", QUICK);
    let scratch = Scratch::new("mismatch");
    let out = run(&[args(&["capture", "--rig", "m1", "--out", &scratch.path("ref.png")]), z.clone()].concat(), QUICK);
    assert!(!out.status.success(), "a frame from a mismatched rig: {}", describe(&out));
    let text = describe(&out);
    assert!(text.contains("other rig arguments") && text.contains("seed 4") && text.contains("seed 5"), "{text}");
    assert!(!std::path::Path::new(&scratch.path("ref.png")).exists(), "no reference written");
}
