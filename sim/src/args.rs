//! The command-line arguments that build a simulated rig (`acr sim`, the split `acr camera` and
//! `acr platform --driver sim`, demo and benchmarks), and the flags that build it again.

use clap::Args;
use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::scene::pose_from_written;
use crate::{IlluminationChange, NoiseConfig, RigConfig, SceneEdit, SceneSpec, SimError};

/// How a simulated rig is built (`acr sim`, and `acr camera` / `acr platform --driver sim`, which
/// must be given the same to play one rig).
#[derive(Args, Debug, Clone)]
pub struct RigArgs {
    /// Scene: desk, shelf, wall; rgbd:PATH (RGB-D frames in the TUM layout: their folder with a
    /// scene.toml, or a scene TOML file); mesh:FILE (.glb, .gltf or .obj, metres).
    #[arg(long, default_value = "desk", value_parser = parse_scene)]
    pub scene: String,
    /// The camera's pose at home, world_from_camera "tx,ty,tz,qx,qy,qz,qw" (metres); default: the
    /// scene's own (a mesh's scene.toml, a capture's first frame).
    #[arg(long, value_parser = acr_net::parse_list::<7>, allow_hyphen_values = true)]
    pub home_pose: Option<[f64; 7]>,
    #[allow(missing_docs)] // a doc comment would become the flag's --help text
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
    /// Change the scene after the first frame (the reference), repeatable: remove:OBJECT,
    /// move:OBJECT,X,Y,Z, add:SURFACE,SIDE, stain:SURFACE,DIAMETER, crack:SURFACE,LENGTH (metres;
    /// objects and surfaces are named in docs/changes.md).
    #[arg(long = "edit")]
    pub edits: Vec<SceneEdit>,
    /// Relight every frame after the first with the sim's spatial illumination change (a gain,
    /// an offset and a left-to-right gradient).
    #[arg(long)]
    pub illumination: bool,
    #[allow(missing_docs)] // a doc comment would become the flag's --help text
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[allow(missing_docs)] // a doc comment would become the flag's --help text
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Sub-samples per pixel and axis: an edge's rendered position moves in steps of 1/N px.
    #[arg(long, default_value_t = crate::rig::DEFAULT_SUPERSAMPLING)]
    pub supersampling: u32,
}

/// The command line's defaults (the desk, seed 1, 640x480, noise on, no edits), read from the
/// argument definitions themselves, so that code building a rig states only what differs.
impl Default for RigArgs {
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Defaults {
            #[command(flatten)]
            rig: RigArgs,
        }
        <Defaults as clap::Parser>::parse_from(["acr"]).rig
    }
}

/// Why [`RigArgs`] build no rig configuration.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RigArgsError {
    /// `--home-pose` is not finite, or its quaternion is not of unit length.
    #[error("--home-pose {0:?}: not finite, or the quaternion is not of unit length")]
    HomePose([f64; 7]),
    /// `--hand-eye-deg` is not finite.
    #[error("hand-eye angle must be a finite number")]
    AngleNotFinite,
    /// `--hand-eye-axis` holds a value that is not finite.
    #[error("hand-eye axis must be finite numbers")]
    AxisNotFinite,
    /// `--hand-eye-mm` holds a value that is not finite.
    #[error("hand-eye translation must be finite numbers")]
    TranslationNotFinite,
    /// `--hand-eye-axis` is the zero vector.
    #[error("hand-eye axis must not be zero")]
    ZeroAxis,
}

impl RigArgs {
    /// The rig configuration these arguments describe, its seed raised by `seed_offset` (the
    /// rig's index when one `acr sim` plays several).
    pub fn config(&self, seed_offset: u64) -> Result<RigConfig, RigArgsError> {
        let home_world_from_camera =
            self.home_pose.map(|p| pose_from_written(p).ok_or(RigArgsError::HomePose(p))).transpose()?;
        let mut cfg = RigConfig {
            scene: self.scene.clone(),
            home_world_from_camera,
            seed: self.seed + seed_offset,
            width: self.width,
            height: self.height,
            supersampling: self.supersampling,
            ..RigConfig::default()
        };
        if self.no_noise {
            cfg.noise = NoiseConfig::none();
        }
        if self.illumination {
            cfg.noise.illumination = Some(IlluminationChange::default());
        }
        cfg.edits = self.edits.clone();
        let default = cfg.hand_from_camera;
        let (default_axis, default_angle) =
            default.rotation.axis_angle().map(|(a, angle)| (a.into_inner(), angle)).unwrap_or((Vector3::z(), 0.0));
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !self.hand_eye_deg.is_none_or(f64::is_finite) {
            return Err(RigArgsError::AngleNotFinite);
        }
        if !self.hand_eye_axis.is_none_or(|a| finite(&a)) {
            return Err(RigArgsError::AxisNotFinite);
        }
        if !self.hand_eye_mm.is_none_or(|t| finite(&t)) {
            return Err(RigArgsError::TranslationNotFinite);
        }
        let axis = self.hand_eye_axis.map(Vector3::from).unwrap_or(default_axis);
        let axis = Unit::try_new(axis, 1e-9).ok_or(RigArgsError::ZeroAxis)?;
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
            "--supersampling".into(),
            self.supersampling.to_string(),
        ];
        if self.no_noise {
            out.push("--no-noise".into());
        }
        if self.illumination {
            out.push("--illumination".into());
        }
        for edit in &self.edits {
            out.extend(["--edit".into(), edit.to_string()]);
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
        if let Some(p) = self.home_pose {
            out.extend(["--home-pose".into(), p.map(|v| v.to_string()).join(",")]);
        }
        out
    }
}

/// A scene name as [`SceneSpec`] reads it (the files are read when the rig is built).
fn parse_scene(name: &str) -> Result<String, SimError> {
    name.parse::<SceneSpec>().map(|_| name.to_owned())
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
            "--home-pose",
            "0.5,-1,1.5,0,0,0.6,0.8",
            "--illumination",
            "--edit",
            "move:box2,0.002,0,0",
            "--edit",
            "stain:wall,0.03",
            "--supersampling",
            "3",
        ];
        let rig = Wrapper::parse_from(args).rig;
        let again = Wrapper::parse_from(std::iter::once("x".to_string()).chain(rig.cli_args())).rig;
        assert_eq!(rig.config(0).unwrap(), again.config(0).unwrap());
        assert!(rig.config(0).unwrap().home_world_from_camera.is_some());
    }

    #[test]
    fn the_default_is_the_empty_command_line() {
        let d = RigArgs::default();
        assert_eq!((d.scene.as_str(), d.seed, d.width, d.height), ("desk", 1, 640, 480));
        assert!(!d.no_noise && !d.illumination && d.edits.is_empty() && d.home_pose.is_none());
        assert_eq!(d.config(0).unwrap(), RigConfig::default());
    }

    #[test]
    fn scene_names_are_checked_when_parsed() {
        let parse = |scene: &str| Wrapper::try_parse_from(["x", "--scene", scene]).map(|w| w.rig.scene);
        assert_eq!(parse("rgbd:some/folder").unwrap(), "rgbd:some/folder");
        assert_eq!(parse("mesh:scan.GLB").unwrap(), "mesh:scan.GLB");
        for bad in ["kitchen", "rgbd:", "mesh:scan.ply"] {
            let e = parse(bad).expect_err(bad).to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        let bad_pose = Wrapper::parse_from(["x", "--home-pose", "0,0,0,0,0,0,2"]).rig;
        assert!(bad_pose.config(0).is_err());
    }
}
