//! `acr bench memory`: the resident memory of long-running agents while their clients come and
//! go. Through one `zenohd`: `--runs` `acr relocalize` processes one after the other against one
//! sim rig and one estimator, each after an `acr move` away; then `--ros-sessions` ROS 2 publisher
//! sessions one after the other (a node as rmw_zenoh lays it out, 640x480 rgb8 + 16UC1 + camera
//! info, Zenoh's shared memory on as by default), each until `acr camera --driver ros2` served a
//! capture of it. After each client the RSS and the shared-memory files mapped of every agent
//! and the router; an agent is flat when it grew at most `--limit-mib` from the first client to
//! the last (the first warms allocators and connections up). The router is shown, not judged:
//! it is zenohd's code, and maps the ROS 2 sessions' pools as any receiver with shared memory
//! would (a ROS 2 deployment's router is rmw_zenohd). `--shared-memory on` gives the
//! clients and the ROS 2 camera shared memory again: what they cost with it (Zenoh 1.10 keeps
//! every sender's pool mapped in each receiver for good).

use std::path::{Path, PathBuf};
use std::time::Duration;

use acr_net::SharedMemory;
use acr_protocol::keys::{self, AgentRole};
use acr_protocol::{AgentError, AgentId, CaptureRequest, Frame, RigId, PROTOCOL_VERSION};
use acr_ros2::drivers::image::{from_depth, from_intrinsics, from_rgb};
use acr_ros2::wire::msg::{CameraInfo, Header, Image};
use acr_ros2::{Graph, Node, NodeName, Qos, Ros2Config};
use clap::Args;

use crate::procs::{find_zenohd, rss_mib, run_acr, shm_files, wait_alive, Children, Router};
use crate::ros2_latency::BenchFrame;

// No doc comments on clap items without help text: clap would show them in --help.
#[allow(missing_docs)]
#[derive(Args, Debug)]
pub struct MemoryArgs {
    /// `acr relocalize` processes, one after the other, against one estimator.
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    /// ROS 2 publisher sessions, one after the other, each served once by the ROS 2 camera.
    #[arg(long, default_value_t = 50)]
    pub ros_sessions: usize,
    /// `--shared-memory` of the relocalize runs and the ROS 2 camera (default: theirs, off).
    #[arg(long, value_enum)]
    pub shared_memory: Option<SharedMemory>,
    /// The most an agent's RSS may grow from the first client to the last, MiB.
    #[arg(long, default_value_t = 50.0)]
    pub limit_mib: f64,
    /// The zenohd binary (default: on PATH, else ~/.cargo/bin/zenohd).
    #[arg(long)]
    pub zenohd: Option<PathBuf>,
    /// Write the samples as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

const RIG: &str = "mem";
const ROS_RIG: &str = "mem-ros";
const ESTIMATOR: &str = "e-mem";
/// A relocalization from the bench's offsets takes a few iterations; this is its bound.
const RUN_LIMIT: Duration = Duration::from_secs(180);
/// How long one ROS 2 session publishes (at 30 Hz) for a capture before the capture is asked again.
const CAPTURE_LIMIT: Duration = Duration::from_secs(5);
const CAPTURE_ATTEMPTS: usize = 3;
const FRAME_GAP: Duration = Duration::from_millis(33);

/// One process's memory after each client.
#[derive(Debug, serde::Serialize)]
struct Series {
    name: &'static str,
    /// An acr agent, held to the limit (the router is not).
    judged: bool,
    rss_mib: Vec<f64>,
    shm_files: Vec<usize>,
}

impl Series {
    fn new(name: &'static str) -> Series {
        Series { name, judged: name != "zenohd", rss_mib: Vec::new(), shm_files: Vec::new() }
    }

    fn sample(&mut self, children: &Children) -> anyhow::Result<()> {
        let pid = children.pid(self.name).ok_or_else(|| anyhow::anyhow!("{} is not running", self.name))?;
        self.rss_mib.push(rss_mib(pid).ok_or_else(|| anyhow::anyhow!("no RSS of {} in /proc", self.name))?);
        self.shm_files.push(shm_files(pid).map_or(0, |files| files.len()));
        Ok(())
    }

    /// RSS growth from the first sample to the last, MiB.
    fn growth(&self) -> f64 {
        match (self.rss_mib.first(), self.rss_mib.last()) {
            (Some(first), Some(last)) => last - first,
            _ => f64::NAN,
        }
    }

    fn line(&self) -> String {
        let first = self.rss_mib.first().copied().unwrap_or(f64::NAN);
        let last = self.rss_mib.last().copied().unwrap_or(f64::NAN);
        let max = self.rss_mib.iter().copied().fold(f64::NAN, f64::max);
        let files = |v: Option<&usize>| v.map(|n| n.to_string()).unwrap_or_else(|| "-".into());
        format!(
            "  {:<12} {first:8.1} {last:8.1} {max:8.1} {:+8.1}   {} -> {}{}",
            self.name,
            self.growth(),
            files(self.shm_files.first()),
            files(self.shm_files.last()),
            if self.judged { "" } else { "   (the router: shown, not judged)" }
        )
    }
}

fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// Run `acr ARGS` off the async threads; Ok(true) when it exited 0.
async fn acr(args: Vec<String>, router: &Router, log: &Path) -> anyhow::Result<bool> {
    let (router, log) = (Router { endpoint: router.endpoint.clone() }, log.to_path_buf());
    Ok(tokio::task::spawn_blocking(move || run_acr(&args, &router, &log, RUN_LIMIT)).await??.success())
}

/// One ROS 2 publisher session: a node of its own publishing a camera until the ROS 2 camera
/// served a capture of it, then closed. Ok(true) when a capture was served.
async fn ros_session(router: &Router, client: &zenoh::Session, frame: &BenchFrame) -> anyhow::Result<bool> {
    let session = router.session().await?;
    let graph = Graph::default();
    let node = Node::declare(&session, &graph, NodeName::new("bench_memory_camera")?).await?;
    let settings = Ros2Config::default().camera()?;
    let color = node.publisher::<Image>(&settings.color_topic, Qos::SENSOR_DATA).await?;
    let depth = node.publisher::<Image>(&settings.depth_topic, Qos::SENSOR_DATA).await?;
    let info = node.publisher::<CameraInfo>(&settings.info_topic, Qos::SENSOR_DATA).await?;
    let rig = RigId::new(ROS_RIG)?;
    let mut served = false;
    for _ in 0..CAPTURE_ATTEMPTS {
        let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig.clone(), after_motion: 0, with_depth: true };
        let (client, key) = (client.clone(), keys::camera_capture(&rig));
        let capture = tokio::spawn(async move {
            acr_net::query::<_, Frame, AgentError>(&client, &key, &req, CAPTURE_LIMIT + Duration::from_secs(5)).await
        });
        let until = tokio::time::Instant::now() + CAPTURE_LIMIT;
        while !capture.is_finished() && tokio::time::Instant::now() < until {
            let header = || Header::new(acr_protocol::now_ns(), "camera_color_optical_frame");
            color.put(&from_rgb(&frame.rgb, header())).await?;
            depth.put(&from_depth(&frame.depth, header())).await?;
            info.put(&from_intrinsics(&frame.intrinsics, header())).await?;
            tokio::time::sleep(FRAME_GAP).await;
        }
        match capture.await? {
            Ok(Ok(_)) => {
                served = true;
                break;
            }
            Ok(Err(e)) => tracing::debug!(error = %e, "capture refused; asking again"),
            Err(e) => tracing::debug!(error = %e, "capture unanswered; asking again"),
        }
    }
    drop((color, depth, info, node));
    session.close().await.map_err(|e| anyhow::anyhow!("closing the ROS 2 session: {e}"))?;
    Ok(served)
}

/// What `acr bench memory` measured; [`MemoryReport::ok`] says whether acr's agents stayed flat
/// and every client did its part.
#[derive(Debug, serde::Serialize)]
pub struct MemoryReport {
    runs: usize,
    ros_sessions: usize,
    shared_memory: &'static str,
    limit_mib: f64,
    converged: usize,
    moved: usize,
    served: usize,
    panics: usize,
    after_relocalize_runs: Vec<Series>,
    after_ros2_sessions: Vec<Series>,
    /// The agents' and clients' log, kept when something was wrong.
    log: Option<PathBuf>,
}

impl MemoryReport {
    /// acr's agents that grew past the limit.
    fn grown(&self) -> impl Iterator<Item = &Series> {
        self.after_relocalize_runs
            .iter()
            .chain(&self.after_ros2_sessions)
            .filter(|s| s.judged && (s.growth().is_nan() || s.growth() > self.limit_mib))
    }

    /// Whether acr's agents stayed within the limit.
    pub fn flat(&self) -> bool {
        self.grown().next().is_none()
    }

    /// Flat, every client done (moved, converged, served) and no panic anywhere.
    pub fn ok(&self) -> bool {
        self.flat()
            && self.converged == self.runs
            && self.moved == self.runs
            && self.served == self.ros_sessions
            && self.panics == 0
    }

    /// The report as JSON, the samples and the verdict included.
    pub fn write_json(&self, path: &Path) -> anyhow::Result<()> {
        let mut value = serde_json::to_value(self)?;
        value["flat"] = self.flat().into();
        std::fs::write(path, serde_json::to_string_pretty(&value)?)?;
        Ok(())
    }
}

impl std::fmt::Display for MemoryReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "memory: {} `acr relocalize` runs (each after an `acr move` away) against one estimator, then {} ROS 2 \
             publisher sessions served by `acr camera --driver ros2`; their shared memory {}",
            self.runs, self.ros_sessions, self.shared_memory
        )?;
        writeln!(
            f,
            "after each relocalize run:   first     last      max   growth (RSS MiB)   /dev/shm files first -> last"
        )?;
        for series in &self.after_relocalize_runs {
            writeln!(f, "{}", series.line())?;
        }
        writeln!(f, "after each ROS 2 session:")?;
        for series in &self.after_ros2_sessions {
            writeln!(f, "{}", series.line())?;
        }
        writeln!(
            f,
            "relocalize runs converged {}/{} (moves away {}/{}); ROS 2 sessions served {}/{}",
            self.converged, self.runs, self.moved, self.runs, self.served, self.ros_sessions
        )?;
        for s in self.grown() {
            writeln!(f, "  {} grew {:.1} MiB, over the limit of {} MiB", s.name, s.growth(), self.limit_mib)?;
        }
        writeln!(f, "panics in the agents' and clients' logs: {} (must be 0)", self.panics)?;
        writeln!(f, "acr's agents flat within {} MiB: {}", self.limit_mib, if self.flat() { "yes" } else { "no" })?;
        if let Some(log) = &self.log {
            writeln!(f, "the agents' log: {}", log.display())?;
        }
        Ok(())
    }
}

/// Run the benchmark: it starts its own `zenohd` and agents.
pub async fn run(args: &MemoryArgs) -> anyhow::Result<MemoryReport> {
    anyhow::ensure!(args.runs >= 2 && args.ros_sessions >= 2, "--runs and --ros-sessions must be at least 2");
    let dir = std::env::temp_dir().join(format!("acr-bench-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let log = dir.join("agents.log");
    // The flag only when given: without it each command opens as it does by default.
    let shm: Vec<String> = args.shared_memory.map(|s| strings(&["--shared-memory", s.as_str()])).unwrap_or_default();
    let mut children = Children::default();
    let router = Router::start(&mut children, &find_zenohd(args.zenohd.as_deref())?)?;
    children.acr_logged("sim", &strings(&["sim", "--rig", RIG]), &router, &log)?;
    children.acr_logged("estimator", &strings(&["estimator", "--id", ESTIMATOR]), &router, &log)?;
    let camera = [strings(&["camera", "--driver", "ros2", "--rig", ROS_RIG, "--no-platform"]), shm.clone()].concat();
    children.acr_logged("ros2-camera", &camera, &router, &log)?;
    let session = router.session().await?;
    let (rig, ros_rig) = (RigId::new(RIG)?, RigId::new(ROS_RIG)?);
    wait_alive(&session, &mut children, AgentRole::Platform, &AgentId::from(&rig)).await?;
    wait_alive(&session, &mut children, AgentRole::Estimator, &AgentId::from_static(ESTIMATOR)).await?;
    wait_alive(&session, &mut children, AgentRole::Camera, &AgentId::from(&ros_rig)).await?;
    let reference = dir.join("ref.png").display().to_string();
    anyhow::ensure!(
        acr(strings(&["capture", "--rig", RIG, "--out", &reference]), &router, &log).await?,
        "the reference capture failed (log: {})",
        log.display()
    );
    tracing::info!(runs = args.runs, ros_sessions = args.ros_sessions, "clients coming and going");

    let mut relocalize_series = [Series::new("estimator"), Series::new("sim"), Series::new("zenohd")];
    let (mut converged, mut moved) = (0usize, 0usize);
    for i in 0..args.runs {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        let away = [
            strings(&["move", "--rig", RIG, "--axis", "1,1,0"]),
            vec![
                "--rotate-deg".into(),
                format!("{}", 3.0 * s),
                "--translate-mm".into(),
                format!("{},{},20", 30.0 * s, -15.0 * s),
            ],
        ]
        .concat();
        moved += usize::from(acr(away, &router, &log).await?);
        let relocalize = [strings(&["relocalize", "--rig", RIG, "--reference", &reference]), shm.clone()].concat();
        converged += usize::from(acr(relocalize, &router, &log).await?);
        children.check()?;
        for series in &mut relocalize_series {
            series.sample(&children)?;
        }
        tracing::info!(run = i + 1, converged, "relocalize run done");
    }

    let frame = BenchFrame::new(640, 480);
    let mut ros_series = [Series::new("ros2-camera"), Series::new("zenohd")];
    let mut served = 0usize;
    for i in 0..args.ros_sessions {
        served += usize::from(ros_session(&router, &session, &frame).await?);
        children.check()?;
        for series in &mut ros_series {
            series.sample(&children)?;
        }
        tracing::info!(session = i + 1, served, "ROS 2 session done");
    }
    session.close().await.map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;

    // Every client's and agent's standard error is in the log: a panic anywhere, even in a
    // Zenoh thread at exit with the exit code still 0, is counted.
    let panics = std::fs::read_to_string(&log).map_or(0, |text| text.matches("panicked at").count());
    let mut report = MemoryReport {
        runs: args.runs,
        ros_sessions: args.ros_sessions,
        // The clients' default, unless told.
        shared_memory: args.shared_memory.unwrap_or(SharedMemory::Off).as_str(),
        limit_mib: args.limit_mib,
        converged,
        moved,
        served,
        panics,
        after_relocalize_runs: relocalize_series.into(),
        after_ros2_sessions: ros_series.into(),
        log: None,
    };
    if report.ok() {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        report.log = Some(log);
    }
    Ok(report)
}
