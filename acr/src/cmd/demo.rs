//! `acr demo`: the whole job in one process over an embedded Zenoh peer on loopback: a sim rig,
//! an estimator and a controller; reference capture, a perturbation, relocalization, summary.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_bench::lab::{EpisodePlan, Lab, Perturbation};
use acr_jobs::{HandEyeProfile, Watch};
use acr_protocol::RigId;
use acr_record::Recording;
use acr_ros2::config::MonitorArgs;
use acr_sim::args::RigArgs;
use clap::Args;

use super::relocalize::{conclude, JobArgs};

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
    #[command(flatten)]
    pub ros2: MonitorArgs,
    /// Also connect to this Zenoh endpoint (repeatable), e.g. the router of a ROS 2 system for
    /// --ros2 (tcp/127.0.0.1:7447); the demo is otherwise isolated on loopback.
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
}

pub async fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let rig = RigId::from_static(DEMO_RIG);
    let settings = match &args.job.profile_dir {
        Some(_) => args.job.settings(&rig)?,
        // A demo learns from nothing and leaves nothing behind unless told where profiles live.
        None => args.job.settings_with(HandEyeProfile::Ignore),
    };
    let recording = args.record.as_deref().map(Recording::create).transpose()?;
    let watch =
        Watch { progress: true, recorder: recording.as_ref().map(Recording::recorder), ros2: args.ros2.graph()? };
    let lab = Lab::start_connected(args.connect.clone()).await?;
    let reference = args.out.join("reference.png");
    let plan = EpisodePlan {
        perturbation: &args.perturbation,
        job: &settings,
        reference_out: Some(&reference),
        watch: &watch,
    };
    let outcome = lab.episode(&rig, args.rig.config(0)?, &plan).await;
    lab.close().await?;
    conclude(outcome, recording, args.record.as_deref(), None, Some(&args.out))
}
