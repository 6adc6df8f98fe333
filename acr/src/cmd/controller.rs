//! `acr controller`: the controller as a daemon (`acr_jobs::daemon`): relocalization jobs for its
//! rigs, requested on `rig/{rig}/controller/job`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use acr_jobs::daemon::{serve, DaemonConfig};
use acr_net::ZenohArgs;
use acr_protocol::RigId;
use acr_ros2::MonitorArgs;
use clap::Args;

#[derive(Args, Debug)]
pub struct ControllerArgs {
    /// Rigs this controller drives (repeatable).
    #[arg(long = "rig", required = true)]
    pub rigs: Vec<RigId>,
    /// Where rig hand-eye profiles live (see `acr relocalize --help`).
    #[arg(long)]
    pub profile_dir: Option<PathBuf>,
    /// How long a job waits for an estimator to come up, seconds.
    #[arg(long, default_value_t = 60)]
    pub estimator_wait: u64,
    /// The journal of job ids started (each runs at most once, across restarts); default
    /// CONFIG/controller/jobs.log in acr's configuration folder (see --profile-dir).
    #[arg(long)]
    pub journal: Option<PathBuf>,
    #[command(flatten)]
    pub ros2: MonitorArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr controller`: the exit code says how it ended.
pub async fn run(args: &ControllerArgs) -> anyhow::Result<ExitCode> {
    let journal = match &args.journal {
        Some(path) => path.clone(),
        None => acr_controller::config_dir(args.profile_dir.as_deref())?.join("controller").join("jobs.log"),
    };
    let config = DaemonConfig {
        profile_dir: args.profile_dir.clone(),
        estimator_wait: Duration::from_secs(args.estimator_wait),
        journal,
        ros2: args.ros2.graph()?,
    };
    let session = args.zenoh.open().await?;
    super::serve_until_signal(session.clone(), serve(&session, &args.rigs, &config)).await
}
