//! `acr demo`: the whole job in one process over an embedded Zenoh peer on loopback: a sim rig,
//! an estimator and a controller; reference capture, a perturbation, relocalization, summary.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_estimator::agent::AgentConfig;
use acr_platform::PlatformLimits;
use acr_protocol::net::ZenohArgs;
use acr_protocol::MotionOutcome;
use acr_sim::RigConfig;
use clap::Args;
use zenoh::Session;

use super::relocalize::{finish_recording, print_summary, relocalize, JobArgs, Outcome, Profiles, Watch};
use super::sim::RigArgs;
use crate::record::Recording;
use crate::rig_io::{capture_frame, send_motion, Timeouts};

const DEMO_RIG: &str = "demo";

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Where to write summary.json and the report pictures.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Record the job's frames, estimates, motions and statuses to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub rig: RigArgs,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub perturbation: Perturbation,
}

/// The hand motion that takes the rig away from the reference pose.
#[derive(Args, Debug, Clone, serde::Deserialize)]
pub struct Perturbation {
    /// Perturbation: rotation angle (degrees) about --axis ...
    #[arg(long, default_value_t = 12.0)]
    pub rotate_deg: f64,
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "1,2,0", allow_hyphen_values = true)]
    pub axis: [f64; 3],
    /// ... and translation "x,y,z" in millimetres, both in the hand frame.
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "80,-40,60", allow_hyphen_values = true)]
    pub translate_mm: [f64; 3],
}

/// A session with an estimator agent running in it; agents stop when it is dropped.
pub struct Lab {
    pub session: Session,
    estimator: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Lab {
    pub async fn start() -> anyhow::Result<Lab> {
        let session = ZenohArgs::isolated().open().await?;
        let s = session.clone();
        let estimator = tokio::spawn(async move { acr_estimator::agent::serve(&s, AgentConfig::default()).await });
        Ok(Lab { session, estimator })
    }

    /// One episode on a fresh sim rig: reference, perturbation, relocalization.
    pub async fn episode(&self, rig: &str, config: RigConfig, plan: &EpisodePlan<'_>) -> anyhow::Result<Outcome> {
        let session = self.session.clone();
        let id = rig.to_string();
        let sim =
            tokio::spawn(
                async move { acr_sim::agent::serve_rig(&session, &id, config, PlatformLimits::default()).await },
            );
        let outcome = run_episode(&self.session, rig, plan).await;
        // Wait until the rig's services are really gone, so the next episode cannot meet them.
        sim.abort();
        let _ = sim.await;
        outcome
    }

    pub async fn close(self) -> anyhow::Result<()> {
        self.estimator.abort();
        self.session.close().await.map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// What one episode does once its rig is up.
pub struct EpisodePlan<'a> {
    pub perturbation: &'a Perturbation,
    pub job: &'a JobArgs,
    /// Where to save the reference image, if anywhere.
    pub reference_out: Option<&'a Path>,
    pub watch: &'a Watch,
    pub profiles: Profiles,
}

async fn run_episode(session: &Session, rig: &str, plan: &EpisodePlan<'_>) -> anyhow::Result<Outcome> {
    let EpisodePlan { perturbation, job, reference_out, watch, profiles } = *plan;
    let timeouts = Timeouts::default();
    let reference = capture_frame(session, rig, false, &timeouts).await?;
    if let Some(path) = reference_out {
        super::capture::write_reference(path, &reference.rgb, &reference.intrinsics)?;
    }
    let p = perturbation;
    let motion = super::motion::hand_motion(p.rotate_deg, p.axis, p.translate_mm)?;
    let moved = send_motion(session, rig, &motion, &timeouts).await?;
    if moved.outcome == MotionOutcome::Refused {
        anyhow::bail!("the perturbation was refused: {}", moved.reason);
    }
    if watch.progress {
        println!(
            "rig moved away: {:.1} deg about {:?}, {:?} mm; relocalizing with {}",
            p.rotate_deg, p.axis, p.translate_mm, job.strategy
        );
    }
    relocalize(session, rig, reference.rgb, reference.intrinsics, job, watch, profiles).await
}

pub async fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let recording = args.record.as_deref().map(Recording::create).transpose()?;
    let watch = Watch { progress: true, recorder: recording.as_ref().map(Recording::recorder) };
    let lab = Lab::start().await?;
    let reference = args.out.join("reference.png");
    let plan = EpisodePlan {
        perturbation: &args.perturbation,
        job: &args.job,
        reference_out: Some(&reference),
        watch: &watch,
        profiles: Profiles::Use,
    };
    let outcome = lab.episode(DEMO_RIG, args.rig.config(0)?, &plan).await;
    lab.close().await?;
    finish_recording(recording, args.record.as_deref())?;
    let outcome = outcome?;
    print_summary(&outcome.report);
    outcome.write_report(&args.out)?;
    Ok(if outcome.report.converged { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
