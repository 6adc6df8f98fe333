//! `acr bench changes`: change detection after a real relocalization. Each case edits a sim
//! scene after the reference (and relights it, or not), moves the rig away, relocalizes it with a
//! strategy (acr-dx by default) and compares the final frame with the reference; beside it, on
//! the same images, the two baselines of [`acr_changes::baseline`]: `homography` (the moved-away
//! first frame put onto the reference, no relocalization) and `absdiff` (the relocalized frame,
//! plain difference and a fixed threshold). Scores are against the sim's truth mask at the
//! reference view ([`acr_sim::truth`]). docs/bench.md has the suite and the figures.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_changes::metrics::{self, PixelScores};
use acr_changes::{baseline, ChangeConfig};
use acr_controller::StrategyConfig;
use acr_jobs::{write_json, HandEyeProfile, JobSettings, Watch};
use acr_protocol::RigId;
use acr_sim::args::RigArgs;
use acr_sim::{Rig, RigConfig, SceneEdit};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::lab::{EpisodePlan, Lab, Perturbation};
use crate::median;

const ESTIMATOR_WAIT: std::time::Duration = std::time::Duration::from_secs(30);
/// An edit this large (fraction of the image) must be found: half its pixels flagged.
pub const LARGE_EDIT: f64 = 0.005;

#[derive(Args, Debug)]
pub struct ChangesArgs {
    /// `standard` (desk, shelf, wall x no edit and five edits x light changed or not) or a
    /// suite TOML file of `[[case]]`s.
    #[arg(long, default_value = "standard")]
    pub suite: String,
    /// The strategy that relocalizes before the comparison.
    #[arg(long, default_value = "acr-dx")]
    pub strategy: String,
    #[arg(long, default_value_t = 30)]
    pub max_iterations: u32,
    /// Sub-samples per pixel and axis of the sim's renders, for cases that do not say (the sim's
    /// default is 2, where an edge's rendered position moves in steps of 0.5 px: nearly as much
    /// as the suite's 3 mm moves of the wall's pipe).
    #[arg(long, default_value_t = 4)]
    pub supersampling: u32,
    /// Write `{"cases": [...]}`: one object per case and method.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write each case's changes.png, mask.png and changes.json (acr's) into DIR/NN-scene-edit/,
    /// beside the images compared (reference.png, frame.png: the relocalized last frame,
    /// moved-away.png: the first frame after the move) and the sim's truth.png.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One case of a change suite.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChangeCase {
    /// A built-in scene: `desk`, `shelf` or `wall` (edits name their objects).
    pub scene: String,
    pub seed: u64,
    /// A scene edit (`remove:box2`, ...; docs/changes.md); none: nothing changes.
    #[serde(default)]
    pub edit: Option<String>,
    /// The sim's illumination change on every frame after the reference.
    #[serde(default)]
    pub illumination: bool,
    #[serde(default = "default_rotate")]
    pub rotate_deg: f64,
    #[serde(default = "default_axis")]
    pub axis: [f64; 3],
    #[serde(default = "default_translate")]
    pub translate_mm: [f64; 3],
    /// Sub-samples per pixel and axis of the sim's renderer; default: `--supersampling`.
    #[serde(default)]
    pub supersampling: Option<u32>,
}

fn default_rotate() -> f64 {
    10.0
}
fn default_axis() -> [f64; 3] {
    [1.0, 2.0, 0.0]
}
fn default_translate() -> [f64; 3] {
    [80.0, -40.0, 60.0]
}

impl ChangeCase {
    /// The case's rig, rendered with `supersampling` unless the case says otherwise.
    fn rig_config(&self, supersampling: u32) -> anyhow::Result<RigConfig> {
        let edits: Vec<SceneEdit> = self.edit.iter().map(|e| e.parse()).collect::<Result<_, _>>()?;
        let rig = RigArgs {
            scene: self.scene.clone(),
            seed: self.seed,
            edits,
            illumination: self.illumination,
            supersampling: self.supersampling.unwrap_or(supersampling),
            ..RigArgs::default()
        };
        Ok(rig.config(0)?)
    }
}

/// The edits of the standard suite, per scene: a removal, a move of a few millimetres, an added
/// box, a stain and a crack-like mark.
const STANDARD_EDITS: [(&str, [&str; 5]); 3] = [
    ("desk", ["remove:box2", "move:mug,0.003,0,0", "add:desk,0.03", "stain:wall,0.06", "crack:wall,0.12"]),
    ("shelf", ["remove:box7", "move:can1,0.003,0,0", "add:bin5,0.03", "stain:bin5,0.04", "crack:bin8,0.08"]),
    ("wall", ["remove:pipe", "move:pipe,0.003,0,0", "add:bricks,0.03", "stain:window2,0.06", "crack:wall,0.15"]),
];

/// The standard change suite: per scene, no edit and each of its five edits, with the light
/// unchanged and changed: 36 relocalizations.
pub fn standard_suite() -> Vec<ChangeCase> {
    let mut out = Vec::new();
    for (i, (scene, edits)) in STANDARD_EDITS.iter().enumerate() {
        for illumination in [false, true] {
            for edit in std::iter::once(None).chain(edits.iter().map(|e| Some(e.to_string()))) {
                out.push(ChangeCase {
                    scene: scene.to_string(),
                    seed: 20 + i as u64,
                    edit,
                    illumination,
                    rotate_deg: default_rotate(),
                    axis: default_axis(),
                    translate_mm: default_translate(),
                    supersampling: None,
                });
            }
        }
    }
    out
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    case: Vec<ChangeCase>,
}

/// The cases of a suite file, each checked (scene, edit, numbers) before any runs.
pub fn read_suite(path: &Path) -> anyhow::Result<Vec<ChangeCase>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("suite {}", path.display()))?;
    let cases = toml::from_str::<SuiteFile>(&text).with_context(|| format!("suite {}", path.display()))?.case;
    anyhow::ensure!(!cases.is_empty(), "suite {}: no [[case]]", path.display());
    for (i, c) in cases.iter().enumerate() {
        let at = || format!("suite {}, case {} (scene {:?})", path.display(), i + 1, c.scene);
        anyhow::ensure!(
            acr_sim::Scene::NAMES.contains(&c.scene.as_str()),
            "{}: field scene: a built-in scene is needed",
            at()
        );
        let numbers = [c.rotate_deg].into_iter().chain(c.axis).chain(c.translate_mm);
        anyhow::ensure!(
            numbers.into_iter().all(f64::is_finite),
            "{}: the perturbation is not all finite numbers",
            at()
        );
        anyhow::ensure!(c.axis.iter().any(|v| *v != 0.0), "{}: field axis: not a direction", at());
        // Builds the rig: an edit naming an object the scene lacks fails here, not mid-run.
        Rig::new(c.rig_config(RigArgs::default().supersampling).map_err(|e| anyhow::anyhow!("{}: {e:#}", at()))?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
    }
    Ok(cases)
}

/// One method's result on one case, as `--json` writes it.
#[derive(Serialize)]
struct CaseResult {
    scene: String,
    seed: u64,
    edit: Option<String>,
    illumination: bool,
    /// Sub-samples per pixel and axis the sim rendered the case with.
    supersampling: u32,
    method: &'static str,
    #[serde(flatten)]
    scores: Option<PixelScores>,
    /// Why the method gave no mask (a refused comparison), if it did not.
    error: Option<String>,
    /// The relocalization the case ran first.
    converged: bool,
    iterations: u32,
    final_error_mm: Option<f64>,
}

const METHODS: [&str; 3] = ["acr", "homography", "absdiff"];

pub async fn run(args: &ChangesArgs) -> anyhow::Result<ExitCode> {
    let suite = match args.suite.as_str() {
        "standard" => standard_suite(),
        path => read_suite(Path::new(path))?,
    };
    let lab = Lab::start().await?;
    let job = JobSettings {
        strategy: args.strategy.clone(),
        config: StrategyConfig { max_iterations: args.max_iterations, ..StrategyConfig::default() },
        estimator_wait: ESTIMATOR_WAIT,
        profile: HandEyeProfile::Ignore,
    };
    let bar = ProgressBar::new(suite.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} cases [{elapsed}<{eta}] {msg}")?);
    let config = ChangeConfig::default();
    let mut results = Vec::new();
    for (i, case) in suite.iter().enumerate() {
        let edit = case.edit.as_deref().unwrap_or("no edit");
        bar.set_message(format!("{} {edit}{}", case.scene, if case.illumination { ", new light" } else { "" }));
        let rig_config = case.rig_config(args.supersampling)?;
        let supersampling = rig_config.supersampling;
        let truth = Rig::new(rig_config.clone())?.truth_mask()?;
        let perturbation =
            Perturbation { rotate_deg: case.rotate_deg, axis: case.axis, translate_mm: case.translate_mm };
        let watch = Watch::default();
        let plan = EpisodePlan { perturbation: &perturbation, job: &job, reference_out: None, watch: &watch };
        let outcome = lab.episode(&RigId::new(format!("changes{i}"))?, rig_config, &plan).await?;
        let (reference, last, initial) = (&outcome.reference, outcome.last.as_ref(), outcome.initial.as_ref());
        let missing = || acr_changes::ChangeError::BadImage { which: "frame", detail: "the job kept no frame".into() };
        let acr = last.ok_or_else(missing).and_then(|f| acr_changes::detect(reference, f, &config));
        if let Some(dir) = &args.out {
            let name = format!(
                "{i:02}-{}-{}{}",
                case.scene,
                edit.replace([':', ','], "_"),
                if case.illumination { "-light" } else { "" }
            );
            let dir = dir.join(name);
            std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
            if let Ok(changes) = &acr {
                acr_changes::output::write(&dir, reference, changes)?;
            }
            write_images(&dir, reference, last, initial, &truth)?;
        }
        let masks = [
            acr.map(|c| c.mask),
            initial.ok_or_else(missing).and_then(|f| baseline::homography(reference, f, &config)).map(|c| c.mask),
            last.ok_or_else(missing).and_then(|f| baseline::absdiff(reference, f)),
        ];
        for (method, mask) in METHODS.into_iter().zip(masks) {
            let (scores, error) = match mask {
                Ok(m) => (Some(metrics::score(&m, &truth.set)), None),
                Err(e) => (None, Some(e.to_string())),
            };
            results.push(CaseResult {
                scene: case.scene.clone(),
                seed: case.seed,
                edit: case.edit.clone(),
                illumination: case.illumination,
                supersampling,
                method,
                scores,
                error,
                converged: outcome.report.converged,
                iterations: outcome.report.iterations,
                final_error_mm: outcome.report.final_error_mm,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    lab.close().await?;
    print_table(&results);
    if let Some(path) = &args.json {
        write_json(path, &serde_json::json!({ "cases": results }))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The images a case compared and its truth mask (white where changed), as PNG.
fn write_images(
    dir: &Path,
    reference: &acr_protocol::RgbImage,
    last: Option<&acr_protocol::RgbImage>,
    initial: Option<&acr_protocol::RgbImage>,
    truth: &acr_sim::truth::Mask,
) -> anyhow::Result<()> {
    let frames = [("reference.png", Some(reference)), ("frame.png", last), ("moved-away.png", initial)];
    for (name, image) in frames {
        if let Some(image) = image {
            acr_sim::write_png_rgb(dir.join(name), image)?;
        }
    }
    let grey: Vec<u8> = truth.set.iter().flat_map(|&t| [if t { 255 } else { 0 }; 3]).collect();
    let truth = acr_protocol::RgbImage { width: truth.width, height: truth.height, data: grey };
    acr_sim::write_png_rgb(dir.join("truth.png"), &truth)?;
    Ok(())
}

fn three(v: Option<f64>) -> String {
    v.map(|v| format!("{:.3}", v)).unwrap_or_else(|| "-".into())
}

fn print_table(results: &[CaseResult]) {
    println!(
        "{:<6} {:<22} {:<5} {:>5} {:>8} | {:>6} {:>6} {:>8} | {:>6} {:>8} | {:>6} {:>8}",
        "scene",
        "edit",
        "light",
        "iters",
        "truth%",
        "acr F1",
        "recall",
        "false%",
        "homog",
        "false%",
        "absdif",
        "false%"
    );
    for case in results.chunks(METHODS.len()) {
        let [acr, homography, absdiff] = case else { continue };
        let f = |r: &CaseResult| r.scores.as_ref().and_then(|s| s.f1);
        let false_pct = |r: &CaseResult| {
            r.scores
                .as_ref()
                .map(|s| format!("{:.3}", 100.0 * s.false_change_fraction))
                .unwrap_or_else(|| "refused".into())
        };
        println!(
            "{:<6} {:<22} {:<5} {:>5} {:>8.3} | {:>6} {:>6} {:>8} | {:>6} {:>8} | {:>6} {:>8}",
            acr.scene,
            acr.edit.as_deref().unwrap_or("-"),
            if acr.illumination { "new" } else { "same" },
            acr.iterations,
            100.0 * acr.scores.as_ref().or(absdiff.scores.as_ref()).map_or(0.0, |s| s.changed_fraction_truth),
            three(f(acr)),
            three(acr.scores.as_ref().and_then(|s| s.recall)),
            false_pct(acr),
            three(f(homography)),
            false_pct(homography),
            three(f(absdiff)),
            false_pct(absdiff),
        );
    }
    println!();
    let of = |method: &str, scene: Option<&str>| -> Vec<f64> {
        results
            .iter()
            .filter(|r| r.method == method && r.edit.is_some() && scene.is_none_or(|s| r.scene == s))
            // A refused comparison found nothing.
            .map(|r| r.scores.as_ref().and_then(|s| s.f1).unwrap_or(0.0))
            .collect()
    };
    for method in METHODS {
        let per_scene: Vec<String> =
            ["desk", "shelf", "wall"].iter().map(|s| format!("{s} {:.3}", median(of(method, Some(s))))).collect();
        println!("{method:<10} median F1 over edited cases {:.3} ({})", median(of(method, None)), per_scene.join(", "));
    }
    let acr: Vec<&CaseResult> = results.iter().filter(|r| r.method == "acr").collect();
    let large: Vec<&&CaseResult> =
        acr.iter().filter(|r| r.scores.as_ref().is_some_and(|s| s.changed_fraction_truth >= LARGE_EDIT)).collect();
    let found = large.iter().filter(|r| r.scores.as_ref().and_then(|s| s.recall).is_some_and(|v| v >= 0.5)).count();
    println!(
        "acr: {found}/{} edits of at least {:.1}% of the image detected (half their pixels flagged)",
        large.len(),
        100.0 * LARGE_EDIT
    );
    let unedited_lit: Vec<f64> = acr
        .iter()
        .filter(|r| r.edit.is_none() && r.illumination)
        .map(|r| r.scores.as_ref().map_or(f64::NAN, |s| s.false_change_fraction))
        .collect();
    let worst = unedited_lit.iter().copied().fold(0.0f64, f64::max);
    println!("acr: false-change area on unedited scenes with new light, worst {:.4}% of the image", 100.0 * worst);
    let refused = acr.iter().filter(|r| r.error.is_some()).count();
    if refused > 0 {
        println!("acr: {refused} comparisons refused (see --json for why)");
    }
}
