//! `acr estimate`: offline relative pose of RGB-D frames against a reference image, one JSON
//! object per frame on stdout; exits 1 if any frame failed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_estimator::io::{load_depth, load_rgb};
use acr_estimator::pipeline::estimate;
use acr_estimator::{GuidedConfig, Pipeline, Profile, Reference};
use acr_protocol::{Frame, Intrinsics, Method, PROTOCOL_VERSION};
use anyhow::{bail, Context};
use serde_json::json;

#[derive(clap::Args, Debug)]
pub struct EstimateArgs {
    /// Reference image (RGB only; PNG or JPEG).
    #[arg(long)]
    pub reference: PathBuf,
    /// Current colour image; repeat together with --depth for several frames.
    #[arg(long, required = true)]
    pub rgb: Vec<PathBuf>,
    /// Current 16-bit depth image registered to --rgb, one per --rgb.
    #[arg(long)]
    pub depth: Vec<PathBuf>,
    /// Current camera intrinsics `fx,fy,cx,cy` in pixels.
    #[arg(long, value_parser = acr_net::parse_list::<4>)]
    pub intrinsics: [f64; 4],
    /// Current camera distortion `k1,k2,p1,p2[,k3]`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub distortion: Vec<f64>,
    /// Reference camera intrinsics `fx,fy,cx,cy` (default: the current camera's).
    #[arg(long, value_parser = acr_net::parse_list::<4>)]
    pub reference_intrinsics: Option<[f64; 4]>,
    /// Reference camera distortion (default: the current camera's when --reference-intrinsics is absent).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub reference_distortion: Vec<f64>,
    /// Depth units per metre (5000 for TUM, 1000 for millimetres).
    #[arg(long, default_value_t = 5000.0)]
    pub depth_scale: f64,
    /// epnp, five-point or homography.
    #[arg(long, default_value = "epnp")]
    pub method: Method,
    /// Estimator settings: default (SIFT), low-texture, fast (ORB, about a tenth of the time,
    /// somewhat less accurate) or auto (default, then low-texture when it finds too little).
    #[arg(long, default_value_t = Profile::Auto)]
    pub profile: Profile,
}

fn camera(k: [f64; 4], width: u32, height: u32, distortion: &[f64]) -> Intrinsics {
    Intrinsics { fx: k[0], fy: k[1], cx: k[2], cy: k[3], width, height, distortion: distortion.to_vec() }
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}

/// Run `acr estimate`: the exit code says how it ended.
pub fn run(args: &EstimateArgs) -> anyhow::Result<ExitCode> {
    if args.method != Method::FivePoint && args.depth.len() != args.rgb.len() {
        bail!(
            "{} needs one --depth per --rgb ({} rgb, {} depth)",
            args.method.as_str(),
            args.rgb.len(),
            args.depth.len()
        );
    }
    if !args.depth.is_empty() && args.depth.len() != args.rgb.len() {
        bail!("give one --depth per --rgb or none ({} rgb, {} depth)", args.rgb.len(), args.depth.len());
    }
    // Frames here come without a prediction: every one takes the full path.
    let pipeline = Pipeline { profile: args.profile, guided: GuidedConfig::default() };
    let reference_rgb = load_rgb(&args.reference).with_context(|| format!("reference {}", args.reference.display()))?;
    let reference_k = match args.reference_intrinsics {
        Some(k) => camera(k, reference_rgb.width, reference_rgb.height, &args.reference_distortion),
        None => camera(args.intrinsics, reference_rgb.width, reference_rgb.height, &args.distortion),
    };
    let (reference, _) = Reference::register(&pipeline, &reference_k, &reference_rgb)
        .map_err(|e| anyhow::anyhow!("reference {}: {e}", args.reference.display()))?;

    let mut failed = false;
    for (i, rgb_path) in args.rgb.iter().enumerate() {
        let rgb = load_rgb(rgb_path).with_context(|| format!("rgb {}", rgb_path.display()))?;
        let depth = match args.depth.get(i) {
            Some(p) => Some(load_depth(p, args.depth_scale).with_context(|| format!("depth {}", p.display()))?),
            None => None,
        };
        let frame = Frame {
            v: PROTOCOL_VERSION,
            rig: acr_protocol::RigId::from_static("offline"),
            seq: i as u64 + 1,
            stamp_ns: 0,
            after_motion: 0,
            intrinsics: camera(args.intrinsics, rgb.width, rgb.height, &args.distortion),
            rgb,
            depth,
        };
        let line = match estimate(&pipeline, &reference, &frame, args.method, None) {
            Ok(e) => json!({
                "ok": true,
                "rgb": path_str(rgb_path),
                "profile": e.profile,
                "path": e.path,
                "failed_attempts": e.failed_attempts,
                "ref_from_cur": { "translation": e.ref_from_cur.translation, "rotation_xyzw": e.ref_from_cur.rotation_xyzw },
                "metric": e.metric,
                "inliers": e.inliers,
                "matches": e.matches,
                "afd_px": e.afd_px,
                "reprojection_rms_px": e.reprojection_rms_px,
                "timings_ms": {
                    "detect": e.timings.detect_ms,
                    "match": e.timings.match_ms,
                    "solve": e.timings.solve_ms,
                    "refine": e.timings.refine_ms,
                    "total": e.timings.total_ms,
                },
            }),
            Err(e) => {
                failed = true;
                json!({ "ok": false, "rgb": path_str(rgb_path), "error": e.code.as_str(), "message": e.message })
            }
        };
        println!("{line}");
    }
    Ok(if failed { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
