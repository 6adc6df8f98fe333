//! Relocalization jobs over Zenoh: the controller's view of a rig ([`rig_io::ZenohRig`], a
//! [`acr_controller::RigIo`]), one [`relocalize`] that `acr relocalize`, `acr demo` and the
//! benchmarks call with a [`JobSpec`], and the controller daemon that runs the same for jobs
//! requested on `controller/job` ([`daemon`]). A job prints nothing: it emits [`JobEvent`]s to
//! its [`Watch`], and the command line says what a person sees.

pub mod daemon;
mod error;
mod event;
mod journal;
pub mod lease;
mod reference;
pub mod rig_io;
mod runner;

pub use error::{HandMotionError, HandOverError, ReferenceError, RigError, WriteJsonError};
pub use event::{Events, JobEvent};
pub use reference::{hand_motion, intrinsics_path, read_reference, write_reference};
pub use rig_io::{capture_frame, error_of, platform_state, send_motion, Timeouts, ZenohRig};
pub use runner::{relocalize, write_json, HandEyeProfile, JobSettings, JobSpec, Outcome, ReportFiles, Watch};
