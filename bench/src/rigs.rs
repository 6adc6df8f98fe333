//! `acr bench rigs`: one estimator serving 1, 2, 4, 8 ... rigs at once. Each rig is a closed-loop
//! client here (one request outstanding, the next sent when the answer comes back) replaying one
//! pre-rendered, pre-encoded frame of its own scene, so the client side costs next to nothing.
//! By default the request carries a prediction off the true pose by 1 degree and 10 mm, as a
//! servoing rig's requests after its first motion do (guided matching); `--no-prediction` sends
//! the frame alone (the full path, as a first frame). Per rig count: completed requests per second,
//! per-rig counts, the smallest share, busy answers, and how many answers were guided.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use acr_estimator::Pipeline;
use acr_net::{query_all, ZenohArgs};
use acr_platform::PlatformLimits;
use acr_protocol::keys::AgentRole;
use acr_protocol::{
    decode, encode, keys, Estimate, EstimateError, EstimateErrorCode, EstimatePath, EstimateRequest, Method,
    MotionOutcome, Pose, Prediction, ReferenceRegistered, ReferenceRegistration, PROTOCOL_VERSION,
};
use acr_protocol::{AgentId, RigId};
use acr_sim::{RigConfig, Scene};
use clap::Args;
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;
use zenoh::bytes::ZBytes;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Session;

use crate::lab::local_rig::LocalRig;
use crate::procs::{find_zenohd, wait_alive, Children, CpuMeter, CpuUse, Router};
use crate::{cores, median};
use acr_jobs::write_json;

/// The estimator child's liveliness id.
const ESTIMATOR_ID: &str = "bench";
/// Most rigs in one run.
const MAX_RIGS: usize = 64;
/// Rig i renders scene `NAMES[i % 3]` with seed `SEED_BASE + i`.
const SEED_BASE: u64 = 100;
/// Deadline of one registration or estimate; an estimate queued behind 8 others still makes it.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// Pause after a `busy` answer (or none) before asking again.
const BACKOFF: Duration = Duration::from_millis(20);
/// Attempts per rig and run, as a multiple of `--requests-max` (busy answers are retried).
const ATTEMPTS_PER_REQUEST: u64 = 20;
/// Start perturbation of rig i: 6 degrees about `AXES[i % 4]`, then this translation (mm).
const AXES: [[f64; 3]; 4] = [[1.0, 2.0, 0.0], [0.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [1.0, -1.0, 0.5]];
const PERTURBATION_DEG: f64 = 6.0;
const PERTURBATION_MM: [f64; 3] = [40.0, -20.0, 30.0];

// No doc comments on clap items without help text: clap would show them in --help.
#[allow(missing_docs)]
#[derive(Args, Debug)]
pub struct RigsArgs {
    /// Rig counts to run, one after the other.
    #[arg(long, default_value = "1,2,4,8", value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=MAX_RIGS as i64))]
    pub rigs: Vec<u32>,
    /// Length of each run, seconds ...
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// ... or until this many requests completed in it, whichever comes first.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub requests_max: u64,
    /// Worker threads of the estimator started here (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub workers: usize,
    /// OpenCV threads inside each request of the estimator started here (default: OpenCV's).
    #[arg(long)]
    pub opencv_threads: Option<u32>,
    /// Queue of the estimator started here.
    #[arg(long, default_value_t = acr_estimator::agent::AgentConfig::default().queue)]
    pub queue: usize,
    /// The Zenoh router binary (default: `zenohd` on PATH, else in ~/.cargo/bin). Not started
    /// when `-e/--connect` names an existing deployment with an estimator.
    #[arg(long)]
    pub zenohd: Option<PathBuf>,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Send frames without a prediction: every estimate takes the full path.
    #[arg(long)]
    pub no_prediction: bool,
    /// Arguments passed on to the estimator started here (e.g. `--estimator-args=--no-guided`).
    #[arg(long, allow_hyphen_values = true, value_delimiter = ' ')]
    pub estimator_args: Vec<String>,
    /// An existing deployment to measure (`-e` to its router); default: a zenohd started here.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The prediction a rig sends: its true pose off by this rotation (about the camera's x axis)
/// and translation (along x), about what a servo loop's prediction is off by after one motion
/// with a 15 degree hand-eye rotation it does not know.
const PREDICTION_ERROR_DEG: f64 = 1.0;
const PREDICTION_ERROR_MM: f64 = 10.0;

/// One rig's reference registration and its pre-encoded estimate request.
struct Prepared {
    registration: ReferenceRegistration,
    payload: ZBytes,
}

/// What one rig saw in one run.
#[derive(Default)]
struct RigRun {
    /// Completion time, latency (ms) and whether it was guided, of each estimate.
    done: Vec<(Instant, f64, bool)>,
    busy: u64,
    errors: u64,
    no_reply: u64,
    last_error: Option<String>,
}

#[derive(Serialize)]
struct Run {
    rigs: usize,
    seconds: f64,
    completed: u64,
    requests_per_s: f64,
    /// Throughput over the single-rig run's, when there was one.
    throughput_vs_one_rig: Option<f64>,
    per_rig: Vec<u64>,
    /// Smallest rig share over the mean share (1 = perfectly even).
    min_share_over_mean: f64,
    busy: u64,
    errors: u64,
    no_reply: u64,
    latency_ms_median: f64,
    /// Completed estimates the guided path produced.
    guided: u64,
    /// Cores busy over the run: the whole machine, the estimator started here, this process.
    cpu: CpuUse,
}

enum Answer {
    /// Whether the guided path produced it.
    Estimate {
        guided: bool,
    },
    Busy,
    Error(String),
    NoReply,
}

/// Run the benchmark: it starts its own `zenohd` and agents.
pub async fn run(args: &RigsArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.seconds > 0.0 && args.seconds.is_finite(), "--seconds must be positive");
    let most = *args.rigs.iter().max().ok_or_else(|| anyhow::anyhow!("--rigs is empty"))? as usize;
    let rigs = (0..most).map(|i| prepare(i, !args.no_prediction)).collect::<anyhow::Result<Vec<_>>>()?;

    let mut children = Children::default();
    let (session, router) = if args.zenoh.connect.is_empty() {
        let zenohd = find_zenohd(args.zenohd.as_deref())?;
        let router = Router::start(&mut children, &zenohd)?;
        let (workers, queue) = (args.workers.to_string(), args.queue.to_string());
        let mut estimator: Vec<String> =
            ["estimator", "--id", ESTIMATOR_ID, "--workers", &workers, "--queue", &queue].map(String::from).into();
        if let Some(n) = args.opencv_threads {
            estimator.extend(["--opencv-threads".to_string(), n.to_string()]);
        }
        estimator.extend(args.estimator_args.iter().filter(|a| !a.is_empty()).cloned());
        children.acr("estimator", &estimator, &router)?;
        let session = router.session().await?;
        wait_alive(&session, &mut children, AgentRole::Estimator, &AgentId::from_static(ESTIMATOR_ID)).await?;
        (session, Some(router))
    } else {
        let session = args.zenoh.open().await?;
        anyhow::ensure!(
            acr_net::any_alive(&session, AgentRole::Estimator, Duration::from_secs(5)).await?,
            "no estimator alive at {:?}",
            args.zenoh.connect
        );
        (session, None)
    };
    let estimator = match &router {
        Some(_) => format!(
            "estimator started here: workers {} (0 = one per core), queue {}, OpenCV threads per request {}{}",
            args.workers,
            args.queue,
            args.opencv_threads.map(|n| n.to_string()).unwrap_or_else(|| "default (one per core)".into()),
            if args.estimator_args.is_empty() { String::new() } else { format!(", {}", args.estimator_args.join(" ")) }
        ),
        None => format!("estimator of the deployment at {}", args.zenoh.connect.join(",")),
    };
    let requests = if args.no_prediction {
        "requests without a prediction (full path)".to_string()
    } else {
        format!("requests with a prediction {PREDICTION_ERROR_DEG} deg / {PREDICTION_ERROR_MM} mm off the truth")
    };
    println!("rigs: {} cores on this machine; {estimator}; {requests}", cores());

    // Register every reference and check each rig's frame is estimated, before any timing.
    for (i, rig) in rigs.iter().enumerate() {
        register(&session, &rig.registration).await.map_err(|e| anyhow::anyhow!("rig {i}: {e}"))?;
        match ask(&session, rig.payload.clone()).await {
            Answer::Estimate { .. } => {}
            Answer::Busy => anyhow::bail!("rig {i}: the idle estimator answered busy"),
            Answer::Error(e) => anyhow::bail!("rig {i}: its frame is not estimated: {e}"),
            Answer::NoReply => anyhow::bail!("rig {i}: no estimate within {REQUEST_TIMEOUT:?}"),
        }
    }

    let mut runs: Vec<Run> = Vec::new();
    for &n in &args.rigs {
        if router.is_some() {
            children.check()?;
        }
        let meter = CpuMeter::start(children.pid("estimator"));
        let mut run = measure(&session, &rigs[..n as usize], args).await?;
        run.cpu = meter.stop();
        run.throughput_vs_one_rig = match n {
            1 => Some(1.0),
            _ => runs.iter().find(|r| r.rigs == 1).map(|one| run.requests_per_s / one.requests_per_s),
        };
        runs.push(run);
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    drop(children);

    println!(
        "  {:>4} {:>9} {:>8} {:>9} {:>10} {:>6} {:>6} {:>11} {:>22} {:>7}  per rig",
        "rigs",
        "completed",
        "req/s",
        "vs 1 rig",
        "min share",
        "busy",
        "errors",
        "latency ms",
        "cores: all/estim./here",
        "guided"
    );
    let show = |c: Option<f64>| c.map(|c| format!("{c:.2}")).unwrap_or_else(|| "-".into());
    for r in &runs {
        let ratio = r.throughput_vs_one_rig.map(|x| format!("{x:.2}x")).unwrap_or_else(|| "-".into());
        let per_rig = r.per_rig.iter().map(u64::to_string).collect::<Vec<_>>().join(" ");
        let cpu = format!(
            "{}/{}/{}",
            show(r.cpu.machine_busy_cores),
            show(r.cpu.child_cores),
            show(r.cpu.this_process_cores)
        );
        println!(
            "  {:>4} {:>9} {:>8.2} {:>9} {:>10.2} {:>6} {:>6} {:>11.1} {cpu:>22} {:>7}  {per_rig}",
            r.rigs,
            r.completed,
            r.requests_per_s,
            ratio,
            r.min_share_over_mean,
            r.busy,
            r.errors + r.no_reply,
            r.latency_ms_median,
            r.guided
        );
    }
    println!("targets: with 2+ rigs at least 1.7x the single-rig throughput; min share at least 0.67 of the mean");
    if let Some(path) = &args.json {
        let value = serde_json::json!({
            "cores": cores(),
            "estimator": estimator,
            "router": router.as_ref().map(|r| r.endpoint.clone()),
            "seconds": args.seconds,
            "requests_max": args.requests_max,
            "runs": runs,
        });
        write_json(path, &value)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Rig `i`: its reference, one perturbation, one frame with depth, and (`predict`) a prediction
/// off the frame's true pose by [`PREDICTION_ERROR_DEG`] / [`PREDICTION_ERROR_MM`].
fn prepare(i: usize, predict: bool) -> anyhow::Result<Prepared> {
    let config = RigConfig {
        scene: Scene::NAMES[i % Scene::NAMES.len()].to_string(),
        seed: SEED_BASE + i as u64,
        ..RigConfig::default()
    };
    let mut rig =
        LocalRig::new(&RigId::new(format!("rig{i}"))?, config, PlatformLimits::default(), Pipeline::default())?;
    let reference = rig.frame(false)?;
    let (hash, _) = rig.register(&reference).map_err(|e| anyhow::anyhow!("rig {i}: reference: {e}"))?;
    let moved = rig.move_hand(&acr_jobs::hand_motion(PERTURBATION_DEG, AXES[i % AXES.len()], PERTURBATION_MM)?)?;
    anyhow::ensure!(moved.outcome == MotionOutcome::Executed, "rig {i}: perturbation refused: {}", moved.reason);
    let frame = rig.frame(true)?;
    let prediction = match predict {
        true => {
            let truth = rig.truth().ok_or_else(|| anyhow::anyhow!("rig {i}: no truth"))?.ref_from_cur.to_isometry();
            let off = Isometry3::new(
                Vector3::new(PREDICTION_ERROR_MM * 1e-3, 0.0, 0.0),
                Vector3::new(PREDICTION_ERROR_DEG.to_radians(), 0.0, 0.0),
            );
            Some(Prediction { reference: hash.clone(), ref_from_cur: Pose::from_isometry(&(truth * off)) })
        }
        false => None,
    };
    let request =
        EstimateRequest { v: PROTOCOL_VERSION, reference: hash.clone(), method: Method::Epnp, frame, prediction };
    Ok(Prepared {
        registration: ReferenceRegistration {
            v: PROTOCOL_VERSION,
            hash,
            intrinsics: reference.intrinsics,
            image: reference.rgb,
        },
        payload: ZBytes::from(encode(&request)),
    })
}

async fn register(session: &Session, registration: &ReferenceRegistration) -> anyhow::Result<()> {
    let key = keys::estimator_reference(&registration.hash)?;
    let answers =
        query_all::<_, ReferenceRegistered, EstimateError>(session, &key, registration, REQUEST_TIMEOUT, None).await?;
    match answers.into_iter().find(Result::is_ok) {
        Some(_) => Ok(()),
        None => anyhow::bail!("no estimator registered the reference"),
    }
}

/// One estimate request with a pre-encoded payload; the reply's kind is all that is decoded.
async fn ask(session: &Session, payload: ZBytes) -> Answer {
    let key = keys::estimator_estimate().expr();
    let replies = match session
        .get(&key)
        .payload(payload)
        .target(QueryTarget::BestMatching)
        .consolidation(ConsolidationMode::None)
        .timeout(REQUEST_TIMEOUT)
        .await
    {
        Ok(r) => r,
        Err(e) => return Answer::Error(e.to_string()),
    };
    let Ok(reply) = replies.recv_async().await else { return Answer::NoReply };
    match reply.result() {
        Ok(sample) => match decode::<Estimate>(&sample.payload().to_bytes()) {
            Ok(e) => Answer::Estimate { guided: e.path == Some(EstimatePath::Guided) },
            Err(e) => Answer::Error(format!("undecodable estimate: {e}")),
        },
        Err(err) => match decode::<EstimateError>(&err.payload().to_bytes()) {
            Ok(e) if e.code == EstimateErrorCode::Busy => Answer::Busy,
            Ok(e) => Answer::Error(e.to_string()),
            Err(e) => Answer::Error(format!("undecodable error reply: {e}")),
        },
    }
}

/// All `rigs` asking at once, until the time or the request budget runs out.
async fn measure(session: &Session, rigs: &[Prepared], args: &RigsArgs) -> anyhow::Result<Run> {
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(args.seconds);
    let budget = Arc::new(AtomicI64::new(args.requests_max as i64));
    let attempts = args.requests_max.saturating_mul(ATTEMPTS_PER_REQUEST);
    let clients: Vec<_> = rigs
        .iter()
        .map(|rig| tokio::spawn(client(session.clone(), rig.payload.clone(), deadline, budget.clone(), attempts)))
        .collect();
    let mut results = Vec::new();
    let limit = Duration::from_secs_f64(args.seconds) + REQUEST_TIMEOUT * 2;
    for c in clients {
        results.push(
            tokio::time::timeout(limit, c).await.map_err(|_| anyhow::anyhow!("a rig client hung past {limit:?}"))??,
        );
    }
    // The window ends at the deadline, or earlier when the budget ran out: at the last completion.
    let last = results.iter().flat_map(|r| r.done.iter().map(|d| d.0)).max();
    let end = match last {
        Some(last) if budget.load(Ordering::SeqCst) <= 0 => last.min(deadline),
        _ => deadline,
    };
    let per_rig: Vec<u64> = results.iter().map(|r| r.done.iter().filter(|d| d.0 <= end).count() as u64).collect();
    let completed: u64 = per_rig.iter().sum();
    let seconds = (end - start).as_secs_f64();
    let mean = completed as f64 / rigs.len() as f64;
    if let Some(e) = results.iter().find_map(|r| r.last_error.as_ref()) {
        eprintln!("rigs {}: an estimate failed: {e}", rigs.len());
    }
    Ok(Run {
        rigs: rigs.len(),
        seconds,
        completed,
        requests_per_s: completed as f64 / seconds,
        throughput_vs_one_rig: None,
        min_share_over_mean: per_rig.iter().copied().min().unwrap_or(0) as f64 / mean,
        per_rig,
        busy: results.iter().map(|r| r.busy).sum(),
        errors: results.iter().map(|r| r.errors).sum(),
        no_reply: results.iter().map(|r| r.no_reply).sum(),
        latency_ms_median: median(results.iter().flat_map(|r| r.done.iter().map(|d| d.1)).collect()),
        guided: results.iter().map(|r| r.done.iter().filter(|d| d.0 <= end && d.2).count() as u64).sum(),
        cpu: CpuUse { machine_busy_cores: None, child_cores: None, this_process_cores: None },
    })
}

/// A closed-loop rig: one request at a time until the deadline, the shared budget of requests
/// or its own attempt count runs out. A `busy` answer is counted, not completed, and retried.
async fn client(session: Session, payload: ZBytes, deadline: Instant, budget: Arc<AtomicI64>, attempts: u64) -> RigRun {
    let mut run = RigRun::default();
    for _ in 0..attempts {
        if Instant::now() >= deadline || budget.fetch_sub(1, Ordering::SeqCst) <= 0 {
            break;
        }
        let sent = Instant::now();
        match ask(&session, payload.clone()).await {
            Answer::Estimate { guided } => run.done.push((Instant::now(), sent.elapsed().as_secs_f64() * 1e3, guided)),
            Answer::Error(e) => {
                run.errors += 1;
                run.last_error = Some(e);
            }
            retry @ (Answer::Busy | Answer::NoReply) => {
                budget.fetch_add(1, Ordering::SeqCst);
                match retry {
                    Answer::Busy => run.busy += 1,
                    _ => run.no_reply += 1,
                }
                tokio::time::sleep(BACKOFF).await;
            }
        }
    }
    run
}
