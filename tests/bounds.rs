//! What one client can do to an agent and to the other clients: memory stays bounded under huge
//! payloads, an agent that never answers holds nobody up, a capture waiting for a motion does
//! not block other captures. Real processes on loopback, every wait bounded.

mod support;

use std::time::Duration;

use acr_protocol::*;
use support::*;

const ANSWER: Duration = Duration::from_secs(30);

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime")
}

/// A client session of the agent listening on `port`; `max_message_mib` lets it send (and
/// receive) messages that large.
async fn client(port: u16, max_message_mib: u32) -> zenoh::Session {
    wait_listening(port, "the agent");
    let z = acr_net::ZenohArgs {
        mode: Some("client".into()),
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        no_multicast_scouting: true,
        max_message_mib,
        ..Default::default()
    };
    z.open().await.expect("a client session")
}

/// `VmRSS` and `VmHWM` (peak) of process `pid`, MiB, from /proc.
fn memory_mib(pid: u32) -> (f64, f64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc status");
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .unwrap_or_else(|| panic!("{name} in /proc/{pid}/status"))
            / 1024.0
    };
    (field("VmRSS:"), field("VmHWM:"))
}

async fn platform_state(session: &zenoh::Session, rig: &str) -> PlatformState {
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id(rig) };
    acr_net::query::<_, PlatformState, AgentError>(session, &keys::platform_state(&rig_id(rig)), &req, ANSWER)
        .await
        .expect("an answer")
        .expect("a platform state")
}

/// Four 200 MiB payloads sent at once to the platform/move key of a sim rig started with
/// `extra`: its (idle, now, peak) resident memory, MiB, and the error codes it answered them
/// with; it must answer state afterwards.
fn flooded(extra: &[&str]) -> (f64, f64, f64, Vec<AgentErrorCode>) {
    let port = free_port();
    let sim = Agent::start(&[args(&["sim", "--rig", "m1"]), args(extra), listen(port)].concat());
    let rt = runtime();
    rt.block_on(async {
        let session = client(port, 1024).await;
        platform_state(&session, "m1").await;
        tokio::time::sleep(Duration::from_secs(1)).await;
        let (idle, _) = memory_mib(sim.pid());
        let key = keys::platform_move(&rig_id("m1"));
        let sends = (0..4u8).map(|i| {
            let session = session.clone();
            let expr = key.expr();
            async move {
                let junk = vec![i; 200 << 20];
                // Nobody answers a message that never arrives whole: each query ends at its timeout.
                let replies = session.get(&expr).payload(junk).timeout(Duration::from_secs(10)).await.expect("query");
                let mut codes = Vec::new();
                while let Ok(reply) = replies.recv_async().await {
                    if let Err(e) = reply.result() {
                        let bytes = e.payload().to_bytes();
                        match acr_protocol::decode::<AgentError>(&bytes) {
                            Ok(error) => codes.push(error.code),
                            // Zenoh's own word that the query's time ran out.
                            Err(_) if &bytes[..] == b"Timeout" => {}
                            Err(d) => panic!("{d}: {:?}", String::from_utf8_lossy(&bytes)),
                        }
                    }
                }
                codes
            }
        });
        let codes: Vec<AgentErrorCode> = futures_join_all(sends).await.into_iter().flatten().collect();
        tokio::time::sleep(Duration::from_secs(1)).await;
        let (rss, peak) = memory_mib(sim.pid());
        platform_state(&session, "m1").await;
        let _ = session.close().await;
        (idle, rss, peak, codes)
    })
}

/// The agent's transport refuses messages over its maximum size (16 MiB by default) instead of
/// assembling them: four 200 MiB payloads at once grow its peak resident memory by less than
/// 100 MiB over idle (the bound; before the limit it peaked at 1.1 GiB and kept 716 MB),
/// and it still answers afterwards. The positive control: the same payloads to a sim started
/// with `--max-message-mib 1024` are assembled, and its peak grows by at least one of them.
#[test]
fn huge_payloads_do_not_grow_an_agents_memory() {
    let (idle, rss, peak, codes) = flooded(&[]);
    assert!(peak - idle < 100.0, "peak {peak:.0} MiB against {idle:.0} MiB idle");
    assert!(rss - idle < 100.0, "now {rss:.0} MiB against {idle:.0} MiB idle");
    assert!(codes.is_empty(), "dropped by the transport, never read: {codes:?}");
    // Assembled, they reach the platform, which refuses each before decoding it (over 64 KiB).
    let (idle, _, peak, codes) = flooded(&["--max-message-mib", "1024"]);
    assert!(peak - idle >= 200.0, "with a 1 GiB limit the payloads are assembled: peak {peak:.0} MiB, idle {idle:.0}");
    assert_eq!(codes, vec![AgentErrorCode::TooLarge; 4]);
}

/// A command run again and again leaves nothing of itself in the agents it talks to. Zenoh 1.10
/// never unmaps a shared-memory segment it has read from, so an estimator kept every `acr
/// relocalize` session's pool mapped (RSS 69 -> 338 MiB over six runs); `acr relocalize` now opens
/// without shared memory: after the first run, three more map nothing new in the estimator. The
/// positive control, two runs with `--shared-memory on`: each leaves at least one new segment
/// mapped (through a zenohd with shared memory, as `ops/setup.sh --tests` installs it).
#[test]
fn relocalize_runs_leave_no_shared_memory_mapped_in_the_estimator() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sim = Agent::start(&[args(&["sim", "--rig", "sm1"]), z.clone()].concat());
    let estimator = Agent::start(&[args(&["estimator", "--id", "e-shm"]), z.clone()].concat());
    let scratch = Scratch::new("shm-runs");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "sm1", "--out", &reference]), z.clone()].concat(), ANSWER);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let relocalize = |extra: &[&str]| {
        let command = [args(&["relocalize", "--rig", "sm1", "--reference", &reference]), args(extra), z.clone()];
        let out = run(&command.concat(), Duration::from_secs(120));
        assert!(out.status.success(), "relocalize {extra:?}: {}", describe(&out));
    };
    relocalize(&[]);
    let first = shm_mappings(estimator.pid());
    for _ in 0..3 {
        relocalize(&[]);
    }
    assert_eq!(shm_mappings(estimator.pid()), first, "runs without shared memory left segments mapped");
    relocalize(&["--shared-memory", "on"]);
    let one = shm_mappings(estimator.pid());
    relocalize(&["--shared-memory", "on"]);
    let two = shm_mappings(estimator.pid());
    assert!(
        first.len() < one.len() && one.len() < two.len(),
        "runs with shared memory map a segment each (the control; is zenohd built with shared memory?): \
         {} then {} then {}",
        first.len(),
        one.len(),
        two.len()
    );
}

/// Wait for every future, their outputs in order (a tiny join_all, not worth a dependency).
async fn futures_join_all<T: Send + 'static, F: std::future::Future<Output = T> + Send + 'static>(
    futures: impl Iterator<Item = F>,
) -> Vec<T> {
    let handles: Vec<_> = futures.map(tokio::spawn).collect();
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.expect("task"));
    }
    out
}

/// A standby "estimator" that accepts reference registrations and never answers: the healthy
/// estimator's answer is taken, and the registration returns within the grace after it
/// (REGISTRATION_GRACE, 3 s) plus the healthy estimator's own time, not when its timeout ends:
/// with an estimate timeout of an hour, a registration that waited for the hung one would
/// never return within the test's 2 minutes.
#[test]
fn a_hung_standby_estimator_does_not_hold_up_registration() {
    let port = free_port();
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-healthy"]), listen(port)].concat());
    let mut rig = acr_sim::Rig::new(acr_sim::RigConfig { seed: 5, ..Default::default() }).expect("sim rig");
    let (image, _) = rig.capture(false);
    let intrinsics = rig.intrinsics().clone();
    let rt = runtime();
    rt.block_on(async {
        let session = client(port, 16).await;
        // The hung one: holds every query it gets, answering none.
        let hung = session.declare_queryable(format!("{}/estimator/reference/*", keys::ROOT)).await.expect("queryable");
        let held = tokio::spawn(async move {
            let mut held = Vec::new();
            while let Ok(q) = hung.recv_async().await {
                held.push(q);
            }
        });
        acr_net::any_alive(&session, keys::AgentRole::Estimator, ANSWER).await.expect("liveliness");
        let hash = reference_hash(&intrinsics, &image);
        let reg = ReferenceRegistration { v: PROTOCOL_VERSION, hash, intrinsics, image };
        let timeouts = acr_jobs::Timeouts { estimate: Duration::from_secs(3600), ..acr_jobs::Timeouts::default() };
        let zrig = acr_jobs::ZenohRig::new(session.clone(), &rig_id("h1"), reg, timeouts).await;
        let features = tokio::time::timeout(Duration::from_secs(120), zrig.register())
            .await
            .expect("the registration returned without waiting out the hung estimator")
            .expect("registered by the healthy estimator");
        assert!(features > 100, "{features} features");
        held.abort();
        let _ = session.close().await;
    });
}

/// A capture after a motion that never comes waits for it (and is refused after its wait), but a
/// capture after motion 0 sent while it waits (the camera's log says it does) is answered first:
/// captures are served side by side.
#[test]
fn a_capture_waiting_for_a_motion_does_not_block_other_captures() {
    let port = free_port();
    let sim = Watched::start_filtered(&[args(&["sim", "--rig", "c1"]), listen(port)].concat(), "warn,acr_camera=debug");
    let rt = runtime();
    rt.block_on(async {
        let session = client(port, 16).await;
        platform_state(&session, "c1").await;
        let key = keys::camera_capture(&rig_id("c1"));
        let request =
            |after_motion| CaptureRequest { v: PROTOCOL_VERSION, rig: rig_id("c1"), after_motion, with_depth: false };
        let waiting = {
            let (session, key, req) = (session.clone(), key.clone(), request(99));
            tokio::spawn(async move { acr_net::query_once::<_, Frame, AgentError>(&session, &key, &req, ANSWER).await })
        };
        let line = tokio::task::block_in_place(|| sim.wait_for("capture waits for its motion", ANSWER));
        // The log's colours (ANSI escapes, ESC ... m) aside: the fields as `wanted=99`.
        let mut plain = String::new();
        let mut in_escape = false;
        for c in line.chars() {
            match (in_escape, c) {
                (false, '\u{1b}') => in_escape = true,
                (true, 'm') => in_escape = false,
                (false, c) => plain.push(c),
                (true, _) => {}
            }
        }
        assert!(plain.contains("wanted=99"), "{plain}");
        let frame = acr_net::query::<_, Frame, AgentError>(&session, &key, &request(0), ANSWER)
            .await
            .expect("an answer")
            .expect("a frame after motion 0");
        assert_eq!(frame.after_motion, 0);
        assert!(!waiting.is_finished(), "the first capture is still waiting for motion 99");
        let first = waiting.await.expect("task").expect("an answer");
        let err = first.expect_err("no frame after a motion that never came");
        assert_eq!(err.code, AgentErrorCode::NotAcknowledged, "{err}");
        let _ = session.close().await;
    });
}
