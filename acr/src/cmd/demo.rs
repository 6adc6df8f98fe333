//! `acr demo`: the whole job in one process over an embedded Zenoh peer on loopback: a sim rig,
//! an estimator and a controller; reference capture, a perturbation, relocalization, summary;
//! with `--changes`, scene edits after the reference and what changed at the end.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_bench::lab::{EpisodePlan, Lab, Perturbation};
use acr_jobs::{HandEyeProfile, Watch};
use acr_protocol::RigId;
use acr_record::Recording;
use acr_ros2::MonitorArgs;
use acr_sim::args::RigArgs;
use anyhow::Context;
use clap::Args;

use super::changes::{self, DetectorArgs};
use super::relocalize::{conclude, progress, start_recording, AfterJob, JobArgs};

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
    /// Edit the scene after the reference (the rig's --edit; without one, a removal and a stain
    /// in the scene's view) and end with what changed: changes.png, mask.png and changes.json in
    /// --out, scored against the sim's truth.
    #[arg(long)]
    pub changes: bool,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// Also connect to this Zenoh endpoint (repeatable), e.g. the router of a ROS 2 system for
    /// --ros2 (tcp/127.0.0.1:7447); the demo is otherwise isolated on loopback.
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
}

/// Run `acr demo`: the exit code says how it ended.
pub async fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let rig = RigId::from_static(DEMO_RIG);
    let settings = match &args.job.profile_dir {
        Some(_) => args.job.settings(&rig)?,
        // A demo learns from nothing and leaves nothing behind unless told where profiles live.
        None => args.job.settings_with(HandEyeProfile::Ignore),
    };
    let recording = args.record.as_deref().map(start_recording).transpose()?;
    let watch = Watch {
        events: Some(progress()),
        recorder: recording.as_ref().map(Recording::recorder),
        ros2: args.ros2.graph()?,
    };
    let lab = Lab::start_connected(args.connect.clone()).await?;
    let reference = args.out.join("reference.png");
    let moved = |p: &Perturbation| {
        println!(
            "rig moved away: {:.1} deg about {:?}, {:?} mm; relocalizing with {}",
            p.rotate_deg, p.axis, p.translate_mm, settings.strategy
        )
    };
    let plan = EpisodePlan {
        perturbation: &args.perturbation,
        job: &settings,
        reference_out: Some(&reference),
        watch: &watch,
        moved: Some(&moved),
    };
    let mut config = args.rig.config(0)?;
    if args.changes && config.edits.is_empty() {
        config.edits = demo_edits(&config.scene)?;
    }
    if !config.edits.is_empty() {
        let edits: Vec<String> = config.edits.iter().map(ToString::to_string).collect();
        println!("scene edits after the reference: {}", edits.join(", "));
    }
    let truth = config.clone();
    let outcome = lab.episode(&rig, config, &plan).await;
    lab.close().await?;
    let step = |outcome: &acr_jobs::Outcome, out: &Path| -> anyhow::Result<()> {
        let last = outcome.last.as_ref().context("change detection: the job kept no last frame")?;
        let found = changes::detect_and_write(&outcome.reference, last, out, &args.detector)?;
        // The sim knows what changed: score the mask against it.
        let truth = acr_sim::Rig::new(truth.clone())?.truth_mask()?;
        let s = acr_changes::metrics::score(&found.mask, &truth.set);
        let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "changes against the sim's truth ({:.3}% of the image changed): precision {}, recall {}, F1 {}, false changes {:.3}% of the image",
            100.0 * s.changed_fraction_truth,
            show(s.precision),
            show(s.recall),
            show(s.f1),
            100.0 * s.false_change_fraction
        );
        Ok(())
    };
    let after = args.changes.then_some(&step as &AfterJob<'_>);
    conclude(outcome, recording, args.record.as_deref(), None, Some(&args.out), after)
}

/// What `--changes` edits when no --edit is given: a removal and a stain the reference sees.
fn demo_edits(scene: &str) -> anyhow::Result<Vec<acr_sim::SceneEdit>> {
    let edits: &[&str] = match scene {
        "desk" => &["remove:mug", "stain:wall,0.06"],
        "shelf" => &["remove:box7", "stain:bin5,0.04"],
        "wall" => &["remove:pipe", "stain:window2,0.06"],
        other => anyhow::bail!("--changes on scene {other}: give the edits with --edit (docs/changes.md)"),
    };
    Ok(edits.iter().map(|e| e.parse()).collect::<Result<_, _>>()?)
}
