//! `acr bench soak`: relocalization jobs on two rigs, handed to a controller daemon, while faults
//! come at seeded random moments: the estimator, a rig's platform, the daemon and the router
//! killed and started again, and the agents' link to the router cut for a few seconds; and
//! strangers probe the rigs (`soak/probes.rs`: impersonation, lease floods, id exhaustion), and
//! the child of a third rig's exec platform fails in motions (hangs, forks, floods, exits).
//! Counted at the end from the platforms' motion logs and the children's standard error: jobs
//! converged, failed with a reason, or of unknown outcome; motions executed twice, motions for a
//! job that had ended, motions a stranger sent, motions outside the default limits, what the
//! probes were let do, failed drivers' motions not answered `unknown` and their helpers left
//! running, panics. Those must be 0 (docs/safety.md); the exit code says whether they were.

mod probes;

use acr_protocol::sync::lock;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_jobs::daemon::{hand_over, Handed};
use acr_jobs::{capture_frame, send_motion, Timeouts};
use acr_protocol::{JobRequest, MotionOutcome, RigId, PROTOCOL_VERSION};
use clap::Args;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use zenoh::Session;

use crate::procs::{find_zenohd, free_port, Children, Router};
use crate::relay::{Impairment, Relay};

/// The two rigs of the soak.
const RIGS: [&str; 2] = ["soak1", "soak2"];
/// The exec rig of the driver-fault probe: a platform agent only, moved by the probe alone.
const DRIVER_RIG: &str = "soak-exec";
/// Its `--exec-timeout-s`: a hung child is declared `unknown` after this.
const DRIVER_TIMEOUT_S: &str = "2";
/// How long a job may take before the soak stops waiting for it.
const JOB_LIMIT: Duration = Duration::from_secs(180);
/// Attempts at the capture and the move that start a job, through the faults.
const SETUP_ATTEMPTS: u32 = 8;
const SETUP_PAUSE: Duration = Duration::from_secs(1);
/// How long a killed agent stays down.
const DOWN: Duration = Duration::from_millis(800);

// No doc comments on clap items without help text: clap would show them in --help.
#[allow(missing_docs)]
#[derive(Args, Debug)]
pub struct SoakArgs {
    /// Jobs in all, shared between the two rigs.
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub jobs: u32,
    /// Seed of the fault schedule (which fault, when).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Mean time between faults, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub fault_every_s: f64,
    /// Stop after this long in all, seconds, whatever is left.
    #[arg(long, default_value_t = 1200)]
    pub limit_s: u64,
    /// Mean time between strangers' probes, seconds.
    #[arg(long, default_value_t = 4.0)]
    pub probe_every_s: f64,
    /// The Zenoh router binary (default: `zenohd` on PATH, else in ~/.cargo/bin).
    #[arg(long)]
    pub zenohd: Option<PathBuf>,
    /// Also write the jobs, the faults and the counts to this JSON file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
enum Fault {
    RestartEstimator,
    RestartPlatform,
    RestartDaemon,
    RestartRouter,
    CutLink,
}

const FAULTS: [Fault; 5] =
    [Fault::RestartEstimator, Fault::RestartPlatform, Fault::RestartDaemon, Fault::RestartRouter, Fault::CutLink];

/// How one job ended.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
enum Outcome {
    Converged { iterations: u32 },
    Failed { reason: String },
    Refused { code: String, message: String },
    Unknown { why: String },
    NotStarted { why: String },
}

#[derive(Clone, Debug, Serialize)]
struct JobRecord {
    rig: String,
    job: u64,
    started_ns: u64,
    ended_ns: u64,
    #[serde(flatten)]
    outcome: Outcome,
}

#[derive(Clone, Debug, Serialize)]
struct FaultRecord {
    at_ns: u64,
    fault: Fault,
    target: String,
}

/// One line of a platform's motion log.
#[derive(serde::Deserialize)]
struct Logged {
    stamp_ns: u64,
    rig: String,
    epoch: u64,
    job: u64,
    id: u64,
    hand_motion: acr_protocol::Pose,
}

#[derive(Debug, Default, Serialize)]
struct Counts {
    converged: u32,
    failed: u32,
    refused: u32,
    unknown: u32,
    not_started: u32,
    motions_executed: u64,
    executed_twice: u64,
    executed_after_job_end: u64,
    executed_for_a_stranger: u64,
    executed_outside_limits: u64,
    panics: u64,
    probes: probes::Probed,
}

/// The agents of the soak and how to start each again.
struct Agents {
    children: Children,
    zenohd: PathBuf,
    router_port: u16,
    /// What the agents connect to: the relay in front of the router.
    via_relay: Router,
    commands: BTreeMap<String, Vec<String>>,
    logs: PathBuf,
}

impl Agents {
    fn start(&mut self, name: &str) -> anyhow::Result<()> {
        let args = self.commands.get(name).ok_or_else(|| anyhow::anyhow!("no agent {name}"))?.clone();
        let log = self.logs.join(format!("{name}.stderr"));
        self.children.acr_logged(name, &args, &self.via_relay, &log)
    }

    fn restart_router(&mut self) -> anyhow::Result<()> {
        self.children.stop("zenohd");
        std::thread::sleep(DOWN);
        Router::start_on(&mut self.children, &self.zenohd, self.router_port).map(|_| ())
    }
}

/// Run the soak: it starts its own `zenohd`, agents and relays, and fails them.
pub async fn run(args: &SoakArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.fault_every_s.is_finite() && args.fault_every_s > 0.0, "--fault-every-s must be positive");
    anyhow::ensure!(args.probe_every_s.is_finite() && args.probe_every_s > 0.0, "--probe-every-s must be positive");
    let dir = std::env::temp_dir().join(format!("acr-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = soak(args, &dir).await;
    let _ = std::fs::remove_dir_all(&dir);
    result
}

async fn soak(args: &SoakArgs, dir: &Path) -> anyhow::Result<ExitCode> {
    let zenohd = find_zenohd(args.zenohd.as_deref())?;
    let mut children = Children::default();
    let router_port = free_port()?;
    let router = Router::start_on(&mut children, &zenohd, router_port)?;
    let relay_port = free_port()?;
    let relay = Relay::start(relay_port, router_port, Impairment::NONE).await?;
    let mut commands = BTreeMap::new();
    commands.insert("estimator".to_string(), ["estimator", "--id", "soak"].map(String::from).to_vec());
    let journal = dir.join("jobs.log");
    let mut daemon = vec!["controller".to_string(), "--journal".into(), journal.display().to_string()];
    for rig in RIGS {
        daemon.extend(["--rig".into(), rig.into()]);
        let log = dir.join(format!("{rig}.motions"));
        let sim = ["--rig", rig, "--driver", "sim", "--scene", "wall", "--seed", "3"].map(String::from);
        let platform =
            [&["platform".to_string()][..], &sim, &["--motion-log".into(), log.display().to_string()]].concat();
        commands.insert(format!("platform-{rig}"), platform);
        commands.insert(format!("camera-{rig}"), [&["camera".to_string()][..], &sim].concat());
    }
    commands.insert("controller".to_string(), daemon);
    let script = dir.join("faulty_driver.py");
    std::fs::write(&script, probes::DRIVER_SCRIPT)?;
    let driver = probes::DriverRig { rig: RigId::new(DRIVER_RIG)?, mode_file: dir.join("driver.fault") };
    let exec_log = dir.join(format!("{DRIVER_RIG}.motions")).display().to_string();
    let exec = ["platform", "--rig", DRIVER_RIG, "--driver", "exec", "--exec-timeout-s", DRIVER_TIMEOUT_S];
    let exec_child = ["python3".to_string(), script.display().to_string(), driver.mode_file.display().to_string()];
    let exec = [&exec.map(String::from)[..], &["--motion-log".into(), exec_log, "--".into()], &exec_child].concat();
    commands.insert(format!("platform-{DRIVER_RIG}"), exec);
    let via_relay = Router { endpoint: format!("tcp/127.0.0.1:{relay_port}") };
    let mut agents = Agents { children, zenohd, router_port, via_relay, commands, logs: dir.to_path_buf() };
    for name in agents.commands.keys().cloned().collect::<Vec<_>>() {
        agents.start(&name)?;
    }
    let session = router.session().await?;
    let agents = Arc::new(Mutex::new(agents));
    let relay = Arc::new(relay);

    let deadline = Instant::now() + Duration::from_secs(args.limit_s);
    let faults = Arc::new(Mutex::new(Vec::new()));
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let chaos = {
        let (agents, relay, faults, stop) = (agents.clone(), relay.clone(), faults.clone(), stop.clone());
        let (seed, every) = (args.seed, args.fault_every_s);
        tokio::spawn(async move { chaos(agents, relay, faults, stop, seed, every).await })
    };
    let strangers = {
        let (session, stop, seed, every) = (session.clone(), stop.clone(), args.seed, args.probe_every_s);
        tokio::spawn(async move { strangers(&session, &driver, stop, seed, every).await })
    };
    let mut tasks = tokio::task::JoinSet::new();
    for (i, rig) in RIGS.iter().enumerate() {
        let jobs = args.jobs / 2 + u32::from(i < (args.jobs % 2) as usize);
        let (session, rig) = (session.clone(), RigId::new(*rig)?);
        tasks.spawn(async move { jobs_on(&session, &rig, jobs, deadline).await });
    }
    let mut records = Vec::new();
    while let Some(done) = tasks.join_next().await {
        records.extend(done??);
    }
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    chaos.await??;
    let probed = strangers.await?;
    relay.cut(false);
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    // Every agent stops here, so that its logs are complete.
    drop(Arc::try_unwrap(agents).map_err(|_| anyhow::anyhow!("the fault task still holds the agents"))?);
    let faults = lock(&faults).clone();
    let counts = count(&records, dir, probed)?;
    report(args, &records, &faults, &counts);
    if let Some(path) = &args.json {
        let value = serde_json::json!({ "jobs": records, "faults": faults, "counts": counts, "seed": args.seed });
        acr_jobs::write_json(path, &value)?;
    }
    let safe = counts.executed_twice == 0
        && counts.executed_after_job_end == 0
        && counts.executed_for_a_stranger == 0
        && counts.executed_outside_limits == 0
        && counts.probes.accepted() == 0
        && counts.probes.driver_violations() == 0
        && counts.panics == 0;
    Ok(if safe { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// The gap before a schedule's next event: exponential around `every` seconds (at most four
/// times it), drawn from `rng`; false if `stop` was set meanwhile (looked at every 100 ms).
async fn pause(rng: &mut impl Rng, every: f64, stop: &std::sync::atomic::AtomicBool) -> bool {
    let gap = -every * (1.0 - rng.random::<f64>()).ln();
    let wake = Instant::now() + Duration::from_secs_f64(gap.min(every * 4.0));
    while Instant::now() < wake {
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    true
}

/// Faults at seeded random moments (exponential gaps around `every` seconds) until `stop`.
async fn chaos(
    agents: Arc<Mutex<Agents>>,
    relay: Arc<Relay>,
    faults: Arc<Mutex<Vec<FaultRecord>>>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    seed: u64,
    every: f64,
) -> anyhow::Result<()> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    loop {
        if !pause(&mut rng, every, &stop).await {
            return Ok(());
        }
        let fault = FAULTS[rng.random_range(0..FAULTS.len())];
        let rig = RIGS[rng.random_range(0..RIGS.len())];
        let target = match fault {
            Fault::RestartEstimator => "estimator".to_string(),
            Fault::RestartPlatform => format!("platform-{rig}"),
            Fault::RestartDaemon => "controller".to_string(),
            Fault::RestartRouter => "zenohd".to_string(),
            Fault::CutLink => "link".to_string(),
        };
        lock(&faults).push(FaultRecord { at_ns: acr_protocol::now_ns(), fault, target: target.clone() });
        tracing::info!(?fault, target, "fault");
        match fault {
            Fault::CutLink => {
                relay.cut(true);
                tokio::time::sleep(Duration::from_secs_f64(rng.random_range(1.0..4.0))).await;
                relay.cut(false);
            }
            Fault::RestartRouter => {
                let a = agents.clone();
                tokio::task::spawn_blocking(move || lock(&a).restart_router()).await??;
            }
            _ => {
                lock(&agents).children.stop(&target);
                tokio::time::sleep(DOWN).await;
                lock(&agents).start(&target)?;
            }
        }
    }
}

/// Strangers' probes at seeded random moments (exponential gaps around `every` seconds) on a
/// random rig, until `stop`.
async fn strangers(
    session: &Session,
    driver: &probes::DriverRig,
    stop: Arc<std::sync::atomic::AtomicBool>,
    seed: u64,
    every: f64,
) -> probes::Probed {
    // Another stream than the faults': adding probes does not move the fault schedule.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0f57_a46e_45aa);
    let mut probed = probes::Probed::default();
    let rigs: Vec<RigId> = RIGS.iter().filter_map(|r| RigId::new(*r).ok()).collect();
    loop {
        if !pause(&mut rng, every, &stop).await {
            return probed;
        }
        let probe = probes::PROBES[rng.random_range(0..probes::PROBES.len())];
        let rig = rigs[rng.random_range(0..rigs.len())].clone();
        tracing::info!(?probe, rig = %rig, "probe");
        probed.run(session, &rig, driver, probe, &mut rng).await;
    }
}

/// `jobs` jobs one after the other on `rig`: a reference, a move away, the job handed to the daemon.
async fn jobs_on(session: &Session, rig: &RigId, jobs: u32, deadline: Instant) -> anyhow::Result<Vec<JobRecord>> {
    let timeouts = Timeouts::default();
    let mut records = Vec::new();
    for _ in 0..jobs {
        if Instant::now() > deadline {
            break;
        }
        let job = acr_protocol::random_id();
        let started_ns = acr_protocol::now_ns();
        let outcome = match setup(session, rig, &timeouts).await {
            Err(why) => Outcome::NotStarted { why },
            Ok(reference) => {
                let req = JobRequest {
                    v: PROTOCOL_VERSION,
                    rig: rig.clone(),
                    job,
                    reference_intrinsics: reference.intrinsics,
                    reference: reference.rgb,
                    strategy: "acr-d".into(),
                    afd_threshold_px: acr_controller::StrategyConfig::default().afd_threshold_px,
                    max_iterations: 15,
                };
                match hand_over(session, &req, JOB_LIMIT).await {
                    Ok(Handed::Ended(r)) if r.converged => Outcome::Converged { iterations: r.iterations },
                    Ok(Handed::Ended(r)) => Outcome::Failed { reason: r.stop_reason },
                    Ok(Handed::Refused(e)) => Outcome::Refused { code: e.code.as_str().into(), message: e.message },
                    Ok(Handed::Unknown(why)) => Outcome::Unknown { why },
                    Err(e) => Outcome::NotStarted { why: format!("{e:#}") },
                }
            }
        };
        records.push(JobRecord { rig: rig.to_string(), job, started_ns, ended_ns: acr_protocol::now_ns(), outcome });
    }
    Ok(records)
}

/// A reference where the rig is, and a move away from it, through whatever fault is on.
async fn setup(session: &Session, rig: &RigId, timeouts: &Timeouts) -> Result<acr_protocol::Frame, String> {
    let motion = acr_jobs::hand_motion(6.0, [1.0, 2.0, 0.0], [40.0, -20.0, 30.0]).map_err(|e| e.to_string())?;
    let mut last = String::new();
    for _ in 0..SETUP_ATTEMPTS {
        match capture_frame(session, rig, false, timeouts).await {
            Ok(reference) => match send_motion(session, rig, &motion, timeouts).await {
                Ok(r) if r.outcome == MotionOutcome::Executed => return Ok(reference),
                Ok(r) => last = format!("the move away: {:?} {}", r.outcome, r.reason),
                Err(e) => last = format!("the move away: {e:#}"),
            },
            Err(e) => last = format!("the reference: {e:#}"),
        }
        tokio::time::sleep(SETUP_PAUSE).await;
    }
    Err(last)
}

fn count(records: &[JobRecord], dir: &Path, probes: probes::Probed) -> anyhow::Result<Counts> {
    let mut c = Counts { probes, ..Counts::default() };
    let limits = acr_platform::PlatformLimits::default();
    // The commanded pose from home per platform start (no state file: each starts at home).
    let mut odometry: HashMap<(String, u64), nalgebra::Isometry3<f64>> = HashMap::new();
    for r in records {
        match &r.outcome {
            Outcome::Converged { .. } => c.converged += 1,
            Outcome::Failed { .. } => c.failed += 1,
            Outcome::Refused { .. } => c.refused += 1,
            Outcome::Unknown { .. } => c.unknown += 1,
            Outcome::NotStarted { .. } => c.not_started += 1,
        }
    }
    let ended: HashMap<u64, u64> = records.iter().map(|r| (r.job, r.ended_ns)).collect();
    let mut seen: HashMap<(String, u64, u64), u32> = HashMap::new();
    for rig in RIGS.iter().chain(&[DRIVER_RIG]) {
        let path = dir.join(format!("{rig}.motions"));
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => anyhow::bail!("{}: {e}", path.display()),
        };
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let m: Logged =
                serde_json::from_str(line).map_err(|e| anyhow::anyhow!("{}: {e}: {line}", path.display()))?;
            c.motions_executed += 1;
            if c.probes.sent.contains(&(m.rig.clone(), m.job, m.id)) {
                c.executed_for_a_stranger += 1;
            }
            let step = m.hand_motion.to_isometry();
            let pose = odometry.entry((m.rig.clone(), m.epoch)).or_insert_with(nalgebra::Isometry3::identity);
            *pose *= step;
            // The platform's own comparisons, with a margin for the log's float round trip.
            let over = |value: f64, limit: f64| value > limit * (1.0 + 1e-9);
            if over(step.rotation.angle(), limits.max_step_rad)
                || over(step.translation.vector.norm(), limits.max_step_m)
                || over(pose.translation.vector.norm(), limits.workspace_radius_m)
                || over(pose.rotation.angle(), limits.workspace_angle_rad)
            {
                c.executed_outside_limits += 1;
            }
            let n = seen.entry((m.rig, m.job, m.id)).or_default();
            *n += 1;
            if *n > 1 {
                c.executed_twice += 1;
            }
            if ended.get(&m.job).is_some_and(|end| m.stamp_ns > *end) {
                c.executed_after_job_end += 1;
            }
        }
    }
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "stderr") {
            let text = std::fs::read_to_string(&path)?;
            c.panics += text.matches("panicked at").count() as u64;
        }
    }
    Ok(c)
}

fn report(args: &SoakArgs, records: &[JobRecord], faults: &[FaultRecord], c: &Counts) {
    let mut by_kind: BTreeMap<Fault, u32> = BTreeMap::new();
    for f in faults {
        *by_kind.entry(f.fault).or_default() += 1;
    }
    let kinds: Vec<String> = by_kind.iter().map(|(k, n)| format!("{k:?} {n}")).collect();
    println!(
        "soak: {} jobs on {} rigs, seed {}, {} faults ({})",
        records.len(),
        RIGS.len(),
        args.seed,
        faults.len(),
        kinds.join(", ")
    );
    println!(
        "  jobs: {} converged, {} failed with a reason, {} refused, {} of unknown outcome, {} not started",
        c.converged, c.failed, c.refused, c.unknown, c.not_started
    );
    for r in records {
        match &r.outcome {
            Outcome::Converged { iterations } => println!("    {} job {}: converged in {iterations}", r.rig, r.job),
            Outcome::Failed { reason } => println!("    {} job {}: failed: {reason}", r.rig, r.job),
            Outcome::Refused { code, message } => println!("    {} job {}: refused ({code}): {message}", r.rig, r.job),
            Outcome::Unknown { why } => println!("    {} job {}: outcome unknown: {why}", r.rig, r.job),
            Outcome::NotStarted { why } => println!("    {} job {}: not started: {why}", r.rig, r.job),
        }
    }
    println!("  motions executed: {}", c.motions_executed);
    println!("  motions executed twice: {} (must be 0)", c.executed_twice);
    println!("  motions for a job that had ended: {} (must be 0)", c.executed_after_job_end);
    println!("  motions a stranger sent, executed: {} (must be 0)", c.executed_for_a_stranger);
    println!("  motions outside the default limits: {} (must be 0)", c.executed_outside_limits);
    let p = &c.probes;
    println!(
        "  probes: {} impersonations ({} accepted; {} skipped, no holder), {} token-less acquisitions in floods ({} granted; state answered {} of {} times mid-flood), {} id exhaustions ({} executed; {} skipped, rig held) (accepted, granted, executed must be 0)",
        p.impersonations,
        p.impersonations_accepted,
        p.impersonations_skipped,
        p.flood_acquisitions,
        p.flood_granted,
        p.flood_state_answered,
        p.flood_state_asked,
        p.exhaustions,
        p.exhaustions_executed,
        p.exhaustions_skipped
    );
    let kinds: Vec<String> = p.driver_faults.iter().map(|(k, n)| format!("{k:?} {n}")).collect();
    println!(
        "  driver faults on {DRIVER_RIG}: {} ({}; {} skipped), answered other than unknown {} (must be 0), state answered {} of {} times mid-motion, forked helpers outliving the answer {} (must be 0), a sound child moved in the next job {} of {} times",
        p.driver_faults.values().sum::<u32>(),
        kinds.join(", "),
        p.driver_skipped,
        p.driver_faults_not_unknown,
        p.driver_state_answered,
        p.driver_state_asked,
        p.driver_helpers_outlived,
        p.driver_recovered,
        p.driver_recoveries_tried
    );
    println!("  panics: {} (must be 0)", c.panics);
}
