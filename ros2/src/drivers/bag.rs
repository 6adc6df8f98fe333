//! ROS 2 bags as a camera: an MCAP file as `ros2 bag record -s mcap` writes it (schemas
//! `ros2msg`, messages `cdr`, each payload the rmw serialized message with its CDR header),
//! turned into acr frames: each colour image on the colour topic paired with the depth image of
//! the nearest stamp within the sync tolerance, and the latest camera_info before it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use acr_protocol::{Frame, RigId, PROTOCOL_VERSION};
use thiserror::Error;

use crate::drivers::config::{ConfigError, Ros2Config};
use crate::drivers::image::{to_depth, to_intrinsics, to_rgb, RosImageError};
use crate::wire::cdr::CdrError;
use crate::wire::keys::TopicName;
use crate::wire::msg::{CameraInfo, Image, RosMessage};

/// Message encoding of ROS 2 channels.
pub const CDR_ENCODING: &str = "cdr";

/// A bag that gives no frames. Sources are not repeated in the messages: print the chain.
#[derive(Debug, Error)]
pub enum BagError {
    /// The file could not be read.
    #[error("reading {}", path.display())]
    Read {
        /// The bag.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Something in the bag at `path` (what [`frames`] adds to [`frames_of`]'s errors).
    #[error("ROS 2 bag {}", path.display())]
    Bag {
        /// The bag.
        path: PathBuf,
        /// What is wrong in it.
        source: Box<BagError>,
    },
    /// The bytes are not MCAP.
    #[error("not an MCAP file")]
    NotMcap(#[source] mcap::McapError),
    /// The `[ros2]` settings are unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A topic acr reads carries another message type.
    #[error("{topic} carries {schema:?}, not {expected}")]
    Schema {
        /// The topic.
        topic: String,
        /// Its schema name in the bag.
        schema: String,
        /// The type acr reads from it.
        expected: &'static str,
    },
    /// A message that is not the CDR of its type.
    #[error("{topic} message at log time {log_time}")]
    Decode {
        /// The topic.
        topic: String,
        /// The message's log time, ns.
        log_time: u64,
        /// Why.
        source: CdrError,
    },
    /// No images on the colour topic.
    #[error("no {} images on {topic}", Image::TYPE)]
    NoImages {
        /// The colour topic.
        topic: TopicName,
    },
    /// No camera_info on the info topic.
    #[error("no camera_info on {topic}")]
    NoCameraInfo {
        /// The camera_info topic.
        topic: TopicName,
    },
    /// An image or camera model acr cannot use.
    #[error(transparent)]
    Image(#[from] RosImageError),
    /// Depth or camera_info of another size than the colour image.
    #[error(
        "colour {}x{}, depth {}x{}, camera_info {}x{}: depth must be registered to colour",
        colour.0,
        colour.1,
        depth.0,
        depth.1,
        info.0,
        info.1
    )]
    Unregistered {
        /// Width and height of the colour image.
        colour: (u32, u32),
        /// ... of the depth image.
        depth: (u32, u32),
        /// ... of the camera_info.
        info: (u32, u32),
    },
    /// No colour image has a depth image close enough in time.
    #[error("no colour image on {color_topic} has a depth image on {depth_topic} within {tolerance:?}")]
    Unpaired {
        /// The colour topic.
        color_topic: TopicName,
        /// The depth topic.
        depth_topic: TopicName,
        /// The sync tolerance.
        tolerance: Duration,
    },
}

/// Whether the MCAP in `bytes` holds ROS 2 messages (any `cdr` channel).
pub fn is_ros2(bytes: &[u8]) -> Result<bool, BagError> {
    // ROS 2 bags hold nothing else: the first message tells.
    let first = mcap::MessageStream::new(bytes).map_err(BagError::NotMcap)?.next();
    Ok(matches!(first, Some(Ok(m)) if m.channel.message_encoding == CDR_ENCODING))
}

struct Stamped<T> {
    stamp_ns: u64,
    msg: T,
}

/// The frames of the bag at `path`, in colour-stamp order: colour, registered depth and
/// intrinsics from the topics of `config` (as `acr camera --driver ros2` reads them live).
pub fn frames(path: &Path, rig: &RigId, config: &Ros2Config) -> Result<Vec<Frame>, BagError> {
    let bytes = std::fs::read(path).map_err(|source| BagError::Read { path: path.to_path_buf(), source })?;
    frames_of(&bytes, rig, config).map_err(|e| BagError::Bag { path: path.to_path_buf(), source: Box::new(e) })
}

/// The frames of the bag in `bytes`, as [`frames`] reads a file.
pub fn frames_of(bytes: &[u8], rig: &RigId, config: &Ros2Config) -> Result<Vec<Frame>, BagError> {
    let settings = config.camera()?;
    let (mut colors, mut depths, mut infos) = (Vec::new(), Vec::new(), Vec::new());
    for message in mcap::MessageStream::new(bytes).map_err(BagError::NotMcap)? {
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
        let log_time = message.log_time;
        let schema_is = |expected: &'static str| {
            if schema == expected {
                Ok(())
            } else {
                Err(BagError::Schema { topic: topic.to_string(), schema: schema.to_string(), expected })
            }
        };
        let what = |source| BagError::Decode { topic: topic.to_string(), log_time, source };
        if topic == settings.color_topic.as_str() || topic == settings.depth_topic.as_str() {
            schema_is(Image::TYPE)?;
            let img = Image::decode(data).map_err(what)?;
            let stamped = Stamped { stamp_ns: img.header.stamp.as_ns(), msg: img };
            if topic == settings.color_topic.as_str() {
                colors.push(stamped);
            } else {
                depths.push(stamped);
            }
        } else if topic == settings.info_topic.as_str() {
            schema_is(CameraInfo::TYPE)?;
            let info = CameraInfo::decode(data).map_err(what)?;
            infos.push(Stamped { stamp_ns: info.header.stamp.as_ns(), msg: info });
        }
    }
    if colors.is_empty() {
        return Err(BagError::NoImages { topic: settings.color_topic });
    }
    if infos.is_empty() {
        return Err(BagError::NoCameraInfo { topic: settings.info_topic });
    }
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
        let (colour, depth_size, info_size) =
            ((rgb.width, rgb.height), (depth.width, depth.height), (intrinsics.width, intrinsics.height));
        if depth_size != colour || info_size != colour {
            return Err(BagError::Unregistered { colour, depth: depth_size, info: info_size });
        }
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
    if frames.is_empty() {
        return Err(BagError::Unpaired {
            color_topic: settings.color_topic,
            depth_topic: settings.depth_topic,
            tolerance: settings.sync_tolerance,
        });
    }
    Ok(frames)
}
