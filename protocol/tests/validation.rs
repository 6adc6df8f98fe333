//! Golden bytes and every validation error of the decoder, one test each.

use acr_protocol::*;

fn small_frame() -> Frame {
    Frame {
        v: PROTOCOL_VERSION,
        rig: RigId::from_static("r1"),
        seq: 7,
        stamp_ns: 1_000_000_000,
        after_motion: 3,
        intrinsics: Intrinsics { fx: 500.0, fy: 500.0, cx: 1.0, cy: 0.5, width: 2, height: 1, distortion: vec![] },
        rgb: RgbImage { width: 2, height: 1, data: vec![1, 2, 3, 4, 5, 6] },
        depth: Some(DepthImage::from_values(2, 1, 5000.0, &[5000, 0])),
    }
}

fn motion() -> MotionCommand {
    MotionCommand {
        v: PROTOCOL_VERSION,
        rig: RigId::from_static("r1"),
        id: 42,
        job: 7,
        epoch: 1000,
        hand_motion: Pose { translation: [0.1, -0.05, 0.25], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        secret: LeaseSecret::from_bytes([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]),
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A change of these bytes is a wire-format change: bump PROTOCOL_VERSION and update
/// docs/protocol.md (whose worked example is the MotionCommand below) together with this test.
#[test]
fn golden_frame_bytes() {
    assert_eq!(
        hex(&encode(&small_frame())),
        "a8617603637269676272316373657107687374616d705f6e731a3b9aca006c61667465725f6d6f74696f6e036a69\
         6e7472696e73696373a7626678f95fd0626679f95fd0626378f93c00626379f93800657769647468026668656967\
         6874016a646973746f7274696f6e8063726762a36577696474680266686569676874016464617461460102030405\
         06656465707468a4657769647468026668656967687401657363616c65f96ce264646174614488130000"
            .replace(char::is_whitespace, "")
    );
}

#[test]
fn golden_motion_command_bytes() {
    assert_eq!(
        hex(&encode(&motion())),
        "a761760363726967627231626964182a636a6f62076565706f63681903e86b68616e645f6d6f74696f6ea26b7472616e73\
         6c6174696f6e83fb3fb999999999999afbbfa999999999999af934006d726f746174696f6e5f78797a7784f90000f90000\
         f90000f93c006673656372657478203030303130323033303430353036303730383039306130623063306430653066"
            .replace(char::is_whitespace, "")
    );
}

fn invalid<T: Message + std::fmt::Debug>(msg: &T) -> ValidationError {
    match decode::<T>(&encode(msg)) {
        Err(DecodeError::Invalid { source, .. }) => source,
        other => panic!("expected a validation error, got {other:?}"),
    }
}

#[test]
fn unknown_version_is_refused() {
    let mut f = small_frame();
    f.v = 4;
    assert_eq!(decode::<Frame>(&encode(&f)), Err(DecodeError::UnknownVersion { found: 4, supported: 3 }));
    f.v = 1;
    assert_eq!(
        decode::<Frame>(&encode(&f)),
        Err(DecodeError::UnknownVersion { found: 1, supported: 3 }),
        "a v1 peer is refused: it knows no leases"
    );
    f.v = 2;
    assert_eq!(
        decode::<Frame>(&encode(&f)),
        Err(DecodeError::UnknownVersion { found: 2, supported: 3 }),
        "a v2 peer is refused: it knows no lease secrets"
    );
}

#[test]
fn empty_and_truncated_are_refused() {
    assert_eq!(decode::<Frame>(&[]), Err(DecodeError::Empty));
    let bytes = encode(&small_frame());
    assert_eq!(decode::<Frame>(&bytes[..bytes.len() - 1]), Err(DecodeError::Truncated));
    assert_eq!(decode::<Frame>(&bytes[..2]), Err(DecodeError::Truncated));
}

#[test]
fn trailing_bytes_are_refused() {
    let mut bytes = encode(&motion());
    bytes.extend_from_slice(&[0, 0]);
    assert_eq!(decode::<MotionCommand>(&bytes), Err(DecodeError::TrailingBytes { count: 2 }));
}

#[test]
fn non_map_and_missing_version_are_malformed() {
    assert!(matches!(decode::<Frame>(&[0x82, 0x01, 0x02]), Err(DecodeError::Malformed { .. })));
    // {"x": 1}: a map whose first key is not "v".
    assert!(matches!(decode::<Frame>(&[0xa1, 0x61, b'x', 0x01]), Err(DecodeError::Malformed { .. })));
    // The right version but the wrong message type.
    assert!(matches!(decode::<Frame>(&encode(&motion())), Err(DecodeError::Malformed { .. })));
}

#[test]
fn image_length_must_match_size() {
    let mut f = small_frame();
    f.rgb.data.push(0);
    assert_eq!(invalid(&f), ValidationError::BadImageLength { field: "rgb", expected: 6, actual: 7 });
    let mut f = small_frame();
    f.depth.as_mut().unwrap().data.pop();
    assert_eq!(invalid(&f), ValidationError::BadImageLength { field: "depth", expected: 4, actual: 3 });
}

#[test]
fn zero_and_absurd_sizes_are_refused() {
    let mut f = small_frame();
    f.intrinsics.width = 0;
    assert_eq!(invalid(&f), ValidationError::BadSize { width: 0, height: 1 });
    let mut f = small_frame();
    f.intrinsics.height = 100_000;
    assert_eq!(invalid(&f), ValidationError::BadSize { width: 2, height: 100_000 });
    let mut f = small_frame();
    f.rgb.width = 3;
    f.rgb.height = 1;
    f.rgb.data = vec![0; 9];
    assert_eq!(invalid(&f), ValidationError::SizeMismatch { what: "rgb vs intrinsics" });
}

#[test]
fn bad_intrinsics_are_refused() {
    for (fx, cx) in [(0.0, 1.0), (-1.0, 1.0), (f64::NAN, 1.0), (f64::INFINITY, 1.0), (500.0, f64::NAN)] {
        let mut f = small_frame();
        f.intrinsics.fx = fx;
        f.intrinsics.cx = cx;
        assert!(matches!(invalid(&f), ValidationError::BadIntrinsics { .. }), "fx {fx} cx {cx}");
    }
    let mut f = small_frame();
    f.intrinsics.distortion = vec![0.1, 0.2, 0.3];
    assert_eq!(invalid(&f), ValidationError::BadDistortion { len: 3 });
    let mut f = small_frame();
    f.depth.as_mut().unwrap().scale = 0.0;
    assert_eq!(invalid(&f), ValidationError::BadDepthScale { scale: 0.0 });
}

#[test]
fn non_unit_quaternion_is_refused() {
    let mut m = motion();
    m.hand_motion.rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
    assert_eq!(invalid(&m), ValidationError::NonUnitQuaternion { norm: 2.0 });
    let mut m = motion();
    m.hand_motion.translation[1] = f64::NAN;
    assert_eq!(invalid(&m), ValidationError::NonFinite { field: "pose" });
}

/// A MotionCommand as a client in another language could write it, rig id unchecked.
#[derive(serde::Serialize)]
struct LooseMotionCommand {
    v: u16,
    rig: String,
    id: u64,
    job: u64,
    epoch: u64,
    hand_motion: Pose,
    secret: String,
}

#[test]
fn rig_ids_that_would_break_a_key_are_refused() {
    for bad in ["", "R1", "a/b", "a*", "$*", "a b", "ü", &"x".repeat(65)] {
        let loose = LooseMotionCommand {
            v: PROTOCOL_VERSION,
            rig: bad.to_string(),
            id: 1,
            job: 1,
            epoch: 1,
            hand_motion: Pose::IDENTITY,
            secret: "0".repeat(LEASE_SECRET_LEN),
        };
        let mut bytes = Vec::new();
        ciborium::into_writer(&loose, &mut bytes).unwrap();
        match decode::<MotionCommand>(&bytes) {
            Err(DecodeError::Malformed { detail, .. }) => assert!(detail.contains("rig id"), "{bad:?}: {detail}"),
            other => panic!("{bad:?} decoded as {other:?}"),
        }
        assert!(RigId::new(bad).is_err(), "{bad:?}");
    }
    // The same command with a good id decodes: only the id was wrong.
    let good = LooseMotionCommand {
        v: PROTOCOL_VERSION,
        rig: "r1".into(),
        id: 1,
        job: 1,
        epoch: 1,
        hand_motion: Pose::IDENTITY,
        secret: "0".repeat(LEASE_SECRET_LEN),
    };
    let mut bytes = Vec::new();
    ciborium::into_writer(&good, &mut bytes).unwrap();
    assert_eq!(decode::<MotionCommand>(&bytes).unwrap().rig, "r1");
}

/// Intrinsics of another image size (640x480 ones on a 320x240 image) are refused, not turned
/// into a pose.
#[test]
fn intrinsics_that_do_not_fit_the_image_are_refused() {
    let mut f = small_frame();
    f.intrinsics.cx = 2.0; // the right edge of a 2-pixel-wide image: out of the middle half
    assert!(matches!(invalid(&f), ValidationError::PrincipalPointOutside { .. }));
    let k = Intrinsics { fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 320, height: 240, distortion: vec![] };
    assert!(matches!(k.validate(), Err(ValidationError::PrincipalPointOutside { .. })));
    let fits = Intrinsics { width: 640, height: 480, ..k };
    assert_eq!(fits.validate(), Ok(()));
}

#[test]
fn motion_id_zero_is_refused() {
    let mut m = motion();
    m.id = 0;
    assert_eq!(invalid(&m), ValidationError::ZeroMotionId);
}

#[test]
fn reference_hash_must_match_content() {
    let f = small_frame();
    let mut reg = ReferenceRegistration {
        v: PROTOCOL_VERSION,
        hash: reference_hash(&f.intrinsics, &f.rgb),
        intrinsics: f.intrinsics,
        image: f.rgb,
    };
    assert!(decode::<ReferenceRegistration>(&encode(&reg)).is_ok());
    reg.image.data[0] ^= 1;
    assert!(matches!(invalid(&reg), ValidationError::HashMismatch { .. }));
}

#[test]
fn keys_build_and_parse_back() {
    let hash = "0f".repeat(32);
    let r1 = RigId::from_static("r1");
    let all = [
        keys::camera_capture(&r1),
        keys::camera_frame(&r1),
        keys::platform_move(&RigId::from_static("r-2")),
        keys::platform_state(&RigId::from_static("r_3")),
        keys::controller_status(&r1),
        keys::controller_job(&r1),
        keys::sim_truth(&r1),
        keys::sim_hand(&r1),
        keys::estimator_reference(&hash).unwrap(),
        keys::estimator_estimate(),
        keys::alive(keys::AgentRole::Estimator, &AgentId::from_static("e1")),
    ];
    for key in all {
        assert_eq!(keys::Key::parse(&key.expr()).unwrap(), key);
    }
    assert_eq!(keys::camera_capture(&r1).expr(), "acr/v1/rig/r1/camera/capture");
    assert!(keys::Key::parse("acr/v1/rig/R1/camera/capture").is_err());
    assert!(keys::Key::parse("acr/v2/estimator/estimate").is_err());
    assert!(keys::estimator_reference("abc").is_err());
}

/// EstimateRequest and Estimate as peers written before predictions, profiles and guided
/// matching encode them (docs/protocol.md, "Added within 1"): the fields they lack decode as
/// absent, and what a newer peer adds is ignored by them.
mod older_peers {
    use super::*;

    #[derive(serde::Serialize, serde::Deserialize)]
    struct OldEstimateRequest {
        v: u16,
        reference: String,
        method: Method,
        frame: Frame,
    }

    #[derive(serde::Serialize, serde::Deserialize, Debug, PartialEq)]
    struct OldTimings {
        detect_ms: f64,
        match_ms: f64,
        solve_ms: f64,
        refine_ms: f64,
        total_ms: f64,
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    struct OldEstimate {
        v: u16,
        reference: String,
        method: Method,
        frame_seq: u64,
        after_motion: u64,
        ref_from_cur: Pose,
        metric: bool,
        matches: u32,
        inliers: u32,
        inlier_ratio: f64,
        reprojection_rms_px: f64,
        afd_px: f64,
        timings: OldTimings,
    }

    fn cbor(value: &impl serde::Serialize) -> Vec<u8> {
        let mut bytes = Vec::new();
        ciborium::into_writer(value, &mut bytes).expect("CBOR into a Vec");
        bytes
    }

    fn estimate() -> Estimate {
        Estimate {
            v: PROTOCOL_VERSION,
            reference: "ab".repeat(32),
            method: Method::Epnp,
            frame_seq: 4,
            after_motion: 3,
            ref_from_cur: Pose { translation: [0.01, 0.0, -0.02], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
            metric: true,
            matches: 300,
            inliers: 280,
            inlier_ratio: 280.0 / 300.0,
            reprojection_rms_px: 0.4,
            afd_px: 1.5,
            timings: StageTimings {
                detect_ms: 1.0,
                match_ms: 2.0,
                solve_ms: 3.0,
                refine_ms: 4.0,
                total_ms: 12.0,
                track_ms: 1.5,
            },
            profile: Some(EstimatorProfile::Default),
            path: Some(EstimatePath::Guided),
            failed_attempts: vec![FailedAttempt {
                profile: EstimatorProfile::Default,
                path: EstimatePath::Full,
                code: EstimateErrorCode::TooFewInliers,
                message: "inliers: found 3, need at least 20".into(),
            }],
        }
    }

    #[test]
    fn an_old_request_decodes_without_a_prediction() {
        let old = OldEstimateRequest {
            v: PROTOCOL_VERSION,
            reference: "ab".repeat(32),
            method: Method::Epnp,
            frame: small_frame(),
        };
        let new = decode::<EstimateRequest>(&cbor(&old)).unwrap();
        assert_eq!(new.prediction, None);
        assert_eq!(new.frame, small_frame());
    }

    #[test]
    fn an_old_estimate_decodes_without_profile_path_or_tracking_time() {
        let e = estimate();
        let old = OldEstimate {
            v: e.v,
            reference: e.reference.clone(),
            method: e.method,
            frame_seq: e.frame_seq,
            after_motion: e.after_motion,
            ref_from_cur: e.ref_from_cur,
            metric: e.metric,
            matches: e.matches,
            inliers: e.inliers,
            inlier_ratio: e.inlier_ratio,
            reprojection_rms_px: e.reprojection_rms_px,
            afd_px: e.afd_px,
            timings: OldTimings { detect_ms: 1.0, match_ms: 2.0, solve_ms: 3.0, refine_ms: 4.0, total_ms: 12.0 },
        };
        let new = decode::<Estimate>(&cbor(&old)).unwrap();
        assert_eq!((new.profile, new.path, new.timings.track_ms), (None, None, 0.0));
        assert!(new.failed_attempts.is_empty());
        assert_eq!(new.ref_from_cur, e.ref_from_cur);
    }

    #[test]
    fn new_messages_decode_in_an_old_peer() {
        let prediction = Prediction { reference: "ab".repeat(32), ref_from_cur: Pose::IDENTITY };
        let bytes = encode(&EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: "ab".repeat(32),
            method: Method::Homography,
            frame: small_frame(),
            prediction: Some(prediction),
        });
        let request: OldEstimateRequest = ciborium::from_reader(bytes.as_slice()).unwrap();
        assert_eq!((request.reference, request.method), ("ab".repeat(32), Method::Homography));
        let old: OldEstimate = ciborium::from_reader(encode(&estimate()).as_slice()).unwrap();
        assert_eq!(
            old.timings,
            OldTimings { detect_ms: 1.0, match_ms: 2.0, solve_ms: 3.0, refine_ms: 4.0, total_ms: 12.0 }
        );
        assert_eq!(old.inliers, 280);
    }

    #[test]
    fn a_prediction_must_be_a_valid_pose() {
        let mut prediction = Prediction { reference: "ab".repeat(32), ref_from_cur: Pose::IDENTITY };
        prediction.ref_from_cur.rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
        let request = EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: "ab".repeat(32),
            method: Method::Epnp,
            frame: small_frame(),
            prediction: Some(prediction),
        };
        assert_eq!(invalid(&request), ValidationError::NonUnitQuaternion { norm: 2.0 });
    }
}

/// A lease request's `ttl_ms` out of range is said as the whole number it is (2^64 − 1, not a
/// float rounded to 18446744073709552000), and a `holder` longer than 256 bytes is refused: every
/// PlatformState echoes it.
#[test]
fn lease_requests_bound_their_ttl_and_holder() {
    let rig: RigId = "r1".parse().unwrap();
    let ok = LeaseRequest {
        v: PROTOCOL_VERSION,
        rig,
        op: LeaseOp::Acquire,
        job: 1,
        holder: "h".into(),
        ttl_ms: 1000,
        secret: LeaseSecret::default(),
    };
    assert_eq!(ok.validate(), Ok(()));
    let huge = LeaseRequest { ttl_ms: u64::MAX, ..ok.clone() };
    let e = huge.validate().unwrap_err();
    assert_eq!(e, ValidationError::CountOutOfRange { field: "ttl_ms", value: u64::MAX, max: MAX_LEASE_MS });
    assert!(e.to_string().contains("18446744073709551615"), "{e}");
    let at_limit = LeaseRequest { holder: "x".repeat(MAX_HOLDER_BYTES), ..ok.clone() };
    assert_eq!(at_limit.validate(), Ok(()));
    let long = LeaseRequest { holder: "x".repeat(60_000), ..ok };
    assert_eq!(long.validate(), Err(ValidationError::TooLong { field: "holder", len: 60_000, max: MAX_HOLDER_BYTES }));
    assert!(matches!(decode::<LeaseRequest>(&encode(&long)), Err(DecodeError::Invalid { .. })));
}
