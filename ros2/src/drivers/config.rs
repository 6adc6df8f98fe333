//! How acr meets a ROS 2 system: the `[ros2]` section of a rig configuration file and the
//! flags of the same names (`--color-topic` is `color_topic`), flags first, then the file, then
//! the defaults (those of RealSense and Orbbec drivers, and of a UR-style arm's frames).

use std::time::Duration;

use serde::Deserialize;
use thiserror::Error;

use crate::drivers::arm::ArmSettings;
use crate::drivers::camera::CameraSettings;
use crate::wire::keys::{Distro, Domain, NameError, Namespace, TopicName};
use crate::wire::node::Graph;

/// The `[ros2]` section, and the flags: every field optional.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// ROS_DOMAIN_ID of the ROS 2 system [default: 0].
    #[arg(long)]
    pub domain: Option<u32>,
    /// jazzy (also kilted, lyrical, rolling: keys carry type hashes) or humble [default: jazzy].
    #[arg(long)]
    pub ros_distro: Option<String>,
    /// Namespace of acr's ROS nodes; relative topic names are resolved in it [default: /].
    #[arg(long)]
    pub ros_namespace: Option<String>,
    /// Colour image topic (sensor_msgs/Image) [default: /camera/color/image_raw].
    #[arg(long)]
    pub color_topic: Option<String>,
    /// Depth registered to colour (sensor_msgs/Image, 16UC1 mm or 32FC1 m)
    /// [default: /camera/aligned_depth_to_color/image_raw].
    #[arg(long)]
    pub depth_topic: Option<String>,
    /// Colour camera_info topic [default: /camera/color/camera_info].
    #[arg(long)]
    pub info_topic: Option<String>,
    /// Colour and depth whose stamps differ by at most this are one frame, ms [default: 10].
    #[arg(long)]
    pub sync_tolerance_ms: Option<f64>,
    /// A frame counts as after a motion only if stamped this long after its acknowledgement, ms
    /// [default: 100].
    #[arg(long)]
    pub settle_ms: Option<f64>,
    /// A topic with nothing fresh for this long is reported stalled, ms [default: 2000].
    #[arg(long)]
    pub stall_timeout_ms: Option<f64>,
    /// Where hand goals go (geometry_msgs/PoseStamped in the base frame) [default: /acr/hand_goal].
    #[arg(long)]
    pub goal_topic: Option<String>,
    /// TF topic [default: /tf].
    #[arg(long)]
    pub tf_topic: Option<String>,
    /// Static TF topic [default: /tf_static].
    #[arg(long)]
    pub tf_static_topic: Option<String>,
    /// The arm's base frame [default: base_link].
    #[arg(long)]
    pub base_frame: Option<String>,
    /// The hand (tool) frame the camera is fixed to [default: tool0].
    #[arg(long)]
    pub hand_frame: Option<String>,
    /// A goal is reached within this distance, mm [default: 1].
    #[arg(long)]
    pub tolerance_mm: Option<f64>,
    /// ... and this angle, degrees [default: 0.1].
    #[arg(long)]
    pub tolerance_deg: Option<f64>,
    /// A goal not reached within this is a failed motion, s [default: 10].
    #[arg(long)]
    pub move_timeout_s: Option<f64>,
    /// TF older than this is stale and no goal is sent from it, ms [default: 500].
    #[arg(long)]
    pub tf_max_age_ms: Option<f64>,
}

/// `--ros2` on the tools that run jobs: show the job to ROS 2 tools ([`crate::drivers::monitor`]).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct MonitorArgs {
    /// Publish the job to ROS 2 tools: reference and latest frame (sensor_msgs/Image), estimate
    /// (geometry_msgs/PoseStamped), status (diagnostic_msgs/DiagnosticArray) under /acr/RIG/.
    #[arg(long)]
    pub ros2: bool,
    /// ROS_DOMAIN_ID for --ros2 [default: 0].
    #[arg(long, requires = "ros2")]
    pub ros2_domain: Option<u32>,
    /// jazzy or humble, for --ros2 [default: jazzy].
    #[arg(long, requires = "ros2")]
    pub ros2_distro: Option<String>,
    /// Namespace of the published topics, for --ros2 [default: /].
    #[arg(long, requires = "ros2")]
    pub ros2_namespace: Option<String>,
}

impl MonitorArgs {
    /// The ROS graph to publish in, if `--ros2`.
    pub fn graph(&self) -> Result<Option<Graph>, ConfigError> {
        if !self.ros2 {
            return Ok(None);
        }
        let cfg = Ros2Config {
            domain: self.ros2_domain,
            ros_distro: self.ros2_distro.clone(),
            ros_namespace: self.ros2_namespace.clone(),
            ..Ros2Config::default()
        };
        cfg.graph().map(Some)
    }
}

/// A `[ros2]` setting that cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A duration or tolerance that is not a positive number.
    #[error("ros2 {field} = {value} must be a finite number above zero")]
    NotPositive {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A topic, namespace or distro that is not a valid name.
    #[error("ros2 {field}: {source}")]
    Name {
        /// The setting.
        field: &'static str,
        /// Why.
        source: NameError,
    },
    /// A frame name with spaces, or empty.
    #[error("ros2 {field} {value:?} is not a TF frame name (no spaces, not empty)")]
    Frame {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: String,
    },
}

fn positive(field: &'static str, v: Option<f64>, default: f64) -> Result<f64, ConfigError> {
    match v {
        Some(value) if !(value.is_finite() && value > 0.0) => Err(ConfigError::NotPositive { field, value }),
        v => Ok(v.unwrap_or(default)),
    }
}

fn frame(field: &'static str, v: &Option<String>, default: &str) -> Result<String, ConfigError> {
    let value = v.clone().unwrap_or_else(|| default.to_string());
    let name = value.trim_start_matches('/');
    if name.is_empty() || name.chars().any(char::is_whitespace) {
        return Err(ConfigError::Frame { field, value });
    }
    Ok(name.to_string())
}

impl Ros2Config {
    /// These settings where given, else `file`'s.
    pub fn over(&self, file: &Ros2Config) -> Ros2Config {
        macro_rules! pick {
            ($($f:ident),*) => { Ros2Config { $($f: self.$f.clone().or_else(|| file.$f.clone())),* } };
        }
        pick!(
            domain,
            ros_distro,
            ros_namespace,
            color_topic,
            depth_topic,
            info_topic,
            sync_tolerance_ms,
            settle_ms,
            stall_timeout_ms,
            goal_topic,
            tf_topic,
            tf_static_topic,
            base_frame,
            hand_frame,
            tolerance_mm,
            tolerance_deg,
            move_timeout_s,
            tf_max_age_ms
        )
    }

    /// Domain, distribution and namespace of acr's nodes.
    pub fn graph(&self) -> Result<Graph, ConfigError> {
        let name = |field| move |source| ConfigError::Name { field, source };
        Ok(Graph {
            domain: Domain::new(self.domain.unwrap_or(0)).map_err(name("domain"))?,
            distro: match &self.ros_distro {
                Some(d) => d.parse::<Distro>().map_err(name("ros_distro"))?,
                None => Distro::default(),
            },
            namespace: Namespace::new(self.ros_namespace.as_deref().unwrap_or("/")).map_err(name("ros_namespace"))?,
        })
    }

    fn topic(&self, field: &'static str, v: &Option<String>, default: &str) -> Result<TopicName, ConfigError> {
        let ns = self.graph()?.namespace;
        TopicName::new(v.as_deref().unwrap_or(default), &ns).map_err(|source| ConfigError::Name { field, source })
    }

    /// The camera driver's settings, defaults filled in.
    pub fn camera(&self) -> Result<CameraSettings, ConfigError> {
        let ms = |field, v, d| positive(field, v, d).map(|ms| Duration::from_secs_f64(ms / 1e3));
        Ok(CameraSettings {
            color_topic: self.topic("color_topic", &self.color_topic, CameraSettings::DEFAULT_COLOR)?,
            depth_topic: self.topic("depth_topic", &self.depth_topic, CameraSettings::DEFAULT_DEPTH)?,
            info_topic: self.topic("info_topic", &self.info_topic, CameraSettings::DEFAULT_INFO)?,
            sync_tolerance: ms("sync_tolerance_ms", self.sync_tolerance_ms, 10.0)?,
            settle: match self.settle_ms {
                // Zero is a valid settle time: a camera that never shows motion blur.
                Some(0.0) => Duration::ZERO,
                v => ms("settle_ms", v, CameraSettings::DEFAULT_SETTLE.as_secs_f64() * 1e3)?,
            },
            stall_timeout: ms("stall_timeout_ms", self.stall_timeout_ms, 2000.0)?,
        })
    }

    /// The arm driver's settings, defaults filled in.
    pub fn arm(&self) -> Result<ArmSettings, ConfigError> {
        Ok(ArmSettings {
            goal_topic: self.topic("goal_topic", &self.goal_topic, ArmSettings::DEFAULT_GOAL)?,
            tf_topic: self.topic("tf_topic", &self.tf_topic, ArmSettings::DEFAULT_TF)?,
            tf_static_topic: self.topic("tf_static_topic", &self.tf_static_topic, ArmSettings::DEFAULT_TF_STATIC)?,
            base_frame: frame("base_frame", &self.base_frame, ArmSettings::DEFAULT_BASE)?,
            hand_frame: frame("hand_frame", &self.hand_frame, ArmSettings::DEFAULT_HAND)?,
            tolerance_m: positive("tolerance_mm", self.tolerance_mm, ArmSettings::DEFAULT_TOLERANCE_MM)? * 1e-3,
            tolerance_rad: positive("tolerance_deg", self.tolerance_deg, ArmSettings::DEFAULT_TOLERANCE_DEG)?
                .to_radians(),
            move_timeout: Duration::from_secs_f64(positive(
                "move_timeout_s",
                self.move_timeout_s,
                ArmSettings::DEFAULT_MOVE_TIMEOUT.as_secs_f64(),
            )?),
            tf_max_age: Duration::from_secs_f64(
                positive("tf_max_age_ms", self.tf_max_age_ms, ArmSettings::DEFAULT_TF_MAX_AGE.as_secs_f64() * 1e3)?
                    / 1e3,
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_over_file_over_defaults() {
        let file = Ros2Config {
            domain: Some(7),
            color_topic: Some("rgb".into()),
            ros_namespace: Some("r1".into()),
            ..Default::default()
        };
        let flags = Ros2Config { domain: Some(3), tolerance_mm: Some(0.5), ..Default::default() };
        let merged = flags.over(&file);
        assert_eq!(merged.domain, Some(3));
        let cam = merged.camera().unwrap();
        assert_eq!(cam.color_topic.as_str(), "/r1/rgb", "a relative name is under the namespace");
        assert_eq!(cam.depth_topic.as_str(), CameraSettings::DEFAULT_DEPTH);
        let arm = merged.arm().unwrap();
        assert!((arm.tolerance_m - 0.5e-3).abs() < 1e-15);
        assert_eq!((arm.base_frame.as_str(), arm.hand_frame.as_str()), ("base_link", "tool0"));
        assert_eq!(merged.graph().unwrap().domain.id(), 3);
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let bad = [
            (Ros2Config { tolerance_deg: Some(-1.0), ..Default::default() }, "tolerance_deg"),
            (Ros2Config { color_topic: Some("/a//b".into()), ..Default::default() }, "color_topic"),
            (Ros2Config { ros_distro: Some("iron".into()), ..Default::default() }, "ros_distro"),
            (Ros2Config { hand_frame: Some("".into()), ..Default::default() }, "hand_frame"),
            (Ros2Config { domain: Some(300), ..Default::default() }, "domain"),
        ];
        for (cfg, field) in bad {
            let err =
                cfg.camera().and_then(|_| cfg.arm()).and_then(|_| cfg.graph().map(|_| cfg.arm().unwrap())).unwrap_err();
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
    }
}
