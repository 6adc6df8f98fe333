//! Secure deployments end to end: `acr ops secure` writes a CA, identities and a default-deny
//! `zenohd` configuration; a real `zenohd` (TLS on 127.0.0.1 only) enforces it on real agents.
//!
//! A denied query is not answered by anyone: the router drops it, so the asker sees "no agent
//! answered" after its timeout. DENIED_WAIT is that timeout; every denial is paired with the same
//! request from the right identity, answered, so a slow machine cannot fake a denial.
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

mod support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use acr_net::{query, QueryError, ZenohArgs};
use acr_protocol::{keys, AgentError, MotionResult, PlatformState, Pose, StateRequest, PROTOCOL_VERSION};
use support::*;

const QUICK: Duration = Duration::from_secs(60);
const JOB_LIMIT: Duration = Duration::from_secs(240);
/// How long a request the router should drop is given to be answered anyway.
const DENIED_WAIT: Duration = Duration::from_secs(3);
/// How long an allowed request may take (first queries wait for declarations to propagate).
const ALLOWED_WAIT: Duration = Duration::from_secs(20);

/// A generated deployment for rigs r1 and r2 with its router running.
struct Deployment {
    dir: PathBuf,
    port: u16,
    _router: Router,
}

impl Deployment {
    fn start(scratch: &Scratch, name: &str, auth: &str) -> Deployment {
        let port = free_port();
        let dir = PathBuf::from(scratch.path(name));
        let out = run(
            &args(&[
                "ops",
                "secure",
                "--rigs",
                "r1,r2",
                "--auth",
                auth,
                "--port",
                &port.to_string(),
                "--out",
                dir.to_str().unwrap(),
            ]),
            QUICK,
        );
        assert!(out.status.success(), "ops secure: {}", describe(&out));
        let router = Router::with_config(&dir.join("router.json5"), port);
        Deployment { dir, port, _router: router }
    }

    /// The arguments that make an `acr` command use `identity`'s configuration.
    fn as_(&self, identity: &str) -> Vec<String> {
        vec!["-c".into(), self.config(identity).display().to_string()]
    }

    fn config(&self, identity: &str) -> PathBuf {
        self.dir.join(format!("{identity}.json5"))
    }

    async fn session(&self, identity: &str) -> zenoh::Session {
        ZenohArgs { config: Some(self.config(identity)), ..ZenohArgs::default() }.open().await.expect("open session")
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap()
}

async fn state(session: &zenoh::Session, rig: &str, wait: Duration) -> Result<PlatformState, QueryError> {
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id(rig) };
    let answer =
        query::<_, PlatformState, AgentError>(session, &keys::platform_state(&rig_id(rig)), &req, wait).await?;
    Ok(answer.expect("a state, not an error"))
}

/// One motion of `mm` along x with motion id `id`, under a lease of its own: what the router
/// lets through of it. A lease that nobody grants (the router drops it) is a `NoReply`, as the
/// motion would be.
/// Everything `sub` hears until a platform state whose last motion is `motion` (within
/// `ALLOWED_WAIT`), that state included.
async fn heard_until_state_of(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    motion: u64,
) -> Vec<Vec<u8>> {
    let deadline = tokio::time::Instant::now() + ALLOWED_WAIT;
    let mut got = Vec::new();
    loop {
        let sample = tokio::time::timeout_at(deadline, sub.recv_async())
            .await
            .unwrap_or_else(|_| panic!("no state of motion {motion} heard within {ALLOWED_WAIT:?}"))
            .unwrap();
        let bytes = sample.payload().to_bytes().to_vec();
        let done = acr_protocol::decode::<PlatformState>(&bytes).is_ok_and(|s| s.last_motion == motion);
        got.push(bytes);
        if done {
            return got;
        }
    }
}

async fn jog(
    session: &zenoh::Session,
    rig: &str,
    id: u64,
    mm: f64,
    wait: Duration,
) -> Result<MotionResult, QueryError> {
    let job = acr_protocol::random_id();
    let lease = acr_jobs::lease::LeaseKeeper::acquire(
        session,
        &rig_id(rig),
        job,
        "secure test".into(),
        Duration::from_secs(10),
    )
    .await;
    let (lease, keeper) = match lease {
        Ok(l) => l,
        Err(acr_controller::IoError::Timeout { .. }) => {
            return Err(QueryError::NoReply { key: keys::platform_lease(&rig_id(rig)).expr(), timeout: wait })
        }
        Err(e) => panic!("lease of {rig}: {e}"),
    };
    let cmd =
        command(&lease, id, Pose::from_axis_angle(nalgebra::Vector3::zeros(), nalgebra::Vector3::x() * mm * 1e-3));
    let key = keys::platform_move(&rig_id(rig));
    // Too soon after the last motion (the 10 Hz limit): the same command again when the platform
    // says, as a job does (a bounded number of times).
    let mut answer = query::<_, MotionResult, AgentError>(session, &key, &cmd, wait).await;
    for _ in 0..20 {
        let Ok(Ok(r)) = &answer else { break };
        let Some(ms) = r.retry_after_ms.filter(|_| r.refusal == Some(acr_protocol::RefusalCode::RateExceeded)) else {
            break;
        };
        tokio::time::sleep(Duration::from_millis(ms + 2)).await;
        answer = query::<_, MotionResult, AgentError>(session, &key, &cmd, wait).await;
    }
    keeper.release().await.expect("the lease is released");
    Ok(answer?.expect("a motion result, not an error"))
}

fn denied<T: std::fmt::Debug>(what: &str, answer: Result<T, QueryError>) {
    match answer {
        Err(QueryError::NoReply { .. }) => {}
        other => panic!("{what}: expected the router to drop it, got {other:?}"),
    }
}

/// The whole job through the secure deployment: sim, estimator and controller each with their
/// own identity, so every key a job needs is granted to the right agent.
#[test]
fn a_job_runs_through_a_default_deny_router_with_mutual_tls() {
    let scratch = Scratch::new("secure-job");
    let d = Deployment::start(&scratch, "deploy", "mtls");
    let _sim =
        Agent::start(&[args(&["sim", "--rig", "r1", "--scene", "shelf", "--seed", "4"]), d.as_("r1-sim")].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e1"]), d.as_("estimator")].concat());

    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "r1", "--out", &reference]), d.as_("r1-controller")].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "r1", "--rotate-deg", "6", "--axis", "1,2,0", "--translate-mm", "40,-20,30"]);
    let out = run(&[mv, d.as_("r1-controller")].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    let summary = scratch.path("summary.json");
    let reloc = args(&["relocalize", "--rig", "r1", "--reference", &reference, "--json", &summary]);
    let out = run(&[reloc, d.as_("r1-controller")].concat(), JOB_LIMIT);
    assert!(out.status.success(), "relocalize: {}", describe(&out));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    // sim/truth answered through the router too: the true error is known and small (e2e.rs bound).
    assert!(s["final_error_mm"].as_f64().unwrap() < 2.0, "{s}");
}

#[test]
fn no_or_wrong_credentials_reach_nothing() {
    let scratch = Scratch::new("secure-creds");
    let d = Deployment::start(&scratch, "deploy", "mtls");
    let other = PathBuf::from(scratch.path("other"));
    let out = run(&args(&["ops", "secure", "--rigs", "r1", "--out", other.to_str().unwrap()]), QUICK);
    assert!(out.status.success(), "second deployment: {}", describe(&out));
    let _sim = Agent::start(&[args(&["sim", "--rig", "r1"]), d.as_("r1-sim")].concat());

    // The right identity works (and waits until the sim is up).
    let out = run(
        &[args(&["capture", "--rig", "r1", "--out", &scratch.path("ok.png")]), d.as_("r1-controller")].concat(),
        QUICK,
    );
    assert!(out.status.success(), "capture with the right identity: {}", describe(&out));

    let endpoint = format!("tls/127.0.0.1:{}", d.port);
    // No certificate at all, plain TCP, and a certificate from another CA (trusting our router's
    // CA, so only the client's identity is wrong): the session is never opened.
    let mut stranger = std::fs::read_to_string(other.join("r1-controller.json5")).unwrap();
    stranger =
        stranger.replace(&other.join("ca.pem").display().to_string(), &d.dir.join("ca.pem").display().to_string());
    stranger = stranger.replace("127.0.0.1:7447", &format!("127.0.0.1:{}", d.port)); // its default port
    let stranger_config = scratch.path("stranger.json5");
    std::fs::write(&stranger_config, stranger).unwrap();
    // Our own controller's configuration, the CA trusted, without its client certificate.
    let own = std::fs::read_to_string(d.config("r1-controller")).unwrap();
    let anonymous: Vec<&str> =
        own.lines().filter(|l| !l.contains("connect_certificate") && !l.contains("connect_private_key")).collect();
    let anonymous = anonymous.join("\n");
    assert_ne!(anonymous.len(), own.len(), "the certificate lines were taken out");
    let anonymous_config = scratch.path("anonymous.json5");
    std::fs::write(&anonymous_config, anonymous).unwrap();
    let attempts: [(&str, Vec<String>); 4] = [
        ("no TLS settings at all", args(&["-m", "client", "-e", &endpoint, "--no-multicast-scouting"])),
        ("plain tcp", args(&["-m", "client", "-e", &format!("tcp/127.0.0.1:{}", d.port), "--no-multicast-scouting"])),
        ("another CA's certificate", args(&["-c", &stranger_config])),
        ("the CA trusted, no client certificate", args(&["-c", &anonymous_config])),
    ];
    for (what, zenoh) in attempts {
        let capture = args(&["capture", "--rig", "r1", "--out", &scratch.path("no.png"), "--router-wait", "3"]);
        let out = run(&[capture, zenoh].concat(), QUICK);
        assert!(!out.status.success(), "{what} must not capture: {}", describe(&out));
        // Why: the session never opened (the TLS handshake or the link failed; with -e after
        // --router-wait, with -c at once), not an agent's silence behind a router that let it in.
        let stderr = String::from_utf8_lossy(&out.stderr);
        let unopened = stderr.contains("no router answered at") || stderr.contains("Unable to connect to any of");
        assert!(unopened, "{what}: {}", describe(&out));
        assert!(!Path::new(&scratch.path("no.png")).exists(), "{what}: nothing written");
    }
}

#[test]
fn a_wrong_password_reaches_nothing_and_the_right_one_works() {
    let scratch = Scratch::new("secure-password");
    let d = Deployment::start(&scratch, "deploy", "password");
    let _sim = Agent::start(&[args(&["sim", "--rig", "r1"]), d.as_("r1-sim")].concat());
    let out = run(
        &[args(&["capture", "--rig", "r1", "--out", &scratch.path("ok.png")]), d.as_("r1-controller")].concat(),
        QUICK,
    );
    assert!(out.status.success(), "capture with the right password: {}", describe(&out));

    let config = std::fs::read_to_string(d.config("r1-controller")).unwrap();
    let users = std::fs::read_to_string(d.dir.join("users.txt")).unwrap();
    let password = users.lines().find_map(|l| l.strip_prefix("r1-controller:")).expect("r1-controller in users.txt");
    assert!(config.contains(password));
    let wrong = scratch.path("wrong.json5");
    std::fs::write(&wrong, config.replace(password, "not-the-password")).unwrap();
    let out = run(
        &[args(&["capture", "--rig", "r1", "--out", &scratch.path("no.png")]), args(&["-c", &wrong])].concat(),
        QUICK,
    );
    assert!(!out.status.success(), "a wrong password must not capture: {}", describe(&out));
    assert!(!Path::new(&scratch.path("no.png")).exists());
}

/// r1's controller cannot move r2's platform or capture from r2's camera; the estimator cannot
/// command any platform; a monitor sees traffic but can neither publish nor ask.
#[test]
fn identities_stay_on_their_own_keys() {
    let scratch = Scratch::new("secure-acl");
    let d = Deployment::start(&scratch, "deploy", "mtls");
    let _r1 = Agent::start(&[args(&["sim", "--rig", "r1"]), d.as_("r1-sim")].concat());
    let _r2 = Agent::start(&[args(&["sim", "--rig", "r2", "--seed", "2"]), d.as_("r2-sim")].concat());
    runtime().block_on(async {
        let r1c = d.session("r1-controller").await;
        let r2c = d.session("r2-controller").await;
        let estimator = d.session("estimator").await;
        let monitor = d.session("monitor").await;
        // Both platforms are up and answer their own controllers.
        assert_eq!(state(&r1c, "r1", ALLOWED_WAIT).await.unwrap().motions_executed, 0);
        assert_eq!(state(&r2c, "r2", ALLOWED_WAIT).await.unwrap().motions_executed, 0);

        denied("r1's controller moving r2", jog(&r1c, "r2", 1, 10.0, DENIED_WAIT).await);
        denied("r1's controller asking r2's state", state(&r1c, "r2", DENIED_WAIT).await);
        let capture =
            acr_protocol::CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("r2"), after_motion: 0, with_depth: false };
        let frame = query::<_, acr_protocol::Frame, AgentError>(
            &r1c,
            &keys::camera_capture(&rig_id("r2")),
            &capture,
            DENIED_WAIT,
        )
        .await;
        denied("r1's controller capturing from r2", frame);
        denied("the estimator moving r1", jog(&estimator, "r1", 1, 10.0, DENIED_WAIT).await);
        denied("the estimator moving r2", jog(&estimator, "r2", 1, 10.0, DENIED_WAIT).await);
        denied("a monitor moving r1", jog(&monitor, "r1", 1, 10.0, DENIED_WAIT).await);

        // The monitor hears r1's platform state when r1's controller moves it, but what it
        // publishes itself on r1's keys reaches nobody. Both subscriptions are known to be in
        // place once each has heard a state of an allowed motion; the monitor's puts go after
        // that, and another allowed motion's state closes the window in which they could arrive.
        let heard = monitor.declare_subscriber(keys::rig_pattern(&rig_id("r1"))).await.unwrap();
        let listener = r1c.declare_subscriber(keys::rig_pattern(&rig_id("r1"))).await.unwrap();
        let moved = jog(&r1c, "r1", 1, 10.0, ALLOWED_WAIT).await.expect("r1's controller moves r1");
        assert_eq!(moved.outcome, acr_protocol::MotionOutcome::Executed);
        heard_until_state_of(&heard, 1).await;
        heard_until_state_of(&listener, 1).await;
        let garbage = keys::platform_state(&rig_id("r1")).expr();
        for _ in 0..5 {
            monitor.put(&garbage, vec![0xffu8; 16]).await.unwrap();
        }
        let moved = jog(&r1c, "r1", 2, -10.0, ALLOWED_WAIT).await.expect("r1's controller moves r1 back");
        assert_eq!(moved.outcome, acr_protocol::MotionOutcome::Executed);
        let got = heard_until_state_of(&listener, 2).await;
        assert!(got.iter().all(|p| p != &vec![0xffu8; 16]), "the monitor's puts were dropped by the router");

        // Nothing moved on r2; r1 moved exactly twice.
        assert_eq!(state(&r2c, "r2", ALLOWED_WAIT).await.unwrap().motions_executed, 0, "r2 never moved");
        assert_eq!(state(&r1c, "r1", ALLOWED_WAIT).await.unwrap().motions_executed, 2);
        for s in [r1c, r2c, estimator, monitor] {
            s.close().await.unwrap();
        }
    });
}

/// Listening beyond loopback without authentication is refused with the reason, unless
/// `--insecure` says so; a loopback listener starts.
#[test]
fn agents_refuse_to_listen_beyond_loopback_without_authentication() {
    let port = free_port();
    let out =
        run(&args(&["sim", "--rig", "r1", "-l", &format!("tcp/0.0.0.0:{port}"), "--no-multicast-scouting"]), QUICK);
    assert!(!out.status.success(), "{}", describe(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("without authentication") && stderr.contains("--insecure"), "{stderr}");
    // With --insecure it starts and serves. Beyond loopback means a real interface: the rig host
    // of a network-namespace set this test creates (10.77.0.2), never the machine's own.
    let net = Netns::up();
    let acr_bin = Path::new(env!("CARGO_BIN_EXE_acr"));
    let listen = format!("tcp/10.77.0.2:{port}");
    let mut sim = net.command("rig", acr_bin);
    sim.args(["sim", "--rig", "r1", "-l", &listen, "--no-multicast-scouting", "--insecure"]).env("ACR_LOG", "warn");
    let _sim = Guard(sim.stdout(std::process::Stdio::null()).spawn().expect("spawn sim in the rig namespace"));
    let scratch = Scratch::new("secure-insecure");
    let reference = scratch.path("ref.png");
    let mut capture = net.command("rig", acr_bin);
    capture
        .args(["capture", "--rig", "r1", "--out", &reference, "-e", &listen, "--no-multicast-scouting"])
        .env("ACR_LOG", "warn");
    let out = finish(
        capture.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap(),
        QUICK,
    );
    assert!(out.status.success(), "capture from an --insecure sim: {}", describe(&out));
}

/// The platform's own limits hold for an authenticated controller: past the step or the
/// workspace box, typed refusals and no motion; the hand stays inside the box.
#[test]
fn an_authenticated_controller_past_the_limits_gets_typed_refusals() {
    let scratch = Scratch::new("secure-limits");
    let d = Deployment::start(&scratch, "deploy", "mtls");
    let config = scratch.path("rig.toml");
    // Box 50 mm along x, steps of 30 mm at most; the default rate (10 Hz) is far above the pace
    // of these queries, each a round trip through the router.
    std::fs::write(&config, "[limits]\nmax_step_mm = 30.0\nworkspace_box_mm = [50.0, 50.0, 50.0]\n").unwrap();
    let _sim = Agent::start(&[args(&["sim", "--rig", "r1", "--rig-config", &config]), d.as_("r1-sim")].concat());
    runtime().block_on(async {
        use acr_protocol::{MotionOutcome, RefusalCode};
        let c = d.session("r1-controller").await;
        let wait = ALLOWED_WAIT;
        let plan: [(f64, MotionOutcome, Option<RefusalCode>); 5] = [
            (20.0, MotionOutcome::Executed, None),
            (45.0, MotionOutcome::Refused, Some(RefusalCode::StepTooLarge)),
            (25.0, MotionOutcome::Executed, None),
            (25.0, MotionOutcome::Refused, Some(RefusalCode::OutsideWorkspace)), // 70 mm > 50 mm
            (-30.0, MotionOutcome::Executed, None),
        ];
        let mut id = 0;
        for (mm, outcome, refusal) in plan {
            id += 1;
            let r = jog(&c, "r1", id, mm, wait).await.expect("the platform answers its controller");
            assert_eq!((r.outcome, r.refusal), (outcome, refusal), "{mm} mm: {}", r.reason);
        }
        let s = state(&c, "r1", wait).await.unwrap();
        assert_eq!(s.motions_executed, 3, "refused motions did not move");
        assert!((s.hand_pose.translation[0] - 0.015).abs() < 1e-9, "20 + 25 - 30 mm: {:?}", s.hand_pose);
        c.close().await.unwrap();
    });
}

/// Camera and platform as separate agents, each with its own identity, serve their rig; the
/// identity of r1's platform cannot serve r2's platform keys, nor r1's camera identity r2's
/// camera keys: r2's controller gets no answer from those impostors (up and serving, as their
/// logs say), and answers once r2's own identities serve.
#[test]
fn camera_and_platform_identities_serve_only_their_own_rig() {
    let scratch = Scratch::new("secure-split");
    let d = Deployment::start(&scratch, "deploy", "mtls");
    let _platform =
        Agent::start(&[args(&["platform", "--rig", "r1", "--driver", "sim"]), d.as_("r1-platform")].concat());
    let _camera = Agent::start(&[args(&["camera", "--rig", "r1", "--driver", "sim"]), d.as_("r1-camera")].concat());
    let impostor =
        Watched::start_log(&[args(&["platform", "--rig", "r2", "--driver", "sim"]), d.as_("r1-platform")].concat());
    impostor.wait_for("platform serving", QUICK);
    let camera_impostor =
        Watched::start_log(&[args(&["camera", "--rig", "r2", "--driver", "sim"]), d.as_("r1-camera")].concat());
    camera_impostor.wait_for("camera serving", QUICK);
    let mv = args(&["move", "--rig", "r1", "--translate-mm", "10,0,0"]);
    let out = run(&[mv, d.as_("r1-controller")].concat(), QUICK);
    assert!(out.status.success(), "move r1 through its own platform identity: {}", describe(&out));
    // A capture after that motion needs the camera to learn it from the platform (sim/hand).
    let out = run(
        &[args(&["capture", "--rig", "r1", "--out", &scratch.path("r1.png")]), d.as_("r1-controller")].concat(),
        QUICK,
    );
    assert!(out.status.success(), "capture after the move: {}", describe(&out));
    let capture_r2 = |session: zenoh::Session, wait: Duration| async move {
        let req =
            acr_protocol::CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("r2"), after_motion: 0, with_depth: false };
        query::<_, acr_protocol::Frame, AgentError>(&session, &keys::camera_capture(&rig_id("r2")), &req, wait).await
    };
    let rt = runtime();
    rt.block_on(async {
        let r2c = d.session("r2-controller").await;
        denied("r2's platform served by r1's identity", state(&r2c, "r2", DENIED_WAIT).await);
        denied("a move of r2 through r1's identity", jog(&r2c, "r2", 1, 10.0, DENIED_WAIT).await);
        denied("r2's camera served by r1's camera identity", capture_r2(r2c.clone(), DENIED_WAIT).await);
        r2c.close().await.unwrap();
    });
    // The same requests, once r2's own identities serve its keys, are answered.
    drop((impostor, camera_impostor));
    let _r2_platform =
        Agent::start(&[args(&["platform", "--rig", "r2", "--driver", "sim"]), d.as_("r2-platform")].concat());
    let _r2_camera = Agent::start(&[args(&["camera", "--rig", "r2", "--driver", "sim"]), d.as_("r2-camera")].concat());
    rt.block_on(async {
        let r2c = d.session("r2-controller").await;
        state(&r2c, "r2", ALLOWED_WAIT).await.expect("r2's platform answers r2's controller");
        let moved = jog(&r2c, "r2", 1, 10.0, ALLOWED_WAIT).await.expect("r2's controller moves r2");
        assert_eq!(moved.outcome, acr_protocol::MotionOutcome::Executed, "{}", moved.reason);
        capture_r2(r2c.clone(), ALLOWED_WAIT).await.expect("an answer").expect("r2's camera serves r2's controller");
        r2c.close().await.unwrap();
    });
}
