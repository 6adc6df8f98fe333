//! Foxglove well-known views of acr messages, JSON-encoded with their JSON Schemas: camera images
//! (`foxglove.RawImage`, rgb8 and 16UC1 depth), `foxglove.CameraCalibration`, hand and camera poses
//! as `foxglove.FrameTransform`, and the controller status as plain JSON for plots.

use acr_protocol::{ControllerStatus, Frame, Intrinsics, PlatformState, Pose, RgbImage};
use base64::Engine;
use serde_json::{json, Value};

/// Message encoding of every view channel.
pub const ENCODING: &str = "json";
/// Schema encoding of every view channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Depth is u16 little-endian per pixel on the wire, which is what Foxglove reads as 16UC1.
const DEPTH_ENCODING: &str = "16UC1";
const DEPTH_BYTES_PER_PIXEL: u32 = 2;
const RGB_ENCODING: &str = "rgb8";
const NS_PER_S: u64 = 1_000_000_000;

/// A view's kind: its schema name and JSON Schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewKind {
    RawImage,
    CameraCalibration,
    FrameTransform,
    ControllerStatus,
}

impl ViewKind {
    pub fn schema_name(self) -> &'static str {
        match self {
            ViewKind::RawImage => "foxglove.RawImage",
            ViewKind::CameraCalibration => "foxglove.CameraCalibration",
            ViewKind::FrameTransform => "foxglove.FrameTransform",
            ViewKind::ControllerStatus => "acr.ControllerStatusView",
        }
    }

    pub fn schema(self) -> Value {
        let time = json!({
            "type": "object",
            "properties": { "sec": { "type": "integer", "minimum": 0 }, "nsec": { "type": "integer", "minimum": 0 } }
        });
        let vector = |names: &[&str]| {
            let props: serde_json::Map<String, Value> =
                names.iter().map(|n| (n.to_string(), json!({ "type": "number" }))).collect();
            json!({ "type": "object", "properties": props })
        };
        let numbers =
            |n: usize| json!({ "type": "array", "items": { "type": "number" }, "minItems": n, "maxItems": n });
        let number_or_null = json!({ "type": ["number", "null"] });
        let (title, properties) = match self {
            ViewKind::RawImage => (
                "A raw image",
                json!({
                    "timestamp": time, "frame_id": { "type": "string" },
                    "width": { "type": "integer" }, "height": { "type": "integer" },
                    "encoding": { "type": "string" }, "step": { "type": "integer" },
                    "data": { "type": "string", "contentEncoding": "base64" }
                }),
            ),
            ViewKind::CameraCalibration => (
                "Camera calibration parameters",
                json!({
                    "timestamp": time, "frame_id": { "type": "string" },
                    "width": { "type": "integer" }, "height": { "type": "integer" },
                    "distortion_model": { "type": "string" },
                    "D": { "type": "array", "items": { "type": "number" } },
                    "K": numbers(9), "R": numbers(9), "P": numbers(12)
                }),
            ),
            ViewKind::FrameTransform => (
                "A transform between two reference frames in 3D space",
                json!({
                    "timestamp": time, "parent_frame_id": { "type": "string" }, "child_frame_id": { "type": "string" },
                    "translation": vector(&["x", "y", "z"]), "rotation": vector(&["x", "y", "z", "w"])
                }),
            ),
            ViewKind::ControllerStatus => (
                "acr controller status in people's units (mm, degrees)",
                json!({
                    "timestamp": time, "strategy": { "type": "string" }, "state": { "type": "string" },
                    "iteration": { "type": "integer" }, "afd_px": number_or_null,
                    "estimate_deg": number_or_null, "estimate_mm": number_or_null,
                    "rotation_bound_deg": number_or_null, "translation_bound_mm": number_or_null,
                    "motion_deg": number_or_null, "motion_mm": number_or_null, "message": { "type": "string" }
                }),
            ),
        };
        json!({ "title": self.schema_name(), "description": title, "type": "object", "properties": properties })
    }
}

/// One derived message: its topic, kind and JSON body.
pub struct View {
    pub topic: String,
    pub kind: ViewKind,
    pub body: Value,
}

/// Frame ids in Foxglove's transform tree, per rig. The hand tree (`home` → `hand`) and the
/// camera tree (`reference` → `camera`) stay apart: the hand-eye transform is never known.
pub fn frame_id(rig: &acr_protocol::RigId, frame: &str) -> String {
    format!("{rig}/{frame}")
}

fn time(stamp_ns: u64) -> Value {
    json!({ "sec": stamp_ns / NS_PER_S, "nsec": stamp_ns % NS_PER_S })
}

fn raw_image(frame: &Frame, encoding: &str, bytes_per_pixel: u32, data: &[u8]) -> Value {
    json!({
        "timestamp": time(frame.stamp_ns),
        "frame_id": frame_id(&frame.rig, "camera"),
        "width": frame.intrinsics.width,
        "height": frame.intrinsics.height,
        "encoding": encoding,
        "step": frame.intrinsics.width * bytes_per_pixel,
        "data": base64::engine::general_purpose::STANDARD.encode(data),
    })
}

fn calibration(frame: &Frame, k: &Intrinsics) -> Value {
    let model = if k.distortion.len() == 8 { "rational_polynomial" } else { "plumb_bob" };
    json!({
        "timestamp": time(frame.stamp_ns),
        "frame_id": frame_id(&frame.rig, "camera"),
        "width": k.width,
        "height": k.height,
        "distortion_model": model,
        "D": k.distortion,
        "K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    })
}

/// `parent_from_child` as a FrameTransform.
pub fn transform(stamp_ns: u64, parent: &str, child: &str, parent_from_child: &Pose) -> Value {
    let [x, y, z] = parent_from_child.translation;
    let [qx, qy, qz, qw] = parent_from_child.rotation_xyzw;
    json!({
        "timestamp": time(stamp_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": { "x": x, "y": y, "z": z },
        "rotation": { "x": qx, "y": qy, "z": qz, "w": qw },
    })
}

/// The camera's RGB and depth images and its calibration.
pub fn frame_views(frame: &Frame) -> Vec<View> {
    let rig = &frame.rig;
    let rgb = raw_image(frame, RGB_ENCODING, RgbImage::CHANNELS as u32, &frame.rgb.data);
    let mut views = vec![
        View { topic: format!("/{rig}/camera/rgb"), kind: ViewKind::RawImage, body: rgb },
        View {
            topic: format!("/{rig}/camera/calibration"),
            kind: ViewKind::CameraCalibration,
            body: calibration(frame, &frame.intrinsics),
        },
    ];
    if let Some(depth) = &frame.depth {
        let body = raw_image(frame, DEPTH_ENCODING, DEPTH_BYTES_PER_PIXEL, &depth.data);
        views.push(View { topic: format!("/{rig}/camera/depth"), kind: ViewKind::RawImage, body });
    }
    views
}

/// The platform's odometry: `home_from_hand`.
pub fn hand_view(state: &PlatformState) -> View {
    let rig = &state.rig;
    View {
        topic: format!("/{rig}/tf/hand"),
        kind: ViewKind::FrameTransform,
        body: transform(state.stamp_ns, &frame_id(rig, "home"), &frame_id(rig, "hand"), &state.hand_pose),
    }
}

/// The estimated camera pose (`ref_from_cur`) carried by a status.
pub fn camera_view(status: &ControllerStatus, ref_from_cur: &Pose) -> View {
    let rig = &status.rig;
    View {
        topic: format!("/{rig}/tf/camera"),
        kind: ViewKind::FrameTransform,
        body: transform(status.stamp_ns, &frame_id(rig, "reference"), &frame_id(rig, "camera"), ref_from_cur),
    }
}

/// The status in people's units, for plots.
pub fn status_view(s: &ControllerStatus) -> View {
    let deg = |p: &Option<Pose>| p.as_ref().map(|p| p.angle().to_degrees());
    let mm = |p: &Option<Pose>| p.as_ref().map(|p| p.distance() * 1e3);
    View {
        topic: format!("/{}/controller/status", s.rig),
        kind: ViewKind::ControllerStatus,
        body: json!({
            "timestamp": time(s.stamp_ns),
            "strategy": s.strategy,
            "state": s.state,
            "iteration": s.iteration,
            "afd_px": s.afd_px,
            "estimate_deg": deg(&s.estimate),
            "estimate_mm": mm(&s.estimate),
            "rotation_bound_deg": s.rotation_bound_rad.map(f64::to_degrees),
            "translation_bound_mm": s.translation_bound_m.map(|m| m * 1e3),
            "motion_deg": deg(&s.motion),
            "motion_mm": mm(&s.motion),
            "message": s.message,
        }),
    }
}
