//! Recording, replay and report pictures over real processes on loopback, each bounded in time.
//! A demo recording is read back by acr's own reader (`acr replay --info`) and by the Python
//! `mcap` package; recorders are killed mid-run; a replay's frames give an estimator the inputs of
//! the recorded estimates, bit for bit, and so the same estimates.
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

mod support;

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use acr_net::{query, ZenohArgs};
use acr_protocol::*;
use support::*;

const DEMO_LIMIT: Duration = Duration::from_secs(240);
const QUICK: Duration = Duration::from_secs(60);
/// The recorder finishes a chunk at least this often; waiting longer than it means the traffic
/// so far is on disk in whole chunks.
const FLUSHED_AFTER: Duration = Duration::from_millis(2500);
const DEMO_RIG: &str = "demo";

/// One demo run with `--record`, shared by the tests below (made once, by the first to ask).
struct Demo {
    dir: Scratch,
    summary: serde_json::Value,
}

impl Demo {
    fn recording(&self) -> String {
        self.dir.path("demo.mcap")
    }
}

fn demo() -> &'static Demo {
    static DEMO: OnceLock<Demo> = OnceLock::new();
    DEMO.get_or_init(|| {
        let dir = Scratch::new("record-demo");
        let out = run(&args(&["demo", "--out", &dir.path(""), "--record", &dir.path("demo.mcap")]), DEMO_LIMIT);
        assert!(out.status.success(), "demo: {}", describe(&out));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("recording ") && stdout.contains("compression"), "recording stats printed:\n{stdout}");
        let summary = json(&dir.path("summary.json"));
        Demo { dir, summary }
    })
}

/// `acr replay --info FILE` as JSON.
fn info(file: &str) -> serde_json::Value {
    let out = run(&args(&["replay", "--info", file]), QUICK);
    assert!(out.status.success(), "replay --info: {}", describe(&out));
    serde_json::from_slice(&out.stdout).expect("JSON from replay --info")
}

/// Message counts by topic, from `acr replay --info`.
fn counts(info: &serde_json::Value) -> HashMap<String, u64> {
    let channels = info["channels"].as_array().expect("channels");
    channels.iter().map(|c| (c["topic"].as_str().unwrap().to_string(), c["messages"].as_u64().unwrap())).collect()
}

/// Protocol messages of one type (`Frame`) in a recording, read with the project's reader.
fn recorded(file: &str, type_name: &str) -> Vec<Vec<u8>> {
    let contents = acr_record::read(Path::new(file)).expect("a readable recording");
    contents.protocol.into_iter().filter(|m| m.message_type == type_name).map(|m| m.bytes).collect()
}

/// The Python reader: the summary's channels (topic, schema, encoding, count) and chunk count,
/// or for a file without summary the messages read before its end; the first RawImage's pixels
/// go to `pixels`.
const PYTHON_READER: &str = r#"
import base64, json, sys
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message
path, pixels, complete = sys.argv[1], sys.argv[2], sys.argv[3] == "complete"
with open(path, "rb") as f:
    if complete:
        reader = make_reader(f)
        summary = reader.get_summary()
        stats = summary.statistics
        channels = {c.topic: {"schema": summary.schemas[c.schema_id].name, "encoding": c.message_encoding,
                              "messages": stats.channel_message_counts[c.id]} for c in summary.channels.values()}
        for schema, channel, message in reader.iter_messages(topics=["/demo/camera/rgb"]):
            image = json.loads(message.data)
            with open(pixels, "wb") as out:
                out.write(base64.b64decode(image["data"]))
            break
        print(json.dumps({"channels": channels, "chunks": len(summary.chunk_indexes), "messages": stats.message_count}))
    else:
        messages, ended = 0, None
        try:
            for record in StreamReader(f).records:
                messages += isinstance(record, Message)
        except Exception as e:
            ended = type(e).__name__
        print(json.dumps({"messages": messages, "ended": ended}))
"#;

fn python_read(file: &str, pixels: &str, complete: bool) -> serde_json::Value {
    let mode = if complete { "complete" } else { "prefix" };
    let out = python_mcap().args(["-c", PYTHON_READER, file, pixels, mode]).output().expect("python3");
    assert!(out.status.success(), "python mcap reader: {}", describe(&out));
    serde_json::from_slice(&out.stdout).expect("JSON from the python reader")
}

#[test]
fn demo_recording_reads_back_in_acr_and_in_python() {
    let demo = demo();
    let file = demo.recording();
    let ours = info(&file);
    assert_eq!(ours["complete"], true, "{ours}");
    assert!(ours["chunks"].as_u64().unwrap() >= 2, "chunked: {ours}");
    let by_topic = counts(&ours);
    let iterations = demo.summary["iterations"].as_u64().unwrap();
    let estimates = demo.summary["history"].as_array().unwrap().len() as u64;
    let rig = |k: &str| format!("acr/v1/rig/{DEMO_RIG}/{k}");
    // One frame per estimate (no failed attempts in the demo), one motion per iteration.
    assert_eq!(demo.summary["failed_attempts"], 0);
    assert_eq!(by_topic[&rig("camera/capture")], estimates, "{ours}");
    assert_eq!(by_topic[&rig("camera/capture/request")], estimates);
    assert_eq!(by_topic["acr/v1/estimator/estimate"], estimates);
    // One motion executed per iteration; a request that came sooner than the platform's rate
    // limit allows (guided estimates are fast) is refused rate_exceeded and sent again.
    let results: Vec<MotionResult> =
        recorded(&file, "MotionResult").iter().map(|b| acr_protocol::decode(b).expect("a MotionResult")).collect();
    let executed = results.iter().filter(|r| r.outcome == MotionOutcome::Executed).count() as u64;
    assert_eq!(executed, iterations, "one motion executed per iteration");
    for r in results.iter().filter(|r| r.outcome != MotionOutcome::Executed) {
        assert_eq!(r.refusal, Some(RefusalCode::RateExceeded), "only rate-limit refusals are resent: {}", r.reason);
    }
    assert_eq!(by_topic[&rig("platform/move")], results.len() as u64);
    assert_eq!(by_topic[&rig("platform/move/request")], results.len() as u64, "one request per answer");
    assert_eq!(by_topic["/demo/camera/rgb"], estimates);
    assert_eq!(by_topic["/demo/camera/depth"], estimates);
    assert_eq!(by_topic["/demo/camera/calibration"], estimates);
    assert_eq!(by_topic["/demo/tf/hand"], results.len() as u64, "the hand's pose with every platform answer");
    assert_eq!(by_topic["/demo/tf/camera"], estimates, "one camera pose per estimate acted on");
    assert_eq!(by_topic[&rig("controller/status")], by_topic["/demo/controller/status"]);
    for c in ours["channels"].as_array().unwrap() {
        let (schema, encoding) = (c["schema"].as_str().unwrap(), c["message_encoding"].as_str().unwrap());
        match encoding {
            "cbor" => assert!(schema.starts_with("acr.v1."), "{c}"),
            "json" => assert_eq!(c["schema_encoding"], "jsonschema", "{c}"),
            other => panic!("unexpected encoding {other}: {c}"),
        }
    }

    let pixels = demo.dir.path("first_rgb.bin");
    let python = python_read(&file, &pixels, true);
    assert_eq!(python["messages"], ours["messages"], "python {python}\nacr {ours}");
    assert_eq!(python["chunks"], ours["chunks"]);
    let channels = python["channels"].as_object().unwrap();
    assert_eq!(channels.len(), by_topic.len());
    for c in ours["channels"].as_array().unwrap() {
        let theirs = &channels[c["topic"].as_str().unwrap()];
        assert_eq!(theirs["schema"], c["schema"]);
        assert_eq!(theirs["encoding"], c["message_encoding"]);
        assert_eq!(theirs["messages"], c["messages"]);
    }
    assert_eq!(channels["/demo/camera/rgb"]["schema"], "foxglove.RawImage");
    assert_eq!(channels["/demo/tf/camera"]["schema"], "foxglove.FrameTransform");
    // The Foxglove image Python decoded holds the pixels of the first protocol frame.
    let frames = recorded(&file, "Frame");
    let first: Frame = decode(&frames[0]).expect("a protocol frame");
    assert_eq!(std::fs::read(&pixels).unwrap(), first.rgb.data, "RawImage rgb8 = Frame.rgb");
}

/// Mean |red - green| of an overlay: how much the reference (red) and the frame (green, blue)
/// disagree, in grey levels.
fn disagreement(path: &Path) -> f64 {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    let n = (img.width() * img.height()) as f64;
    img.pixels().map(|p| f64::from(p[0].abs_diff(p[1]))).sum::<f64>() / n
}

#[test]
fn demo_writes_report_pictures() {
    let demo = demo();
    let dir = &demo.dir.0;
    for (name, size) in [
        ("reference.png", (640, 480)),
        ("initial.png", (640, 480)),
        ("final.png", (640, 480)),
        ("overlay_initial.png", (640, 480)),
        ("overlay_final.png", (640, 480)),
        ("afd.png", (800, 500)),
        ("error.png", (800, 500)),
        ("path.png", (1200, 560)),
    ] {
        let path = dir.join(name);
        let dims = image::image_dimensions(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(dims, size, "{name}");
    }
    // Converged means the final view matches the reference far better than the start did.
    let before = disagreement(&dir.join("overlay_initial.png"));
    let after = disagreement(&dir.join("overlay_final.png"));
    assert!(after < before / 2.0, "reference and frame agree after relocalization: {after:.1} vs {before:.1}");
    // The overlay's green and blue are both the frame: a grey where the images agree.
    let overlay = image::open(dir.join("overlay_final.png")).unwrap().to_rgb8();
    assert!(overlay.pixels().all(|p| p[1] == p[2]), "green and blue channels are the frame's luminance");
}

#[test]
fn killed_recorder_leaves_a_readable_prefix_and_sigint_closes_cleanly() {
    let port = free_port();
    let scratch = Scratch::new("record-kill");
    let mut sim = args(&["sim", "--rig", "k1", "--scene", "wall", "--seed", "2", "-l"]);
    sim.push(format!("tcp/127.0.0.1:{port}"));
    sim.push("--no-multicast-scouting".into());
    let _sim = Agent::start(&sim);
    let (killed, stopped) = (scratch.path("killed.mcap"), scratch.path("stopped.mcap"));
    let start = |file: &str| {
        let r = Watched::start(&[args(&["record", "--rig", "k1", "--out", file]), connect(port)].concat());
        r.wait_for("recording", QUICK);
        r
    };
    let kill_me = start(&killed);
    let mut stop_me = start(&stopped);
    // Let the subscriptions reach the sim before it publishes.
    std::thread::sleep(Duration::from_secs(1));
    let captures = 2;
    for i in 0..captures {
        let out = run(
            &[args(&["capture", "--rig", "k1", "--out", &scratch.path(&format!("c{i}.png"))]), connect(port)].concat(),
            QUICK,
        );
        assert!(out.status.success(), "capture: {}", describe(&out));
    }
    let out = run(&[args(&["move", "--rig", "k1", "--translate-mm", "10,0,0"]), connect(port)].concat(), QUICK);
    assert!(out.status.success(), "move: {}", describe(&out));
    std::thread::sleep(FLUSHED_AFTER);

    kill_me.signal("KILL");
    drop(kill_me);
    let prefix = info(&killed);
    assert_eq!(prefix["complete"], false, "no summary after SIGKILL: {prefix}");
    let by_topic = counts(&prefix);
    assert_eq!(by_topic["acr/v1/rig/k1/camera/frame"], captures, "{prefix}");
    assert_eq!(by_topic["acr/v1/rig/k1/platform/state"], 1, "{prefix}");
    assert_eq!(by_topic["/k1/camera/rgb"], captures, "{prefix}");
    let python = python_read(&killed, &scratch.path("unused.bin"), false);
    assert_eq!(python["messages"], prefix["messages"], "python reads the same prefix: {python}");
    assert_eq!(python["ended"], "EndOfFile", "the prefix ends between records: {python}");

    stop_me.signal("INT");
    let (status, lines) = stop_me.wait(QUICK);
    assert!(status.success(), "recorder exits 0 on SIGINT: {status:?}");
    assert!(lines.iter().any(|l| l.contains("messages on")), "stats printed: {lines:?}");
    let full = info(&stopped);
    assert_eq!(full["complete"], true, "summary and footer after SIGINT: {full}");
    assert_eq!(counts(&full)["acr/v1/rig/k1/camera/frame"], captures);
    let python = python_read(&stopped, &scratch.path("unused.bin"), true);
    assert_eq!(python["messages"], full["messages"]);
}

#[test]
fn replayed_frames_give_the_recorded_estimates() {
    let demo = demo();
    let file = demo.recording();
    let frames = recorded(&file, "Frame");
    let estimates: HashMap<u64, Estimate> = recorded(&file, "Estimate")
        .iter()
        .map(|b| decode::<Estimate>(b).expect("a recorded estimate"))
        .map(|e| (e.frame_seq, e))
        .collect();
    // The job sent each frame after a motion with a prediction: the estimate before the motion
    // composed with it (the demo's acr-d guesses the hand-eye transform as the identity). Both
    // are recorded, so the replay sends the same hint and must get the same guided estimate.
    let motions: HashMap<u64, MotionCommand> = recorded(&file, "MotionCommand")
        .iter()
        .map(|b| decode::<MotionCommand>(b).expect("a recorded motion"))
        .map(|m| (m.id, m))
        .collect();
    let acted_on =
        |after_motion: u64| estimates.values().filter(|e| e.after_motion == after_motion).max_by_key(|e| e.frame_seq);
    let prediction = |frame: &Frame| {
        let motion = motions.get(&frame.after_motion)?;
        let before = acted_on(frame.after_motion.checked_sub(1)?)?;
        acr_controller::predict(before, &motion.hand_motion.to_isometry(), &nalgebra::Isometry3::identity())
    };
    assert!(
        estimates.values().any(|e| e.path == Some(EstimatePath::Guided)),
        "the demo's later estimates are guided: {:?}",
        estimates.values().map(|e| e.path).collect::<Vec<_>>()
    );
    let registrations = recorded(&file, "ReferenceRegistration");
    assert_eq!(registrations.len(), 1, "the reference registration is recorded");
    let registration: ReferenceRegistration = decode(&registrations[0]).unwrap();

    let (estimator_port, listen_port) = (free_port(), free_port());
    let mut est = args(&["estimator", "--id", "e-replay", "-l"]);
    est.push(format!("tcp/127.0.0.1:{estimator_port}"));
    est.push("--no-multicast-scouting".into());
    let _estimator = Agent::start(&est);

    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let zenoh = ZenohArgs {
            listen: vec![format!("tcp/127.0.0.1:{listen_port}")],
            connect: vec![format!("tcp/127.0.0.1:{estimator_port}")],
            no_multicast_scouting: true,
            ..Default::default()
        };
        let session = zenoh.open().await.unwrap();
        let timeout = Duration::from_secs(30);
        let key = keys::estimator_reference(&registration.hash).unwrap();
        let r = query::<_, ReferenceRegistered, EstimateError>(&session, &key, &registration, timeout).await.unwrap();
        r.expect("the recorded reference registers");
        let subscriber = session.declare_subscriber(keys::rig_pattern(&rig_id(DEMO_RIG))).await.unwrap();

        let _replay = Agent::start(&[args(&["replay", &file, "--rate", "4"]), connect(listen_port)].concat());
        let mut replayed = Vec::new();
        let deadline = Instant::now() + QUICK;
        while replayed.len() < frames.len() {
            let left = deadline.saturating_duration_since(Instant::now());
            let sample =
                tokio::time::timeout(left, subscriber.recv_async()).await.expect("replayed frames in time").unwrap();
            if sample.key_expr().as_str().ends_with("camera/capture") {
                replayed.push(sample.payload().to_bytes().into_owned());
            }
        }
        assert_eq!(replayed, frames, "replayed frames are the recorded bytes");

        for bytes in &replayed {
            let frame: Frame = decode(bytes).unwrap();
            let recorded = &estimates[&frame.seq];
            let request = EstimateRequest {
                v: PROTOCOL_VERSION,
                reference: registration.hash.clone(),
                method: recorded.method,
                prediction: prediction(&frame),
                frame,
            };
            let again = query::<_, Estimate, EstimateError>(&session, &keys::estimator_estimate(), &request, timeout)
                .await
                .unwrap()
                .expect("an estimate of a replayed frame");
            assert_eq!(again.ref_from_cur, recorded.ref_from_cur, "frame {}", recorded.frame_seq);
            assert_eq!((again.matches, again.inliers), (recorded.matches, recorded.inliers));
            assert_eq!(again.afd_px, recorded.afd_px);
            assert_eq!(again.reprojection_rms_px, recorded.reprojection_rms_px);
            assert_eq!((again.path, again.profile), (recorded.path, recorded.profile));
        }
        session.close().await.unwrap();
    });
}

/// A recording that cannot be written (here /dev/full: every write fails as on a full disk)
/// costs the recording, never the result: the job still converges, its summary is printed and
/// summary.json written, the recorder says at once that it stopped, and the exit code is 1
/// because a file asked for is missing.
#[test]
fn a_full_disk_loses_the_recording_not_the_result() {
    let dir = Scratch::new("record-full");
    let out = run(&args(&["demo", "--out", &dir.path(""), "--record", "/dev/full"]), DEMO_LIMIT);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stdout.contains("converged after"), "the summary is printed: {}", describe(&out));
    let summary = json(&dir.path("summary.json"));
    assert_eq!(summary["converged"], true, "summary.json is written");
    assert!(stderr.contains("recording /dev/full stopped"), "the recorder warned: {}", describe(&out));
    assert_eq!(out.status.code(), Some(1), "a missing recording is an error: {}", describe(&out));
}
