//! `acr platform`: the platform agent of one rig as its own process, behind a driver. With
//! `--driver sim` it is the simulated rig's platform (same rig arguments and seeds as `acr sim`) and
//! also tells the rig's sim camera the true hand pose on `sim/hand`; `--driver ros2` moves a ROS 2
//! arm (goals on a topic, the hand from TF); `--driver exec -- COMMAND` talks JSON lines to a child
//! process (docs/drivers.md).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_net::{SharedMemory, ZenohArgs};
use acr_platform::exec::{ExecDriver, ExecTimeouts};
use acr_platform::PlatformOptions;
use acr_protocol::keys::AgentRole;
use acr_protocol::{AgentId, RigId};
use acr_ros2::Ros2Config;
use acr_sim::args::RigArgs;
use acr_sim::Rig;
use clap::{Args, ValueEnum};

use super::serve_until_signal;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PlatformDriverKind {
    /// The simulated rig's platform: motions with their execution noise.
    Sim,
    /// A ROS 2 arm: PoseStamped goals, the hand pose from TF (docs/ros2.md).
    Ros2,
    /// A child process speaking JSON lines: `--driver exec -- COMMAND [ARGS]` (docs/drivers.md).
    Exec,
}

#[derive(Args, Debug)]
pub struct PlatformArgs {
    #[arg(long)]
    pub rig: RigId,
    #[arg(long, value_enum)]
    pub driver: PlatformDriverKind,
    /// Rig configuration (TOML) with the platform's `[limits]` (and `[ros2]`); defaults without it.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Append every executed motion to this file, one JSON line each (an audit trail).
    #[arg(long)]
    pub motion_log: Option<PathBuf>,
    /// Keep the last motion id, the recent commands and the odometry (the workspace's home) in
    /// this file across restarts (`--driver ros2` or `exec`: real hardware; docs/safety.md).
    #[arg(long)]
    pub state_file: Option<PathBuf>,
    /// `--driver exec`: how long the child may take to answer one move, settling included, s.
    #[arg(long, default_value_t = 30.0)]
    pub exec_timeout_s: f64,
    /// `--driver exec`: send `home` to the child once it has started.
    #[arg(long)]
    pub home: bool,
    /// `--driver exec`: the child's command and arguments, after `--`.
    #[arg(last = true)]
    pub exec: Vec<String>,
    /// How the simulated rig is built (`--driver sim`); give its camera the same.
    #[command(flatten)]
    pub sim: RigArgs,
    #[command(flatten)]
    pub ros2: Ros2Config,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr platform`: the exit code says how it ended.
pub async fn run(args: &PlatformArgs) -> anyhow::Result<ExitCode> {
    let file = acr_ops::rig_config::load(args.rig_config.as_deref())?;
    let limits = acr_ops::rig_config::limits(args.rig_config.as_deref())?;
    if !matches!(args.driver, PlatformDriverKind::Exec) && !args.exec.is_empty() {
        anyhow::bail!("a command after -- is for --driver exec");
    }
    if matches!(args.driver, PlatformDriverKind::Sim) && args.state_file.is_some() {
        anyhow::bail!("--state-file is for hardware: the simulated world starts afresh with its platform");
    }
    let options = PlatformOptions { limits, state_file: args.state_file.clone(), motion_log: args.motion_log.clone() };
    match args.driver {
        PlatformDriverKind::Sim => {
            let rig = Rig::new(args.sim.config(0)?).map_err(|e| anyhow::anyhow!("rig {}: {e}", args.rig))?;
            let session = args.zenoh.open().await?;
            let serve =
                acr_sim::agent::serve_platform(&session, &args.rig, rig, options.limits, args.motion_log.as_deref());
            serve_until_signal(session.clone(), serve).await
        }
        PlatformDriverKind::Ros2 => {
            let ros2 = args.ros2.over(&file.ros2);
            // As the ROS 2 camera: nodes come and go, their pools would stay mapped here.
            let session = args.zenoh.open_with(SharedMemory::Off).await?;
            let serve =
                async { anyhow::Ok(acr_ros2::drivers::agent::serve_arm(&session, &args.rig, &ros2, &options).await?) };
            serve_until_signal(session.clone(), serve).await
        }
        PlatformDriverKind::Exec => {
            anyhow::ensure!(
                args.exec_timeout_s.is_finite() && args.exec_timeout_s > 0.0,
                "--exec-timeout-s must be above zero"
            );
            let timeouts = ExecTimeouts { motion: Duration::from_secs_f64(args.exec_timeout_s), ..Default::default() };
            let driver = ExecDriver::start(args.exec.clone(), timeouts, args.home)?;
            let platform = Arc::new(Mutex::new(options.platform(&args.rig, driver)?));
            let session = args.zenoh.open().await?;
            let _alive = acr_net::declare_sole(&session, &[AgentRole::Platform], &AgentId::from(&args.rig)).await?;
            serve_until_signal(session.clone(), acr_platform::serve(&session, platform, |_| {})).await
        }
    }
}
