//! ROS 2 wire compatibility, judged by implementations acr did not write: acr's CDR, RIHS01 type
//! hashes and GIDs against Python's rosbags and xxhash, from the venv `ops/setup.sh --tests` makes.
//! No network: one Python process per test, killed when its test ends.

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message
mod support;

use std::io::Write;
use std::process::Stdio;
use std::time::Duration;

use acr_ros2::wire::keys;
use acr_ros2::wire::msg::*;
use acr_ros2::RosMessage;
use support::*;

fn hex(b: &[u8]) -> String {
    b.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
}

/// Run tests/ros2/compat.py on `request`, bounded to 60 s.
fn compat(request: &serde_json::Value) -> serde_json::Value {
    let mut child = ros_python()
        .arg(ros_script("compat.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python");
    child.stdin.take().unwrap().write_all(request.to_string().as_bytes()).unwrap();
    let out = finish(child, Duration::from_secs(60));
    assert!(out.status.success(), "compat.py: {}", describe(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn header(sec: i32, frame: &str) -> Header {
    Header { stamp: Time { sec, nanosec: 123_456_789 }, frame_id: frame.into() }
}

fn transform(child: &str, x: f64) -> TransformStamped {
    TransformStamped {
        header: header(1_700_000_001, "base_link"),
        child_frame_id: child.into(),
        transform: Pose {
            position: Vector3 { x, y: -0.25, z: 1e-9 },
            orientation: Quaternion { x: 0.5, y: -0.5, z: 0.5, w: 0.5 },
        },
    }
}

/// Every message type acr speaks, with awkward content: odd lengths that force padding, a
/// padded image row (`step` > width * channels), both distortion models, nested sequences.
fn cases() -> Vec<(&'static str, Vec<u8>)> {
    let image = Image {
        header: header(1_700_000_000, "camera_color_optical_frame"),
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 10,
        data: (0..20).collect(),
    };
    let depth = Image {
        encoding: "16UC1".into(),
        step: 6,
        data: vec![0xe8, 0x03, 0, 0, 0xff, 0xff, 1, 2, 3, 4, 5, 6],
        ..image.clone()
    };
    let info = |model: &str, d: Vec<f64>| CameraInfo {
        header: header(1_700_000_000, "cam"),
        height: 480,
        width: 640,
        distortion_model: model.into(),
        d,
        k: [554.3, 0.0, 320.5, 0.0, 554.1, 240.5, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [554.3, 0.0, 320.5, 0.0, 0.0, 554.1, 240.5, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 1,
        roi: RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: true },
    };
    let status = DiagnosticStatus {
        level: DiagnosticStatus::WARN,
        name: "acr/r1".into(),
        message: "moving".into(),
        hardware_id: "r1".into(),
        values: vec![
            KeyValue { key: "afd_px".into(), value: "1.25".into() },
            KeyValue { key: "iteration".into(), value: "3".into() },
        ],
    };
    vec![
        (Header::TYPE, header(7, "x").encode().unwrap()),
        (StringMsg::TYPE, StringMsg { data: "Hello World: 3".into() }.encode().unwrap()),
        (Image::TYPE, image.encode().unwrap()),
        (Image::TYPE, depth.encode().unwrap()),
        (CameraInfo::TYPE, info("plumb_bob", vec![0.1, -0.2, 0.001, 0.002, 0.03]).encode().unwrap()),
        (
            CameraInfo::TYPE,
            info("rational_polynomial", vec![0.1, -0.2, 0.001, 0.002, 0.03, 0.4, 0.5, 0.6]).encode().unwrap(),
        ),
        (
            CompressedImage::TYPE,
            CompressedImage { header: header(5, "c"), format: "png".into(), data: vec![0x89, b'P', b'N', b'G', 1] }
                .encode()
                .unwrap(),
        ),
        (
            PoseStamped::TYPE,
            PoseStamped { header: header(9, "base_link"), pose: transform("x", 0.5).transform }.encode().unwrap(),
        ),
        (TransformStamped::TYPE, transform("tool0", 0.125).encode().unwrap()),
        (
            TFMessage::TYPE,
            TFMessage { transforms: vec![transform("link_1", 1.0), transform("tool0", 2.0)] }.encode().unwrap(),
        ),
        (TFMessage::TYPE, TFMessage::default().encode().unwrap()),
        (DiagnosticStatus::TYPE, status.encode().unwrap()),
        (
            DiagnosticArray::TYPE,
            DiagnosticArray { header: header(3, ""), status: vec![status.clone(), DiagnosticStatus::default()] }
                .encode()
                .unwrap(),
        ),
    ]
}

/// Decode `bytes` as the message type named `type_name`, and encode it again.
fn acr_round_trip(type_name: &str, bytes: &[u8]) -> Vec<u8> {
    fn again<M: RosMessage>(b: &[u8]) -> Vec<u8> {
        M::decode(b).unwrap_or_else(|e| panic!("{}: {e}", M::TYPE)).encode().unwrap()
    }
    match type_name {
        Header::TYPE => again::<Header>(bytes),
        StringMsg::TYPE => again::<StringMsg>(bytes),
        Image::TYPE => again::<Image>(bytes),
        CameraInfo::TYPE => again::<CameraInfo>(bytes),
        CompressedImage::TYPE => again::<CompressedImage>(bytes),
        PoseStamped::TYPE => again::<PoseStamped>(bytes),
        TransformStamped::TYPE => again::<TransformStamped>(bytes),
        TFMessage::TYPE => again::<TFMessage>(bytes),
        DiagnosticStatus::TYPE => again::<DiagnosticStatus>(bytes),
        DiagnosticArray::TYPE => again::<DiagnosticArray>(bytes),
        other => panic!("no case for {other}"),
    }
}

/// acr's CDR is rosbags' CDR, both ways: rosbags decodes every payload acr writes to the values
/// acr put in and writes back the very same bytes; the big-endian form rosbags writes decodes in
/// acr to the same message. The pinned RIHS01 hashes are rosbags' hashes, and GIDs are the
/// XXH3-128 Python's xxhash computes from the same tokens.
#[test]
fn acr_cdr_hashes_and_gids_are_those_of_rosbags_and_xxhash() {
    let cases = cases();
    let node = keys::NodeIdentity {
        domain: keys::Domain::new(17).unwrap(),
        distro: keys::Distro::Jazzy,
        zid: "16a25e588aeb51c11d8c2340714f13f".into(),
        node_id: 4,
        namespace: keys::Namespace::new("/robot1").unwrap(),
        name: keys::NodeName::new("acr_camera_r1").unwrap(),
    };
    let topic = keys::TopicName::from_static("/camera/color/image_raw");
    let tokens = vec![
        node.node_token(),
        node.endpoint_token::<Image>(5, keys::EndpointKind::Subscription, &topic, keys::Qos::SENSOR_DATA),
        node.endpoint_token::<TFMessage>(
            6,
            keys::EndpointKind::Publisher,
            &keys::TopicName::from_static("/tf"),
            keys::Qos::reliable(100),
        ),
    ];
    let hashes = [
        (Header::TYPE, Header::TYPE_HASH),
        (StringMsg::TYPE, StringMsg::TYPE_HASH),
        (Image::TYPE, Image::TYPE_HASH),
        (CameraInfo::TYPE, CameraInfo::TYPE_HASH),
        (CompressedImage::TYPE, CompressedImage::TYPE_HASH),
        (PoseStamped::TYPE, PoseStamped::TYPE_HASH),
        (TransformStamped::TYPE, TransformStamped::TYPE_HASH),
        (TFMessage::TYPE, TFMessage::TYPE_HASH),
        (DiagnosticStatus::TYPE, DiagnosticStatus::TYPE_HASH),
        (DiagnosticArray::TYPE, DiagnosticArray::TYPE_HASH),
    ];
    let request = serde_json::json!({
        "cases": cases.iter().map(|(t, b)| serde_json::json!({"type": t, "hex": hex(b)})).collect::<Vec<_>>(),
        "types": hashes.iter().map(|(t, _)| t).collect::<Vec<_>>(),
        "tokens": tokens,
    });
    let answer = compat(&request);
    for (i, (type_name, bytes)) in cases.iter().enumerate() {
        let got = &answer["cases"][i];
        assert_eq!(
            got["reencoded"].as_str().unwrap(),
            hex(bytes),
            "case {i} ({type_name}): rosbags writes other bytes"
        );
        let big = unhex(got["big_endian"].as_str().unwrap());
        assert_eq!(big[..2], [0, 0], "rosbags wrote big endian");
        assert_eq!(hex(&acr_round_trip(type_name, &big)), hex(bytes), "case {i} ({type_name}) read from big endian");
    }
    // The values rosbags read are the ones acr wrote.
    let image = &answer["cases"][2]["value"];
    assert_eq!((image["width"].as_u64(), image["step"].as_u64()), (Some(3), Some(10)));
    assert_eq!(image["encoding"], "rgb8");
    assert_eq!(image["data"].as_str().unwrap(), hex(&(0..20).collect::<Vec<u8>>()));
    assert_eq!(image["header"]["frame_id"], "camera_color_optical_frame");
    assert_eq!(image["header"]["stamp"]["nanosec"], 123_456_789);
    let rational = &answer["cases"][5]["value"];
    assert_eq!(rational["distortion_model"], "rational_polynomial");
    assert_eq!(rational["d"].as_array().unwrap().len(), 8);
    assert_eq!(rational["k"][2].as_f64(), Some(320.5));
    assert_eq!(rational["roi"]["do_rectify"], 1);
    let tf = &answer["cases"][9]["value"]["transforms"];
    assert_eq!(tf[1]["child_frame_id"], "tool0");
    assert_eq!(tf[1]["transform"]["translation"]["x"].as_f64(), Some(2.0));
    assert_eq!(tf[1]["transform"]["rotation"]["y"].as_f64(), Some(-0.5));
    let diag = &answer["cases"][12]["value"]["status"][0];
    assert_eq!(diag["values"][0]["key"], "afd_px");
    assert_eq!(diag["level"], 1);
    for (type_name, pinned) in hashes {
        assert_eq!(answer["hashes"][type_name].as_str(), Some(pinned), "{type_name}");
    }
    for token in &tokens {
        assert_eq!(answer["gids"][token].as_str().unwrap(), hex(&keys::gid(token)), "{token}");
    }
}
