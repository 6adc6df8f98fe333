//! `acr bench` (no subcommand): relocalization episodes in the sim for each strategy, with a table
//! per strategy (iterations, final AFD, true final error, camera path, compute per iteration and
//! its split by stage over every estimate) and `--json`. Suites are built in (`standard`) or TOML
//! files (docs/bench.md); `--out` adds a plot. `--estimator-profile` and `--no-guided` choose the
//! lab estimator's pipeline (`--estimator-profile default --no-guided`: the pipeline before guided
//! matching).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::lab::{EpisodePlan, Lab, Perturbation};
use crate::median;
use acr_controller::{IterationRecord, StopReason, StrategyConfig};
use acr_estimator::{GuidedConfig, Pipeline, Profile};
use acr_jobs::{write_json, HandEyeProfile, JobSettings, Watch};
use acr_protocol::RigId;
use acr_protocol::{EstimatePath, EstimatorProfile, StageTimings};
use acr_record::report::{write_bench_plot, EpisodePoint};
use acr_sim::args::RigArgs;
use acr_sim::{RigConfig, SceneSpec};

/// How long an episode waits for the lab's estimator to come up.
const ESTIMATOR_WAIT: std::time::Duration = std::time::Duration::from_secs(30);
/// Progress over the suite's episodes (drawn on a terminal only).
const PROGRESS_TEMPLATE: &str = "{bar:40} {pos}/{len} episodes [{elapsed}<{eta}] {msg}";

#[derive(Args, Debug)]
pub struct SuiteArgs {
    /// `standard` (3 scenes x 3 perturbations) or a suite TOML file.
    #[arg(long, default_value = "standard")]
    pub suite: String,
    /// Comma-separated strategies to run on every scenario.
    #[arg(long, default_value = "acr-d,acr-b,acr-h", value_delimiter = ',')]
    pub strategies: Vec<String>,
    #[arg(long, default_value_t = 30)]
    pub max_iterations: u32,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a comparison plot per strategy (bench_STRATEGY.png) into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The lab estimator's settings (`acr estimator --profile`).
    #[arg(long, default_value_t = Profile::Auto)]
    pub estimator_profile: Profile,
    /// The lab estimator ignores predictions: every frame takes the full path.
    #[arg(long)]
    pub no_guided: bool,
    /// Also run every scenario with the pipeline before guided matching (profile default,
    /// guided matching off), right after the same scenario with the pipeline asked for, and
    /// compare their compute.
    #[arg(long)]
    pub baseline: bool,
}

/// One scenario of a suite.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// A scene name (`desk`, `rgbd:PATH`, `mesh:FILE`); in a file, paths are relative to it.
    pub scene: String,
    /// The camera's pose at home, world_from_camera `[tx, ty, tz, qx, qy, qz, qw]` (metres).
    #[serde(default)]
    pub home_pose: Option<[f64; 7]>,
    pub seed: u64,
    #[serde(default)]
    pub hand_eye_deg: Option<f64>,
    #[serde(default)]
    pub hand_eye_axis: Option<[f64; 3]>,
    #[serde(default)]
    pub hand_eye_mm: Option<[f64; 3]>,
    pub rotate_deg: f64,
    pub axis: [f64; 3],
    pub translate_mm: [f64; 3],
    #[serde(default = "yes")]
    pub noise: bool,
}

fn yes() -> bool {
    true
}

impl Scenario {
    /// The sim rig of the scenario, at 640x480.
    pub fn rig_config(&self) -> anyhow::Result<RigConfig> {
        let rig = RigArgs {
            scene: self.scene.clone(),
            home_pose: self.home_pose,
            seed: self.seed,
            no_noise: !self.noise,
            hand_eye_deg: self.hand_eye_deg,
            hand_eye_axis: self.hand_eye_axis,
            hand_eye_mm: self.hand_eye_mm,
            ..RigArgs::default()
        };
        Ok(rig.config(0)?)
    }

    /// Every number finite, every axis non-zero where it is used, the home pose a pose: the
    /// error names the field.
    fn check(&self) -> anyhow::Result<()> {
        let finite = |field: &str, v: &[f64]| {
            anyhow::ensure!(v.iter().all(|x| x.is_finite()), "field {field}: {v:?} is not all finite numbers");
            Ok(())
        };
        let nonzero = |field: &str, v: &[f64; 3]| {
            anyhow::ensure!(v.iter().any(|x| *x != 0.0), "field {field}: {v:?} is not a direction");
            Ok(())
        };
        if let Some(p) = &self.home_pose {
            finite("home_pose", p)?;
            let q = (p[3] * p[3] + p[4] * p[4] + p[5] * p[5] + p[6] * p[6]).sqrt();
            anyhow::ensure!((q - 1.0).abs() < 1e-3, "field home_pose: the quaternion's norm is {q}, not 1");
        }
        finite("hand_eye_deg", self.hand_eye_deg.as_slice())?;
        if let Some(a) = &self.hand_eye_axis {
            finite("hand_eye_axis", a)?;
            nonzero("hand_eye_axis", a)?;
        }
        if let Some(t) = &self.hand_eye_mm {
            finite("hand_eye_mm", t)?;
        }
        finite("rotate_deg", &[self.rotate_deg])?;
        finite("axis", &self.axis)?;
        nonzero("axis", &self.axis)?;
        finite("translate_mm", &self.translate_mm)
    }

    /// The start: the hand motion away from the reference pose.
    pub fn perturbation(&self) -> Perturbation {
        Perturbation { rotate_deg: self.rotate_deg, axis: self.axis, translate_mm: self.translate_mm }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    scenario: Vec<Scenario>,
}

/// The standard suite: the three scenes x three start perturbations (5-15 degrees, 50-200 mm),
/// hidden X of 15 degrees and (50, 50, 50) mm, noise on.
pub fn standard_suite() -> Vec<Scenario> {
    let perturbations = [
        (5.0, [0.0, 1.0, 0.3], [30.0, -20.0, 35.0]),
        (10.0, [1.0, 2.0, 0.0], [80.0, -40.0, 60.0]),
        (15.0, [-1.0, 1.0, 1.0], [120.0, 100.0, -110.0]),
    ];
    let mut out = Vec::new();
    for (i, scene) in ["desk", "shelf", "wall"].iter().enumerate() {
        for (j, (deg, axis, mm)) in perturbations.iter().enumerate() {
            out.push(Scenario {
                scene: scene.to_string(),
                home_pose: None,
                seed: 1 + (i * 3 + j) as u64,
                hand_eye_deg: None,
                hand_eye_axis: None,
                hand_eye_mm: None,
                rotate_deg: *deg,
                axis: *axis,
                translate_mm: *mm,
                noise: true,
            });
        }
    }
    out
}

#[derive(Serialize)]
struct Episode {
    scene: String,
    seed: u64,
    strategy: String,
    /// `estimator` (the pipeline asked for) or `baseline` (with `--baseline`).
    estimator: &'static str,
    converged: bool,
    stop_reason: StopReason,
    iterations: u32,
    final_afd_px: Option<f64>,
    final_error_mm: Option<f64>,
    final_error_deg: Option<f64>,
    path_length_mm: Option<f64>,
    path_length_deg: Option<f64>,
    compute_ms_per_iteration: Option<f64>,
    /// Every estimate of the episode: the stage timings, the settings and path that produced it,
    /// and whether its request carried a prediction.
    estimates: Vec<EstimateTiming>,
}

#[derive(Clone, Serialize)]
struct EstimateTiming {
    timings: StageTimings,
    profile: Option<EstimatorProfile>,
    path: Option<EstimatePath>,
    predicted: bool,
}

impl From<&IterationRecord> for EstimateTiming {
    fn from(h: &IterationRecord) -> Self {
        EstimateTiming { timings: h.timings, profile: h.profile, path: h.path, predicted: h.predicted }
    }
}

/// One estimator pipeline of a run, with its lab.
struct Arm {
    name: &'static str,
    lab: Lab,
}

/// The scenarios of a suite file, scene paths made relative to the working folder; every
/// scenario checked before any runs, errors naming the file, the scenario (1-based) and the field.
pub fn read_suite(path: &Path) -> anyhow::Result<Vec<Scenario>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("suite {}", path.display()))?;
    let mut scenarios =
        toml::from_str::<SuiteFile>(&text).with_context(|| format!("suite {}", path.display()))?.scenario;
    anyhow::ensure!(!scenarios.is_empty(), "suite {}: no [[scenario]]", path.display());
    let dir = path.parent().unwrap_or(Path::new(""));
    for (i, sc) in scenarios.iter_mut().enumerate() {
        let at = || format!("suite {}, scenario {} (scene {:?})", path.display(), i + 1, sc.scene);
        let spec: SceneSpec = sc.scene.parse().map_err(|e| anyhow::anyhow!("{}: field scene: {e}", at()))?;
        let spec = spec.relative_to(dir);
        if let SceneSpec::Rgbd(p) | SceneSpec::Mesh(p) = &spec {
            anyhow::ensure!(p.exists(), "{}: field scene: {} does not exist", at(), p.display());
        }
        sc.check().map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        sc.scene = spec.to_string();
    }
    Ok(scenarios)
}

pub async fn run(args: &SuiteArgs) -> anyhow::Result<ExitCode> {
    let suite = match args.suite.as_str() {
        "standard" => standard_suite(),
        path => read_suite(Path::new(path))?,
    };
    let pipeline = Pipeline {
        profile: args.estimator_profile,
        guided: GuidedConfig { enabled: !args.no_guided, ..GuidedConfig::default() },
    };
    println!(
        "estimator: profile {}, guided matching {}{}",
        args.estimator_profile,
        if args.no_guided { "off (every frame the full path)" } else { "on" },
        if args.baseline { "; side by side with the baseline (profile default, guided matching off)" } else { "" }
    );
    let mut arms = vec![Arm { name: ESTIMATOR, lab: Lab::with_pipeline(pipeline).await? }];
    if args.baseline {
        arms.push(Arm { name: BASELINE, lab: Lab::with_pipeline(Pipeline::full_default()).await? });
    }
    let mut episodes = Vec::new();
    let total = suite.len() * args.strategies.len() * arms.len();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(ProgressStyle::with_template(PROGRESS_TEMPLATE)?);
    for sc in &suite {
        for strategy in &args.strategies {
            // The arms run each scenario one after the other, so they share the machine's load.
            for arm in &arms {
                bar.set_message(format!("{} seed {} {strategy} ({})", sc.scene, sc.seed, arm.name));
                let id = RigId::new(format!("bench{}", episodes.len()))?;
                episodes.push(episode(&arm.lab, arm.name, &id, sc, strategy, args).await?);
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    for arm in arms {
        arm.lab.close().await?;
    }
    let arms: Vec<&str> = if args.baseline { vec![ESTIMATOR, BASELINE] } else { vec![ESTIMATOR] };
    for strategy in &args.strategies {
        for arm in &arms {
            let of: Vec<&Episode> =
                episodes.iter().filter(|e| &e.strategy == strategy && e.estimator == *arm).collect();
            let title = if args.baseline { format!("{strategy} ({arm})") } else { strategy.clone() };
            print_table(&title, &of);
            if let (Some(dir), true) = (&args.out, *arm == ESTIMATOR) {
                let points: Vec<EpisodePoint> = of
                    .iter()
                    .map(|e| EpisodePoint {
                        iterations: e.iterations,
                        final_error_mm: e.final_error_mm,
                        converged: e.converged,
                    })
                    .collect();
                let path = dir.join(format!("bench_{strategy}.png"));
                write_bench_plot(&path, strategy, &points)?;
                println!("plot {}", path.display());
            }
        }
        if args.baseline {
            let compute = |arm: &str| {
                median(
                    episodes
                        .iter()
                        .filter(|e| &e.strategy == strategy && e.estimator == arm)
                        .flat_map(|e| e.estimates.iter().map(|t| t.timings.total_ms))
                        .collect(),
                )
            };
            let (new, old) = (compute(ESTIMATOR), compute(BASELINE));
            println!(
                "\n{strategy}: estimator compute per estimate, median: {new:.1} ms against {old:.1} ms for the baseline = {:.2}x",
                new / old
            );
        }
    }
    if let Some(path) = &args.json {
        write_json(path, &serde_json::json!({ "episodes": episodes }))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The arm names in the tables and the JSON: the pipeline asked for, and the baseline.
const ESTIMATOR: &str = "estimator";
const BASELINE: &str = "baseline";

async fn episode(
    lab: &Lab,
    arm: &'static str,
    id: &RigId,
    sc: &Scenario,
    strategy: &str,
    args: &SuiteArgs,
) -> anyhow::Result<Episode> {
    let job = JobSettings {
        strategy: strategy.to_string(),
        config: StrategyConfig { max_iterations: args.max_iterations, ..StrategyConfig::default() },
        estimator_wait: ESTIMATOR_WAIT,
        profile: HandEyeProfile::Ignore,
    };
    let p = sc.perturbation();
    let watch = Watch::default();
    let plan = EpisodePlan { perturbation: &p, job: &job, reference_out: None, watch: &watch };
    let o = lab.episode(id, sc.rig_config()?, &plan).await?;
    let r = &o.report;
    let compute: Vec<f64> = r.history.iter().map(|h| h.timings.total_ms).collect();
    Ok(Episode {
        scene: sc.scene.clone(),
        seed: sc.seed,
        strategy: strategy.to_string(),
        estimator: arm,
        converged: r.converged,
        stop_reason: r.stop_reason.clone(),
        iterations: r.iterations,
        final_afd_px: r.final_afd_px,
        final_error_mm: r.final_error_mm,
        final_error_deg: r.final_error_deg,
        path_length_mm: o.path.map(|p| p.0),
        path_length_deg: o.path.map(|p| p.1),
        compute_ms_per_iteration: (!compute.is_empty()).then(|| compute.iter().sum::<f64>() / compute.len() as f64),
        estimates: r.history.iter().map(EstimateTiming::from).collect(),
    })
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

fn print_table(strategy: &str, eps: &[&Episode]) {
    let col = |f: &dyn Fn(&Episode) -> Option<f64>| eps.iter().filter_map(|e| f(e)).collect::<Vec<f64>>();
    let iters = col(&|e| Some(e.iterations as f64));
    let afd = col(&|e| e.final_afd_px);
    let mm = col(&|e| e.final_error_mm);
    let deg = col(&|e| e.final_error_deg);
    let path_mm = col(&|e| e.path_length_mm);
    let path_deg = col(&|e| e.path_length_deg);
    let compute = col(&|e| e.compute_ms_per_iteration);
    let converged = eps.iter().filter(|e| e.converged).count();
    println!("\n{strategy}: {converged}/{} converged", eps.len());
    println!("  {:<36} {:>10} {:>10}", "", "median", "max");
    for (name, v) in [
        ("iterations", &iters),
        ("final AFD (px)", &afd),
        ("final error (mm)", &mm),
        ("final error (deg)", &deg),
        ("camera path (mm)", &path_mm),
        ("camera path (deg)", &path_deg),
        ("compute per iteration, episode mean (ms)", &compute),
    ] {
        println!("  {name:<36} {:>10.3} {:>10.3}", median(v.clone()), max(v));
    }
    let all: Vec<&EstimateTiming> = eps.iter().flat_map(|e| e.estimates.iter()).collect();
    let guided = all.iter().filter(|t| t.path == Some(EstimatePath::Guided)).count();
    let predicted = all.iter().filter(|t| t.predicted).count();
    println!(
        "  every estimate ({}: {guided} guided, {} full; {predicted} with a prediction), per stage (ms):",
        all.len(),
        all.len() - guided
    );
    for (name, f) in STAGES {
        let v: Vec<f64> = all.iter().map(|t| f(&t.timings)).collect();
        println!("    {name:<34} {:>10.3} {:>10.3}", median(v.clone()), max(&v));
    }
}

/// One stage's time out of [`StageTimings`].
type Stage = fn(&StageTimings) -> f64;

/// The stages of [`StageTimings`], as printed.
const STAGES: [(&str, Stage); 6] = [
    ("detect", |t| t.detect_ms),
    ("match", |t| t.match_ms),
    ("track (guided)", |t| t.track_ms),
    ("solve", |t| t.solve_ms),
    ("refine", |t| t.refine_ms),
    ("total", |t| t.total_ms),
];
