//! Through a real `zenohd` on loopback: agents as separate client processes, as in an edge +
//! workstation deployment (docs/deploy.md). Bounds as in e2e.rs: converged means AFD < 0.5 px
//! and a true final error under 2 mm.

mod support;

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(300);
/// The link cut in mid-job, and the longest wait for the job to say it is paused.
const CUT: Duration = Duration::from_secs(5);
const PAUSE_LIMIT: Duration = Duration::from_secs(8);

/// Two sim rigs (one process each) and one estimator, all clients of one router: both rigs
/// relocalize at the same time, sharing the estimator. At the same time, as their progress lines
/// show: each job printed its first iteration before the other printed its last.
#[test]
fn two_rigs_share_one_estimator_through_zenohd() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sims: Vec<Agent> = [("r1", "desk", "11"), ("r2", "wall", "12")]
        .iter()
        .map(|(rig, scene, seed)| {
            Agent::start(&[args(&["sim", "--rig", rig, "--scene", scene, "--seed", seed]), z.clone()].concat())
        })
        .collect();
    let _estimator = Agent::start(&[args(&["estimator", "--id", "shared"]), z.clone()].concat());
    let scratch = Scratch::new("two-rigs");

    for rig in ["r1", "r2"] {
        let reference = scratch.path(&format!("{rig}.png"));
        let out = run(&[args(&["capture", "--rig", rig, "--out", &reference]), z.clone()].concat(), JOB_LIMIT);
        assert!(out.status.success(), "capture {rig}: {}", describe(&out));
        let mv = args(&["move", "--rig", rig, "--rotate-deg", "8", "--axis", "0,1,1", "--translate-mm", "50,30,-40"]);
        let out = run(&[mv, z.clone()].concat(), JOB_LIMIT);
        assert!(out.status.success(), "move {rig}: {}", describe(&out));
    }

    // Both jobs at once.
    let jobs: Vec<_> = ["r1", "r2"]
        .iter()
        .map(|rig| {
            let summary = scratch.path(&format!("{rig}.json"));
            let reference = scratch.path(&format!("{rig}.png"));
            let job = Watched::start(
                &[args(&["relocalize", "--rig", rig, "--reference", &reference, "--json", &summary]), z.clone()]
                    .concat(),
            );
            (rig.to_string(), summary, job)
        })
        .collect();
    let mut iterations = Vec::new();
    for (rig, summary, mut job) in jobs {
        let (status, lines) = job.wait_timed(JOB_LIMIT);
        let text: Vec<&str> = lines.iter().map(|(_, l)| l.as_str()).collect();
        assert!(status.success(), "relocalize {rig}: {status}\n{}", text.join("\n"));
        let s = json(&summary);
        assert_eq!(s["converged"], true, "{rig}: {s}");
        assert!(s["final_error_mm"].as_f64().unwrap() < 2.0, "{rig}: {s}");
        let times: Vec<Instant> = lines.iter().filter(|(_, l)| l.starts_with("iter ")).map(|(t, _)| *t).collect();
        assert!(!times.is_empty(), "{rig} printed no iteration:\n{}", text.join("\n"));
        iterations.push((times[0], times[times.len() - 1]));
    }
    let ((first_1, last_1), (first_2, last_2)) = (iterations[0], iterations[1]);
    assert!(first_1 < last_2 && first_2 < last_1, "the two jobs did not overlap: {iterations:?}");
}

/// Failover: the job registers its reference with estimator `first` only; a standby `second`
/// comes up and `first` is killed while the job still runs. The job's next estimate reaches
/// `second`, which does not know the reference (`unknown_reference`): the job registers it
/// again there (seen in `second`'s log: only this job could register it, and only after the
/// kill) and converges. The platform's own count of executed motions shows no motion was
/// executed twice: the perturbation plus one per iteration.
#[test]
fn a_standby_estimator_takes_over_when_the_first_is_killed_mid_job() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let _sim = Agent::start(&[args(&["sim", "--rig", "f1", "--scene", "shelf", "--seed", "21"]), z.clone()].concat());
    let mut first = Agent::start(&[args(&["estimator", "--id", "first"]), z.clone()].concat());
    let scratch = Scratch::new("failover");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "f1", "--out", &reference]), z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "capture: {}", describe(&out));
    // A large perturbation, so the job needs several iterations (6-8 here).
    let mv = args(&["move", "--rig", "f1", "--rotate-deg", "18", "--axis", "-1,1,1", "--translate-mm", "150,120,-130"]);
    let out = run(&[mv, z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "move: {}", describe(&out));
    let before = state(&z, "f1");

    let summary = scratch.path("summary.json");
    let mut job = Watched::start(
        &[args(&["relocalize", "--rig", "f1", "--reference", &reference, "--json", &summary]), z.clone()].concat(),
    );
    job.wait_for("reference registered", JOB_LIMIT);
    let second = Watched::start_log(&[args(&["estimator", "--id", "second"]), z.clone()].concat());
    second.wait_for("estimator serving", JOB_LIMIT);
    first.kill();
    let dead = Instant::now();
    assert!(job.running(), "the job was still running when the first estimator died");
    let (status, rest) = job.wait_timed(JOB_LIMIT);
    let text = rest.iter().map(|(_, l)| l.as_str()).collect::<Vec<_>>().join("\n");
    assert!(status.success(), "relocalize: {status}\n{text}");
    // A job prints an iteration's line as soon as its estimate is answered (stdout is line
    // buffered): a line read 200 ms after the kill is an estimate the dead `first` cannot have
    // given.
    let after = rest.iter().filter(|(at, l)| l.starts_with("iter ") && *at > dead + Duration::from_millis(200)).count();
    assert!(after >= 1, "iterations estimated after the first estimator died:\n{text}");
    second.wait_for("reference registered", Duration::from_secs(10));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    let iterations = s["iterations"].as_u64().unwrap();
    let after = state(&z, "f1");
    assert_eq!(after.motions_executed - before.motions_executed, iterations, "one motion executed per iteration");
}

/// The platform state of `rig`, asked with `acr`'s own client (the zenoh arguments `z`).
fn state(z: &[String], rig: &str) -> acr_protocol::PlatformState {
    let port: u16 = z[3].rsplit(':').next().and_then(|p| p.parse().ok()).expect("a port in the client arguments");
    let client = Client::connect(port);
    let req = acr_protocol::StateRequest { v: acr_protocol::PROTOCOL_VERSION, rig: rig_id(rig) };
    client.ask(&acr_protocol::keys::platform_state(&rig_id(rig)), &req, Duration::from_secs(20)).expect("a state")
}

/// The rig behind an impaired link to the router (20 ms delay + up to 10 ms jitter each way, a
/// 50 Mbit/s cap), then a 5 s cut of that link in mid-job: ACR-D still converges in the same
/// iteration budget as on loopback (8, the e2e bound), the job says it is waiting during the cut
/// and that it resumed after, instead of failing, and no motion is executed twice.
#[test]
fn a_slow_link_and_a_five_second_cut_do_not_break_a_job() {
    let router_port = free_port();
    let relay_port = free_port();
    let _router = Router::start(router_port);
    let relay = Relay::start(
        relay_port,
        router_port,
        Impairment { delay: Duration::from_millis(20), jitter: Duration::from_millis(10), bytes_per_s: 50e6 / 8.0 },
    );
    let z = client_of(router_port);
    let _sim = Agent::start(
        &[args(&["sim", "--rig", "w1", "--scene", "desk", "--seed", "31"]), client_of(relay_port)].concat(),
    );
    let _estimator = Agent::start(&[args(&["estimator", "--id", "ws"]), z.clone()].concat());
    let scratch = Scratch::new("impaired");
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "w1", "--out", &reference]), z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "w1", "--rotate-deg", "12", "--axis", "1,2,0", "--translate-mm", "80,-40,60"]);
    let out = run(&[mv, z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "move: {}", describe(&out));
    let before = state(&z, "w1");

    let summary = scratch.path("summary.json");
    let mut job = Watched::start(
        &[args(&["relocalize", "--rig", "w1", "--reference", &reference, "--json", &summary]), z.clone()].concat(),
    );
    // Cut mid-job: once the first iteration is done (its motion executed), more are to come.
    job.wait_for("iter  1", JOB_LIMIT);
    relay.cut(true);
    let cut = Instant::now();
    // Within an iteration the job needs the rig (a capture or a motion); unanswered for 2 s
    // (rig_io::STALL_NOTICE) the controller says it is waiting. The link stays cut for 5 s, or
    // until that line shows if a slow estimate delayed it (at most PAUSE_LIMIT, under the
    // 10 s capture deadline, so the job waits out the cut rather than retrying).
    let line = job.wait_for("waiting: no reply from rig w1", PAUSE_LIMIT);
    assert!(line.contains("still waiting"), "{line}");
    std::thread::sleep(CUT.saturating_sub(cut.elapsed()));
    relay.cut(false);
    let (status, rest) = job.wait(JOB_LIMIT);
    assert!(status.success(), "relocalize: {status}\n{}", rest.join("\n"));
    assert!(rest.iter().any(|l| l.starts_with("resumed: rig w1")), "the job said it resumed:\n{}", rest.join("\n"));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    let iterations = s["iterations"].as_u64().unwrap();
    assert!(iterations <= 8, "{iterations} iterations over the impaired link");
    // The platform's own count: one executed motion per iteration, none twice across the cut.
    let after = state(&z, "w1");
    assert_eq!(after.motions_executed - before.motions_executed, iterations, "one motion executed per iteration");
}

/// An edge + workstation deployment on hosts of our own: network namespaces for the router, the
/// rig and the workstation (ops/netns/netns.sh), zenohd on the router host, the sim on the rig
/// host, estimator and controller on the workstation; the rig's link is taken down for 5 s after
/// the job's first iteration (a partition): the job says it waits and that it resumed, converges
/// within the loopback bound of 8 iterations, and the platform executed one motion per iteration.
#[test]
fn edge_and_workstation_in_network_namespaces_survive_a_partition() {
    let net = Netns::up();
    let acr = Path::new(env!("CARGO_BIN_EXE_acr"));
    let spawn = |host: &str, program: &Path, a: &[String]| {
        Guard(
            net.command(host, program)
                .args(a)
                .env("ACR_LOG", "warn")
                .stdout(Stdio::null())
                .stderr(Stdio::inherit())
                .spawn()
                .expect("spawn"),
        )
    };
    let _router = spawn("router", &zenohd(), &args(&["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]));
    net.wait_for("rig", "10.77.0.1", 7447);
    net.wait_for("ws", "10.78.0.1", 7447);
    let rig_z = args(&["-m", "client", "-e", "tcp/10.77.0.1:7447", "--no-multicast-scouting"]);
    let ws_z = args(&["-m", "client", "-e", "tcp/10.78.0.1:7447", "--no-multicast-scouting"]);
    let _sim = spawn("rig", acr, &[args(&["sim", "--rig", "n1", "--scene", "wall", "--seed", "51"]), rig_z].concat());
    let _estimator = spawn("ws", acr, &[args(&["estimator", "--id", "ws"]), ws_z.clone()].concat());
    let scratch = Scratch::new("netns");
    let ws_run = |a: Vec<String>| {
        let child = net
            .command("ws", acr)
            .args(&a)
            .env("ACR_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        child
    };
    let wait = |child: Child| finish(child, JOB_LIMIT);
    let reference = scratch.path("ref.png");
    let out = wait(ws_run([args(&["capture", "--rig", "n1", "--out", &reference]), ws_z.clone()].concat()));
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "n1", "--rotate-deg", "12", "--axis", "1,2,0", "--translate-mm", "80,-40,60"]);
    let out = wait(ws_run([mv, ws_z.clone()].concat()));
    assert!(out.status.success(), "move: {}", describe(&out));

    let before = executed_in_status(&wait(ws_run([args(&["status"]), ws_z.clone()].concat())), "n1");

    let summary = scratch.path("summary.json");
    let mut job = Watched::spawn({
        let mut c = net.command("ws", acr);
        c.args(
            [args(&["relocalize", "--rig", "n1", "--reference", &reference, "--json", &summary]), ws_z.clone()]
                .concat(),
        )
        .env("ACR_LOG", "warn")
        .stderr(Stdio::inherit());
        c
    });
    // The cut must land mid-job: after the first iteration's line, and confirmed by the job
    // saying it waits for the rig (rig_io::STALL_NOTICE, 2 s unanswered) before the link returns.
    job.wait_for("iter  1", JOB_LIMIT);
    net.cut(true);
    let cut = Instant::now();
    let line = job.wait_for("waiting: no reply from rig n1", PAUSE_LIMIT);
    assert!(line.contains("still waiting"), "{line}");
    std::thread::sleep(CUT.saturating_sub(cut.elapsed()));
    net.cut(false);
    let (status, rest) = job.wait(JOB_LIMIT);
    assert!(status.success(), "relocalize: {status}\n{}", rest.join("\n"));
    assert!(rest.iter().any(|l| l.starts_with("resumed: rig n1")), "the job said it resumed:\n{}", rest.join("\n"));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    let iterations = s["iterations"].as_u64().unwrap();
    // The loopback e2e bound: a partition costs time, not iterations.
    assert!(iterations <= 8, "{iterations} iterations across the partition");
    let after = executed_in_status(&wait(ws_run([args(&["status"]), ws_z].concat())), "n1");
    assert_eq!(after - before, iterations, "the platform executed one motion per iteration, none twice");
}

/// The `motions` column of `acr status` (the platform's executed count) for `rig`.
fn executed_in_status(out: &std::process::Output, rig: &str) -> u64 {
    assert!(out.status.success(), "status: {}", describe(out));
    let text = String::from_utf8_lossy(&out.stdout);
    let row = text
        .lines()
        .find(|l| l.split_whitespace().next() == Some(rig))
        .unwrap_or_else(|| panic!("no {rig} in:\n{text}"));
    row.split_whitespace().nth(4).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no motion count in {row:?}"))
}

/// The controller as its own process: `acr controller` takes the job over Zenoh from
/// `acr relocalize --via-controller`, runs it against the sim and the estimator (each a process
/// of its own) and answers with the report.
#[test]
fn a_controller_daemon_runs_a_job_it_is_handed() {
    let port = free_port();
    let _router = Router::start(port);
    let z = client_of(port);
    let scratch = Scratch::new("daemon");
    let _sim = Agent::start(&[args(&["sim", "--rig", "d1", "--scene", "desk", "--seed", "61"]), z.clone()].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "de"]), z.clone()].concat());
    let profiles = scratch.path("profiles");
    let _controller =
        Agent::start(&[args(&["controller", "--rig", "d1", "--profile-dir", &profiles]), z.clone()].concat());
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "d1", "--out", &reference]), z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "d1", "--rotate-deg", "9", "--axis", "1,-1,0.5", "--translate-mm", "-60,40,50"]);
    let out = run(&[mv, z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "move: {}", describe(&out));
    let summary = scratch.path("summary.json");
    let reloc = args(&["relocalize", "--rig", "d1", "--reference", &reference, "--via-controller", "--json", &summary]);
    let out = run(&[reloc, z.clone()].concat(), JOB_LIMIT);
    assert!(out.status.success(), "relocalize via the daemon: {}", describe(&out));
    let s = json(&summary);
    assert_eq!(s["converged"], true, "{s}");
    assert!(s["final_error_mm"].as_f64().unwrap() < 2.0, "{s}");
}

/// Processes whose command line contains `needle`.
fn processes_with(needle: &str) -> Vec<String> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        if let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) {
            let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            if cmdline.contains(needle) {
                found.push(format!("{}: {cmdline}", entry.file_name().to_string_lossy()));
            }
        }
    }
    found
}

/// Every child of a benchmark (zenohd and the agents) has the router's endpoint on its command
/// line; once the benchmark exited none may be left.
fn assert_no_children_left(report: &serde_json::Value) {
    let router = report["router"].as_str().expect("the report names its router");
    let left = processes_with(router);
    assert!(left.is_empty(), "processes left behind: {left:?}");
}

/// `acr bench overhead` with one episode per mode, through a zenohd of its own. Structure only,
/// no timing: the figures are for docs/bench.md. Both modes must have run the same episode (same
/// seed, so the same frames and estimates), or the comparison would mean nothing.
#[test]
fn bench_overhead_runs_the_same_episode_in_both_modes() {
    let scratch = Scratch::new("bench-overhead");
    let report = scratch.path("overhead.json");
    let zenohd = zenohd().to_string_lossy().into_owned();
    let out = run(&args(&["bench", "overhead", "--episodes", "1", "--zenohd", &zenohd, "--json", &report]), JOB_LIMIT);
    assert!(out.status.success(), "bench overhead: {}", describe(&out));
    let o = json(&report);
    for field in ["cores", "local", "distributed", "overhead_ms", "overhead_pct_of_compute", "same_episode", "episodes"]
    {
        assert!(o.get(field).is_some(), "no {field} in {o}");
    }
    for mode in ["local", "distributed"] {
        for field in ["iteration_ms_median", "estimate_ms_median", "samples"] {
            assert!(o[mode].get(field).is_some(), "no {mode}.{field} in {o}");
        }
        assert_eq!(o[mode]["converged"], serde_json::json!([true]), "{mode}: {o}");
    }
    assert_eq!(o["same_episode"], true, "both modes ran the same episode: {o}");
    assert_eq!(o["local"]["iterations"], o["distributed"]["iterations"], "{o}");
    assert!(o["local"]["iterations"][0].as_u64().unwrap() >= 1, "{o}");
    assert!(o["local"]["compute_ms_median"].as_f64().is_some(), "the local mode times render and estimate: {o}");
    assert_eq!(o["episodes"].as_array().unwrap().len(), 2, "{o}");
    assert_no_children_left(&o);
}

/// `acr bench rigs` with 1 and 2 rigs for 10 s each (an estimate of these frames takes about
/// 0.5-0.8 s on 2 cores, so each rig completes several even while another test of this file
/// runs beside it): every rig is served.
#[test]
fn bench_rigs_serves_every_rig() {
    let scratch = Scratch::new("bench-rigs");
    let report = scratch.path("rigs.json");
    let zenohd = zenohd().to_string_lossy().into_owned();
    let out = run(
        &args(&["bench", "rigs", "--rigs", "1,2", "--seconds", "10", "--zenohd", &zenohd, "--json", &report]),
        JOB_LIMIT,
    );
    assert!(out.status.success(), "bench rigs: {}", describe(&out));
    let r = json(&report);
    let runs = r["runs"].as_array().expect("runs");
    assert_eq!(runs.iter().map(|x| x["rigs"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2], "{r}");
    for run in runs {
        for field in ["completed", "requests_per_s", "min_share_over_mean", "busy", "per_rig", "throughput_vs_one_rig"]
        {
            assert!(run.get(field).is_some(), "no {field} in {run}");
        }
        let per_rig = run["per_rig"].as_array().unwrap();
        assert_eq!(per_rig.len() as u64, run["rigs"].as_u64().unwrap(), "{run}");
        assert!(per_rig.iter().all(|c| c.as_u64().unwrap() >= 1), "every rig completed a request: {run}");
    }
    assert_no_children_left(&r);
}
