//! `acr camera --driver ros2`: an RGB-D camera of a ROS 2 system as acr's camera driver. It
//! subscribes to the colour image, the depth image registered to it, and the colour camera_info,
//! keeps the last few of each, and answers a capture with the newest colour and depth whose
//! header stamps agree within the sync tolerance and that are fresh: received after the capture
//! was asked for, and stamped after the motion's acknowledgement plus the settle time. A topic
//! that delivers nothing fresh within the stall timeout is an error naming it, never an old frame.
//!
//! Stamps are the ROS side's clock, acknowledgements the platform's: on different machines both
//! must be synchronised (chrony, PTP), or the settle time must cover their offset.

use acr_protocol::sync::{lock, wait_timeout};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use acr_camera::{Acknowledged, CameraDriver, CameraDriverError, Capture};
use thiserror::Error;

use crate::drivers::image::{to_depth, to_intrinsics, to_rgb, RosImageError};
use crate::wire::msg::{CameraInfo, Header, Image, RosMessage};
use crate::wire::node::{Node, NodeError, Received, Subscription};
use crate::{Qos, TopicName};

/// Messages kept per image topic: about a quarter of a second at 30 Hz, enough to pair colour
/// and depth that arrive out of step.
const KEPT: usize = 8;

/// What the driver subscribes to and how strict it is.
#[derive(Clone, Debug)]
pub struct CameraSettings {
    /// The colour image topic (`sensor_msgs/Image`).
    pub color_topic: TopicName,
    /// The depth image topic, registered to colour.
    pub depth_topic: TopicName,
    /// The colour camera_info topic.
    pub info_topic: TopicName,
    /// Colour and depth stamps this close are one frame.
    pub sync_tolerance: Duration,
    /// After a motion's acknowledgement, how long images still show it moving.
    pub settle: Duration,
    /// How long a capture waits for fresh images before it names the topic that stalled.
    pub stall_timeout: Duration,
}

impl CameraSettings {
    /// The topics RealSense (`realsense2_camera`) and Orbbec (`orbbec_camera`) drivers publish
    /// with `align_depth` on.
    pub const DEFAULT_COLOR: &'static str = "/camera/color/image_raw";
    /// The depth topic unless configured (see [`Self::DEFAULT_COLOR`]).
    pub const DEFAULT_DEPTH: &'static str = "/camera/aligned_depth_to_color/image_raw";
    /// The camera_info topic unless configured (see [`Self::DEFAULT_COLOR`]).
    pub const DEFAULT_INFO: &'static str = "/camera/color/camera_info";
    /// The sync tolerance unless configured.
    pub const DEFAULT_SYNC_TOLERANCE: Duration = Duration::from_millis(10);
    /// The settle time unless configured.
    pub const DEFAULT_SETTLE: Duration = Duration::from_millis(100);
    /// The stall timeout unless configured.
    pub const DEFAULT_STALL_TIMEOUT: Duration = Duration::from_secs(2);
}

/// Why a capture has no frame.
#[derive(Debug, Error)]
pub enum RosCameraError {
    /// A topic delivered nothing fresh within the stall timeout.
    #[error("topic {topic} stalled: nothing received for {silent_ms} ms (waited {waited_ms} ms for a fresh message)")]
    Stalled {
        /// The topic.
        topic: String,
        /// Since its last message, ms.
        silent_ms: u64,
        /// How long the capture waited, ms.
        waited_ms: u64,
    },
    /// A topic that has delivered nothing at all.
    #[error(
        "topic {topic} has received nothing since acr subscribed (is it published, in this domain and namespace?)"
    )]
    NeverReceived {
        /// The topic.
        topic: String,
    },
    /// Messages arrive, but stamped before the motion settled.
    #[error("topic {topic}: the newest stamp {newest_ms} ms is before the {needed_ms} ms the motion's acknowledgement plus settle time needs (stamps in ms since the epoch; are the clocks synchronised?)")]
    StaleStamps {
        /// The topic.
        topic: String,
        /// Its newest stamp, ms since the epoch.
        newest_ms: u64,
        /// The stamp needed, ms since the epoch.
        needed_ms: u64,
    },
    /// No colour and depth pair within the sync tolerance.
    #[error("{color} and {depth} are not synchronised: the nearest stamps are {gap_ms:.1} ms apart, the tolerance is {tolerance_ms:.1} ms")]
    Unsynchronised {
        /// The colour topic.
        color: String,
        /// The depth topic.
        depth: String,
        /// The smallest stamp difference, ms.
        gap_ms: f64,
        /// The sync tolerance, ms.
        tolerance_ms: f64,
    },
    /// A message that is not the CDR of its type.
    #[error("{topic}: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// Why.
        source: crate::wire::cdr::CdrError,
    },
    /// An image or camera model acr cannot use.
    #[error(transparent)]
    Image(#[from] RosImageError),
    /// Depth of another size than colour: not registered to it.
    #[error("depth {depth} is {dw}x{dh} but colour {color} is {cw}x{ch}: subscribe to the depth registered to colour (aligned_depth_to_color)")]
    NotRegistered {
        /// The colour topic.
        color: String,
        /// The depth topic.
        depth: String,
        /// Colour width.
        cw: u32,
        /// Colour height.
        ch: u32,
        /// Depth width.
        dw: u32,
        /// Depth height.
        dh: u32,
    },
    /// A camera_info for another image size than colour.
    #[error("camera_info {info} is for {iw}x{ih} but {color} is {cw}x{ch}")]
    InfoMismatch {
        /// The camera_info topic.
        info: String,
        /// The colour topic.
        color: String,
        /// camera_info width.
        iw: u32,
        /// camera_info height.
        ih: u32,
        /// Colour width.
        cw: u32,
        /// Colour height.
        ch: u32,
    },
}

/// One message as it arrived: its header stamp, arrival time and payload.
#[derive(Clone)]
struct Arrived {
    stamp_ns: u64,
    received_ns: u64,
    payload: Arc<Vec<u8>>,
}

#[derive(Default)]
struct Streams {
    color: VecDeque<Arrived>,
    depth: VecDeque<Arrived>,
    info: Option<Arrived>,
    /// Last arrival on each topic (even of a message that could not be read), for diagnosis.
    last_color_ns: Option<u64>,
    last_depth_ns: Option<u64>,
    last_info_ns: Option<u64>,
}

#[derive(Default)]
struct Shared {
    streams: Mutex<Streams>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Streams> {
        lock(&self.streams)
    }
}

#[derive(Clone, Copy)]
enum Which {
    Color,
    Depth,
    Info,
}

/// The driver: three subscriptions feeding the latest messages.
pub struct RosCamera {
    settings: CameraSettings,
    shared: Arc<Shared>,
    _subscriptions: Vec<Subscription>,
}

impl RosCamera {
    /// Subscribe to the three topics through `node`.
    pub async fn subscribe(node: &Node, settings: CameraSettings) -> Result<RosCamera, NodeError> {
        let shared = Arc::new(Shared::default());
        let feed = |which: Which| {
            let shared = shared.clone();
            move |r: Received| {
                // The header leads every image message: its stamp, without decoding the pixels.
                let stamp_ns = match Header::decode(&r.payload) {
                    Ok(h) => Some(h.stamp.as_ns()),
                    Err(e) => {
                        tracing::warn!(error = %e, "unreadable camera message dropped");
                        None
                    }
                };
                let arrived = stamp_ns.map(|stamp_ns| Arrived {
                    stamp_ns,
                    received_ns: r.received_ns,
                    payload: Arc::new(r.payload),
                });
                let mut guard = shared.lock();
                let s = &mut *guard;
                let push = |q: &mut VecDeque<Arrived>, a: Option<Arrived>| {
                    if let Some(a) = a {
                        q.push_back(a);
                        while q.len() > KEPT {
                            q.pop_front();
                        }
                    }
                };
                match which {
                    Which::Color => {
                        s.last_color_ns = Some(r.received_ns);
                        push(&mut s.color, arrived);
                    }
                    Which::Depth => {
                        s.last_depth_ns = Some(r.received_ns);
                        push(&mut s.depth, arrived);
                    }
                    Which::Info => {
                        s.last_info_ns = Some(r.received_ns);
                        if arrived.is_some() {
                            s.info = arrived;
                        }
                    }
                }
                drop(guard);
                shared.changed.notify_all();
            }
        };
        let subscriptions = vec![
            node.subscribe::<Image>(&settings.color_topic, Qos::SENSOR_DATA, feed(Which::Color)).await?,
            node.subscribe::<Image>(&settings.depth_topic, Qos::SENSOR_DATA, feed(Which::Depth)).await?,
            node.subscribe::<CameraInfo>(&settings.info_topic, Qos::SENSOR_DATA, feed(Which::Info)).await?,
        ];
        Ok(RosCamera { settings, shared, _subscriptions: subscriptions })
    }

    /// Wait for a fresh, synchronised set and turn it into a capture.
    pub fn capture_after(&self, after: &Acknowledged, with_depth: bool) -> Result<Capture, RosCameraError> {
        let asked_ns = acr_protocol::now_ns();
        let settle_ns = u64::try_from(self.settings.settle.as_nanos()).unwrap_or(u64::MAX);
        // Motion 0 is "before any motion": any image taken since the request will do.
        let stamp_min = if after.motion == 0 { 0 } else { after.at_ns.unwrap_or(asked_ns).saturating_add(settle_ns) };
        let start = Instant::now();
        let deadline = start + self.settings.stall_timeout + self.settings.settle;
        let mut streams = self.shared.lock();
        loop {
            if let Some(found) = self.pick(&streams, asked_ns, stamp_min, with_depth) {
                drop(streams);
                return self.assemble(found);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(self.diagnose(&streams, asked_ns, stamp_min, with_depth, start.elapsed()));
            }
            streams = wait_timeout(&self.shared.changed, streams, left);
        }
    }

    fn fresh(q: &VecDeque<Arrived>, asked_ns: u64, stamp_min: u64) -> impl Iterator<Item = &Arrived> {
        q.iter().rev().filter(move |a| a.received_ns >= asked_ns && a.stamp_ns >= stamp_min)
    }

    /// The newest fresh colour with a fresh depth within the tolerance, and the info.
    fn pick(
        &self,
        s: &Streams,
        asked_ns: u64,
        stamp_min: u64,
        with_depth: bool,
    ) -> Option<(Arrived, Option<Arrived>, Arrived)> {
        let info = s.info.clone()?;
        let tolerance = self.settings.sync_tolerance.as_nanos() as u64;
        for color in Self::fresh(&s.color, asked_ns, stamp_min) {
            if !with_depth {
                return Some((color.clone(), None, info));
            }
            if let Some(depth) =
                Self::fresh(&s.depth, asked_ns, stamp_min).find(|d| d.stamp_ns.abs_diff(color.stamp_ns) <= tolerance)
            {
                return Some((color.clone(), Some(depth.clone()), info));
            }
        }
        None
    }

    fn assemble(&self, (color, depth, info): (Arrived, Option<Arrived>, Arrived)) -> Result<Capture, RosCameraError> {
        let st = &self.settings;
        fn decode_err(topic: &TopicName) -> impl Fn(crate::wire::cdr::CdrError) -> RosCameraError + '_ {
            move |source| RosCameraError::Decode { topic: topic.to_string(), source }
        }
        let color_msg = Image::decode(&color.payload).map_err(decode_err(&st.color_topic))?;
        let rgb = to_rgb(&color_msg, st.color_topic.as_str())?;
        let info_msg = CameraInfo::decode(&info.payload).map_err(decode_err(&st.info_topic))?;
        let intrinsics = to_intrinsics(&info_msg, st.info_topic.as_str())?;
        if (intrinsics.width, intrinsics.height) != (rgb.width, rgb.height) {
            return Err(RosCameraError::InfoMismatch {
                info: st.info_topic.to_string(),
                color: st.color_topic.to_string(),
                iw: intrinsics.width,
                ih: intrinsics.height,
                cw: rgb.width,
                ch: rgb.height,
            });
        }
        let depth = match depth {
            None => None,
            Some(d) => {
                let depth_msg = Image::decode(&d.payload).map_err(decode_err(&st.depth_topic))?;
                let depth = to_depth(&depth_msg, st.depth_topic.as_str())?;
                if (depth.width, depth.height) != (rgb.width, rgb.height) {
                    return Err(RosCameraError::NotRegistered {
                        color: st.color_topic.to_string(),
                        depth: st.depth_topic.to_string(),
                        cw: rgb.width,
                        ch: rgb.height,
                        dw: depth.width,
                        dh: depth.height,
                    });
                }
                Some(depth)
            }
        };
        Ok(Capture { intrinsics, rgb, depth, stamp_ns: Some(color.stamp_ns) })
    }

    /// Why no set was found: the first topic that is silent, then stamps, then synchronisation.
    fn diagnose(
        &self,
        s: &Streams,
        asked_ns: u64,
        stamp_min: u64,
        with_depth: bool,
        waited: Duration,
    ) -> RosCameraError {
        let st = &self.settings;
        let now = acr_protocol::now_ns();
        let waited_ms = waited.as_millis() as u64;
        let mut topics = vec![(&st.color_topic, s.last_color_ns, &s.color)];
        if with_depth {
            topics.push((&st.depth_topic, s.last_depth_ns, &s.depth));
        }
        let info_age_ok = s.last_info_ns.is_some_and(|t| now.saturating_sub(t) <= (st.stall_timeout.as_nanos() as u64));
        for (topic, last, _) in &topics {
            match last {
                None => return RosCameraError::NeverReceived { topic: topic.to_string() },
                Some(t) if *t < asked_ns => {
                    return RosCameraError::Stalled {
                        topic: topic.to_string(),
                        silent_ms: now.saturating_sub(*t) / 1_000_000,
                        waited_ms,
                    }
                }
                _ => {}
            }
        }
        match s.last_info_ns {
            None => return RosCameraError::NeverReceived { topic: st.info_topic.to_string() },
            Some(t) if !info_age_ok => {
                return RosCameraError::Stalled {
                    topic: st.info_topic.to_string(),
                    silent_ms: now.saturating_sub(t) / 1_000_000,
                    waited_ms,
                }
            }
            _ => {}
        }
        for (topic, _, queue) in &topics {
            let newest = queue.iter().filter(|a| a.received_ns >= asked_ns).map(|a| a.stamp_ns).max();
            if let Some(newest) = newest.filter(|&n| n < stamp_min) {
                return RosCameraError::StaleStamps {
                    topic: topic.to_string(),
                    newest_ms: newest / 1_000_000,
                    needed_ms: stamp_min / 1_000_000,
                };
            }
        }
        let gap = Self::fresh(&s.color, asked_ns, stamp_min)
            .flat_map(|c| Self::fresh(&s.depth, asked_ns, stamp_min).map(move |d| d.stamp_ns.abs_diff(c.stamp_ns)))
            .min()
            .unwrap_or(u64::MAX);
        RosCameraError::Unsynchronised {
            color: st.color_topic.to_string(),
            depth: st.depth_topic.to_string(),
            gap_ms: gap as f64 / 1e6,
            tolerance_ms: st.sync_tolerance.as_secs_f64() * 1e3,
        }
    }
}

impl CameraDriver for RosCamera {
    fn capture(&mut self, after: &Acknowledged, with_depth: bool) -> Result<Capture, CameraDriverError> {
        self.capture_after(after, with_depth).map_err(|e| CameraDriverError::Failed(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arrived(stamp_ms: u64, received_ms: u64) -> Arrived {
        Arrived { stamp_ns: stamp_ms * 1_000_000, received_ns: received_ms * 1_000_000, payload: Arc::new(Vec::new()) }
    }

    fn camera() -> RosCamera {
        let settings = CameraSettings {
            color_topic: TopicName::from_static(CameraSettings::DEFAULT_COLOR),
            depth_topic: TopicName::from_static(CameraSettings::DEFAULT_DEPTH),
            info_topic: TopicName::from_static(CameraSettings::DEFAULT_INFO),
            sync_tolerance: Duration::from_millis(10),
            settle: Duration::from_millis(100),
            stall_timeout: Duration::from_secs(2),
        };
        RosCamera { settings, shared: Arc::new(Shared::default()), _subscriptions: Vec::new() }
    }

    /// A capture asked at 1000 ms after a motion acknowledged at 900 ms with a 100 ms settle
    /// time: only images stamped from 1000 ms and received from 1000 ms count, colour and depth
    /// within 10 ms of each other, the newest such pair wins, and without depth colour alone.
    #[test]
    fn only_fresh_synchronised_images_are_taken() {
        let cam = camera();
        let ms = 1_000_000;
        let (asked, stamp_min) = (1000 * ms, 1000 * ms);
        let mut s = Streams { info: Some(arrived(0, 0)), ..Streams::default() };
        // In flight when the motion settled: stamped before, received after the request.
        s.color.push_back(arrived(990, 1005));
        s.depth.push_back(arrived(991, 1006));
        assert!(cam.pick(&s, asked, stamp_min, true).is_none(), "exposed before the settle time ended");
        s.color.push_back(arrived(1010, 1020));
        s.depth.push_back(arrived(1025, 1030));
        assert!(cam.pick(&s, asked, stamp_min, true).is_none(), "15 ms apart is two frames");
        let (c, _, _) = cam.pick(&s, asked, stamp_min, false).unwrap();
        assert_eq!(c.stamp_ns, 1010 * ms, "colour alone when no depth is asked for");
        s.color.push_back(arrived(1043, 1050));
        s.depth.push_back(arrived(1044, 1052));
        let (c, d, _) = cam.pick(&s, asked, stamp_min, true).unwrap();
        assert_eq!((c.stamp_ns, d.unwrap().stamp_ns), (1043 * ms, 1044 * ms));
        // The same images for a request made later are old: nothing, and the colour topic stalled.
        (s.last_color_ns, s.last_depth_ns, s.last_info_ns) = (Some(1050 * ms), Some(1052 * ms), Some(1050 * ms));
        assert!(cam.pick(&s, 2000 * ms, stamp_min, true).is_none());
        let err = cam.diagnose(&s, 2000 * ms, stamp_min, true, Duration::from_secs(2));
        assert!(
            matches!(err, RosCameraError::Stalled { ref topic, .. } if topic == CameraSettings::DEFAULT_COLOR),
            "{err}"
        );
        s.info = None;
        s.last_info_ns = None;
        s.last_color_ns = Some(2100 * ms);
        s.last_depth_ns = Some(2100 * ms);
        let err = cam.diagnose(&s, 2000 * ms, stamp_min, true, Duration::from_secs(2));
        assert!(err.to_string().contains(CameraSettings::DEFAULT_INFO), "{err}");
    }
}
