//! `acr sim`: serve simulated rigs; `acr sim render`: write one rendered view to files.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_net::ZenohArgs;
use acr_protocol::{Pose, RigId};
use acr_ros2::Ros2Config;
use acr_sim::args::RigArgs;
use acr_sim::ros2_rig::Ros2RigOptions;
use acr_sim::Rig;
use clap::{Args, Subcommand};

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SimArgs {
    #[command(subcommand)]
    pub render: Option<SimCommand>,
    /// Rig ids to serve (repeatable); each gets its own platform, camera and seed.
    #[arg(long = "rig", default_value = "r1")]
    pub rigs: Vec<RigId>,
    /// Rig configuration (TOML) with the platform `[limits]` every served rig enforces, as
    /// `acr platform --rig-config` does; defaults without it.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    #[command(flatten)]
    pub rig: RigArgs,
    /// Speak ROS 2 instead of acr's keys: publish camera topics and TF, follow PoseStamped goals
    /// (a rig for `acr camera --driver ros2` and `acr platform --driver ros2`; docs/ros2.md).
    /// Serves one rig.
    #[arg(long)]
    pub ros2: bool,
    #[command(flatten)]
    pub ros2_rig: Ros2RigArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// How `acr sim --ros2` behaves.
#[derive(Args, Debug)]
pub struct Ros2RigArgs {
    /// Camera frames per second.
    #[arg(long, default_value_t = 10.0)]
    pub ros2_fps: f64,
    /// TF messages per second.
    #[arg(long, default_value_t = 50.0)]
    pub ros2_tf_hz: f64,
    /// How long the arm takes to reach a goal, ms.
    #[arg(long, default_value_t = 300)]
    pub ros2_motion_ms: u64,
    /// Goals farther than this from home are ignored (out of reach), mm.
    #[arg(long, default_value_t = 800.0)]
    pub ros2_reach_mm: f64,
    /// Topics, frames and domain, as `acr camera/platform --driver ros2` take them.
    #[command(flatten)]
    pub topics: Ros2Config,
}

#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Render one view: DIR/rgb.png, DIR/depth.png (16-bit) and DIR/camera.json.
    Render(RenderArgs),
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub rig: RigArgs,
    /// world_from_camera as "tx,ty,tz,qx,qy,qz,qw" (metres); default: the scene's viewpoint.
    #[arg(long, value_parser = acr_net::parse_list::<7>, allow_hyphen_values = true)]
    pub camera_pose: Option<[f64; 7]>,
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `acr sim`: the exit code says how it ended.
pub async fn run(args: &SimArgs) -> anyhow::Result<ExitCode> {
    if let Some(SimCommand::Render(r)) = &args.render {
        return render(r);
    }
    let limits = acr_ops::rig_config::limits(args.rig_config.as_deref())?;
    if args.ros2 {
        let [rig] = args.rigs.as_slice() else { anyhow::bail!("acr sim --ros2 serves one rig") };
        let r = &args.ros2_rig;
        let opts = Ros2RigOptions {
            ros2: r.topics.clone(),
            fps: r.ros2_fps,
            tf_hz: r.ros2_tf_hz,
            motion_time: std::time::Duration::from_millis(r.ros2_motion_ms),
            reach_m: r.ros2_reach_mm * 1e-3,
        };
        let sim = Rig::new(args.rig.config(0)?)?;
        let session = args.zenoh.open().await?;
        return super::serve_until_signal(session.clone(), acr_sim::ros2_rig::serve(&session, rig, sim, opts)).await;
    }
    let session = args.zenoh.open().await?;
    let mut rigs = tokio::task::JoinSet::new();
    for (i, rig) in args.rigs.iter().enumerate() {
        let (session, rig, cfg, limits) = (session.clone(), rig.clone(), args.rig.config(i as u64)?, limits.clone());
        rigs.spawn(async move { acr_sim::agent::serve_rig(&session, &rig, cfg, limits).await });
    }
    let serve = async {
        while let Some(done) = rigs.join_next().await {
            done??;
        }
        Ok(())
    };
    super::serve_until_signal(session.clone(), serve).await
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
    acr_protocol::png::write_rgb(args.out.join("rgb.png"), &rgb)?;
    acr_protocol::png::write_depth16(args.out.join("depth.png"), &depth)?;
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
