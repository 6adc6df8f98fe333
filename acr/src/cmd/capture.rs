//! `acr capture`: save the rig camera's current view as the reference image (PNG) with its
//! intrinsics beside it (`REF.json`), which `acr relocalize` reads back.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use acr_protocol::net::ZenohArgs;
use acr_protocol::Intrinsics;
use clap::Args;

use crate::rig_io::{capture_frame, Timeouts};

#[derive(Args, Debug)]
pub struct CaptureArgs {
    #[arg(long)]
    pub rig: String,
    /// Where to write the reference image (PNG); its intrinsics go to the same path with `.json`.
    #[arg(long)]
    pub out: PathBuf,
}

/// The intrinsics file that goes with a reference image.
pub fn intrinsics_path(image: &Path) -> PathBuf {
    image.with_extension("json")
}

pub fn write_reference(path: &Path, rgb: &acr_protocol::RgbImage, intrinsics: &Intrinsics) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    acr_sim::write_png_rgb(path, rgb)?;
    std::fs::write(intrinsics_path(path), serde_json::to_string_pretty(intrinsics)?)?;
    Ok(())
}

pub async fn run(zenoh: &ZenohArgs, args: &CaptureArgs) -> anyhow::Result<ExitCode> {
    let session = zenoh.open().await?;
    let frame = capture_frame(&session, &args.rig, false, &Timeouts::default()).await?;
    write_reference(&args.out, &frame.rgb, &frame.intrinsics)?;
    println!(
        "captured frame {} of rig {} ({}x{}) to {}",
        frame.seq,
        args.rig,
        frame.rgb.width,
        frame.rgb.height,
        args.out.display()
    );
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}
