//! Round trips of every message through the codec (proptest), and the codec's rejections.
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

use acr_protocol::*;
use proptest::prelude::*;

fn rig() -> impl Strategy<Value = RigId> {
    "[a-z0-9_-]{1,16}".prop_map(|s| RigId::new(s).unwrap())
}

fn pose() -> impl Strategy<Value = Pose> {
    (prop::array::uniform3(-5.0f64..5.0), prop::array::uniform3(-3.0f64..3.0))
        .prop_map(|(t, r)| Pose::from_axis_angle(nalgebra::Vector3::from(r), nalgebra::Vector3::from(t)))
}

fn intrinsics(w: u32, h: u32) -> impl Strategy<Value = Intrinsics> {
    // The principal point anywhere in the middle half of the image, as validation requires.
    (1.0f64..2000.0, 1.0f64..2000.0, 0.25f64..=0.75, 0.25f64..=0.75, prop::sample::select(vec![0usize, 4, 5, 8]))
        .prop_flat_map(move |(fx, fy, u, v, n)| {
            prop::collection::vec(-2.0f64..2.0, n).prop_map(move |distortion| Intrinsics {
                fx,
                fy,
                cx: u * f64::from(w),
                cy: v * f64::from(h),
                width: w,
                height: h,
                distortion,
            })
        })
}

fn frame() -> impl Strategy<Value = Frame> {
    (1u32..12, 1u32..12, any::<bool>()).prop_flat_map(|(w, h, with_depth)| {
        let n = (w * h) as usize;
        (
            rig(),
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            intrinsics(w, h),
            prop::collection::vec(any::<u8>(), n * 3),
            prop::collection::vec(any::<u16>(), if with_depth { n } else { 0 }),
            1.0f64..10000.0,
        )
            .prop_map(move |(rig, seq, stamp_ns, after_motion, intrinsics, rgb, depth, scale)| Frame {
                v: PROTOCOL_VERSION,
                rig,
                seq,
                stamp_ns,
                after_motion,
                intrinsics,
                rgb: RgbImage { width: w, height: h, data: rgb },
                depth: with_depth.then(|| DepthImage::from_values(w, h, scale, &depth)),
            })
    })
}

fn secret() -> impl Strategy<Value = LeaseSecret> {
    any::<[u8; 16]>().prop_map(LeaseSecret::from_bytes)
}

fn id() -> impl Strategy<Value = u64> {
    1..=MAX_ID
}

fn state() -> impl Strategy<Value = PlatformState> {
    (
        (rig(), any::<u64>(), id(), any::<u64>(), any::<u64>(), pose()),
        prop::option::of((id(), ".{0,30}")),
        prop::collection::vec((id(), any::<u64>(), any::<u64>()), 0..4),
    )
        .prop_map(|((rig, stamp_ns, epoch, last_motion, n, hand_pose), lease, jobs)| PlatformState {
            v: PROTOCOL_VERSION,
            rig,
            stamp_ns,
            epoch,
            last_motion,
            motions_executed: n,
            hand_pose,
            acknowledged_ns: Some(stamp_ns / 2),
            lease: lease.map(|(job, holder)| LeaseHolder { job, holder }),
            recent_jobs: jobs
                .into_iter()
                .map(|(job, executed, last_motion)| JobMotions { job, executed, last_motion })
                .collect(),
        })
}

fn method() -> impl Strategy<Value = Method> {
    prop::sample::select(vec![Method::Epnp, Method::FivePoint, Method::Homography])
}

fn refusal_code() -> impl Strategy<Value = RefusalCode> {
    prop::sample::select(vec![
        RefusalCode::StaleId,
        RefusalCode::Conflict,
        RefusalCode::RigBusy,
        RefusalCode::NoLease,
        RefusalCode::PlatformRestarted,
        RefusalCode::StepTooLarge,
        RefusalCode::OutsideWorkspace,
        RefusalCode::RateExceeded,
        RefusalCode::Driver,
    ])
}

fn code() -> impl Strategy<Value = EstimateErrorCode> {
    prop::sample::select(vec![
        EstimateErrorCode::TooFewFeatures,
        EstimateErrorCode::TooFewMatches,
        EstimateErrorCode::TooFewInliers,
        EstimateErrorCode::NoDepth,
        EstimateErrorCode::Degenerate,
        EstimateErrorCode::UnknownReference,
        EstimateErrorCode::InvalidFrame,
        EstimateErrorCode::MissingIntrinsics,
        EstimateErrorCode::Busy,
        EstimateErrorCode::Internal,
        EstimateErrorCode::PredictionMismatch,
    ])
}

fn profile() -> impl Strategy<Value = EstimatorProfile> {
    prop::sample::select(vec![EstimatorProfile::Default, EstimatorProfile::LowTexture, EstimatorProfile::Fast])
}

fn path() -> impl Strategy<Value = EstimatePath> {
    prop::sample::select(vec![EstimatePath::Full, EstimatePath::Guided])
}

fn finite() -> impl Strategy<Value = f64> {
    -1e6f64..1e6
}

/// `bytes` (a message) with the value of one entry other than `v` of its top-level map (chosen by
/// `which`; `None` entries are left, an absent option being valid) replaced by a value of another
/// CBOR type, then decoded.
/// `bytes` (a message) with one value, at any depth below the top-level map (a field, a nested
/// field, the first element of a list; never the version, never a null), given a value of
/// another type, decoded again. A list stands for its elements by its first, so that an image's
/// thousands of pixels do not crowd out the fields.
fn mistyped<T: Message>(bytes: &[u8], which: prop::sample::Index) -> Result<T, DecodeError> {
    use ciborium::Value;
    /// The non-null values below `v`, itself not counted.
    fn count(v: &Value) -> usize {
        children(v).iter().map(|c| 1 + count(c)).sum()
    }
    fn children(v: &Value) -> Vec<&Value> {
        match v {
            Value::Map(entries) => entries.iter().map(|(_, x)| x).filter(|x| !x.is_null()).collect(),
            Value::Array(items) => items.iter().filter(|x| !x.is_null()).take(1).collect(),
            _ => Vec::new(),
        }
    }
    /// Give the `n`th value below `v` (pre-order, as [`count`] counts) another type.
    fn mistype(v: &mut Value, n: &mut usize) -> bool {
        let slots: Vec<&mut Value> = match v {
            Value::Map(entries) => entries.iter_mut().map(|(_, x)| x).filter(|x| !x.is_null()).collect(),
            Value::Array(items) => items.iter_mut().filter(|x| !x.is_null()).take(1).collect(),
            _ => return false,
        };
        for slot in slots {
            if *n == 0 {
                *slot = match slot {
                    Value::Text(_) => Value::Integer(7.into()),
                    Value::Map(_) | Value::Array(_) => Value::Bool(true),
                    _ => Value::Text("not this".into()),
                };
                return true;
            }
            *n -= 1;
            if mistype(slot, n) {
                return true;
            }
        }
        false
    }
    let value: Value = ciborium::from_reader(bytes).unwrap();
    let Value::Map(entries) = value else { panic!("a message is a map") };
    let (version, mut rest): (Vec<_>, Vec<_>) = entries.into_iter().partition(|(k, _)| *k == Value::Text("v".into()));
    let mut body = Value::Map(std::mem::take(&mut rest));
    let mut n = which.index(count(&body));
    assert!(mistype(&mut body, &mut n), "the value picked exists");
    let Value::Map(entries) = body else { unreachable!("still a map") };
    // The version first, where the decoder looks for it.
    let entries = version.into_iter().chain(entries).collect();
    let mut out = Vec::new();
    ciborium::into_writer(&Value::Map(entries), &mut out).unwrap();
    decode::<T>(&out)
}

fn round_trip<T: Message + PartialEq + std::fmt::Debug>(msg: &T) {
    let bytes = encode(msg);
    let back: T = decode(&bytes).expect("a valid message decodes");
    assert_eq!(&back, msg);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn frame_round_trips(f in frame()) { round_trip(&f); }

    #[test]
    fn capture_request_round_trips(rig in rig(), after in any::<u64>(), d in any::<bool>()) {
        round_trip(&CaptureRequest { v: PROTOCOL_VERSION, rig, after_motion: after, with_depth: d });
    }

    #[test]
    fn motion_command_round_trips(rig in rig(), id in id(), job in id(), epoch in any::<u64>(), p in pose(), secret in secret()) {
        round_trip(&MotionCommand { v: PROTOCOL_VERSION, rig, id, job, epoch, hand_motion: p, secret });
    }

    /// Ids above 2^53 - 1 (and a job of 0) are refused by the decoder: every JSON reader keeps the
    /// accepted ones exactly, and no arithmetic on them can overflow a u64.
    #[test]
    fn ids_beyond_2_pow_53_are_refused(rig in rig(), big in (MAX_ID + 1).., p in pose(), secret in secret()) {
        for (id, job) in [(big, 1), (1, big), (1, 0)] {
            let cmd = MotionCommand { v: PROTOCOL_VERSION, rig: rig.clone(), id, job, epoch: 1, hand_motion: p, secret: secret.clone() };
            let refused = matches!(
                decode::<MotionCommand>(&encode(&cmd)),
                Err(DecodeError::Invalid { source: ValidationError::IdOutOfRange { .. }, .. })
            );
            prop_assert!(refused, "id {} job {} decoded", id, job);
        }
    }

    #[test]
    fn lease_messages_round_trip(rig in rig(), job in id(), epoch in any::<u64>(), last in any::<u64>(),
                                 ttl in 1..=MAX_LEASE_MS, holder in ".{0,40}", secret in secret()) {
        // A first acquisition has no secret yet; everything else carries one.
        let requests = [(LeaseOp::Acquire, LeaseSecret::default()), (LeaseOp::Acquire, secret.clone()),
                        (LeaseOp::Renew, secret.clone()), (LeaseOp::Release, secret.clone())];
        for (op, secret) in requests {
            round_trip(&LeaseRequest { v: PROTOCOL_VERSION, rig: rig.clone(), op, job, holder: holder.clone(), ttl_ms: ttl, secret });
        }
        for secret in [LeaseSecret::default(), secret] {
            round_trip(&Lease { v: PROTOCOL_VERSION, rig: rig.clone(), job, epoch, last_motion: last, expires_in_ms: ttl, secret });
        }
    }

    #[test]
    fn motion_result_round_trips(
        s in state(),
        id in any::<u64>(),
        outcome in prop::sample::select(vec![
            MotionOutcome::Executed, MotionOutcome::AlreadyExecuted, MotionOutcome::Refused, MotionOutcome::Unknown,
        ]),
        code in refusal_code(),
        reason in ".{0,40}",
        job in id(),
    ) {
        let refusal = (outcome == MotionOutcome::Refused).then_some(code);
        let execution_error = (outcome == MotionOutcome::Executed).then_some(ExecutionError { translation_m: 1e-4, rotation_rad: 2e-4 });
        let (rig, epoch) = (s.rig.clone(), s.epoch);
        round_trip(&MotionResult { v: PROTOCOL_VERSION, rig, id, job, epoch, outcome, refusal, reason, state: s, execution_error, retry_after_ms: Some(40) });
    }

    /// A refusal code travels exactly with a refused outcome; either without the other is invalid.
    #[test]
    fn refusal_code_goes_with_a_refused_outcome(
        s in state(),
        outcome in prop::sample::select(vec![MotionOutcome::Executed, MotionOutcome::AlreadyExecuted, MotionOutcome::Refused]),
        code in refusal_code(),
    ) {
        let refusal = (outcome != MotionOutcome::Refused).then_some(code);
        let (rig, epoch) = (s.rig.clone(), s.epoch);
        let bad = MotionResult { v: PROTOCOL_VERSION, rig, id: 1, job: 1, epoch, outcome, refusal, reason: String::new(), state: s, execution_error: None, retry_after_ms: None };
        prop_assert_eq!(
            decode::<MotionResult>(&encode(&bad)),
            Err(DecodeError::Invalid { message: "MotionResult", source: ValidationError::RefusalMismatch })
        );
    }

    #[test]
    fn sim_hand_round_trips(rig in rig(), last in any::<u64>(), p in pose(), args in prop::option::of(".{0,200}")) {
        round_trip(&SimHandRequest { v: PROTOCOL_VERSION, rig: rig.clone() });
        round_trip(&SimHand { v: PROTOCOL_VERSION, rig, last_motion: last, home_from_hand: p, rig_arguments: args });
    }

    #[test]
    fn platform_state_round_trips(s in state()) { round_trip(&s); }

    #[test]
    fn reference_registration_round_trips(f in frame()) {
        let hash = reference_hash(&f.intrinsics, &f.rgb);
        round_trip(&ReferenceRegistration { v: PROTOCOL_VERSION, hash, intrinsics: f.intrinsics, image: f.rgb });
    }

    #[test]
    fn reference_registered_round_trips(hash in "[0-9a-f]{64}", n in any::<u32>()) {
        round_trip(&ReferenceRegistered { v: PROTOCOL_VERSION, hash, features: n });
    }

    #[test]
    fn estimate_request_round_trips(
        f in frame(), hash in "[0-9a-f]{64}", m in method(), predicted in prop::option::of(pose()),
    ) {
        let prediction = predicted.map(|ref_from_cur| Prediction { reference: hash.clone(), ref_from_cur });
        round_trip(&EstimateRequest { v: PROTOCOL_VERSION, reference: hash, method: m, frame: f, prediction });
    }

    #[test]
    fn estimate_round_trips(
        p in pose(), m in method(), seq in any::<u64>(), after in any::<u64>(), metric in any::<bool>(),
        counts in (any::<u32>(), any::<u32>()), nums in prop::array::uniform4(finite()),
        t in prop::array::uniform6(finite()), profile in prop::option::of(profile()),
        path in prop::option::of(path()), failed in prop::collection::vec((profile(), path(), code(), ".{0,40}"), 0..3),
    ) {
        let failed_attempts = failed
            .into_iter()
            .map(|(profile, path, code, message)| FailedAttempt { profile, path, code, message })
            .collect();
        round_trip(&Estimate {
            v: PROTOCOL_VERSION, reference: "ab".repeat(32), method: m, frame_seq: seq, after_motion: after,
            ref_from_cur: p, metric, matches: counts.0, inliers: counts.1, inlier_ratio: nums[0],
            reprojection_rms_px: nums[1], afd_px: nums[2],
            timings: StageTimings {
                detect_ms: t[0], match_ms: t[1], solve_ms: t[2], refine_ms: t[3], total_ms: t[4], track_ms: t[5],
            },
            profile, path, failed_attempts,
        });
    }

    #[test]
    fn estimate_error_round_trips(
        code in code(), message in ".{0,60}", required in any::<Option<u32>>(), found in any::<Option<u32>>(),
    ) {
        round_trip(&EstimateError { v: PROTOCOL_VERSION, code, message, required, found });
    }

    #[test]
    fn controller_status_round_trips(
        rig in rig(), stamp in any::<u64>(), it in any::<u32>(), afd in prop::option::of(finite()),
        est in prop::option::of(pose()), motion in prop::option::of(pose()),
        bounds in (prop::option::of(finite()), prop::option::of(finite())),
        state in prop::sample::select(vec![
            JobState::Starting, JobState::WaitingForEstimator, JobState::Capturing, JobState::Estimating,
            JobState::Moving, JobState::Converged, JobState::Failed,
        ]),
        message in ".{0,60}",
    ) {
        round_trip(&ControllerStatus {
            v: PROTOCOL_VERSION, rig, stamp_ns: stamp, job: 1, strategy: "acr-d".into(), state, iteration: it,
            afd_px: afd, estimate: est, rotation_bound_rad: bounds.0, translation_bound_m: bounds.1, motion, message,
        });
    }

    #[test]
    fn truth_round_trips(rig in rig(), a in pose(), b in pose(), hash in "[0-9a-f]{64}") {
        round_trip(&TruthRequest { v: PROTOCOL_VERSION, rig: rig.clone(), reference: hash });
        round_trip(&Truth { v: PROTOCOL_VERSION, rig, ref_from_cur: a, hand_from_camera: b });
    }

    #[test]
    fn agent_error_round_trips(message in ".{0,80}", code in prop::sample::select(vec![
        AgentErrorCode::Malformed, AgentErrorCode::UnsupportedVersion, AgentErrorCode::Invalid, AgentErrorCode::TooLarge,
        AgentErrorCode::WrongRig, AgentErrorCode::WrongKey, AgentErrorCode::NotAcknowledged, AgentErrorCode::NoPlatform,
        AgentErrorCode::Exhausted, AgentErrorCode::Driver, AgentErrorCode::UnknownReference, AgentErrorCode::RigBusy,
        AgentErrorCode::NotHolder, AgentErrorCode::TokenMissing, AgentErrorCode::JobSeen, AgentErrorCode::JobFailed,
        AgentErrorCode::Busy, AgentErrorCode::Internal,
    ])) {
        round_trip(&AgentError::new(code, message));
    }

    #[test]
    fn job_messages_round_trip(f in frame(), strategy in "acr-[a-z]{1,2}", afd in 0.0f64..10.0, n in any::<u32>(),
                               done in any::<bool>(), e in prop::option::of(finite()), text in ".{0,80}") {
        round_trip(&JobRequest {
            v: PROTOCOL_VERSION, rig: f.rig.clone(), job: 9, reference_intrinsics: f.intrinsics, reference: f.rgb,
            strategy, afd_threshold_px: afd, max_iterations: n,
        });
        round_trip(&JobResult {
            v: PROTOCOL_VERSION, rig: f.rig, job: 9, converged: done, stop_reason: text.clone(), iterations: n,
            final_afd_px: e, final_error_mm: e, final_error_deg: e, report_json: text,
        });
    }

    #[test]
    fn state_request_round_trips(rig in rig()) {
        round_trip(&StateRequest { v: PROTOCOL_VERSION, rig });
    }

    /// Arbitrary bytes never panic the decoder; they decode or give a typed error.
    #[test]
    fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let _ = decode::<Frame>(&bytes);
        let _ = decode::<MotionCommand>(&bytes);
        let _ = decode::<EstimateRequest>(&bytes);
    }

    /// Well-formed CBOR with wrong content: a valid message with one value at any depth (a field,
    /// a nested field such as a pose's rotation or the frame's image size, an element of a list)
    /// given a value of another type is refused as `Malformed`, the decoder's word for a
    /// structure that is not the message's. Random bytes (above) rarely get past the version
    /// check; these reach serde.
    #[test]
    fn a_field_of_the_wrong_type_is_refused(
        f in frame(), rig in rig(), id in id(), p in pose(), s in state(), which in any::<prop::sample::Index>(),
    ) {
        let hash = "ab".repeat(32);
        let request = EstimateRequest { v: PROTOCOL_VERSION, reference: hash, method: Method::Epnp, frame: f.clone(), prediction: None };
        let command = MotionCommand { v: PROTOCOL_VERSION, rig, id, job: id, epoch: 1, hand_motion: p, secret: LeaseSecret::from_bytes([7; 16]) };
        let malformed = |r: &Result<(), DecodeError>| matches!(r, Err(DecodeError::Malformed { .. }));
        let frame = mistyped::<Frame>(&encode(&f), which).map(drop);
        prop_assert!(malformed(&frame), "{frame:?}");
        let request = mistyped::<EstimateRequest>(&encode(&request), which).map(drop);
        prop_assert!(malformed(&request), "{request:?}");
        let command = mistyped::<MotionCommand>(&encode(&command), which).map(drop);
        prop_assert!(malformed(&command), "{command:?}");
        let state = mistyped::<PlatformState>(&encode(&s), which).map(drop);
        prop_assert!(malformed(&state), "{state:?}");
    }

    /// Every strict prefix of a valid message is refused (truncation is never silently accepted).
    #[test]
    fn prefixes_are_refused(f in frame(), cut in any::<prop::sample::Index>()) {
        let bytes = encode(&f);
        let n = cut.index(bytes.len());
        prop_assert!(decode::<Frame>(&bytes[..n]).is_err());
    }
}
