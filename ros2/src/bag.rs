//! ROS 2 bags as a camera: an MCAP file as `ros2 bag record -s mcap` writes it (schemas
//! `ros2msg`, messages `cdr`, each payload the rmw serialized message with its CDR header),
//! turned into acr frames: each colour image on the colour topic paired with the depth image of
//! the nearest stamp within the sync tolerance, and the latest camera_info before it.

use std::path::Path;

use acr_protocol::{Frame, RigId, PROTOCOL_VERSION};
use anyhow::Context;

use crate::config::Ros2Config;
use crate::image::{to_depth, to_intrinsics, to_rgb};
use crate::msg::{CameraInfo, Image, RosMessage};

/// Message encoding of ROS 2 channels.
pub const CDR_ENCODING: &str = "cdr";

/// Whether the MCAP in `bytes` holds ROS 2 messages (any `cdr` channel).
pub fn is_ros2(bytes: &[u8]) -> anyhow::Result<bool> {
    // ROS 2 bags hold nothing else: the first message tells.
    let first = mcap::MessageStream::new(bytes).context("not an MCAP file")?.next();
    Ok(matches!(first, Some(Ok(m)) if m.channel.message_encoding == CDR_ENCODING))
}

struct Stamped<T> {
    stamp_ns: u64,
    msg: T,
}

/// The frames of the bag at `path`, in colour-stamp order: colour, registered depth and
/// intrinsics from the topics of `config` (as `acr camera --driver ros2` reads them live).
pub fn frames(path: &Path, rig: &RigId, config: &Ros2Config) -> anyhow::Result<Vec<Frame>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    frames_of(&bytes, rig, config).with_context(|| format!("ROS 2 bag {}", path.display()))
}

pub fn frames_of(bytes: &[u8], rig: &RigId, config: &Ros2Config) -> anyhow::Result<Vec<Frame>> {
    let settings = config.camera()?;
    let (mut colors, mut depths, mut infos) = (Vec::new(), Vec::new(), Vec::new());
    for message in mcap::MessageStream::new(bytes).context("not an MCAP file")? {
        let message = match message {
            Ok(m) => m,
            // A bag cut short (a killed recorder) is read up to its last complete record.
            Err(e) => {
                tracing::warn!(error = %e, "bag ends early");
                break;
            }
        };
        let ch = &message.channel;
        if ch.message_encoding != CDR_ENCODING {
            continue;
        }
        let schema = ch.schema.as_ref().map(|s| s.name.as_str()).unwrap_or_default();
        let topic = ch.topic.as_str();
        let data = &message.data;
        let what = |t: &str| format!("{t} message at log time {}", message.log_time);
        if topic == settings.color_topic.as_str() || topic == settings.depth_topic.as_str() {
            anyhow::ensure!(schema == Image::TYPE, "{topic} carries {schema:?}, not {}", Image::TYPE);
            let img = Image::decode(data).with_context(|| what(topic))?;
            let stamped = Stamped { stamp_ns: img.header.stamp.as_ns(), msg: img };
            if topic == settings.color_topic.as_str() {
                colors.push(stamped);
            } else {
                depths.push(stamped);
            }
        } else if topic == settings.info_topic.as_str() {
            anyhow::ensure!(schema == CameraInfo::TYPE, "{topic} carries {schema:?}, not {}", CameraInfo::TYPE);
            let info = CameraInfo::decode(data).with_context(|| what(topic))?;
            infos.push(Stamped { stamp_ns: info.header.stamp.as_ns(), msg: info });
        }
    }
    anyhow::ensure!(!colors.is_empty(), "no {} images on {}", Image::TYPE, settings.color_topic);
    anyhow::ensure!(!infos.is_empty(), "no camera_info on {}", settings.info_topic);
    colors.sort_by_key(|c| c.stamp_ns);
    infos.sort_by_key(|i| i.stamp_ns);
    let tolerance = settings.sync_tolerance.as_nanos() as u64;
    let mut frames = Vec::new();
    for color in &colors {
        let depth = depths
            .iter()
            .filter(|d| d.stamp_ns.abs_diff(color.stamp_ns) <= tolerance)
            .min_by_key(|d| d.stamp_ns.abs_diff(color.stamp_ns));
        let Some(depth) = depth else { continue };
        // The camera model in force at that colour image: the latest before it, else the first.
        let info = infos.iter().rev().find(|i| i.stamp_ns <= color.stamp_ns).unwrap_or(&infos[0]);
        let rgb = to_rgb(&color.msg, settings.color_topic.as_str())?;
        let depth = to_depth(&depth.msg, settings.depth_topic.as_str())?;
        let intrinsics = to_intrinsics(&info.msg, settings.info_topic.as_str())?;
        anyhow::ensure!(
            (depth.width, depth.height) == (rgb.width, rgb.height)
                && (intrinsics.width, intrinsics.height) == (rgb.width, rgb.height),
            "colour {}x{}, depth {}x{}, camera_info {}x{}: depth must be registered to colour",
            rgb.width,
            rgb.height,
            depth.width,
            depth.height,
            intrinsics.width,
            intrinsics.height
        );
        frames.push(Frame {
            v: PROTOCOL_VERSION,
            rig: rig.clone(),
            seq: frames.len() as u64 + 1,
            stamp_ns: color.stamp_ns,
            after_motion: 0,
            intrinsics,
            rgb,
            depth: Some(depth),
        });
    }
    anyhow::ensure!(
        !frames.is_empty(),
        "no colour image on {} has a depth image on {} within {:?}",
        settings.color_topic,
        settings.depth_topic,
        settings.sync_tolerance
    );
    Ok(frames)
}
