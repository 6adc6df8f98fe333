//! `acr sim`: serve simulated rigs; `acr sim render`: write one rendered view to files.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_protocol::net::ZenohArgs;
use acr_protocol::Pose;
use acr_sim::{NoiseConfig, Rig, RigConfig, Scene};
use clap::{Args, Subcommand};
use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SimArgs {
    #[command(subcommand)]
    pub render: Option<SimCommand>,
    /// Rig ids to serve (repeatable); each gets its own platform, camera and seed.
    #[arg(long = "rig", default_value = "r1")]
    pub rigs: Vec<String>,
    /// Rig configuration (TOML) with the platform `[limits]` every served rig enforces, as
    /// `acr platform --rig-config` does; defaults without it.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    #[command(flatten)]
    pub rig: RigArgs,
}

#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Render one view: DIR/rgb.png, DIR/depth.png (16-bit) and DIR/camera.json.
    Render(RenderArgs),
}

/// How a simulated rig is built (`acr sim`, and `acr camera` / `acr platform --driver sim`, which
/// must be given the same to play one rig).
#[derive(Args, Debug, Clone)]
pub struct RigArgs {
    /// Built-in scene: desk, shelf or wall.
    #[arg(long, default_value = "desk")]
    pub scene: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Turn every noise model off (image, depth, dropout, motion execution).
    #[arg(long)]
    pub no_noise: bool,
    /// Hidden hand-eye rotation angle, degrees (default: the sim's 15 degrees).
    #[arg(long)]
    pub hand_eye_deg: Option<f64>,
    /// Hidden hand-eye rotation axis "x,y,z" (default: the sim's generic axis).
    #[arg(long, value_parser = super::parse_list::<3>, allow_hyphen_values = true)]
    pub hand_eye_axis: Option<[f64; 3]>,
    /// Hidden hand-eye translation "x,y,z" in millimetres (default 50,50,50).
    #[arg(long, value_parser = super::parse_list::<3>, allow_hyphen_values = true)]
    pub hand_eye_mm: Option<[f64; 3]>,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
}

impl RigArgs {
    pub fn config(&self, seed_offset: u64) -> anyhow::Result<RigConfig> {
        let mut cfg = RigConfig {
            scene: self.scene.clone(),
            seed: self.seed + seed_offset,
            width: self.width,
            height: self.height,
            ..RigConfig::default()
        };
        if self.no_noise {
            cfg.noise = NoiseConfig::none();
        }
        let default = cfg.hand_from_camera;
        let (default_axis, default_angle) =
            default.rotation.axis_angle().map(|(a, angle)| (a.into_inner(), angle)).unwrap_or((Vector3::z(), 0.0));
        let axis = self.hand_eye_axis.map(Vector3::from).unwrap_or(default_axis);
        let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| anyhow::anyhow!("hand-eye axis must not be zero"))?;
        let angle = self.hand_eye_deg.map(f64::to_radians).unwrap_or(default_angle);
        let translation = self.hand_eye_mm.map(|t| Vector3::from(t) * 1e-3).unwrap_or(default.translation.vector);
        cfg.hand_from_camera = Isometry3::from_parts(translation.into(), UnitQuaternion::from_axis_angle(&axis, angle));
        Ok(cfg)
    }

    /// The command-line flags that build this rig again (for an `acr sim` child process).
    #[cfg_attr(not(feature = "estimator"), allow(dead_code))] // used by `acr bench overhead`
    pub fn cli_args(&self) -> Vec<String> {
        let list = |v: [f64; 3]| format!("{},{},{}", v[0], v[1], v[2]);
        let mut out = vec![
            "--scene".into(),
            self.scene.clone(),
            "--seed".into(),
            self.seed.to_string(),
            "--width".into(),
            self.width.to_string(),
            "--height".into(),
            self.height.to_string(),
        ];
        if self.no_noise {
            out.push("--no-noise".into());
        }
        if let Some(deg) = self.hand_eye_deg {
            out.extend(["--hand-eye-deg".into(), deg.to_string()]);
        }
        if let Some(axis) = self.hand_eye_axis {
            out.extend(["--hand-eye-axis".into(), list(axis)]);
        }
        if let Some(mm) = self.hand_eye_mm {
            out.extend(["--hand-eye-mm".into(), list(mm)]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        rig: RigArgs,
    }

    #[test]
    fn cli_args_build_the_same_rig() {
        let args = [
            "x",
            "--scene",
            "wall",
            "--seed",
            "9",
            "--no-noise",
            "--hand-eye-deg",
            "20",
            "--hand-eye-axis",
            "1,-2,0.5",
            "--hand-eye-mm",
            "-10,0,30",
        ];
        let rig = Wrapper::parse_from(args).rig;
        let again = Wrapper::parse_from(std::iter::once("x".to_string()).chain(rig.cli_args())).rig;
        assert_eq!(rig.config(0).unwrap(), again.config(0).unwrap());
    }
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub rig: RigArgs,
    /// world_from_camera as "tx,ty,tz,qx,qy,qz,qw" (metres); default: the scene's viewpoint.
    #[arg(long, value_parser = super::parse_list::<7>, allow_hyphen_values = true)]
    pub camera_pose: Option<[f64; 7]>,
    #[arg(long)]
    pub out: PathBuf,
}

pub async fn run(zenoh: &ZenohArgs, args: &SimArgs) -> anyhow::Result<ExitCode> {
    if let Some(SimCommand::Render(r)) = &args.render {
        return render(r);
    }
    if !Scene::NAMES.contains(&args.rig.scene.as_str()) {
        anyhow::bail!("unknown scene {:?}; built-in scenes are {:?}", args.rig.scene, Scene::NAMES);
    }
    let limits = crate::rig_config::limits(args.rig_config.as_deref())?;
    let session = zenoh.open().await?;
    let mut rigs = tokio::task::JoinSet::new();
    for (i, rig) in args.rigs.iter().enumerate() {
        let (session, rig, cfg, limits) = (session.clone(), rig.clone(), args.rig.config(i as u64)?, limits.clone());
        rigs.spawn(async move { acr_sim::agent::serve_rig(&session, &rig, cfg, limits).await });
    }
    tokio::select! {
        _ = super::shutdown_signal() => {}
        Some(done) = rigs.join_next() => done??,
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}

fn render(args: &RenderArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = args.rig.config(0)?;
    // The view is placed exactly: no motion execution error on the way there.
    cfg.noise.motion = None;
    let mut rig = Rig::new(cfg)?;
    if let Some([tx, ty, tz, qx, qy, qz, qw]) = args.camera_pose {
        let pose = Pose { translation: [tx, ty, tz], rotation_xyzw: [qx, qy, qz, qw] };
        pose.validate()?;
        let world_from_camera = pose.to_isometry();
        // world_from_camera = world_from_home * home_from_hand * X: solve for the hand.
        let hand = rig.world_from_home().inverse() * world_from_camera * rig.hand_from_camera().inverse();
        rig.execute(&hand);
    }
    let (rgb, depth) = rig.capture(true);
    let depth = depth.ok_or_else(|| anyhow::anyhow!("the sim rendered no depth"))?;
    std::fs::create_dir_all(&args.out)?;
    acr_sim::write_png_rgb(args.out.join("rgb.png"), &rgb)?;
    acr_sim::write_png_depth16(args.out.join("depth.png"), &depth)?;
    let k = rig.intrinsics();
    let pose = Pose::from_isometry(&rig.world_from_camera());
    let camera = serde_json::json!({
        "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height,
        "distortion": k.distortion, "depth_scale": depth.scale,
        "world_from_camera": { "translation": pose.translation, "rotation_xyzw": pose.rotation_xyzw },
    });
    std::fs::write(args.out.join("camera.json"), serde_json::to_string_pretty(&camera)?)?;
    println!("wrote {}/{{rgb.png,depth.png,camera.json}}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
