//! `acr demo`: the whole job in one process over an embedded Zenoh peer on loopback: a sim rig,
//! an estimator and a controller; reference capture, a perturbation, relocalization, summary.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_estimator::agent::AgentConfig;
use acr_platform::PlatformLimits;
use acr_protocol::net::ZenohArgs;
use acr_protocol::MotionOutcome;
use clap::Args;

use super::relocalize::{print_summary, relocalize, write_json, JobArgs};
use super::sim::RigArgs;
use crate::rig_io::{capture_frame, send_motion, Timeouts};

const DEMO_RIG: &str = "demo";

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Where to write summary.json and the reference image.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    #[command(flatten)]
    pub rig: RigArgs,
    #[command(flatten)]
    pub job: JobArgs,
    /// Perturbation: rotation angle (degrees) about --axis ...
    #[arg(long, default_value_t = 12.0)]
    pub rotate_deg: f64,
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "1,2,0")]
    pub axis: [f64; 3],
    /// ... and translation "x,y,z" in millimetres, both in the hand frame.
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "80,-40,60", allow_hyphen_values = true)]
    pub translate_mm: [f64; 3],
}

pub async fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let session = ZenohArgs::isolated().open().await?;
    let cfg = args.rig.config(0)?;
    let sim = {
        let session = session.clone();
        tokio::spawn(async move { acr_sim::agent::serve_rig(&session, DEMO_RIG, cfg, PlatformLimits::default()).await })
    };
    let estimator = {
        let session = session.clone();
        tokio::spawn(async move { acr_estimator::agent::serve(&session, AgentConfig::default()).await })
    };
    let outcome = job(&session, args).await;
    sim.abort();
    estimator.abort();
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    outcome
}

async fn job(session: &zenoh::Session, args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let timeouts = Timeouts::default();
    let reference = capture_frame(session, DEMO_RIG, false, &timeouts).await?;
    let ref_path = args.out.join("reference.png");
    super::capture::write_reference(&ref_path, &reference.rgb, &reference.intrinsics)?;
    println!("1. reference captured: {}", ref_path.display());

    let perturbation = super::motion::hand_motion(args.rotate_deg, args.axis, args.translate_mm)?;
    let moved = send_motion(session, DEMO_RIG, &perturbation, &timeouts).await?;
    if moved.outcome == MotionOutcome::Refused {
        anyhow::bail!("the perturbation was refused: {}", moved.reason);
    }
    println!(
        "2. rig moved away: {:.1} deg about {:?}, {:?} mm",
        args.rotate_deg, args.axis, args.translate_mm
    );

    println!("3. relocalizing with {}", args.job.strategy);
    let report = relocalize(session, DEMO_RIG, reference.rgb, reference.intrinsics, &args.job, true).await?;
    print_summary(&report);
    let summary = args.out.join("summary.json");
    write_json(&summary, &report)?;
    println!("summary written to {}", summary.display());
    Ok(if report.converged { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
