//! The command-line arguments that build a simulated rig (`acr sim`, the split `acr camera` and
//! `acr platform --driver sim`, demo and benchmarks), and the flags that build it again.

use clap::Args;
use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};

use crate::{NoiseConfig, RigConfig};

/// How a simulated rig is built (`acr sim`, and `acr camera` / `acr platform --driver sim`, which
/// must be given the same to play one rig).
#[derive(Args, Debug, Clone)]
pub struct RigArgs {
    /// Built-in scene: desk, shelf or wall.
    #[arg(long, default_value = "desk")]
    pub scene: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Turn every noise model off (image, depth, dropout, motion execution).
    #[arg(long)]
    pub no_noise: bool,
    /// Hidden hand-eye rotation angle, degrees (default: the sim's 15 degrees).
    #[arg(long)]
    pub hand_eye_deg: Option<f64>,
    /// Hidden hand-eye rotation axis "x,y,z" (default: the sim's generic axis).
    #[arg(long, value_parser = acr_net::parse_list::<3>, allow_hyphen_values = true)]
    pub hand_eye_axis: Option<[f64; 3]>,
    /// Hidden hand-eye translation "x,y,z" in millimetres (default 50,50,50).
    #[arg(long, value_parser = acr_net::parse_list::<3>, allow_hyphen_values = true)]
    pub hand_eye_mm: Option<[f64; 3]>,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
}

impl RigArgs {
    pub fn config(&self, seed_offset: u64) -> anyhow::Result<RigConfig> {
        let mut cfg = RigConfig {
            scene: self.scene.clone(),
            seed: self.seed + seed_offset,
            width: self.width,
            height: self.height,
            ..RigConfig::default()
        };
        if self.no_noise {
            cfg.noise = NoiseConfig::none();
        }
        let default = cfg.hand_from_camera;
        let (default_axis, default_angle) =
            default.rotation.axis_angle().map(|(a, angle)| (a.into_inner(), angle)).unwrap_or((Vector3::z(), 0.0));
        let axis = self.hand_eye_axis.map(Vector3::from).unwrap_or(default_axis);
        let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| anyhow::anyhow!("hand-eye axis must not be zero"))?;
        let angle = self.hand_eye_deg.map(f64::to_radians).unwrap_or(default_angle);
        let translation = self.hand_eye_mm.map(|t| Vector3::from(t) * 1e-3).unwrap_or(default.translation.vector);
        cfg.hand_from_camera = Isometry3::from_parts(translation.into(), UnitQuaternion::from_axis_angle(&axis, angle));
        Ok(cfg)
    }

    /// The command-line flags that build this rig again (for an `acr sim` child process).
    pub fn cli_args(&self) -> Vec<String> {
        let list = |v: [f64; 3]| format!("{},{},{}", v[0], v[1], v[2]);
        let mut out = vec![
            "--scene".into(),
            self.scene.clone(),
            "--seed".into(),
            self.seed.to_string(),
            "--width".into(),
            self.width.to_string(),
            "--height".into(),
            self.height.to_string(),
        ];
        if self.no_noise {
            out.push("--no-noise".into());
        }
        if let Some(deg) = self.hand_eye_deg {
            out.extend(["--hand-eye-deg".into(), deg.to_string()]);
        }
        if let Some(axis) = self.hand_eye_axis {
            out.extend(["--hand-eye-axis".into(), list(axis)]);
        }
        if let Some(mm) = self.hand_eye_mm {
            out.extend(["--hand-eye-mm".into(), list(mm)]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        rig: RigArgs,
    }

    #[test]
    fn cli_args_build_the_same_rig() {
        let args = [
            "x",
            "--scene",
            "wall",
            "--seed",
            "9",
            "--no-noise",
            "--hand-eye-deg",
            "20",
            "--hand-eye-axis",
            "1,-2,0.5",
            "--hand-eye-mm",
            "-10,0,30",
        ];
        let rig = Wrapper::parse_from(args).rig;
        let again = Wrapper::parse_from(std::iter::once("x".to_string()).chain(rig.cli_args())).rig;
        assert_eq!(rig.config(0).unwrap(), again.config(0).unwrap());
    }
}
