//! The subcommands. Each module holds one subcommand's `Args` and its `run`: parse, call the
//! library that does the work, print.

#[cfg(feature = "estimator")]
mod bench;
mod camera;
mod capture;
#[cfg(feature = "estimator")]
pub mod changes;
mod controller;
#[cfg(feature = "estimator")]
mod demo;
#[cfg(feature = "estimator")]
mod estimate;
#[cfg(feature = "estimator")]
mod estimator;
mod motion;
mod ops;
mod platform;
mod record;
mod relocalize;
mod replay;
mod sim;
mod status;

use std::future::Future;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `acr --version`: the version and which build this is.
#[cfg(feature = "estimator")]
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (full build: with the estimator, OpenCV)");
#[cfg(not(feature = "estimator"))]
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (edge build: no estimator, no OpenCV)");

/// The subcommands only the full build has (they need OpenCV).
pub const FULL_BUILD_ONLY: [&str; 5] = ["estimator", "estimate", "bench", "demo", "changes"];

/// Why `subcommand` is not in this build, if it is one the full build has.
pub fn absent_here(subcommand: &str) -> Option<String> {
    (cfg!(not(feature = "estimator")) && FULL_BUILD_ONLY.contains(&subcommand)).then(|| {
        format!(
            "this build has no `{subcommand}`: it is the edge build, without OpenCV (docs/deploy.md); \
             the full build has it (`cargo build -p acr`, or run it on the workstation)"
        )
    })
}

/// Active camera relocalization: move an RGB-D camera on a 6-DoF platform back to the pose of
/// one reference image, without hand-eye calibration (ACR-D).
#[derive(Parser, Debug)]
#[command(name = "acr", version = VERSION, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulated rigs (camera + platform with a hidden hand-eye transform), or `sim render`.
    Sim(Box<sim::SimArgs>),
    /// The camera agent of one rig, alone: `--driver sim` (with `acr platform --driver sim`),
    /// `--driver replay` (a recording's or a ROS 2 bag's frames) or `--driver ros2` (ROS 2 topics).
    Camera(Box<camera::CameraArgs>),
    /// The platform agent of one rig, alone, enforcing the limits of `--rig-config`: `--driver
    /// sim`, `--driver ros2` (a ROS 2 arm) or `--driver exec` (a child process, docs/drivers.md).
    Platform(Box<platform::PlatformArgs>),
    /// The estimator agent: reference registration and relative-pose estimates for every rig.
    #[cfg(feature = "estimator")]
    Estimator(estimator::EstimatorArgs),
    /// Estimate relative poses offline from image files, one JSON object per frame.
    #[cfg(feature = "estimator")]
    Estimate(estimate::EstimateArgs),
    /// The controller as a daemon: relocalization jobs for its rigs, requested over Zenoh.
    Controller(controller::ControllerArgs),
    /// Take a reference image (RGB) where the rig's camera is now.
    Capture(capture::CaptureArgs),
    /// Jog the rig's platform by a hand motion.
    Move(motion::MoveArgs),
    /// Move the rig back to the pose of a reference image.
    Relocalize(relocalize::RelocalizeArgs),
    /// Benchmarks: the strategy suite in the sim (default), `overhead` of the transport, many `rigs`.
    #[cfg(feature = "estimator")]
    Bench(bench::BenchArgs),
    /// The whole job in one process: a sim rig, an estimator and a controller on loopback.
    #[cfg(feature = "estimator")]
    Demo(demo::DemoArgs),
    /// What changed between a reference photograph and a frame taken again from its pose.
    #[cfg(feature = "estimator")]
    Changes(changes::ChangesArgs),
    /// Record what rigs publish to an MCAP file (protocol messages and Foxglove views).
    Record(record::RecordArgs),
    /// Publish a recording's protocol messages again on their keys, with the recorded timing.
    Replay(replay::ReplayArgs),
    /// Deployment tools: `ops secure` writes a TLS deployment with per-agent access control.
    Ops(ops::OpsArgs),
    /// The agents alive on the network: rigs, their controllers and jobs, estimators and their load.
    Status(status::StatusArgs),
}

impl Command {
    /// A long-running agent (as opposed to a tool that prints a result and exits).
    pub fn is_agent(&self) -> bool {
        match self {
            Command::Sim(args) => args.render.is_none(),
            Command::Camera(_) | Command::Platform(_) => true,
            #[cfg(feature = "estimator")]
            Command::Estimator(_) => true,
            Command::Controller(_) => true,
            _ => false,
        }
    }
}

/// Run the subcommand `cli` asks for on a multi-threaded tokio runtime.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    runtime.block_on(async move {
        match cli.command {
            Command::Sim(args) => sim::run(&args).await,
            Command::Camera(args) => camera::run(&args).await,
            Command::Platform(args) => platform::run(&args).await,
            #[cfg(feature = "estimator")]
            Command::Estimator(args) => estimator::run(&args).await,
            // Offline and CPU-bound: no session.
            #[cfg(feature = "estimator")]
            Command::Estimate(args) => estimate::run(&args),
            Command::Capture(args) => capture::run(&args).await,
            Command::Controller(args) => controller::run(&args).await,
            Command::Move(args) => motion::run(&args).await,
            Command::Relocalize(args) => relocalize::run(&args).await,
            #[cfg(feature = "estimator")]
            Command::Demo(args) => demo::run(&args).await,
            #[cfg(feature = "estimator")]
            Command::Bench(args) => bench::run(&args).await,
            #[cfg(feature = "estimator")]
            Command::Changes(args) => changes::run(&args),
            Command::Record(args) => record::run(&args).await,
            Command::Replay(args) => replay::run(&args).await,
            Command::Ops(args) => ops::run(&args),
            Command::Status(args) => status::run(&args).await,
        }
    })
}

/// An agent's life: `serve` on `session` until it ends or Ctrl-C / SIGTERM, then close the session.
async fn serve_until_signal(
    session: zenoh::Session,
    serve: impl Future<Output = anyhow::Result<()>>,
) -> anyhow::Result<ExitCode> {
    let served = tokio::select! {
        _ = acr_net::shutdown_signal() => Ok(()),
        done = serve => done,
    };
    session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    served.map(|()| ExitCode::SUCCESS)
}

#[cfg(all(test, feature = "estimator"))]
mod tests {
    use clap::CommandFactory;

    /// `acr camera` and `acr platform` say every driver they have in their one-line summary
    /// (`acr --help`), so that nobody has to guess that ROS 2 or exec exists.
    #[test]
    fn the_agents_summaries_name_every_driver() {
        use clap::ValueEnum;
        let cli = super::Cli::command();
        let about = |name: &str| cli.find_subcommand(name).and_then(|c| c.get_about()).map(|a| a.to_string());
        let camera = about("camera").expect("acr camera's summary");
        for kind in super::camera::CameraDriverKind::value_variants() {
            let name = kind.to_possible_value().expect("a name").get_name().to_string();
            assert!(camera.contains(&format!("--driver {name}")), "acr camera's summary omits {name}: {camera}");
        }
        let platform = about("platform").expect("acr platform's summary");
        for kind in super::platform::PlatformDriverKind::value_variants() {
            let name = kind.to_possible_value().expect("a name").get_name().to_string();
            assert!(platform.contains(&format!("--driver {name}")), "acr platform's summary omits {name}: {platform}");
        }
    }

    /// The names the edge build explains are real subcommands of the full build.
    #[test]
    fn the_full_build_only_list_names_real_subcommands() {
        let cli = super::Cli::command();
        for name in super::FULL_BUILD_ONLY {
            assert!(cli.find_subcommand(name).is_some(), "{name} is not a subcommand");
            assert_eq!(super::absent_here(name), None, "the full build has {name}");
        }
    }
}
