//! `acr changes`: what changed between a reference photograph and a frame taken again from its
//! pose (docs/changes.md); and the same step at the end of `acr relocalize --changes` and
//! `acr demo --changes`, on the job's reference and last frame.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_changes::{ChangeConfig, Changes};
use acr_jobs::Outcome;
use acr_protocol::RgbImage;
use anyhow::Context;
use clap::Args;

#[derive(Args, Debug)]
pub struct ChangesArgs {
    /// The reference photograph.
    #[arg(long)]
    pub reference: PathBuf,
    /// The frame taken again from the reference's pose (e.g. a relocalized job's last frame).
    #[arg(long)]
    pub image: PathBuf,
    /// Where to write changes.png, mask.png and changes.json.
    #[arg(long, default_value = "out/changes")]
    pub out: PathBuf,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// How the detector compares (`acr changes`, `relocalize --changes`, `demo --changes`).
#[derive(Args, Debug, Clone)]
pub struct DetectorArgs {
    /// Refuse a frame whose average feature displacement against the reference is over this, px.
    #[arg(long, default_value_t = ChangeConfig::default().max_afd_px)]
    pub max_afd_px: f64,
}

impl DetectorArgs {
    fn config(&self) -> anyhow::Result<ChangeConfig> {
        anyhow::ensure!(self.max_afd_px.is_finite() && self.max_afd_px > 0.0, "--max-afd-px must be a positive number");
        Ok(ChangeConfig { max_afd_px: self.max_afd_px, ..ChangeConfig::default() })
    }
}

/// Run `acr changes`: the exit code says how it ended.
pub fn run(args: &ChangesArgs) -> anyhow::Result<ExitCode> {
    let load = |p: &Path| acr_estimator::io::load_rgb(p).with_context(|| format!("reading {}", p.display()));
    let (reference, image) = (load(&args.reference)?, load(&args.image)?);
    detect_and_write(&reference, &image, &args.out, &args.detector)?;
    Ok(ExitCode::SUCCESS)
}

/// Compares, writes the files into `out` and prints what changed.
pub fn detect_and_write(
    reference: &RgbImage,
    image: &RgbImage,
    out: &Path,
    args: &DetectorArgs,
) -> anyhow::Result<Changes> {
    let changes = acr_changes::detect(reference, image, &args.config()?).context("change detection")?;
    acr_changes::output::write(out, reference, &changes)?;
    print(&changes, out);
    Ok(changes)
}

/// The `--changes` step of a job: its last frame against its reference, files into the job's
/// report folder.
pub fn after_job(args: &DetectorArgs) -> impl Fn(&Outcome, &Path) -> anyhow::Result<()> + '_ {
    move |outcome, out| {
        let last = outcome.last.as_ref().context("change detection: the job kept no last frame")?;
        detect_and_write(&outcome.reference, last, out, args).map(|_| ())
    }
}

fn print(c: &Changes, out: &Path) {
    let largest = c
        .regions
        .first()
        .map(|r| format!("; largest {} px at ({:.0}, {:.0})", r.area_px, r.centroid[0], r.centroid[1]))
        .unwrap_or_default();
    println!(
        "changes: {} region(s), {:.3}% of the image{largest} (frame aligned from an AFD of {:.2} px, residual {:.2} px)",
        c.regions.len(),
        100.0 * c.changed_fraction,
        c.alignment.afd_px,
        c.alignment.residual_px
    );
    println!("changes: {}/changes.png, mask.png, changes.json", out.display());
}
