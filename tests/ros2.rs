//! ROS 2 compatibility, judged by implementations acr did not write: Python's rosbags (CDR and
//! RIHS01 type hashes), xxhash (GIDs) and eclipse-zenoh 1.10.2 (the Zenoh binding rmw_zenoh's
//! peers would use), from the venv `ops/setup.sh --tests` makes. Network traffic stays on
//! loopback (a zenohd on 127.0.0.1); every process is killed when its test ends.
//!
//! The CDR, type hashes and GIDs on their own are checked in tests/ros2_cdr.rs.

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message
mod support;

use std::io::Write;
use std::process::Stdio;
use std::time::Duration;

use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(300);
const QUICK: Duration = Duration::from_secs(60);
const ANSWER: Duration = Duration::from_secs(20);
/// As in e2e.rs: ACR-D stops at AFD < 0.5 px, which at 640x480 (~554 px focal length) and 1-2 m
/// is 1-2 mm of camera motion. The ROS path adds 1 mm depth steps (16UC1) and the arm's 1 mm /
/// 0.1 degree goal tolerance, both below what the AFD threshold already allows.
const MAX_FINAL_ERROR_MM: f64 = 2.0;
const MAX_FINAL_ERROR_DEG: f64 = 0.1;

/// A simulated ROS 2 rig (`acr sim --ros2`), with a stdin for fault commands; killed on drop.
struct RosRig(std::process::Child);

impl RosRig {
    fn start(extra: &[&str], zenoh: &[String]) -> RosRig {
        let mut a = args(&["sim", "--ros2", "--rig", "q1", "--scene", "shelf", "--seed", "4"]);
        a.extend(args(extra));
        a.extend(zenoh.iter().cloned());
        let child =
            acr().args(&a).stdin(Stdio::piped()).stdout(Stdio::null()).stderr(Stdio::inherit()).spawn().unwrap();
        RosRig(child)
    }

    fn fault(&mut self, line: &str) {
        let stdin = self.0.stdin.as_mut().unwrap();
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
    }

    fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for RosRig {
    fn drop(&mut self) {
        self.kill();
    }
}

fn platform_state(client: &Client, rig: &str) -> acr_protocol::PlatformState {
    let req = acr_protocol::StateRequest { v: acr_protocol::PROTOCOL_VERSION, rig: rig_id(rig) };
    client.ask(&acr_protocol::keys::platform_state(&rig_id(rig)), &req, ANSWER).expect("a platform state")
}

/// Camera and platform agents of rig q1 on the ROS 2 rig, each a client of the router.
fn ros_agents(z: &[String], platform_extra: &[&str]) -> (Agent, Agent) {
    let mut platform = args(&["platform", "--rig", "q1", "--driver", "ros2"]);
    platform.extend(args(platform_extra));
    let platform = Agent::start(&[platform, z.to_vec()].concat());
    let camera = Agent::start(&[args(&["camera", "--rig", "q1", "--driver", "ros2"]), z.to_vec()].concat());
    (platform, camera)
}

/// zenohd; a simulated RGB-D camera on a ROS 2 arm speaking only ROS 2 topics (camera images and
/// TF out, PoseStamped goals in, 300 ms per motion, the sim's execution error); acr's ros2 camera
/// and platform drivers and an estimator: ACR-D converges within the e2e bounds, then, moved away
/// again, acr-dx (learning the hand-eye transform from nothing) converges too. Every motion id is
/// executed once: the platform's count equals its last id.
#[test]
fn acr_d_and_acr_dx_converge_on_a_ros2_camera_and_arm_through_zenohd() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _rig = RosRig::start(&[], &z);
    let (_platform, _camera) = ros_agents(&z, &[]);
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-ros"]), z.clone()].concat());
    let scratch = Scratch::new("ros2-converge");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "q1", "--out", &reference]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mut executed = 0;
    for (strategy, extra) in [("acr-d", vec![]), ("acr-dx", vec!["--forget-hand-eye", "--profile-dir"])] {
        let mv = args(&["move", "--rig", "q1", "--rotate-deg", "10", "--axis", "1,2,0", "--translate-mm", "60,-30,40"]);
        let out = run(&[mv, z.clone()].concat(), QUICK);
        assert!(out.status.success(), "move: {}", describe(&out));
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(said.contains("from its goal"), "the arm's execution error is reported: {said}");
        let summary = scratch.path(&format!("{strategy}.json"));
        let mut reloc =
            args(&["relocalize", "--rig", "q1", "--reference", &reference, "--json", &summary, "--strategy", strategy]);
        reloc.extend(args(&extra));
        if !extra.is_empty() {
            reloc.push(scratch.path("profiles"));
        }
        let out = run(&[reloc, z.clone()].concat(), JOB_LIMIT);
        assert!(out.status.success(), "{strategy}: {}", describe(&out));
        let s = json(&summary);
        assert_eq!(s["converged"], true, "{strategy}: {s}");
        assert!(
            s["final_error_mm"].as_f64().expect("true error from sim/truth") < MAX_FINAL_ERROR_MM,
            "{strategy}: {s}"
        );
        assert!(s["final_error_deg"].as_f64().unwrap() < MAX_FINAL_ERROR_DEG, "{strategy}: {s}");
        executed += 1 + s["iterations"].as_u64().unwrap();
    }
    let client = Client::connect(port);
    let state = platform_state(&client, "q1");
    assert_eq!((state.motions_executed, state.last_motion), (executed, executed), "each motion id executed once");
}

/// Faults on the ROS side end in typed errors, and nothing moves twice: a stalled depth topic is
/// a capture error naming the topic (never an old frame) and recovers when the topic resumes;
/// stale TF refuses a motion before any goal is published (the id is not used up); a goal out of
/// the arm's reach is refused with the `driver` code after the move timeout, and sent again it is
/// answered from memory; a killed ROS rig ends a running job with a typed error.
#[test]
fn ros2_faults_end_in_typed_errors_and_nothing_moves_twice() {
    use acr_protocol::*;
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let mut rig = RosRig::start(&["--ros2-reach-mm", "100"], &z);
    let (_platform, _camera) = ros_agents(&z, &["--move-timeout-s", "2"]);
    let client = Client::connect(port);
    let capture = |after_motion| {
        let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("q1"), after_motion, with_depth: true };
        client.ask::<_, Frame>(&keys::camera_capture(&rig_id("q1")), &req, ANSWER)
    };
    let (lease, keeper) = client.lease("q1", 3);
    let motion = |id, mm: f64| {
        let cmd =
            command(&lease, id, Pose::from_axis_angle(nalgebra::Vector3::zeros(), nalgebra::Vector3::x() * mm * 1e-3));
        client.ask::<_, MotionResult>(&keys::platform_move(&rig_id("q1")), &cmd, ANSWER).expect("a motion result")
    };
    let first = capture(0).expect("a frame once the rig publishes");
    assert_eq!(first.rgb.width, 640);

    rig.fault("stall depth");
    std::thread::sleep(Duration::from_millis(300));
    let stalled = capture(0).expect_err("no fresh depth");
    assert!(
        stalled.message.contains("/camera/aligned_depth_to_color/image_raw") && stalled.message.contains("stalled"),
        "{stalled}"
    );
    rig.fault("resume depth");
    let fresh = capture(0).expect("depth is back");
    assert!(fresh.stamp_ns > first.stamp_ns && fresh.depth.is_some());

    rig.fault("stall tf");
    std::thread::sleep(Duration::from_millis(800));
    let stale = motion(1, 10.0);
    assert_eq!((stale.outcome, stale.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)), "{}", stale.reason);
    assert!(stale.reason.contains("stale"), "{}", stale.reason);
    assert_eq!((stale.state.last_motion, stale.state.motions_executed), (0, 0), "nothing sent, nothing used up");
    rig.fault("resume tf");
    std::thread::sleep(Duration::from_millis(300));
    let moved = motion(1, 10.0);
    assert_eq!(moved.outcome, MotionOutcome::Executed, "{}", moved.reason);
    let e = moved.execution_error.expect("the ROS arm measures its execution error");
    assert!(e.translation_m <= 1e-3 && e.rotation_rad <= 0.1f64.to_radians(), "{e:?}");

    let far = motion(2, 150.0);
    assert_eq!((far.outcome, far.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)), "{}", far.reason);
    assert!(far.reason.contains("not reached"), "{}", far.reason);
    let again = motion(2, 150.0);
    assert!(again.reason.contains("spent"), "a repeat is not sent to the arm again: {}", again.reason);
    assert_eq!((again.state.last_motion, again.state.motions_executed), (2, 1));

    drop(keeper);
    // A job running when the ROS side dies ends with a typed error, not a hang or a guess.
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-ros-kill"]), z.clone()].concat());
    let scratch = Scratch::new("ros2-kill");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "q1", "--out", &reference]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let summary = scratch.path("summary.json");
    let mut job = Watched::start(
        &[args(&["relocalize", "--rig", "q1", "--reference", &reference, "--json", &summary]), z.clone()].concat(),
    );
    job.wait_for("reference registered", QUICK);
    rig.kill();
    let (status, _) = job.wait(JOB_LIMIT);
    assert!(!status.success(), "a job without its ROS rig cannot succeed");
    let s = json(&summary);
    assert_eq!(s["converged"], false);
    let reason = s["stop_reason"].to_string();
    assert!(reason.contains("stalled") || reason.contains("stale"), "{reason}");
    // Executed: motion 1 before the job, then each motion the job saw acknowledged (an iteration
    // each), none twice and none the job did not count.
    let state = platform_state(&client, "q1");
    let iterations = s["iterations"].as_u64().expect("the job's iterations");
    assert_eq!(state.motions_executed, 1 + iterations, "{state:?}");
}

/// A SQLite bag (`.db3`, rosbag2's other storage), as a file or as a bag folder holding one, is
/// refused at start with how to convert it to MCAP, not read as "no frames"; a folder without
/// any bag says what it wanted.
#[test]
fn sqlite_bags_are_refused_with_how_to_convert_them() {
    let scratch = Scratch::new("ros2-db3");
    let folder = scratch.path("bag_db3");
    std::fs::create_dir_all(&folder).unwrap();
    let db3 = format!("{folder}/bag_db3_0.db3");
    std::fs::write(&db3, [&b"SQLite format 3\0"[..], &[0u8; 84]].concat()).unwrap();
    std::fs::write(format!("{folder}/metadata.yaml"), "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n")
        .unwrap();
    let replay = |recording: &str| {
        run(&args(&["camera", "--rig", "b2", "--driver", "replay", "--recording", recording, "--no-platform"]), QUICK)
    };
    for recording in [db3.as_str(), folder.as_str()] {
        let out = replay(recording);
        assert!(!out.status.success(), "{recording}: {}", describe(&out));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("SQLite") && stderr.contains("ros2 bag convert"), "{recording}: {stderr}");
    }
    let empty = scratch.path("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = replay(&empty);
    assert!(!out.status.success(), "{}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("a folder without an MCAP file"), "{}", describe(&out));
}

/// ROS 2 nodes come and go and leave nothing behind in acr: Zenoh 1.10 never unmaps a
/// shared-memory segment it has read from, so `acr camera --driver ros2` kept every publisher
/// session's pool mapped (~19 MiB RSS per session before); it now opens without shared memory.
/// Three ROS rigs one after the other (three publisher sessions, each served once by both
/// cameras): the default camera maps no shared memory at all, while a second camera on the same
/// topics with `--shared-memory on`, the positive control, maps a new segment for each session.
#[test]
fn ros2_publisher_sessions_leave_no_shared_memory_mapped_in_the_camera() {
    use acr_protocol::*;
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let plain =
        Agent::start(&[args(&["camera", "--rig", "q1", "--driver", "ros2", "--no-platform"]), z.clone()].concat());
    let control = ["camera", "--rig", "q2", "--driver", "ros2", "--no-platform", "--shared-memory", "on"];
    let mapped = Agent::start(&[args(&control), z.clone()].concat());
    let client = Client::connect(port);
    let mut counts = Vec::new();
    for session in 0..3 {
        let started = now_ns();
        let _rig = RosRig::start(&[], &z);
        for rig in ["q1", "q2"] {
            let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id(rig), after_motion: 0, with_depth: true };
            // A frame of this session: stamped after it started (the camera may still hold the last
            // session's until it notices the stall).
            let deadline = std::time::Instant::now() + QUICK;
            loop {
                match client.ask::<_, Frame>(&keys::camera_capture(&rig_id(rig)), &req, ANSWER) {
                    Ok(frame) if frame.stamp_ns > started => break,
                    other => assert!(
                        std::time::Instant::now() < deadline,
                        "camera {rig}, ROS session {session}: no frame of it within {QUICK:?} ({:?})",
                        other.map(|f| f.stamp_ns)
                    ),
                }
            }
        }
        assert_eq!(shm_mappings(plain.pid()), Default::default(), "the default camera mapped shared memory");
        counts.push(shm_mappings(mapped.pid()).len());
    }
    assert!(
        counts.windows(2).all(|w| w[0] < w[1]),
        "with shared memory each publisher session stays mapped (the control; is zenohd built with it?): {counts:?}"
    );
}

/// tests/ros2/ros_peer.py in `mode` for `seconds`, a client of the router on `port`: a ROS 2 node
/// written without acr. Its stdout lines (JSON) come through the receiver; killed on drop.
fn ros_peer(mode: &str, port: u16, seconds: u32) -> (Guard, std::sync::mpsc::Receiver<serde_json::Value>) {
    let mut child = ros_python()
        .arg(ros_script("ros_peer.py"))
        .args([mode, &port.to_string(), &seconds.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python");
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(serde_json::from_str(&line).unwrap_or(serde_json::Value::String(line))).is_err() {
                break;
            }
        }
    });
    let ready = rx.recv_timeout(QUICK).expect("ros_peer.py started");
    assert_eq!(ready["ready"], true, "{ready}");
    (Guard(child), rx)
}

/// A camera published by a node acr did not write (rosbags CDR, keys, attachment and GID built in
/// Python from the rmw_zenoh rules): `acr camera --driver ros2` serves its bgr8 image with padded
/// rows as RGB, its 16UC1 depth in millimetres, and its rational_polynomial camera model.
#[test]
fn acr_reads_a_camera_published_by_python_rosbags_and_zenoh() {
    use acr_protocol::*;
    let port = free_port();
    let _router = Router::start(port);
    let (_peer, _lines) = ros_peer("camera", port, 60);
    let z = client_of(port);
    let _camera = Agent::start(&[args(&["camera", "--rig", "p1", "--driver", "ros2", "--no-platform"]), z].concat());
    let client = Client::connect(port);
    let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("p1"), after_motion: 0, with_depth: true };
    let frame: Frame = client.ask(&keys::camera_capture(&rig_id("p1")), &req, ANSWER).expect("a frame");
    assert_eq!((frame.rgb.width, frame.rgb.height), (8, 6));
    for (x, y) in [(0, 0), (7, 5), (3, 2)] {
        assert_eq!(frame.rgb.pixel(x, y), [100, y as u8, x as u8], "bgr8 ({x}, {y}) as RGB");
        let depth = frame.depth.as_ref().unwrap();
        assert_eq!(depth.metres(x, y), Some(f64::from(1000 + 10 * x + y) / 1000.0), "depth ({x}, {y})");
    }
    let k = &frame.intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (5.5, 5.25, 3.5, 2.5));
    assert_eq!(k.distortion, vec![0.1, -0.2, 0.001, 0.002, 0.01, 0.3, 0.02, 0.003]);
}

/// An arm written without acr (TF published from Python, goals decoded with rosbags) takes
/// `acr move`'s goal: a PoseStamped in base_link at the commanded pose, with the 33-byte
/// attachment whose GID is the XXH3-128 of acr's goal publisher token in the ROS graph, where
/// acr's platform node is listed by name; the motion is acknowledged once TF shows the hand there.
#[test]
fn an_arm_in_python_takes_goals_from_acr_platform() {
    let port = free_port();
    let _router = Router::start(port);
    let (_peer, lines) = ros_peer("arm", port, 60);
    let z = client_of(port);
    let _platform = Agent::start(&[args(&["platform", "--rig", "p2", "--driver", "ros2"]), z.clone()].concat());
    let out = run(&[args(&["move", "--rig", "p2", "--translate-mm", "10,-5,2"]), z].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("ended 0.00 mm"), "{}", describe(&out));
    let goal = lines.recv_timeout(ANSWER).expect("the peer saw a goal");
    assert_eq!(goal["attachment_len"], 33, "{goal}");
    assert_eq!(goal["gid_in_graph"], true, "{goal}");
    assert_eq!(goal["payload_reencodes"], true, "{goal}");
    assert_eq!(goal["frame_id"], "base_link");
    assert!(goal["seq"].as_i64().unwrap() >= 1, "{goal}");
    assert!(goal["stamp_age_s"].as_f64().unwrap().abs() < 5.0, "source timestamp is now: {goal}");
    let p: Vec<f64> = goal["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    for (got, want) in p.iter().zip([0.010, -0.005, 0.002]) {
        assert!((got - want).abs() < 1e-12, "{p:?}");
    }
    assert!(goal["nodes"].as_array().unwrap().iter().any(|n| n == "acr_platform_p2"), "{goal}");
}

/// `acr demo --ros2`, watched from a ROS 2 node written without acr: the reference and the frames
/// arrive as rgb8 Images, the estimates as PoseStamped in the reference camera's frame, and the
/// controller's statuses as DiagnosticArray key/values ending in `converged`; every message
/// carries rmw_zenoh's 33-byte attachment.
#[test]
fn a_job_is_visible_to_ros2_tools_with_ros2() {
    let scratch = Scratch::new("ros2-watch");
    let port = free_port();
    let _router = Router::start(port);
    let (_peer, lines) = ros_peer("watch", port, 240);
    // The demo runs its own agents in one process; its session joins the router as a peer.
    let demo = args(&["demo", "--ros2", "--out", &scratch.path("demo"), "-e", &format!("tcp/127.0.0.1:{port}")]);
    let out = run(&demo, JOB_LIMIT);
    assert!(out.status.success(), "demo: {}", describe(&out));
    let seen = lines.recv_timeout(QUICK).expect("the watcher's summary");
    let count = |topic: &str| seen[topic].as_array().unwrap().last().unwrap()["count"].as_u64().unwrap();
    assert!(count("reference") >= 1 && count("frame") >= 2 && count("estimate") >= 2 && count("status") >= 3, "{seen}");
    for topic in ["reference", "frame"] {
        let img = &seen[topic][0];
        assert_eq!(
            (img["encoding"].as_str(), img["width"].as_u64(), img["bytes"].as_u64()),
            (Some("rgb8"), Some(640), Some(640 * 480 * 3)),
            "{topic}: {img}"
        );
    }
    assert_eq!(seen["estimate"][0]["frame_id"], "acr_reference");
    let statuses = seen["status"].as_array().unwrap();
    let last = &statuses[statuses.len() - 2];
    assert_eq!(last["values"]["state"], "converged", "{seen}");
    assert_eq!(last["name"], "acr/demo");
    for topic in ["reference", "frame", "estimate", "status"] {
        assert_eq!(seen[topic][0]["attachment_len"], 33, "{topic}");
    }
}

/// A ROS 2 bag written by rosbags (MCAP, `ros2msg` schemas, `cdr` messages) served by `acr camera
/// --driver replay`: each colour image with the depth 3 ms after it (32FC1 metres to u16) and the
/// plumb_bob camera model, in stamp order, then an error once the bag is exhausted.
#[test]
fn a_ros2_bag_is_replayed_as_a_camera() {
    use acr_protocol::*;
    let scratch = Scratch::new("ros2-bag");
    let out = ros_python().arg(ros_script("make_bag.py")).arg(&scratch.0).output().unwrap();
    assert!(out.status.success(), "make_bag.py: {}", describe(&out));
    let bag = String::from_utf8(out.stdout).unwrap().trim().to_string();
    // The bag's folder, as `ros2 bag play` takes it: its one MCAP file is read.
    let folder = std::path::Path::new(&bag).parent().unwrap().display().to_string();
    let port = free_port();
    let camera = args(&["camera", "--rig", "b1", "--driver", "replay", "--recording", &folder, "--no-platform", "-l"]);
    let _camera =
        Agent::start(&[camera, vec![format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".into()]].concat());
    let client = Client::connect(port);
    let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("b1"), after_motion: 0, with_depth: true };
    for i in 0..3u8 {
        let f: Frame =
            client.ask(&keys::camera_capture(&rig_id("b1")), &req, ANSWER).unwrap_or_else(|e| panic!("frame {i}: {e}"));
        assert_eq!(f.rgb.pixel(5, 4), [5, 4, i], "frame {i} in stamp order");
        let d = f.depth.unwrap();
        assert_eq!(d.metres(2, 2), Some(0.5 + 0.25 * f64::from(i)));
        assert_eq!((f.intrinsics.fx, f.intrinsics.cy, f.intrinsics.distortion.len()), (6.0, 3.0, 5));
    }
    let done = client.ask::<_, Frame>(&keys::camera_capture(&rig_id("b1")), &req, ANSWER).expect_err("exhausted");
    assert!(done.message.contains("exhausted"), "{done}");
}
