//! `acr camera`: the camera agent of one rig as its own process, behind a driver. `--driver sim`
//! renders the simulated rig from the true hand pose its `acr platform --driver sim` gives, and
//! serves `sim/truth`; `--driver replay` serves a recording's frames of the rig, one per capture.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use acr_camera::{Camera, CameraDriver, Capture, DriverError, NoPlatform, PlatformStateAcks};
use acr_protocol::net::ZenohArgs;
use acr_protocol::Frame;
use acr_sim::Rig;
use clap::{Args, ValueEnum};

use super::sim::RigArgs;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CameraDriverKind {
    /// Render the simulated rig where its sim platform says the hand is.
    Sim,
    /// Serve the rig's frames from a recording (`--recording`).
    Replay,
}

#[derive(Args, Debug)]
pub struct CameraArgs {
    #[arg(long)]
    pub rig: String,
    #[arg(long, value_enum)]
    pub driver: CameraDriverKind,
    /// The MCAP recording to serve (`--driver replay`), e.g. from `acr demo --record`.
    #[arg(long, required_if_eq("driver", "replay"))]
    pub recording: Option<PathBuf>,
    /// Serve without a platform (`--driver replay`): no motion is ever acknowledged, so frames
    /// are stamped after motion 0 and a capture after any later motion is refused.
    #[arg(long)]
    pub no_platform: bool,
    /// How the simulated rig is built (`--driver sim`); give its platform the same.
    #[command(flatten)]
    pub sim: RigArgs,
}

pub async fn run(zenoh: &ZenohArgs, args: &CameraArgs) -> anyhow::Result<ExitCode> {
    acr_protocol::keys::validate_rig_id(&args.rig)?;
    match args.driver {
        CameraDriverKind::Sim => {
            if args.no_platform {
                anyhow::bail!("--no-platform is for --driver replay: a sim camera renders where its sim platform says");
            }
            let rig = Rig::new(args.sim.config(0)?).map_err(|e| anyhow::anyhow!("rig {}: {e}", args.rig))?;
            let session = zenoh.open().await?;
            tokio::select! {
                _ = super::shutdown_signal() => {}
                done = acr_sim::agent::serve_camera(&session, &args.rig, rig) => done?,
            }
            session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        CameraDriverKind::Replay => {
            let path = args.recording.as_ref().ok_or_else(|| anyhow::anyhow!("--driver replay needs --recording"))?;
            let contents = crate::record::read(path)?;
            let frames = crate::record::camera_frames(&contents, &args.rig)?;
            if frames.is_empty() {
                anyhow::bail!("{} holds no frames of rig {}", path.display(), args.rig);
            }
            tracing::info!(rig = %args.rig, frames = frames.len(), file = %path.display(), "replaying a recording");
            let camera = Arc::new(Mutex::new(Camera::new(&args.rig, Replayed::new(frames))?));
            let session = zenoh.open().await?;
            let _alive = acr_protocol::net::declare_alive(&session, "camera", &args.rig).await?;
            let serve = async {
                if args.no_platform {
                    acr_camera::serve(&session, camera, NoPlatform).await
                } else {
                    acr_camera::serve(&session, camera, PlatformStateAcks::new(session.clone(), &args.rig)?).await
                }
            };
            tokio::select! {
                _ = super::shutdown_signal() => {}
                done = serve => done?,
            }
            session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A recording's frames, served in recorded order, each once. [`Camera`] gives them a fresh seq,
/// stamp and acknowledged motion.
struct Replayed {
    frames: VecDeque<Frame>,
    served: usize,
}

impl Replayed {
    fn new(frames: Vec<Frame>) -> Self {
        Replayed { frames: frames.into(), served: 0 }
    }
}

impl CameraDriver for Replayed {
    fn capture(&mut self, with_depth: bool) -> Result<Capture, DriverError> {
        let frame = self.frames.pop_front().ok_or_else(|| {
            DriverError(format!("recording exhausted: all {} recorded frames have been served", self.served))
        })?;
        self.served += 1;
        // A frame recorded without depth stays RGB-only, as a camera without depth would answer.
        Ok(Capture { intrinsics: frame.intrinsics, rgb: frame.rgb, depth: frame.depth.filter(|_| with_depth) })
    }
}
