//! `acr platform`: the platform agent of one rig as its own process, behind a driver. With
//! `--driver sim` it is the simulated rig's platform (same rig arguments and seeds as `acr sim`) and
//! also tells the rig's sim camera the true hand pose on `sim/hand`.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_net::ZenohArgs;
use acr_protocol::RigId;
use acr_sim::args::RigArgs;
use acr_sim::Rig;
use clap::{Args, ValueEnum};

use super::serve_until_signal;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PlatformDriverKind {
    /// The simulated rig's platform: motions with their execution noise.
    Sim,
}

#[derive(Args, Debug)]
pub struct PlatformArgs {
    #[arg(long)]
    pub rig: RigId,
    #[arg(long, value_enum)]
    pub driver: PlatformDriverKind,
    /// Rig configuration (TOML) with the platform's `[limits]`; defaults without it.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Append every executed motion to this file, one JSON line each (an audit trail).
    #[arg(long)]
    pub motion_log: Option<PathBuf>,
    /// How the simulated rig is built (`--driver sim`); give its camera the same.
    #[command(flatten)]
    pub sim: RigArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub async fn run(args: &PlatformArgs) -> anyhow::Result<ExitCode> {
    let limits = acr_ops::rig_config::limits(args.rig_config.as_deref())?;
    let PlatformDriverKind::Sim = args.driver;
    let rig = Rig::new(args.sim.config(0)?).map_err(|e| anyhow::anyhow!("rig {}: {e}", args.rig))?;
    let session = args.zenoh.open().await?;
    serve_until_signal(
        session.clone(),
        acr_sim::agent::serve_platform(&session, &args.rig, rig, limits, args.motion_log.as_deref()),
    )
    .await
}
