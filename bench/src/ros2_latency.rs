//! `acr bench ros2`: how long a 640x480 RGB + depth frame takes from ROS 2 topics to an acr
//! frame through `zenohd`, against the plain Zenoh path of the same bytes. The ROS path: a ROS 2
//! publisher (acr-ros2's, as rmw_zenoh lays it out) puts rgb8 colour, 16UC1 depth and camera_info
//! with the stamp of now; `acr camera --driver ros2`'s driver ([`RosCamera`], asked for a capture
//! just before) receives them, pairs them by stamp and converts them to acr's images and
//! intrinsics; the time is from the stamp to the capture in hand. The plain path: the same 1.5 MB
//! put raw on one key, the time from the put to the subscriber's callback holding the bytes. The
//! receiving session has no shared memory, as `acr camera --driver ros2`'s (`--shared-memory on`
//! gives it).
//! Both through the same router, interleaved; the difference of the medians is what ROS 2 adds.

use std::process::ExitCode;
use std::sync::mpsc;
use std::time::Duration;

use acr_camera::Acknowledged;
use acr_net::SharedMemory;
use acr_ros2::drivers::camera::{CameraSettings, RosCamera};
use acr_ros2::drivers::image::{from_depth, from_intrinsics, from_rgb};
use acr_ros2::wire::msg::{CameraInfo, Header, Image};
use acr_ros2::Ros2Config;
use acr_ros2::{Graph, Node, NodeName, Qos};
use clap::Args;

use crate::median;
use crate::procs::{find_zenohd, Children, Router};

// No doc comments on clap items without help text: clap would show them in --help.
#[allow(missing_docs)]
#[derive(Args, Debug)]
pub struct Ros2LatencyArgs {
    /// Frames per path.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// The zenohd binary (default: on PATH, else ~/.cargo/bin/zenohd).
    #[arg(long)]
    pub zenohd: Option<std::path::PathBuf>,
    /// Write the figures as JSON.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
    /// Shared memory of the receiving session: off, as `acr camera --driver ros2` opens, or on.
    #[arg(long, value_enum, default_value = "off")]
    pub shared_memory: SharedMemory,
}

/// Pause between frames, so one frame's traffic is gone before the next (30 Hz is 33 ms).
const GAP: Duration = Duration::from_millis(30);
/// Longest a frame may take before it counts as lost.
const FRAME_LIMIT: Duration = Duration::from_secs(1);

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// What a benchmark's ROS 2 camera publishes: a patterned colour image, depth from 0.5 to 3.5 m
/// and a pinhole model of ~554 px (a RealSense's 640x480 colour).
pub(crate) struct BenchFrame {
    pub rgb: acr_protocol::RgbImage,
    pub depth: acr_protocol::DepthImage,
    pub intrinsics: acr_protocol::Intrinsics,
}

impl BenchFrame {
    pub fn new(w: u32, h: u32) -> BenchFrame {
        let rgb =
            acr_protocol::RgbImage { width: w, height: h, data: (0..w * h * 3).map(|i| (i % 251) as u8).collect() };
        let values: Vec<u16> = (0..w * h).map(|i| 500 + (i % 3000) as u16).collect();
        let depth = acr_protocol::DepthImage::from_values(w, h, 1000.0, &values);
        let intrinsics = acr_protocol::Intrinsics {
            fx: 554.0,
            fy: 554.0,
            cx: f64::from(w) / 2.0,
            cy: f64::from(h) / 2.0,
            width: w,
            height: h,
            distortion: vec![],
        };
        BenchFrame { rgb, depth, intrinsics }
    }
}

/// Run the benchmark: it starts its own `zenohd`.
pub async fn run(args: &Ros2LatencyArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.frames >= 10, "--frames must be at least 10");
    let mut children = Children::default();
    let router = Router::start(&mut children, &find_zenohd(args.zenohd.as_deref())?)?;
    // acr's side opens as `acr camera --driver ros2` does (without shared memory) unless told.
    let (publisher, subscriber) = (router.session().await?, router.session_with(args.shared_memory).await?);
    let graph = Graph::default();
    let ros2 = Ros2Config::default();
    let settings = CameraSettings { stall_timeout: FRAME_LIMIT, ..ros2.camera()? };
    let pub_node = Node::declare(&publisher, &graph, NodeName::new("bench_camera")?).await?;
    let color = pub_node.publisher::<Image>(&settings.color_topic, Qos::SENSOR_DATA).await?;
    let depth = pub_node.publisher::<Image>(&settings.depth_topic, Qos::SENSOR_DATA).await?;
    let info = pub_node.publisher::<CameraInfo>(&settings.info_topic, Qos::SENSOR_DATA).await?;
    let sub_node = Node::declare(&subscriber, &graph, NodeName::new("bench_acr")?).await?;
    let camera = std::sync::Arc::new(RosCamera::subscribe(&sub_node, settings).await?);

    let (w, h) = (args.width, args.height);
    let BenchFrame { rgb, depth: depth_img, intrinsics: k } = BenchFrame::new(w, h);

    // The plain path: raw bytes on one key, the send time in the first 8 bytes.
    let plain_key = "acr/bench/ros2/plain";
    let (tx, rx) = mpsc::channel::<u64>();
    let _plain_sub = subscriber
        .declare_subscriber(plain_key)
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            let mut stamp = [0u8; 8];
            stamp.copy_from_slice(&bytes[..8]);
            let _ = tx.send(acr_protocol::now_ns().saturating_sub(u64::from_le_bytes(stamp)));
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let plain_pub = publisher.declare_publisher(plain_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut raw = [rgb.data.as_slice(), depth_img.data.as_slice()].concat();
    // Declarations must reach the router before the first frame counts.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let (mut ros_ms, mut plain_ms, mut lost, mut plain_lost) = (Vec::new(), Vec::new(), 0usize, 0usize);
    for i in 0..args.frames + 5 {
        // ROS 2 path: ask first, then publish the frame stamped now.
        let cam = camera.clone();
        let capture = tokio::task::spawn_blocking(move || {
            let c = cam.capture_after(&Acknowledged::default(), true);
            (acr_protocol::now_ns(), c)
        });
        tokio::time::sleep(Duration::from_millis(2)).await;
        let stamp = acr_protocol::now_ns();
        color.put(&from_rgb(&rgb, Header::new(stamp, "cam"))).await?;
        depth.put(&from_depth(&depth_img, Header::new(stamp, "cam"))).await?;
        info.put(&from_intrinsics(&k, Header::new(stamp, "cam"))).await?;
        let (done, captured) = capture.await?;
        // Puts are best effort (as rmw_zenoh's keep-last ones): a frame Zenoh dropped under the
        // burst is counted, not timed; a live camera's next frame would follow it.
        let captured = match captured {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::debug!(frame = i, error = %e, "frame lost");
                lost += 1;
                anyhow::ensure!(lost <= args.frames / 10, "{lost} frames lost; last: {e}");
                None
            }
        };
        if let Some(c) = &captured {
            anyhow::ensure!(c.stamp_ns == Some(stamp), "frame {i}: an older frame was served");
        }
        tokio::time::sleep(GAP).await;
        // The plain path, the same bytes.
        raw[..8].copy_from_slice(&acr_protocol::now_ns().to_le_bytes());
        plain_pub.put(raw.clone()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
        let plain = rx.recv_timeout(FRAME_LIMIT).ok();
        if plain.is_none() {
            plain_lost += 1;
            anyhow::ensure!(plain_lost <= args.frames / 10, "{plain_lost} plain frames lost");
        }
        // The first frames warm up connections and allocators.
        if i >= 5 {
            if captured.is_some() {
                ros_ms.push(done.saturating_sub(stamp) as f64 / 1e6);
            }
            if let Some(plain) = plain {
                plain_ms.push(plain as f64 / 1e6);
            }
        }
        tokio::time::sleep(GAP).await;
    }
    children.check()?;
    let (ros_med, plain_med) = (median(ros_ms.clone()), median(plain_ms.clone()));
    let (ros_p99, plain_p99) = (quantile(ros_ms, 0.99), quantile(plain_ms, 0.99));
    let shm = args.shared_memory.as_str();
    println!(
        "ROS 2 topic -> acr frame through zenohd, {}x{} RGB + depth, {} frames, acr's shared memory {shm}",
        w, h, args.frames
    );
    println!("                         median     p99  (ms)");
    println!("  ROS 2 (rmw_zenoh)    {ros_med:8.2} {ros_p99:7.2}");
    println!("  plain Zenoh          {plain_med:8.2} {plain_p99:7.2}");
    println!("  added by ROS 2       {:8.2}", ros_med - plain_med);
    println!("  frames lost (dropped under congestion, not timed): ROS 2 {lost}, plain {plain_lost}");
    if let Some(path) = &args.json {
        let v = serde_json::json!({
            "frames": args.frames, "width": w, "height": h, "shared_memory": shm,
            "ros2_median_ms": ros_med, "ros2_p99_ms": ros_p99,
            "plain_median_ms": plain_med, "plain_p99_ms": plain_p99,
            "added_median_ms": ros_med - plain_med, "ros2_frames_lost": lost, "plain_frames_lost": plain_lost,
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)?;
    }
    for s in [publisher, subscriber] {
        s.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(ExitCode::SUCCESS)
}
