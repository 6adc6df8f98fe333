//! acr seen from ROS 2 tools while a job runs (`--ros2` on `acr relocalize`, `acr controller`
//! and `acr demo`): a node `acr_controller_<rig>` publishing, under `/acr/<rig>/` (a rig id's
//! `-` written `_`):
//!
//! | topic | type | what |
//! | --- | --- | --- |
//! | `reference` | sensor_msgs/Image (rgb8) | the job's reference image, frame `acr_reference` |
//! | `frame` | sensor_msgs/Image (rgb8) | the latest frame captured, frame `acr_camera` |
//! | `estimate` | geometry_msgs/PoseStamped | `ref_from_cur`: the current camera in the reference camera's frame `acr_reference` (OpenCV axes: x right, y down, z forward) |
//! | `status` | diagnostic_msgs/DiagnosticArray | the controller's state, iteration, AFD, bounds, motion |
//!
//! Images are encoded only while somebody subscribes; the reference goes out again with every
//! frame, so a viewer that joins mid-job gets it too. Best effort: a failed publication is
//! logged, never a reason to stop a job.

use acr_protocol::sync::lock;
use acr_protocol::{ControllerStatus, Estimate, Frame, JobState, RgbImage, RigId};
use thiserror::Error;

use crate::drivers::image::from_rgb;
use crate::wire::keys::NameError;
use crate::wire::msg::{DiagnosticArray, DiagnosticStatus, Header, Image, KeyValue, Pose, PoseStamped};
use crate::wire::node::{Graph, Node, NodeError, Publisher};
use crate::{NodeName, Qos, TopicName};

/// The TF frame of the reference camera (the estimate's frame).
pub const REFERENCE_FRAME: &str = "acr_reference";
/// The TF frame of the current camera.
pub const CAMERA_FRAME: &str = "acr_camera";

/// Why the monitor did not start.
#[derive(Debug, Error)]
pub enum MonitorError {
    /// The node's or a topic's name cannot be made from the rig id.
    #[error(transparent)]
    Name(#[from] NameError),
    /// Declaring the node or a publisher failed.
    #[error(transparent)]
    Node(#[from] NodeError),
}

/// The node publishing one job's reference, frames, estimates and statuses.
pub struct Monitor {
    rig: RigId,
    reference_image: std::sync::Mutex<Option<RgbImage>>,
    _node: Node,
    reference: Publisher<Image>,
    frame: Publisher<Image>,
    estimate: Publisher<PoseStamped>,
    status: Publisher<DiagnosticArray>,
}

fn warn_on(what: &str, r: Result<(), NodeError>) {
    if let Err(e) = r {
        tracing::warn!(error = %e, "ROS 2 {what} not published");
    }
}

impl Monitor {
    /// Declare the node `acr_controller_<rig>` in `graph` and its four publishers.
    pub async fn start(session: &zenoh::Session, graph: &Graph, rig: &RigId) -> Result<Monitor, MonitorError> {
        let node = Node::declare(session, graph, NodeName::for_agent("acr_controller", rig.as_str())?).await?;
        let base = format!("acr/{}", rig.as_str().replace('-', "_"));
        let topic = |leaf: &str| TopicName::new(&format!("{base}/{leaf}"), node.namespace());
        let reliable = Qos::reliable(10);
        Ok(Monitor {
            rig: rig.clone(),
            reference_image: std::sync::Mutex::new(None),
            reference: node.publisher(&topic("reference")?, reliable).await?,
            frame: node.publisher(&topic("frame")?, reliable).await?,
            estimate: node.publisher(&topic("estimate")?, reliable).await?,
            status: node.publisher(&topic("status")?, reliable).await?,
            _node: node,
        })
    }

    /// The job's reference: published now and with every frame.
    pub async fn reference(&self, image: &RgbImage) {
        *lock(&self.reference_image) = Some(image.clone());
        self.publish_reference().await;
    }

    async fn publish_reference(&self) {
        let image = lock(&self.reference_image).clone();
        if let (Some(image), true) = (image, self.reference.matched().await) {
            let msg = from_rgb(&image, Header::new(acr_protocol::now_ns(), REFERENCE_FRAME));
            warn_on("reference", self.reference.put(&msg).await);
        }
    }

    /// A frame captured: published if anybody subscribes, and the reference again.
    pub async fn frame(&self, frame: &Frame) {
        if self.frame.matched().await {
            let msg = from_rgb(&frame.rgb, Header::new(frame.stamp_ns, CAMERA_FRAME));
            warn_on("frame", self.frame.put(&msg).await);
        }
        self.publish_reference().await;
    }

    /// An estimate, `ref_from_cur`, stamped `stamp_ns`.
    pub async fn estimate(&self, estimate: &Estimate, stamp_ns: u64) {
        let msg = PoseStamped {
            header: Header::new(stamp_ns, REFERENCE_FRAME),
            pose: Pose::from_isometry(&estimate.ref_from_cur.to_isometry()),
        };
        warn_on("estimate", self.estimate.put(&msg).await);
    }

    /// A controller status, as [`diagnostics`].
    pub async fn status(&self, s: &ControllerStatus) {
        warn_on("status", self.status.put(&diagnostics(&self.rig, s)).await);
    }
}

/// A controller status as one diagnostic: level by state, key/values people read.
pub fn diagnostics(rig: &RigId, s: &ControllerStatus) -> DiagnosticArray {
    let level = match s.state {
        JobState::Failed => DiagnosticStatus::ERROR,
        JobState::WaitingForEstimator => DiagnosticStatus::WARN,
        _ if s.message.starts_with("waiting") => DiagnosticStatus::WARN,
        _ => DiagnosticStatus::OK,
    };
    let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
    let opt = |v: Option<f64>, f: fn(f64) -> String| v.map(f).unwrap_or_else(|| "-".into());
    let pose = |p: &Option<acr_protocol::Pose>| {
        p.map(|p| format!("{:.3} deg, {:.2} mm", p.angle().to_degrees(), p.distance() * 1e3))
            .unwrap_or_else(|| "-".into())
    };
    let state = serde_plain(&s.state);
    DiagnosticArray {
        header: Header::new(s.stamp_ns, ""),
        status: vec![DiagnosticStatus {
            level,
            name: format!("acr/{rig}"),
            message: s.message.clone(),
            hardware_id: rig.to_string(),
            values: vec![
                kv("state", state),
                kv("strategy", s.strategy.clone()),
                kv("iteration", s.iteration.to_string()),
                kv("afd_px", opt(s.afd_px, |v| format!("{v:.3}"))),
                kv("estimate", pose(&s.estimate)),
                kv("rotation_bound_deg", opt(s.rotation_bound_rad, |v| format!("{:.3}", v.to_degrees()))),
                kv("translation_bound_mm", opt(s.translation_bound_m, |v| format!("{:.2}", v * 1e3))),
                kv("motion", pose(&s.motion)),
            ],
        }],
    }
}

/// The wire name of a job state (`moving`, `converged`, ...).
fn serde_plain(state: &JobState) -> String {
    serde_json::to_value(state).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_reads_as_key_values() {
        let s = ControllerStatus {
            v: 1,
            rig: RigId::from_static("r-1"),
            stamp_ns: 5,
            job: 1,
            strategy: "acr-d".into(),
            state: JobState::WaitingForEstimator,
            iteration: 3,
            afd_px: Some(1.23456),
            estimate: None,
            rotation_bound_rad: Some(0.1),
            translation_bound_m: None,
            motion: None,
            message: "no estimator".into(),
        };
        let d = diagnostics(&s.rig, &s);
        let st = &d.status[0];
        assert_eq!((st.level, st.name.as_str()), (DiagnosticStatus::WARN, "acr/r-1"));
        let get = |k: &str| st.values.iter().find(|kv| kv.key == k).map(|kv| kv.value.clone()).unwrap();
        assert_eq!(get("state"), "waiting_for_estimator");
        assert_eq!(get("afd_px"), "1.235");
        assert_eq!(get("translation_bound_mm"), "-");
    }
}
