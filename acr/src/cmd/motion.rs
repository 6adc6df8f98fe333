//! `acr move`: jog the rig's platform by one hand motion (also how the sim rig is moved away).

use std::process::ExitCode;

use acr_jobs::{send_motion, Timeouts};
use acr_net::ZenohArgs;
use acr_protocol::{MotionOutcome, RigId};
use clap::Args;

#[derive(Args, Debug)]
pub struct MoveArgs {
    #[arg(long)]
    pub rig: RigId,
    /// Rotation angle, degrees, about --axis (in the hand frame).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub rotate_deg: f64,
    /// Rotation axis "x,y,z" (normalised here).
    #[arg(long, value_parser = acr_net::parse_list::<3>, default_value = "0,0,1", allow_hyphen_values = true)]
    pub axis: [f64; 3],
    /// Translation "x,y,z" in millimetres, in the hand frame.
    #[arg(long, value_parser = acr_net::parse_list::<3>, default_value = "0,0,0", allow_hyphen_values = true)]
    pub translate_mm: [f64; 3],
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr move`: the exit code says how it ended.
pub async fn run(args: &MoveArgs) -> anyhow::Result<ExitCode> {
    let motion = acr_jobs::hand_motion(args.rotate_deg, args.axis, args.translate_mm)?;
    let session = args.zenoh.open().await?;
    let result = send_motion(&session, &args.rig, &motion, &Timeouts::default()).await;
    session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    let result = result?;
    match result.outcome {
        MotionOutcome::Refused => {
            let code = result.refusal.map_or("unknown", acr_protocol::RefusalCode::as_str);
            eprintln!("motion {} refused ({code}): {}", result.id, result.reason);
            Ok(ExitCode::FAILURE)
        }
        MotionOutcome::Unknown => {
            eprintln!("motion {}: outcome unknown (the hand may have moved): {}", result.id, result.reason);
            Ok(ExitCode::FAILURE)
        }
        MotionOutcome::Executed => {
            match result.execution_error {
                Some(e) => println!(
                    "motion {} executed on rig {} (ended {:.2} mm, {:.3} deg from its goal)",
                    result.id,
                    args.rig,
                    e.translation_m * 1e3,
                    e.rotation_rad.to_degrees()
                ),
                None => println!("motion {} executed on rig {}", result.id, args.rig),
            }
            Ok(ExitCode::SUCCESS)
        }
        MotionOutcome::AlreadyExecuted => {
            println!("motion {} had already been executed on rig {}: not moved again", result.id, args.rig);
            Ok(ExitCode::SUCCESS)
        }
    }
}
