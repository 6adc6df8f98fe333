//! `acr bench overhead`: what the transport adds to an iteration. The same episode (scene, seed,
//! perturbation, strategy; seeded noise, so both modes see the same frames) runs in one process
//! with no transport ([`LocalRig`]) and with the sim and the estimator as processes of their own
//! behind a `zenohd` on loopback (the controller loop here, over [`ZenohRig`]); modes interleaved.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use acr_controller::{
    run_job, strategy_by_name, EstimateFailure, IoError, JobConfig, JobReport, RigIo, StrategyConfig,
};
use acr_estimator::Pipeline;
use acr_platform::PlatformLimits;
use acr_protocol::keys::AgentRole;
use acr_protocol::{
    reference_hash, ControllerStatus, Estimate, Frame, Lease, LeaseOp, Method, MotionCommand, MotionOutcome,
    MotionResult, Prediction, ReferenceRegistration, PROTOCOL_VERSION,
};
use acr_protocol::{AgentId, RigId};
use clap::Args;
use serde::Serialize;
use zenoh::Session;

use crate::lab::local_rig::LocalRig;
use crate::lab::Perturbation;
use crate::procs::{find_zenohd, wait_alive, Children, Router};
use crate::{cores, median};
use acr_jobs::write_json;
use acr_jobs::{capture_frame, error_of, send_motion, Timeouts, ZenohRig};
use acr_sim::args::RigArgs;

/// The estimator child's liveliness id.
const ESTIMATOR_ID: &str = "bench";
/// Episodes per mode allowed on the command line.
const MAX_EPISODES: u32 = 1000;

// No doc comments on clap items without help text: clap would show them in --help.
#[allow(missing_docs)]
#[derive(Args, Debug)]
pub struct OverheadArgs {
    /// Episodes per mode, interleaved: local, distributed, local, distributed, ...
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=MAX_EPISODES as i64))]
    pub episodes: u32,
    #[command(flatten)]
    pub rig: RigArgs,
    #[command(flatten)]
    pub perturbation: Perturbation,
    #[arg(long, default_value = "acr-d")]
    pub strategy: String,
    #[arg(long, default_value_t = StrategyConfig::default().max_iterations)]
    pub max_iterations: u32,
    /// The Zenoh router binary (default: `zenohd` on PATH, else in ~/.cargo/bin).
    #[arg(long)]
    pub zenohd: Option<PathBuf>,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Shared memory of the distributed controller's session: on, as a controller agent (`acr
    /// controller`) has it, or off, as `acr relocalize` opens.
    #[arg(long, value_enum, default_value = "on")]
    pub shared_memory: acr_net::SharedMemory,
}

/// Wraps a rig's I/O and times each iteration that ended in a motion: from the first capture
/// after the previous acknowledgement to the first capture after its own (retries included).
struct Timed<I> {
    inner: I,
    start: Option<Instant>,
    acked: bool,
    iteration_ms: Vec<f64>,
}

impl<I> Timed<I> {
    fn new(inner: I) -> Self {
        Timed { inner, start: None, acked: false, iteration_ms: Vec::new() }
    }
}

impl<I: RigIo + Send> RigIo for Timed<I> {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        let now = Instant::now();
        match self.start {
            Some(start) if self.acked => {
                self.iteration_ms.push(ms(now - start));
                self.start = Some(now);
                self.acked = false;
            }
            None => self.start = Some(now),
            Some(_) => {}
        }
        self.inner.capture(after_motion).await
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        self.inner.estimate(frame, method, prediction).await
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        self.inner.lease(op, job).await
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        let result = self.inner.execute(command).await;
        if matches!(&result, Ok(r) if r.outcome != MotionOutcome::Refused) {
            self.acked = true;
        }
        result
    }

    async fn report(&mut self, status: &ControllerStatus) {
        self.inner.report(status).await
    }
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Mode {
    Local,
    Distributed,
}

/// One episode in one mode. The per-iteration lists cover the iterations that ended in a motion.
#[derive(Serialize)]
struct Episode {
    mode: Mode,
    episode: u32,
    /// Hash of the reference image: equal in both modes when both saw the same frames.
    reference: String,
    converged: bool,
    stop_reason: String,
    iterations: u32,
    final_afd_px: Option<f64>,
    final_error_mm: Option<f64>,
    /// Wall time of each iteration (capture, estimate, decision, motion, status), milliseconds.
    iteration_ms: Vec<f64>,
    /// The estimator's own time for each iteration's estimate (its `StageTimings::total_ms`).
    estimate_ms: Vec<f64>,
    /// Render time of each iteration's frame; measured in the local mode only.
    render_ms: Vec<f64>,
}

impl Episode {
    fn new(
        mode: Mode,
        episode: u32,
        reference: String,
        report: &JobReport,
        iteration_ms: Vec<f64>,
        render: Option<&[f64]>,
    ) -> Self {
        let moved: Vec<_> = report.history.iter().filter(|h| h.motion_id.is_some()).collect();
        // Camera frames are numbered from 1, the reference being frame 1.
        let render_ms = render
            .map(|r| {
                moved
                    .iter()
                    .filter_map(|h| (h.frame_seq as usize).checked_sub(1).and_then(|i| r.get(i)).copied())
                    .collect()
            })
            .unwrap_or_default();
        Episode {
            mode,
            episode,
            reference,
            converged: report.converged,
            stop_reason: report.stop_reason.to_string(),
            iterations: report.iterations,
            final_afd_px: report.final_afd_px,
            final_error_mm: report.final_error_mm,
            iteration_ms,
            estimate_ms: moved.iter().map(|h| h.timings.total_ms).collect(),
            render_ms,
        }
    }
}

/// Medians over every iteration of one mode's episodes.
#[derive(Serialize)]
struct ModeSummary {
    iterations: Vec<u32>,
    converged: Vec<bool>,
    final_afd_px: Vec<Option<f64>>,
    samples: usize,
    iteration_ms_median: f64,
    estimate_ms_median: f64,
    /// Wall time minus the estimator's own time, per iteration: everything but the estimate.
    outside_estimate_ms_median: f64,
    /// Local mode only: render and render + estimate per iteration.
    render_ms_median: Option<f64>,
    compute_ms_median: Option<f64>,
}

impl ModeSummary {
    fn of(episodes: &[&Episode]) -> Self {
        let all = |f: &dyn Fn(&Episode) -> &Vec<f64>| {
            episodes.iter().flat_map(|e| f(e).iter().copied()).collect::<Vec<f64>>()
        };
        let render = all(&|e| &e.render_ms);
        let estimate = all(&|e| &e.estimate_ms);
        let compute: Vec<f64> =
            episodes.iter().flat_map(|e| e.render_ms.iter().zip(&e.estimate_ms).map(|(r, s)| r + s)).collect();
        let outside: Vec<f64> =
            episodes.iter().flat_map(|e| e.iteration_ms.iter().zip(&e.estimate_ms).map(|(w, s)| w - s)).collect();
        let some = |v: Vec<f64>| (!v.is_empty()).then(|| median(v));
        ModeSummary {
            iterations: episodes.iter().map(|e| e.iterations).collect(),
            converged: episodes.iter().map(|e| e.converged).collect(),
            final_afd_px: episodes.iter().map(|e| e.final_afd_px).collect(),
            samples: all(&|e| &e.iteration_ms).len(),
            iteration_ms_median: median(all(&|e| &e.iteration_ms)),
            estimate_ms_median: median(estimate),
            outside_estimate_ms_median: median(outside),
            render_ms_median: some(render),
            compute_ms_median: some(compute),
        }
    }
}

/// Run the benchmark: it starts its own `zenohd` and agents.
pub async fn run(args: &OverheadArgs) -> anyhow::Result<ExitCode> {
    strategy_by_name(&args.strategy, &strategy_config(args))?;
    let zenohd = find_zenohd(args.zenohd.as_deref())?;
    let mut children = Children::default();
    let router = Router::start(&mut children, &zenohd)?;
    children.acr("estimator", &["estimator", "--id", ESTIMATOR_ID].map(String::from), &router)?;
    let session = router.session_with(args.shared_memory).await?;
    wait_alive(&session, &mut children, AgentRole::Estimator, &AgentId::from_static(ESTIMATOR_ID)).await?;

    let mut episodes = Vec::new();
    for k in 1..=args.episodes {
        episodes.push(local_episode(args, k).await?);
        episodes.push(distributed_episode(&session, &mut children, &router, args, k).await?);
        for e in &episodes[episodes.len() - 2..] {
            eprintln!(
                "episode {k} {:?}: {} iterations, final AFD {:.3} px",
                e.mode,
                e.iterations,
                e.final_afd_px.unwrap_or(f64::NAN)
            );
        }
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    drop(children);

    let of = |mode| episodes.iter().filter(|e| e.mode == mode).collect::<Vec<_>>();
    let (local, distributed) = (of(Mode::Local), of(Mode::Distributed));
    let same_episode = local
        .iter()
        .zip(&distributed)
        .all(|(l, d)| l.reference == d.reference && l.iterations == d.iterations && l.final_afd_px == d.final_afd_px);
    // The same iteration of the same episode in both modes, where both ran the same iterations.
    let paired: Vec<f64> = local
        .iter()
        .zip(&distributed)
        .filter(|(l, d)| l.iteration_ms.len() == d.iteration_ms.len())
        .flat_map(|(l, d)| l.iteration_ms.iter().zip(&d.iteration_ms).map(|(a, b)| b - a))
        .collect();
    let (l, d) = (ModeSummary::of(&local), ModeSummary::of(&distributed));
    let overhead_ms = d.iteration_ms_median - l.iteration_ms_median;
    let compute = l.compute_ms_median.unwrap_or(f64::NAN);
    let overhead_pct = 100.0 * overhead_ms / compute;
    let paired_ms = median(paired.clone());
    // The estimator's own time differs between processes (cache, scheduling, other load); what
    // is left outside it is render plus, in the distributed mode, the transport.
    let outside_ms = d.outside_estimate_ms_median - l.outside_estimate_ms_median;

    println!(
        "transport overhead: {} episode(s) per mode, interleaved; {} seed {}, {}; {} cores; the controller's shared memory {}",
        args.episodes,
        args.rig.scene,
        args.rig.seed,
        args.strategy,
        cores(),
        args.shared_memory.as_str()
    );
    println!("  {:<34} {:>12} {:>12}", "", "local", "distributed");
    let list = |v: &[u32]| v.iter().map(u32::to_string).collect::<Vec<_>>().join(",");
    println!("  {:<34} {:>12} {:>12}", "iterations per episode", list(&l.iterations), list(&d.iterations));
    println!("  {:<34} {:>12} {:>12}", "iterations timed", l.samples, d.samples);
    println!(
        "  {:<34} {:>12.1} {:>12.1}",
        "iteration wall time, median (ms)", l.iteration_ms_median, d.iteration_ms_median
    );
    println!("  {:<34} {:>12.1} {:>12}", "  render, median (ms)", l.render_ms_median.unwrap_or(f64::NAN), "in sim");
    println!("  {:<34} {:>12.1} {:>12.1}", "  estimate, median (ms)", l.estimate_ms_median, d.estimate_ms_median);
    println!("  {:<34} {:>12.1}", "  compute (render + estimate) (ms)", compute);
    println!(
        "  {:<34} {:>12.1} {:>12.1}",
        "  wall minus estimate (ms)", l.outside_estimate_ms_median, d.outside_estimate_ms_median
    );
    println!("overhead: {overhead_ms:.1} ms per iteration = {overhead_pct:.1}% of the compute (target < 5%)");
    println!("paired (same episode and iteration): median {paired_ms:.1} ms over {} iterations", paired.len());
    println!(
        "outside the estimator's own time: {outside_ms:.1} ms = {:.1}% of the compute (the estimate itself took {:+.1} ms in its process)",
        100.0 * outside_ms / compute,
        d.estimate_ms_median - l.estimate_ms_median
    );
    println!("same episode in both modes (frames, iterations, final AFD): {}", if same_episode { "yes" } else { "NO" });

    if let Some(path) = &args.json {
        let value = serde_json::json!({
            "cores": cores(),
            "scene": args.rig.scene,
            "seed": args.rig.seed,
            "strategy": args.strategy,
            "episodes_per_mode": args.episodes,
            "router": router.endpoint,
            "local": l,
            "distributed": d,
            "overhead_ms": overhead_ms,
            "overhead_pct_of_compute": overhead_pct,
            "paired_overhead_ms_median": paired_ms,
            "outside_estimate_overhead_ms": outside_ms,
            "same_episode": same_episode,
            "episodes": episodes,
        });
        write_json(path, &value)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn strategy_config(args: &OverheadArgs) -> StrategyConfig {
    StrategyConfig { max_iterations: args.max_iterations, ..StrategyConfig::default() }
}

fn rig_id(k: u32) -> anyhow::Result<RigId> {
    Ok(RigId::new(format!("overhead{k}"))?)
}

/// Reference, perturbation and job with no transport at all.
async fn local_episode(args: &OverheadArgs, k: u32) -> anyhow::Result<Episode> {
    let id = rig_id(k)?;
    let mut rig = LocalRig::new(&id, args.rig.config(0)?, PlatformLimits::default(), Pipeline::default())?;
    let reference = rig.frame(false)?;
    let (hash, _) = rig.register(&reference).map_err(|e| anyhow::anyhow!("registering the reference: {e}"))?;
    let p = &args.perturbation;
    let moved = rig.move_hand(&p.hand_motion()?)?;
    anyhow::ensure!(moved.outcome == MotionOutcome::Executed, "the perturbation was refused: {}", moved.reason);
    let mut strategy = strategy_by_name(&args.strategy, &strategy_config(args))?;
    let mut timed = Timed::new(rig);
    let mut report = run_job(&mut timed, &id, strategy.as_mut(), &JobConfig::job(acr_protocol::random_id())).await;
    report.final_error_mm = timed.inner.truth().map(|t| error_of(&t.ref_from_cur).0);
    Ok(Episode::new(Mode::Local, k, hash, &report, timed.iteration_ms, Some(timed.inner.render_ms())))
}

/// The same with the sim (a fresh `acr sim` for this episode) and the estimator as processes
/// behind the router; the controller loop runs here.
async fn distributed_episode(
    session: &Session,
    children: &mut Children,
    router: &Router,
    args: &OverheadArgs,
    k: u32,
) -> anyhow::Result<Episode> {
    let id = rig_id(k)?;
    children.acr(
        id.as_str(),
        &[vec!["sim".into(), "--rig".into(), id.to_string()], args.rig.cli_args()].concat(),
        router,
    )?;
    let episode = async {
        wait_alive(session, children, AgentRole::Sim, &AgentId::from(&id)).await?;
        let timeouts = Timeouts::default();
        let reference = capture_frame(session, &id, false, &timeouts).await?;
        let p = &args.perturbation;
        let motion = p.hand_motion()?;
        let moved = send_motion(session, &id, &motion, &timeouts).await?;
        anyhow::ensure!(moved.outcome == MotionOutcome::Executed, "the perturbation was refused: {}", moved.reason);
        let hash = reference_hash(&reference.intrinsics, &reference.rgb);
        let registration = ReferenceRegistration {
            v: PROTOCOL_VERSION,
            hash: hash.clone(),
            intrinsics: reference.intrinsics,
            image: reference.rgb,
        };
        let mut rig = ZenohRig::new(session.clone(), &id, registration, timeouts).await;
        // Truth only at the end: a `sim/truth` query per frame is not part of an iteration.
        rig.truth_per_frame = false;
        rig.register().await.map_err(|e| anyhow::anyhow!("registering the reference: {e}"))?;
        let mut strategy = strategy_by_name(&args.strategy, &strategy_config(args))?;
        let mut timed = Timed::new(rig);
        let mut report = run_job(&mut timed, &id, strategy.as_mut(), &JobConfig::job(acr_protocol::random_id())).await;
        timed.inner.annotate(&mut report).await;
        Ok(Episode::new(Mode::Distributed, k, hash, &report, timed.iteration_ms, None))
    }
    .await;
    children.stop(id.as_str());
    episode
}
