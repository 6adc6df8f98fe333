//! Motion safety end to end (docs/safety.md): real `acr` processes and a real `zenohd` on
//! loopback (127.0.0.1 only, multicast scouting off), every command bounded in time, every agent
//! killed when its test ends. Each case is one that moved a rig wrongly before the leases, epochs
//! and job ids: two controllers on one rig, a wildcard move, ids at u64's end, a replayed command
//! after a platform restart, a daemon killed mid-job, and a password file that authenticates nobody.

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

mod support;

use std::time::{Duration, Instant};

use acr_protocol::*;
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(240);
const QUICK: Duration = Duration::from_secs(60);
const ANSWER: Duration = Duration::from_secs(20);

fn state(client: &Client, rig: &str) -> PlatformState {
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id(rig) };
    client.ask(&keys::platform_state(&rig_id(rig)), &req, ANSWER).expect("a platform state")
}

/// Capture a reference on `rig` and move it away: a job has work to do afterwards.
fn reference_and_move_away(z: &[String], rig: &str, scratch: &Scratch) -> String {
    let reference = scratch.path(&format!("{rig}-ref.png"));
    let out = run(&[args(&["capture", "--rig", rig, "--out", &reference]), z.to_vec()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", rig, "--rotate-deg", "10", "--axis", "1,2,0", "--translate-mm", "60,-30,40"]);
    let out = run(&[mv, z.to_vec()].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    reference
}

/// Two `acr relocalize` on one rig: the second, started while the first is moving the rig, ends
/// at once with "rig busy" naming the first's job, having moved nothing; the first converges,
/// alone. Every motion the platform executed belongs to the first job (plus the move away), each
/// id once. An `acr move` during the job is refused the same way.
#[test]
fn two_controllers_on_one_rig_one_job_moves_it() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sim = Agent::start(&[args(&["sim", "--rig", "c1", "--scene", "desk", "--seed", "5"]), z.clone()].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-two"]), z.clone()].concat());
    let scratch = Scratch::new("two-controllers");
    let reference = reference_and_move_away(&z, "c1", &scratch);
    let client = Client::connect(port);
    let before = state(&client, "c1");

    let (first_json, second_json) = (scratch.path("first.json"), scratch.path("second.json"));
    let reloc = |json: &str| args(&["relocalize", "--rig", "c1", "--reference", &reference, "--json", json]);
    let mut first = Watched::start(&[reloc(&first_json), z.clone()].concat());
    first.wait_for("iter  1", JOB_LIMIT);
    let second = run(&[reloc(&second_json), z.clone()].concat(), JOB_LIMIT);
    let mv = args(&["move", "--rig", "c1", "--translate-mm", "5,0,0"]);
    let intruder = run(&[mv, z.clone()].concat(), QUICK);
    let (code, _) = first.wait(JOB_LIMIT);

    assert!(code.success(), "the first job converged");
    let first = json(&first_json);
    assert_eq!(first["converged"], true, "{first}");
    assert!(!second.status.success(), "the second job did not converge: {}", describe(&second));
    let second_report = json(&second_json);
    assert_eq!(second_report["stop_reason"]["kind"], "rig_busy", "{second_report}");
    assert_eq!(second_report["iterations"], 0, "{second_report}");
    let stdout = String::from_utf8_lossy(&second.stdout);
    let first_job = first["job"].as_u64().unwrap();
    assert!(stdout.contains("rig busy") && stdout.contains(&format!("job {first_job}")), "{stdout}");
    assert!(!intruder.status.success(), "acr move during the job: {}", describe(&intruder));
    assert!(String::from_utf8_lossy(&intruder.stderr).contains("rig_busy"), "{}", describe(&intruder));

    let after = state(&client, "c1");
    let iterations = first["iterations"].as_u64().unwrap();
    assert_eq!(after.motions_executed, before.motions_executed + iterations, "only the first job moved the rig");
    assert_eq!(after.last_motion, before.last_motion + iterations, "each id once");
    let jobs: Vec<u64> = after.recent_jobs.iter().filter(|j| j.executed > 0).map(|j| j.job).collect();
    assert_eq!(jobs.last(), Some(&first_job), "{:?}", after.recent_jobs);
    assert!(!jobs.contains(&second_report["job"].as_u64().unwrap()), "the second job never moved");
    assert_eq!(after.lease, None, "the first job gave the lease back");
}

/// A motion asked through a wildcard reaches every platform and is executed by none: each refuses
/// it as not addressed to its own key, so a stray `rig/*/platform/move` cannot move a fleet.
#[test]
fn a_wildcard_move_moves_no_rig() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _w1 = Agent::start(&[args(&["sim", "--rig", "w1"]), z.clone()].concat());
    let _w2 = Agent::start(&[args(&["sim", "--rig", "w2"]), z.clone()].concat());
    let client = Client::connect(port);
    state(&client, "w2");
    let (lease, _keeper) = client.lease("w1", 77);
    let cmd = command(
        &lease,
        lease.last_motion + 1,
        Pose::from_axis_angle(nalgebra::Vector3::zeros(), nalgebra::Vector3::x() * 0.01),
    );
    let answers = client.ask_all::<_, MotionResult>("acr/v1/rig/*/platform/move", &cmd, ANSWER);
    assert_eq!(answers.len(), 2, "both platforms answered: {answers:?}");
    for answer in &answers {
        let e = answer.as_ref().expect_err("a wildcard is refused");
        assert_eq!(e.code, AgentErrorCode::WrongKey, "{e}");
    }
    for rig in ["w1", "w2"] {
        assert_eq!(state(&client, rig).motions_executed, 0, "{rig} did not move");
    }
    // The same command on w1's own key moves w1.
    let moved: MotionResult = client.ask(&keys::platform_move(&rig_id("w1")), &cmd, ANSWER).unwrap();
    assert_eq!(moved.outcome, MotionOutcome::Executed, "{}", moved.reason);
}

/// Motion ids past 2^53 - 1, u64::MAX among them, are refused as invalid before anything, and
/// the rig goes on working: the next `acr move` executes as motion 1. A rig named in a payload
/// other than its key's is refused as `wrong_rig`.
#[test]
fn ids_at_the_end_of_u64_are_refused_and_the_rig_keeps_working() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sim = Agent::start(&[args(&["sim", "--rig", "m1", "--rig", "m2"]), z.clone()].concat());
    let client = Client::connect(port);
    let (lease, keeper) = client.lease("m1", 5);
    for id in [u64::MAX, MAX_ID + 1] {
        let cmd = command(&lease, id, Pose::IDENTITY);
        let e = client.ask::<_, MotionResult>(&keys::platform_move(&rig_id("m1")), &cmd, ANSWER).unwrap_err();
        assert_eq!(e.code, AgentErrorCode::Invalid, "id {id}: {e}");
    }
    let for_m2 = MotionCommand { rig: rig_id("m2"), ..command(&lease, 1, Pose::IDENTITY) };
    let e = client.ask::<_, MotionResult>(&keys::platform_move(&rig_id("m1")), &for_m2, ANSWER).unwrap_err();
    assert_eq!(e.code, AgentErrorCode::WrongRig, "{e}");
    drop(keeper);
    assert_eq!(state(&client, "m1").motions_executed, 0);
    let out = run(&[args(&["move", "--rig", "m1", "--translate-mm", "5,0,0"]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("motion 1 executed"), "{}", describe(&out));
}

/// A split `acr platform` killed and started again is a new epoch: a command captured before the
/// restart and sent again, or a job's retry planned for the old pose, is refused as
/// `platform_restarted` and nothing moves.
#[test]
fn a_restarted_platform_refuses_what_was_planned_before() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let platform_args = [args(&["platform", "--rig", "p1", "--driver", "sim"]), z.clone()].concat();
    let mut platform = Agent::start(&platform_args);
    let client = Client::connect(port);
    let (lease, keeper) = client.lease("p1", 9);
    let cmd = command(
        &lease,
        lease.last_motion + 1,
        Pose::from_axis_angle(nalgebra::Vector3::zeros(), nalgebra::Vector3::x() * 0.01),
    );
    let moved: MotionResult = client.ask(&keys::platform_move(&rig_id("p1")), &cmd, ANSWER).unwrap();
    assert_eq!(moved.outcome, MotionOutcome::Executed, "{}", moved.reason);
    drop(keeper);
    platform.kill();
    let _platform = Agent::start(&platform_args);
    let deadline = Instant::now() + ANSWER;
    let restarted = loop {
        let s = state(&client, "p1");
        if s.epoch != lease.epoch {
            break s;
        }
        assert!(Instant::now() < deadline, "the platform did not come back");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(restarted.motions_executed, 0);
    // The same job takes the new lease, and replays its old command: refused, nothing moves.
    let (again, _keeper) = client.lease("p1", 9);
    assert_ne!(again.epoch, lease.epoch);
    let replay: MotionResult = client.ask(&keys::platform_move(&rig_id("p1")), &cmd, ANSWER).unwrap();
    assert_eq!((replay.outcome, replay.refusal), (MotionOutcome::Refused, Some(RefusalCode::PlatformRestarted)));
    assert_eq!(state(&client, "p1").motions_executed, 0, "the replayed command did not move the rig");
}

/// The controller daemon killed mid-job: the client says the job's outcome is unknown with the
/// motions the platform reports for it, exits 3 and never sends the job again; a daemon started
/// again runs no job of its own accord, and refuses the same job id (it is in the journal).
#[test]
fn a_daemon_killed_mid_job_leaves_an_unknown_outcome_and_no_second_run() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let scratch = Scratch::new("daemon-killed");
    let _sim = Agent::start(&[args(&["sim", "--rig", "d1", "--scene", "shelf", "--seed", "6"]), z.clone()].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-daemon"]), z.clone()].concat());
    let journal = scratch.path("jobs.log");
    let daemon_args = [args(&["controller", "--rig", "d1", "--journal", &journal]), z.clone()].concat();
    let mut daemon = Agent::start(&daemon_args);
    let reference = reference_and_move_away(&z, "d1", &scratch);
    let client = Client::connect(port);

    let mut job = Watched::start(
        &[args(&["relocalize", "--rig", "d1", "--reference", &reference, "--via-controller"]), z.clone()].concat(),
    );
    let handed = job.wait_for("handed to the controller", QUICK);
    let id: u64 = handed.split_whitespace().nth(1).unwrap().parse().unwrap();
    // Kill it once the job has moved the rig at least once.
    let deadline = Instant::now() + JOB_LIMIT;
    while !state(&client, "d1").recent_jobs.iter().any(|j| j.job == id && j.executed > 0) {
        assert!(Instant::now() < deadline, "the daemon's job never moved");
        std::thread::sleep(Duration::from_millis(50));
    }
    daemon.kill();
    let (code, lines) = job.wait(QUICK);
    assert_eq!(code.code(), Some(3), "exit 3 for an unknown outcome: {lines:?}");
    let text = lines.join("\n");
    assert!(text.contains("outcome unknown") && text.contains("not sent again"), "{text}");
    assert!(text.contains(&format!("for job {id}")), "{text}");
    let moved = state(&client, "d1");

    // The same job sent again to the restarted daemon (the query waits for its queryable): its
    // journal refuses the id, so the answer also says the daemon is up and has read it.
    let _daemon = Agent::start(&daemon_args);
    let (rgb, intrinsics) = acr_jobs::read_reference(std::path::Path::new(&reference)).unwrap();
    let again = acr_protocol::JobRequest {
        v: acr_protocol::PROTOCOL_VERSION,
        rig: rig_id("d1"),
        job: id,
        reference_intrinsics: intrinsics.expect("the capture's intrinsics sidecar"),
        reference: rgb,
        strategy: "acr-d".into(),
        afd_threshold_px: 0.5,
        max_iterations: 8,
    };
    let refused = client
        .ask::<_, acr_protocol::JobResult>(&acr_protocol::keys::controller_job(&rig_id("d1")), &again, JOB_LIMIT)
        .expect_err("a job id the journal holds is refused");
    assert_eq!(refused.code, acr_protocol::AgentErrorCode::JobSeen, "{refused}");
    let later = state(&client, "d1");
    assert_eq!(later.motions_executed, moved.motions_executed, "nothing moved after the daemon came back");
    assert_eq!(later.lease, None, "the killed daemon's lease ended with its token");
    let journal = std::fs::read_to_string(&journal).unwrap();
    assert!(journal.lines().any(|l| l == id.to_string()), "the job id was journalled before it moved: {journal}");
}

/// A password dictionary that authenticates nobody (empty, or a user without a password) is no
/// authentication: an agent told to listen on every interface with it refuses to start.
#[test]
fn an_empty_password_file_is_not_authentication() {
    let scratch = Scratch::new("empty-dictionary");
    for (name, contents) in [("empty.txt", ""), ("no-password.txt", "r1-controller:\n")] {
        let dictionary = scratch.path(name);
        std::fs::write(&dictionary, contents).unwrap();
        let config = scratch.path(&format!("{name}.json5"));
        std::fs::write(
            &config,
            format!(
                "{{ mode: \"peer\", listen: {{ endpoints: [\"tcp/0.0.0.0:0\"] }}, scouting: {{ multicast: {{ enabled: false }} }}, \
                 transport: {{ auth: {{ usrpwd: {{ dictionary_file: {dictionary:?} }} }} }} }}"
            ),
        )
        .unwrap();
        let out = run(&args(&["sim", "--rig", "r1", "-c", &config]), QUICK);
        assert!(!out.status.success(), "{name}: the sim started: {}", describe(&out));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("authenticates nobody"), "{name}: {stderr}");
    }
}
