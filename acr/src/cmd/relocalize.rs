//! `acr relocalize`: run the relocalization loop for a rig against a reference image, with a
//! progress line per iteration and a summary (true error too when the rig is simulated).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use acr_controller::{
    load_profile, run_job, save_profile, strategy_by_name, AcrDx, JobConfig, JobReport, Strategy, StrategyConfig,
};
use acr_protocol::net::ZenohArgs;
use acr_protocol::{
    keys, reference_hash, ControllerStatus, Intrinsics, JobState, Pose, ReferenceRegistered, ReferenceRegistration,
    RgbImage, PROTOCOL_VERSION,
};
use clap::Args;
use zenoh::Session;

use crate::record::tap::Tap;
use crate::record::{Recorder, Recording, Role};
use crate::report::{write_job_pictures, JobPictures};
use crate::rig_io::{capture_frame, platform_state, Timeouts, ZenohRig};
use acr_controller::RigIo;

#[derive(Args, Debug)]
pub struct RelocalizeArgs {
    #[arg(long)]
    pub rig: String,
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
}

/// How long a daemon's job may take before `--via-controller` gives up waiting.
const DAEMON_JOB_TIMEOUT: Duration = Duration::from_secs(30 * 60);

async fn via_controller(
    session: &Session,
    args: &RelocalizeArgs,
    reference: RgbImage,
    intrinsics: Intrinsics,
) -> anyhow::Result<ExitCode> {
    let req = acr_protocol::JobRequest {
        v: PROTOCOL_VERSION,
        rig: args.rig.clone(),
        reference_intrinsics: intrinsics,
        reference,
        strategy: args.job.strategy.clone(),
        afd_threshold_px: args.job.afd_threshold,
        max_iterations: args.job.max_iterations,
    };
    let key = keys::controller_job(&args.rig)?;
    println!("job handed to the controller of rig {}", args.rig);
    let result = match acr_protocol::net::query::<_, acr_protocol::JobResult, acr_protocol::AgentError>(
        session,
        &key,
        &req,
        DAEMON_JOB_TIMEOUT,
    )
    .await?
    {
        Ok(r) => r,
        Err(e) => anyhow::bail!("controller of rig {}: {e}", args.rig),
    };
    let report: JobReport = serde_json::from_str(&result.report_json)?;
    print_summary(&report);
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(if result.converged { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Strategy settings shared by `relocalize` and `demo`.
#[derive(Args, Debug, Clone)]
pub struct JobArgs {
    /// acr-d (the paper's method), acr-b (5-point + bisection) or acr-h (homography).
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

/// Whether a job reads and writes the rig's hand-eye profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profiles {
    /// Load (unless --forget-hand-eye) and save the rig's profile.
    Use,
    /// Neither load nor save: benchmark episodes stay independent.
    Ignore,
}

impl JobArgs {
    pub fn strategy_config(&self) -> StrategyConfig {
        StrategyConfig {
            afd_threshold_px: self.afd_threshold,
            max_iterations: self.max_iterations,
            ..StrategyConfig::default()
        }
    }

    /// The rig's hand-eye profile file.
    pub fn profile_path(&self, rig: &str) -> anyhow::Result<PathBuf> {
        let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
        let dir = self
            .profile_dir
            .clone()
            .or_else(|| env("ACR_CONFIG_DIR"))
            .or_else(|| env("XDG_CONFIG_HOME").map(|d| d.join("acr")))
            .or_else(|| env("HOME").map(|d| d.join(".config/acr")))
            .ok_or_else(|| anyhow::anyhow!("no profile folder: pass --profile-dir"))?;
        Ok(dir.join("rigs").join(keys::validate_rig_id(rig).map(|_| rig)?).join("hand_eye.json"))
    }

    /// The job's strategy; acr-dx starts from the rig's saved hand-eye transform when there is one.
    fn strategy(&self, rig: &str, profiles: Profiles, progress: bool) -> anyhow::Result<Box<dyn Strategy>> {
        let cfg = self.strategy_config();
        if self.strategy != AcrDx::NAME || profiles == Profiles::Ignore || self.forget_hand_eye {
            return Ok(strategy_by_name(&self.strategy, &cfg)?);
        }
        let path = self.profile_path(rig)?;
        Ok(match load_profile(&path)? {
            Some(x) => {
                if progress {
                    println!("hand-eye warm start from {} ({x})", path.display());
                }
                Box::new(AcrDx::with_hand_eye(cfg, x))
            }
            None => Box::new(AcrDx::new(cfg)),
        })
    }
}

/// How a job is watched: a progress line per iteration, and a recording.
#[derive(Clone, Default)]
pub struct Watch {
    pub progress: bool,
    pub recorder: Option<Recorder>,
}

/// A finished job: the controller's report (with truth for sim rigs), for sim rigs the camera's
/// true path length (mm, degrees), and what the report pictures are drawn from.
pub struct Outcome {
    pub report: JobReport,
    #[cfg_attr(not(feature = "estimator"), allow(dead_code))] // read by `acr bench`
    pub path: Option<(f64, f64)>,
    pub reference: RgbImage,
    /// The job's first frame (before its first motion) and its last.
    pub initial: Option<RgbImage>,
    pub last: Option<RgbImage>,
    /// `ref_from_cur` of each estimate acted on.
    pub estimates: Vec<Pose>,
}

impl Outcome {
    /// Write summary.json and the pictures into `dir`; a picture that cannot be drawn (no font)
    /// is reported and the rest still written.
    pub fn write_report(&self, dir: &Path) -> anyhow::Result<()> {
        write_json(&dir.join("summary.json"), &self.report)?;
        let pictures = JobPictures {
            reference: &self.reference,
            initial: self.initial.as_ref(),
            last: self.last.as_ref(),
            report: &self.report,
            estimates: &self.estimates,
        };
        match write_job_pictures(dir, &pictures) {
            Ok(files) => println!("report: summary.json and {} pictures in {}", files.len(), dir.display()),
            Err(e) => eprintln!("acr: warning: report pictures incomplete: {e:#}"),
        }
        Ok(())
    }
}

/// Finish a recording and say what it holds.
pub fn finish_recording(recording: Option<Recording>, path: Option<&Path>) -> anyhow::Result<()> {
    if let (Some(recording), Some(path)) = (recording, path) {
        println!("recording {}: {}", path.display(), recording.finish()?);
    }
    Ok(())
}

/// Run one job on `rig` toward `reference`.
pub async fn relocalize(
    session: &Session,
    rig: &str,
    reference: RgbImage,
    intrinsics: Intrinsics,
    job: &JobArgs,
    watch: &Watch,
    profiles: Profiles,
) -> anyhow::Result<Outcome> {
    let mut strategy = job.strategy(rig, profiles, watch.progress)?;
    // Others see that this rig has a controller at work (undeclared when the job ends).
    let _alive = acr_protocol::net::declare_alive(session, "controller", rig).await?;
    let timeouts = Timeouts::default();
    let hash = reference_hash(&intrinsics, &reference);
    let registration =
        ReferenceRegistration { v: PROTOCOL_VERSION, hash: hash.clone(), intrinsics, image: reference.clone() };
    let reference_key = keys::estimator_reference(&hash)?;
    if let Some(recorder) = &watch.recorder {
        recorder.message(&reference_key, Role::Request, &registration);
    }
    let mut zenoh_rig = ZenohRig::new(session.clone(), rig, registration, timeouts.clone()).await?;
    zenoh_rig.progress = watch.progress;
    let mut io = Tap::new(zenoh_rig, rig, watch.recorder.clone());
    wait_for_estimator(session, &mut io, rig, &job.strategy, Duration::from_secs(job.estimator_wait)).await?;
    let features = io.inner.register().await.map_err(|e| anyhow::anyhow!("registering the reference: {e}"))?;
    if let Some(recorder) = &watch.recorder {
        recorder.message(&reference_key, Role::Reply, &ReferenceRegistered { v: PROTOCOL_VERSION, hash, features });
    }
    if watch.progress {
        println!("reference registered: {features} features");
    }
    let state = platform_state(session, rig, timeouts.motion).await?;
    let mut report = run_job(&mut io, rig, strategy.as_mut(), &JobConfig::after(state.last_motion)).await;
    io.inner.annotate(&mut report).await;
    if let (Some(x), Profiles::Use) = (&report.hand_eye, profiles) {
        let path = job.profile_path(rig)?;
        save_profile(&path, x)?;
        if watch.progress {
            println!("hand-eye profile saved to {} ({x})", path.display());
        }
    }
    let path = io.inner.true_path().await;
    Ok(Outcome { report, path, reference, initial: io.first_frame, last: io.last_frame, estimates: io.estimates })
}

async fn wait_for_estimator(
    session: &Session,
    io: &mut impl RigIo,
    rig: &str,
    strategy: &str,
    wait: Duration,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + wait;
    let mut said = false;
    while !acr_protocol::net::any_alive(session, "estimator", Duration::from_millis(500)).await? {
        if Instant::now() > deadline {
            anyhow::bail!("no estimator alive after {wait:?}");
        }
        if !said {
            said = true;
            io.report(&ControllerStatus {
                v: PROTOCOL_VERSION,
                rig: rig.to_string(),
                stamp_ns: acr_protocol::now_ns(),
                strategy: strategy.to_string(),
                state: JobState::WaitingForEstimator,
                iteration: 0,
                afd_px: None,
                estimate: None,
                rotation_bound_rad: None,
                translation_bound_m: None,
                motion: None,
                message: "no estimator is alive; waiting".into(),
            })
            .await;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    Ok(())
}

/// Print the summary people read at the end of a job.
pub fn print_summary(r: &JobReport) {
    let verdict = if r.converged { "converged" } else { "did not converge" };
    println!("{}: {verdict} ({:?}) after {} iterations", r.strategy, r.stop_reason, r.iterations);
    if let Some(afd) = r.final_afd_px {
        println!("final AFD {afd:.3} px");
    }
    if let (Some(mm), Some(deg)) = (r.final_error_mm, r.final_error_deg) {
        println!("true final error {mm:.3} mm, {deg:.4} deg (from sim/truth)");
    }
    if let Some(x) = &r.hand_eye {
        print!("learned hand-eye: {x}");
        if let Some(truth) = &r.true_hand_from_camera {
            let err = truth.to_isometry().inverse() * x.hand_from_camera.to_isometry();
            print!(
                "; off the hidden one by {:.2} deg, {:.1} mm",
                err.rotation.angle().to_degrees(),
                err.translation.vector.norm() * 1e3
            );
        }
        println!();
    }
}

pub fn write_json(path: &Path, report: &JobReport) -> anyhow::Result<()> {
    write_json_value(path, report)
}

/// Write `value` as pretty JSON, creating the folder; written to a temporary file and renamed so a
/// crash never leaves half a summary.
pub fn write_json_value(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(value)?)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

pub async fn run(zenoh: &ZenohArgs, args: &RelocalizeArgs) -> anyhow::Result<ExitCode> {
    let session = zenoh.open().await?;
    let reference = acr_sim::read_png_rgb(&args.reference)?;
    let sidecar = super::capture::intrinsics_path(&args.reference);
    let intrinsics: Intrinsics = if sidecar.exists() {
        serde_json::from_str(&std::fs::read_to_string(&sidecar)?)?
    } else {
        capture_frame(&session, &args.rig, false, &Timeouts::default()).await?.intrinsics
    };
    if args.via_controller {
        let code = via_controller(&session, args, reference, intrinsics).await;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        return code;
    }
    let recording = args.record.as_deref().map(Recording::create).transpose()?;
    let watch = Watch { progress: true, recorder: recording.as_ref().map(Recording::recorder) };
    let outcome = relocalize(&session, &args.rig, reference, intrinsics, &args.job, &watch, Profiles::Use).await;
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    finish_recording(recording, args.record.as_deref())?;
    let outcome = outcome?;
    print_summary(&outcome.report);
    if let Some(path) = &args.json {
        write_json(path, &outcome.report)?;
    }
    if let Some(dir) = &args.out {
        outcome.write_report(dir)?;
    }
    Ok(if outcome.report.converged { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
