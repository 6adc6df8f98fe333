//! `acr capture`: save the rig camera's current view as the reference image (PNG) with its
//! intrinsics beside it (`REF.json`), which `acr relocalize` reads back.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_jobs::{capture_frame, write_reference, Timeouts};
use acr_net::ZenohArgs;
use acr_protocol::RigId;
use clap::Args;

#[derive(Args, Debug)]
pub struct CaptureArgs {
    #[arg(long)]
    pub rig: RigId,
    /// Where to write the reference image (PNG); its intrinsics go to the same path with `.json`.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr capture`: the exit code says how it ended.
pub async fn run(args: &CaptureArgs) -> anyhow::Result<ExitCode> {
    let session = args.zenoh.open().await?;
    let frame = capture_frame(&session, &args.rig, false, &Timeouts::default()).await;
    session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    let frame = frame?;
    write_reference(&args.out, &frame.rgb, &frame.intrinsics)?;
    println!(
        "captured frame {} of rig {} ({}x{}) to {}",
        frame.seq,
        args.rig,
        frame.rgb.width,
        frame.rgb.height,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
