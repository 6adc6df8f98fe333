//! `acr camera`: the camera agent of one rig as its own process, behind a driver. `--driver sim`
//! renders the simulated rig from the true hand pose its `acr platform --driver sim` gives, and
//! serves `sim/truth`; `--driver replay` serves a recording's frames of the rig, one per capture
//! (an acr recording or a ROS 2 bag); `--driver ros2` serves a ROS 2 RGB-D camera's topics.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use acr_camera::replay::Replayed;
use acr_camera::{Camera, NoPlatform, PlatformStateAcks};
use acr_net::{SharedMemory, ZenohArgs};
use acr_protocol::keys::AgentRole;
use acr_protocol::{AgentId, RigId};
use acr_ros2::Ros2Config;
use acr_sim::args::RigArgs;
use acr_sim::Rig;
use clap::{Args, ValueEnum};

use super::serve_until_signal;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CameraDriverKind {
    /// Render the simulated rig where its sim platform says the hand is.
    Sim,
    /// Serve the rig's frames from a recording (`--recording`).
    Replay,
    /// A ROS 2 RGB-D camera: colour, registered depth and camera_info topics (docs/ros2.md).
    Ros2,
}

#[derive(Args, Debug)]
pub struct CameraArgs {
    #[arg(long)]
    pub rig: RigId,
    #[arg(long, value_enum)]
    pub driver: CameraDriverKind,
    /// The recording to serve (`--driver replay`): an acr MCAP recording (e.g. from `acr demo
    /// --record`) or a ROS 2 bag, its folder or its file (MCAP, as `ros2 bag record -s mcap`
    /// writes; the colour, depth and camera_info topics as for `--driver ros2`; a SQLite bag is
    /// refused with how to convert it).
    #[arg(long, required_if_eq("driver", "replay"))]
    pub recording: Option<PathBuf>,
    /// Serve without a platform: no motion is ever acknowledged, so frames are stamped after
    /// motion 0 and a capture after any later motion is refused.
    #[arg(long)]
    pub no_platform: bool,
    /// Rig configuration (TOML); its `[ros2]` section for `--driver ros2`.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// How the simulated rig is built (`--driver sim`); give its platform the same.
    #[command(flatten)]
    pub sim: RigArgs,
    #[command(flatten)]
    pub ros2: Ros2Config,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr camera`: the exit code says how it ended.
pub async fn run(args: &CameraArgs) -> anyhow::Result<ExitCode> {
    match args.driver {
        CameraDriverKind::Sim => {
            if args.no_platform {
                anyhow::bail!(
                    "--no-platform is for --driver replay and ros2: a sim camera renders where its sim platform says"
                );
            }
            let rig = Rig::new(args.sim.config(0)?).map_err(|e| anyhow::anyhow!("rig {}: {e}", args.rig))?;
            let session = args.zenoh.open().await?;
            serve_until_signal(session.clone(), acr_sim::agent::serve_camera(&session, &args.rig, rig)).await
        }
        CameraDriverKind::Replay => {
            let path = args.recording.as_ref().ok_or_else(|| anyhow::anyhow!("--driver replay needs --recording"))?;
            let path = &recording_file(path)?;
            let ros2 = args.ros2.over(&acr_ops::rig_config::load(args.rig_config.as_deref())?.ros2);
            let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
            if bytes.starts_with(SQLITE_MAGIC) {
                anyhow::bail!("{} is a SQLite bag: {CONVERT_DB3}", path.display());
            }
            let frames = if acr_ros2::drivers::bag::is_ros2(&bytes)? {
                acr_ros2::drivers::bag::frames_of(&bytes, &args.rig, &ros2)
                    .map_err(|e| anyhow::Error::new(e).context(format!("ROS 2 bag {}", path.display())))?
            } else {
                acr_record::camera_frames(&acr_record::read(path)?, &args.rig)?
            };
            if frames.is_empty() {
                anyhow::bail!("{} holds no frames of rig {}", path.display(), args.rig);
            }
            tracing::info!(rig = %args.rig, frames = frames.len(), file = %path.display(), "replaying a recording");
            let camera = Arc::new(Mutex::new(Camera::new(&args.rig, Replayed::new(frames))));
            let session = args.zenoh.open().await?;
            let _alive = acr_net::declare_sole(&session, &[AgentRole::Camera], &AgentId::from(&args.rig)).await?;
            let serve = async {
                if args.no_platform {
                    acr_camera::serve(&session, camera, NoPlatform).await
                } else {
                    acr_camera::serve(&session, camera, PlatformStateAcks::new(session.clone(), &args.rig)).await
                }
            };
            serve_until_signal(session.clone(), serve).await
        }
        CameraDriverKind::Ros2 => {
            let ros2 = args.ros2.over(&acr_ops::rig_config::load(args.rig_config.as_deref())?.ros2);
            // Each ROS 2 publisher session's pool would stay mapped here after the node is gone.
            let session = args.zenoh.open_with(SharedMemory::Off).await?;
            let serve = async {
                if args.no_platform {
                    anyhow::Ok(acr_ros2::drivers::agent::serve_camera(&session, &args.rig, &ros2, NoPlatform).await?)
                } else {
                    let acks = PlatformStateAcks::new(session.clone(), &args.rig);
                    anyhow::Ok(acr_ros2::drivers::agent::serve_camera(&session, &args.rig, &ros2, acks).await?)
                }
            };
            serve_until_signal(session.clone(), serve).await
        }
    }
}

/// The first bytes of a SQLite file (a ROS 2 bag in the `sqlite3` storage, `.db3`).
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// What to do with a SQLite bag.
const CONVERT_DB3: &str = "SQLite (.db3) ROS 2 bags are not read; convert it to MCAP with `ros2 bag convert -i BAG \
     -o out.yaml`, out.yaml holding `output_bags: [{uri: BAG_mcap, storage_id: mcap}]` (or record with `ros2 bag \
     record -s mcap`), and give the converted bag";

/// The file `--recording` names: the file itself, or in a ROS 2 bag's folder (what `ros2 bag
/// record` writes and `ros2 bag play` takes: metadata.yaml and the storage files) its one MCAP
/// file. A folder of SQLite files is refused with how to convert it.
fn recording_file(path: &std::path::Path) -> anyhow::Result<PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| anyhow::anyhow!("reading the folder {}: {e}", path.display()))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let with =
        |ext: &str| files.iter().filter(|f| f.extension().is_some_and(|e| e == ext)).cloned().collect::<Vec<_>>();
    match (with("mcap").as_slice(), with("db3").is_empty()) {
        ([one], _) => Ok(one.clone()),
        ([], false) => anyhow::bail!("{} is a ROS 2 bag in SQLite: {CONVERT_DB3}", path.display()),
        ([], true) => anyhow::bail!(
            "{} is a folder without an MCAP file: give an acr recording, a ROS 2 bag's folder or its .mcap file",
            path.display()
        ),
        (many, _) => anyhow::bail!(
            "{} holds {} MCAP files (a split bag is not read as one): give one of them with --recording",
            path.display(),
            many.len()
        ),
    }
}
