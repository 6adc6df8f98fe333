//! `acr platform --driver exec` with the documented example driver (ops/drivers/http_platform.py,
//! the one docs/drivers.md prints) against a small HTTP platform served by this test on loopback.
//! The platform's hand pose drives a split sim camera (this test answers its `sim/hand`), so a
//! relocalization through the driver is a real closed loop. Every process is killed when the
//! test ends; the HTTP server's threads end with the test process.

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message
mod support;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_protocol::*;
use nalgebra::{Isometry3, Vector3};
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(300);
const QUICK: Duration = Duration::from_secs(60);
/// As in e2e.rs: ACR-D's AFD < 0.5 px at 640x480 is 1-2 mm of camera motion at 1-2 m; this
/// platform moves exactly, so the sim's bounds hold.
const MAX_FINAL_ERROR_MM: f64 = 2.0;
const MAX_FINAL_ERROR_DEG: f64 = 0.1;
/// How long a hung `/rotate` holds its connection (longer than the driver timeout of the test).
const HANG: Duration = Duration::from_secs(20);

#[derive(Default)]
struct Hand {
    home_from_hand: Isometry3<f64>,
    /// Completed moves (each ends with `/rotate`): the last motion id, as ids count from 1 here.
    moves: u64,
    translates: u64,
    /// The next `/rotate` hangs instead of answering.
    hang_next: bool,
}

/// GET /translate?x=..&y=..&z=.. (mm), /rotate?rx=..&ry=..&rz=.. (degrees), /gohome.
fn serve_http(listener: TcpListener, hand: Arc<Mutex<Hand>>) {
    for stream in listener.incoming().map_while(Result::ok) {
        let hand = hand.clone();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut line = String::new();
            reader.read_line(&mut line).unwrap();
            let target = line.split_whitespace().nth(1).unwrap_or("/").to_string();
            let (path, query) = target.split_once('?').unwrap_or((&target, ""));
            let get = |name: &str| -> f64 {
                query.split('&').find_map(|kv| kv.strip_prefix(&format!("{name}="))).map_or(0.0, |v| v.parse().unwrap())
            };
            let mut h = hand.lock().unwrap();
            match path {
                "/translate" => {
                    let t = Vector3::new(get("x"), get("y"), get("z")) * 1e-3;
                    h.home_from_hand *= Isometry3::translation(t.x, t.y, t.z);
                    h.translates += 1;
                }
                "/rotate" if h.hang_next => {
                    h.hang_next = false;
                    drop(h);
                    std::thread::sleep(HANG);
                    return;
                }
                "/rotate" => {
                    let r = Vector3::new(get("rx"), get("ry"), get("rz")).map(f64::to_radians);
                    h.home_from_hand *= Isometry3::new(Vector3::zeros(), r);
                    h.moves += 1;
                }
                "/gohome" => h.home_from_hand = Isometry3::identity(),
                _ => {}
            }
            drop(h);
            let mut stream = stream;
            let _ = stream.write_all(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\nConnection: close\r\n\r\nok");
        });
    }
}

/// Answer `sim/hand` of `rig` from the HTTP platform's pose, as a sim platform would.
fn serve_sim_hand(runtime: &tokio::runtime::Runtime, port: u16, rig: RigId, hand: Arc<Mutex<Hand>>) -> zenoh::Session {
    let zenoh = acr_net::ZenohArgs {
        mode: Some("client".into()),
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        no_multicast_scouting: true,
        ..Default::default()
    };
    let session = runtime.block_on(zenoh.open()).unwrap();
    let s = session.clone();
    runtime.spawn(async move {
        let queryable = s.declare_queryable(keys::sim_hand(&rig).expr()).await.unwrap();
        while let Ok(query) = queryable.recv_async().await {
            let answer = {
                let h = hand.lock().unwrap();
                SimHand {
                    v: PROTOCOL_VERSION,
                    rig: rig.clone(),
                    last_motion: h.moves,
                    home_from_hand: Pose::from_isometry(&h.home_from_hand),
                    rig_arguments: None,
                }
            };
            acr_net::reply(&query, &answer).await.unwrap();
        }
    });
    session
}

fn example_driver() -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../ops/drivers/http_platform.py")
        .to_string_lossy()
        .into_owned()
}

/// docs/drivers.md prints the example driver whole: the file and the page cannot drift apart.
#[test]
fn the_documented_driver_is_the_tested_one() {
    let doc =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/drivers.md")).unwrap();
    let code = std::fs::read_to_string(example_driver()).unwrap();
    assert!(
        doc.contains(&format!("```python\n{code}```")),
        "docs/drivers.md must hold ops/drivers/http_platform.py verbatim"
    );
}

/// The example driver relocalizes a camera: ACR-D converges within the e2e bounds through
/// `acr platform --driver exec`. Then a `/rotate` that hangs past the driver timeout makes the
/// move's outcome unknown: `acr move` says so and fails, the id is spent (the platform's last id
/// moves on, its executed count does not), the move is not retried (one `/translate` for it), and
/// the next move starts a new child and executes.
#[test]
fn the_example_http_driver_relocalizes_and_an_unknown_outcome_is_never_retried() {
    let http = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}", http.local_addr().unwrap().port());
    let hand = Arc::new(Mutex::new(Hand::default()));
    let h = hand.clone();
    std::thread::spawn(move || serve_http(http, h));
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let _hands = serve_sim_hand(&runtime, port, rig_id("x1"), hand.clone());
    let platform = args(&["platform", "--rig", "x1", "--driver", "exec", "--exec-timeout-s", "3"]);
    let driver = args(&["--", "python3", &example_driver(), &url]);
    let _platform = Agent::start(&[platform, z.clone(), driver].concat());
    let _camera = Agent::start(
        &[args(&["camera", "--rig", "x1", "--driver", "sim", "--scene", "shelf", "--seed", "4"]), z.clone()].concat(),
    );
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-exec"]), z.clone()].concat());
    let scratch = Scratch::new("exec");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "x1", "--out", &reference]), z.clone()].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "x1", "--rotate-deg", "10", "--axis", "1,2,0", "--translate-mm", "60,-30,40"]);
    let out = run(&[mv, z.clone()].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    let summary = scratch.path("summary.json");
    let out = run(
        &[args(&["relocalize", "--rig", "x1", "--reference", &reference, "--json", &summary]), z.clone()].concat(),
        JOB_LIMIT,
    );
    assert!(out.status.success(), "relocalize: {}", describe(&out));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    assert!(s["final_error_mm"].as_f64().unwrap() < MAX_FINAL_ERROR_MM, "{s}");
    assert!(s["final_error_deg"].as_f64().unwrap() < MAX_FINAL_ERROR_DEG, "{s}");
    let executed = 1 + s["iterations"].as_u64().unwrap();
    assert_eq!(hand.lock().unwrap().moves, executed, "every motion reached the platform once");

    let translates = {
        let mut h = hand.lock().unwrap();
        h.hang_next = true;
        h.translates
    };
    let out = run(&[args(&["move", "--rig", "x1", "--translate-mm", "5,0,0"]), z.clone()].concat(), QUICK);
    assert!(!out.status.success(), "a hung move cannot succeed: {}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("outcome unknown"), "{}", describe(&out));
    assert_eq!(hand.lock().unwrap().translates, translates + 1, "the unknown move was sent once");
    let client = Client::connect(port);
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig_id("x1") };
    let st: PlatformState = client.ask(&keys::platform_state(&rig_id("x1")), &req, QUICK).unwrap();
    assert_eq!((st.last_motion, st.motions_executed), (executed + 1, executed), "the id is spent, not executed");
    let out = run(&[args(&["move", "--rig", "x1", "--translate-mm", "5,0,0"]), z].concat(), QUICK);
    assert!(out.status.success(), "a new child serves the next motion: {}", describe(&out));
    assert_eq!(hand.lock().unwrap().translates, translates + 2);
}
