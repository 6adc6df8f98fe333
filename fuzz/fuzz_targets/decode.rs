//! Feeds arbitrary bytes to the decoder of every message: it must answer or refuse, never panic,
//! and whatever it accepts must re-encode to bytes that decode to the same message.
#![no_main]

use acr_protocol::*;
use libfuzzer_sys::fuzz_target;

fn check<T: Message + PartialEq + std::fmt::Debug>(data: &[u8]) {
    if let Ok(msg) = decode::<T>(data) {
        let again: T = decode(&encode(&msg)).expect("a decoded message re-encodes validly");
        assert_eq!(again, msg);
    }
}

fuzz_target!(|data: &[u8]| {
    check::<Frame>(data);
    check::<CaptureRequest>(data);
    check::<MotionCommand>(data);
    check::<MotionResult>(data);
    check::<PlatformState>(data);
    check::<ReferenceRegistration>(data);
    check::<ReferenceRegistered>(data);
    check::<EstimateRequest>(data);
    check::<Estimate>(data);
    check::<EstimateError>(data);
    check::<ControllerStatus>(data);
    check::<TruthRequest>(data);
    check::<Truth>(data);
    check::<AgentError>(data);
    check::<StateRequest>(data);
    check::<JobRequest>(data);
    check::<JobResult>(data);
    check::<SimHandRequest>(data);
    check::<SimHand>(data);
});
