//! What a job says as it runs, for whoever watches it: the library emits [`JobEvent`]s to the
//! [`Events`] sink of its [`crate::Watch`]; the command line decides what a person sees.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use acr_controller::HandEyeEstimate;
use acr_protocol::ControllerStatus;

/// One thing that happened in a job, in the order it happened.
#[derive(Clone, Debug)]
pub enum JobEvent {
    /// acr-dx starts from the rig's saved hand-eye transform, read from `path`.
    WarmStart {
        /// The rig's hand-eye profile.
        path: PathBuf,
        /// The transform read.
        hand_eye: HandEyeEstimate,
    },
    /// The reference is registered with the estimators, with this many features.
    ReferenceRegistered {
        /// Features of the reference (the first estimator's count).
        features: u32,
    },
    /// The job's status, as published on `controller/status` at each step of the loop.
    Status(ControllerStatus),
    /// A query has gone unanswered for a while; `message` says whom, for how long and until when
    /// the job waits (it is also the status message published).
    Waiting {
        /// For people: `waiting: no reply from ...`.
        message: String,
    },
    /// A query that stalled (see [`JobEvent::Waiting`]) was answered.
    Resumed {
        /// Who answered (`rig R camera`, `the estimator`).
        whom: String,
        /// How long after the query.
        after: Duration,
    },
    /// What the job learnt of the hand-eye transform is saved at `path`.
    ProfileSaved {
        /// The rig's hand-eye profile.
        path: PathBuf,
        /// The transform saved.
        hand_eye: HandEyeEstimate,
    },
}

/// Where a job's events go: called on the job's task, in order; it should return quickly.
pub type Events = Arc<dyn Fn(&JobEvent) + Send + Sync>;

/// Hand `event` to `events`, if anyone listens; the event is built only then.
pub(crate) fn emit(events: &Option<Events>, event: impl FnOnce() -> JobEvent) {
    if let Some(sink) = events {
        sink(&event());
    }
}
