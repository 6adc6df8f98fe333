//! `acr relocalize`: run the relocalization loop for a rig against a reference image, with a
//! progress line per iteration and a summary (true error too when the rig is simulated).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use acr_controller::{profile_path, JobReport, StrategyConfig};
use acr_jobs::daemon::{hand_over, Handed};
use acr_jobs::{
    capture_frame, platform_state, read_reference, relocalize, write_json, Events, HandEyeProfile, JobEvent,
    JobSettings, JobSpec, Outcome, Timeouts, Watch,
};
use acr_net::{SharedMemory, ZenohArgs};
use acr_protocol::{ControllerStatus, Intrinsics, JobState, RgbImage, RigId, PROTOCOL_VERSION};
use acr_record::Recording;
use acr_ros2::MonitorArgs;
use anyhow::Context;
use clap::Args;
use zenoh::Session;

#[derive(Args, Debug)]
pub struct RelocalizeArgs {
    #[arg(long)]
    pub rig: RigId,
    /// The reference image (PNG); intrinsics from REF.json beside it, else the current camera's.
    #[arg(long)]
    pub reference: PathBuf,
    #[command(flatten)]
    pub job: JobArgs,
    /// Write the summary (with the per-iteration history) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write summary.json and the report pictures into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Record the job's frames, estimates, motions and statuses to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Hand the job to the rig's controller daemon (`acr controller`) instead of running the loop
    /// here; its progress is on `controller/status`.
    #[arg(long, conflicts_with_all = ["record", "out"])]
    pub via_controller: bool,
    /// After the job, compare its last frame with the reference and write what changed
    /// (changes.png, mask.png, changes.json) into --out.
    #[cfg(feature = "estimator")]
    #[arg(long, requires = "out")]
    pub changes: bool,
    #[cfg(feature = "estimator")]
    #[command(flatten)]
    pub detector: super::changes::DetectorArgs,
    #[command(flatten)]
    pub ros2: MonitorArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// How long a daemon's job may take before `--via-controller` gives up waiting.
const DAEMON_JOB_TIMEOUT: Duration = Duration::from_secs(30 * 60);

/// Strategy settings shared by `relocalize` and `demo`.
#[derive(Args, Debug, Clone)]
pub struct JobArgs {
    /// acr-d (the paper's method), acr-dx (learns the hand-eye transform), acr-b (5-point +
    /// bisection) or acr-h (homography).
    #[arg(long, default_value = "acr-d")]
    pub strategy: String,
    /// Stop once the average feature displacement is below this, pixels.
    #[arg(long, default_value_t = StrategyConfig::default().afd_threshold_px)]
    pub afd_threshold: f64,
    #[arg(long, default_value_t = StrategyConfig::default().max_iterations)]
    pub max_iterations: u32,
    /// How long to wait for an estimator to come up, seconds.
    #[arg(long, default_value_t = 60)]
    pub estimator_wait: u64,
    /// acr-dx: do not warm-start from the rig's saved hand-eye profile (a new one is still saved).
    #[arg(long)]
    pub forget_hand_eye: bool,
    /// Where rig profiles live (DIR/rigs/RIG/hand_eye.json); default $ACR_CONFIG_DIR, else
    /// $XDG_CONFIG_HOME/acr, else ~/.config/acr.
    #[arg(long)]
    pub profile_dir: Option<PathBuf>,
}

impl JobArgs {
    /// The job settings these arguments give, reading and writing `rig`'s hand-eye profile.
    pub fn settings(&self, rig: &RigId) -> anyhow::Result<JobSettings> {
        let path = profile_path(self.profile_dir.as_deref(), rig)?;
        Ok(self.settings_with(HandEyeProfile::Use { path, warm_start: !self.forget_hand_eye }))
    }

    /// The job settings these arguments give, with this profile rule.
    pub fn settings_with(&self, profile: HandEyeProfile) -> JobSettings {
        JobSettings {
            strategy: self.strategy.clone(),
            config: StrategyConfig {
                afd_threshold_px: self.afd_threshold,
                max_iterations: self.max_iterations,
                ..StrategyConfig::default()
            },
            estimator_wait: Duration::from_secs(self.estimator_wait),
            profile,
        }
    }
}

/// Exit code of `--via-controller` when the daemon went away mid-job: the outcome is unknown.
const EXIT_UNKNOWN: u8 = 3;
/// How long the platform may take to say what an unknown job did.
const STATE_WAIT: Duration = Duration::from_secs(5);

/// Hand the job to the rig's daemon, once (`acr_jobs::daemon::hand_over`). If the daemon goes
/// away before it answers, the job's outcome is unknown, and said so with the motions the
/// platform reports for the job.
async fn via_controller(
    session: &Session,
    args: &RelocalizeArgs,
    reference: RgbImage,
    intrinsics: Intrinsics,
) -> anyhow::Result<ExitCode> {
    let rig = &args.rig;
    let job = acr_protocol::random_id();
    let req = acr_protocol::JobRequest {
        v: PROTOCOL_VERSION,
        rig: rig.clone(),
        job,
        reference_intrinsics: intrinsics,
        reference,
        strategy: args.job.strategy.clone(),
        afd_threshold_px: args.job.afd_threshold,
        max_iterations: args.job.max_iterations,
    };
    println!("job {job} handed to the controller of rig {rig}");
    let result = match hand_over(session, &req, DAEMON_JOB_TIMEOUT).await? {
        Handed::Ended(r) => r,
        Handed::Refused(e) => anyhow::bail!("controller of rig {rig}: {e}"),
        Handed::Unknown(why) => return unknown_outcome(session, rig, job, &why).await,
    };
    let report: JobReport = serde_json::from_str(&result.report_json)?;
    print_summary(&report);
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(if result.converged { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Say that job `job`'s outcome is unknown, with what the platform says it did for it.
async fn unknown_outcome(session: &Session, rig: &RigId, job: u64, why: &str) -> anyhow::Result<ExitCode> {
    println!("job {job} on rig {rig}: outcome unknown: {why}; it is not sent again");
    match platform_state(session, rig, STATE_WAIT).await {
        Ok(state) => match state.recent_jobs.iter().find(|j| j.job == job) {
            Some(j) => println!(
                "the platform reports {} motion(s) executed for job {job}, the last one id {}",
                j.executed, j.last_motion
            ),
            None => println!("the platform reports no motion executed for job {job}"),
        },
        Err(e) => println!("the platform could not be asked what job {job} did: {:#}", anyhow::Error::from(e)),
    }
    Ok(ExitCode::from(EXIT_UNKNOWN))
}

/// Start recording to `path`; should the recording stop early (a full disk), say so at once.
pub fn start_recording(path: &Path) -> anyhow::Result<Recording> {
    let shown = path.display().to_string();
    Ok(Recording::create(path, move |e| {
        eprintln!("acr: warning: recording {shown} stopped: {}; the job goes on without it", causes(e));
    })?)
}

/// An error and its causes, as `anyhow` shows them with `{:#}`: `error: cause: cause`.
fn causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text += &format!(": {c}");
        cause = c.source();
    }
    text
}

/// The events of a job watched by a person: its progress lines on stdout.
pub fn progress() -> Events {
    std::sync::Arc::new(|event: &JobEvent| match event {
        JobEvent::WarmStart { path, hand_eye } => {
            println!("hand-eye warm start from {} ({hand_eye})", path.display())
        }
        JobEvent::ReferenceRegistered { features } => println!("reference registered: {features} features"),
        JobEvent::Status(status) => print_progress(status),
        JobEvent::Waiting { message } => println!("{message}"),
        JobEvent::Resumed { whom, after } => println!("resumed: {whom} answered after {:.1} s", after.as_secs_f64()),
        JobEvent::ProfileSaved { path, hand_eye } => {
            println!("hand-eye profile saved to {} ({hand_eye})", path.display())
        }
    })
}

/// One line per iteration for people: AFD, the estimate, the bounds and the motion sent.
fn print_progress(s: &ControllerStatus) {
    let pose = |p: &Option<acr_protocol::Pose>| match p {
        Some(p) => format!("{:6.3} deg {:7.2} mm", p.angle().to_degrees(), p.distance() * 1e3),
        None => "-".into(),
    };
    match s.state {
        JobState::Moving => println!(
            "iter {:2}  AFD {:8.3} px  estimate {}  bounds {:.3} deg {:.2} mm  motion {}",
            s.iteration,
            s.afd_px.unwrap_or(f64::NAN),
            pose(&s.estimate),
            s.rotation_bound_rad.unwrap_or(f64::NAN).to_degrees(),
            s.translation_bound_m.unwrap_or(f64::NAN) * 1e3,
            pose(&s.motion),
        ),
        // The end of the job is the caller's summary line, not a progress line.
        JobState::WaitingForEstimator => println!("{}: {}", s.state, s.message),
        _ => {}
    }
}

/// Write summary.json and the report pictures into `dir` and say what was written; pictures
/// that could not be drawn are a warning, a summary not written an error.
fn write_report(outcome: &Outcome, dir: &Path) -> anyhow::Result<()> {
    match outcome.write_report(dir)?.pictures {
        Ok(files) => println!("report: summary.json and {} pictures in {}", files.len(), dir.display()),
        Err(e) => eprintln!("acr: warning: report pictures incomplete: {}", causes(&e)),
    }
    Ok(())
}

/// Finish a recording and say what it holds.
pub fn finish_recording(recording: Option<Recording>, path: Option<&Path>) -> anyhow::Result<()> {
    if let (Some(recording), Some(path)) = (recording, path) {
        let stats = recording.finish().with_context(|| format!("recording {}", path.display()))?;
        println!("recording {}: {stats}", path.display());
    }
    Ok(())
}

/// Print the summary people read at the end of a job: one result line in words, then figures.
pub fn print_summary(r: &JobReport) {
    let verdict = if r.converged { "converged" } else { "did not converge" };
    println!("{}: {verdict} after {} iterations: {}", r.strategy, r.iterations, r.stop_reason);
    if let Some(afd) = r.final_afd_px {
        println!("final AFD {afd:.3} px");
    }
    if let (Some(mm), Some(deg)) = (r.final_error_mm, r.final_error_deg) {
        println!("true final error {mm:.3} mm, {deg:.4} deg (from sim/truth)");
    }
    if let Some(x) = &r.hand_eye {
        let mut line = format!("learned hand-eye: {x}");
        if let Some(truth) = &r.true_hand_from_camera {
            let err = truth.to_isometry().inverse() * x.hand_from_camera.to_isometry();
            line += &format!(
                "; off the hidden one by {:.2} deg, {:.1} mm",
                err.rotation.angle().to_degrees(),
                err.translation.vector.norm() * 1e3
            );
        }
        println!("{line}");
    }
}

/// A last step on a finished job's outcome with its report folder (`--changes`).
pub type AfterJob<'a> = dyn Fn(&Outcome, &Path) -> anyhow::Result<()> + 'a;

/// The end of a job run from this process: the summary and the JSON first, then what is optional
/// (the recording, the report folder), so that a full disk costs the extras, never the result.
/// Exit 0 only for a converged job whose files were all written; every failure is printed.
pub fn conclude(
    outcome: anyhow::Result<Outcome>,
    recording: Option<Recording>,
    record: Option<&Path>,
    json: Option<&Path>,
    out: Option<&Path>,
    after: Option<&AfterJob<'_>>,
) -> anyhow::Result<ExitCode> {
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            if let Err(r) = finish_recording(recording, record) {
                eprintln!("acr: warning: {r:#}");
            }
            return Err(e);
        }
    };
    print_summary(&outcome.report);
    let mut failed = Vec::new();
    if let Some(path) = json {
        failed.extend(write_json(path, &outcome.report).err().map(anyhow::Error::from));
    }
    failed.extend(finish_recording(recording, record).err());
    if let Some(dir) = out {
        failed.extend(write_report(&outcome, dir).err());
        if let Some(step) = after {
            failed.extend(step(&outcome, dir).err());
        }
    }
    for e in &failed {
        eprintln!("acr: error: {e:#}");
    }
    Ok(if outcome.report.converged && failed.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Run `acr relocalize`: the exit code says how it ended.
pub async fn run(args: &RelocalizeArgs) -> anyhow::Result<ExitCode> {
    let (reference, intrinsics) = read_reference(&args.reference)?;
    // A command run again and again sends the reference and every frame: with shared memory each
    // run would leave its pool mapped in the estimator, the controller and the router for good.
    let session = args.zenoh.open_with(SharedMemory::Off).await?;
    let intrinsics = match intrinsics {
        Some(k) => k,
        None => capture_frame(&session, &args.rig, false, &Timeouts::default()).await?.intrinsics,
    };
    if args.via_controller {
        let code = via_controller(&session, args, reference, intrinsics).await;
        session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
        return code;
    }
    let recording = args.record.as_deref().map(start_recording).transpose()?;
    let watch = Watch {
        events: Some(progress()),
        recorder: recording.as_ref().map(Recording::recorder),
        ros2: args.ros2.graph()?,
    };
    let spec = JobSpec {
        rig: args.rig.clone(),
        job: acr_protocol::random_id(),
        reference,
        intrinsics,
        settings: args.job.settings(&args.rig)?,
    };
    let outcome = relocalize(&session, spec, &watch).await;
    session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    #[cfg(feature = "estimator")]
    let step = super::changes::after_job(&args.detector);
    #[cfg(feature = "estimator")]
    let after = args.changes.then_some(&step as &AfterJob<'_>);
    #[cfg(not(feature = "estimator"))]
    let after = None;
    conclude(outcome, recording, args.record.as_deref(), args.json.as_deref(), args.out.as_deref(), after)
}
