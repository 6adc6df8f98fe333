//! `acr move`: jog the rig's platform by one hand motion (also how the sim rig is moved away).

use std::process::ExitCode;

use acr_protocol::net::ZenohArgs;
use acr_protocol::MotionOutcome;
use clap::Args;
use nalgebra::{Isometry3, Vector3};

use crate::rig_io::{send_motion, Timeouts};

#[derive(Args, Debug)]
pub struct MoveArgs {
    #[arg(long)]
    pub rig: String,
    /// Rotation angle, degrees, about --axis (in the hand frame).
    #[arg(long, default_value_t = 0.0)]
    pub rotate_deg: f64,
    /// Rotation axis "x,y,z" (normalised here).
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "0,0,1", allow_hyphen_values = true)]
    pub axis: [f64; 3],
    /// Translation "x,y,z" in millimetres, in the hand frame.
    #[arg(long, value_parser = super::parse_list::<3>, default_value = "0,0,0", allow_hyphen_values = true)]
    pub translate_mm: [f64; 3],
}

impl MoveArgs {
    pub fn hand_motion(&self) -> anyhow::Result<Isometry3<f64>> {
        hand_motion(self.rotate_deg, self.axis, self.translate_mm)
    }
}

/// The hand motion `before_from_after` for a rotation (degrees about an axis) and a translation (mm).
pub fn hand_motion(rotate_deg: f64, axis: [f64; 3], translate_mm: [f64; 3]) -> anyhow::Result<Isometry3<f64>> {
    let axis = Vector3::from(axis);
    let norm = axis.norm();
    if !(norm.is_finite() && norm > 0.0) {
        anyhow::bail!("rotation axis must be a non-zero vector");
    }
    Ok(Isometry3::new(Vector3::from(translate_mm) * 1e-3, axis / norm * rotate_deg.to_radians()))
}

pub async fn run(zenoh: &ZenohArgs, args: &MoveArgs) -> anyhow::Result<ExitCode> {
    let session = zenoh.open().await?;
    let result = send_motion(&session, &args.rig, &args.hand_motion()?, &Timeouts::default()).await?;
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    match result.outcome {
        MotionOutcome::Refused => {
            let code = result.refusal.map_or("unknown", acr_protocol::RefusalCode::as_str);
            eprintln!("motion {} refused ({code}): {}", result.id, result.reason);
            Ok(ExitCode::FAILURE)
        }
        outcome => {
            println!("motion {} {:?} on rig {}", result.id, outcome, args.rig);
            Ok(ExitCode::SUCCESS)
        }
    }
}
