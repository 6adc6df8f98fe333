//! The controller's view of a rig over Zenoh: camera, platform and estimator queries with
//! timeouts, reference (re-)registration, status publishing, and ground truth where the rig is
//! simulated (recorded per frame for reports; never used to steer). A query that goes unanswered
//! for a while is said out loud ("waiting: no reply from ...") and on `controller/status`.

use acr_protocol::sync::lock;
use std::collections::HashMap;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_controller::{EstimateFailure, IoError, JobReport, RigIo};
use acr_net::{publish, query, query_all, QueryError};
use acr_protocol::keys::{AgentId, AgentRole};
use acr_protocol::{
    keys, AgentError, CaptureRequest, ControllerStatus, Estimate, EstimateError, EstimateErrorCode, EstimateRequest,
    Frame, Lease, LeaseOp, Method, MotionCommand, MotionResult, PlatformState, Prediction, ReferenceRegistered,
    ReferenceRegistration, RigId, StateRequest, Truth, TruthRequest, PROTOCOL_VERSION,
};
use zenoh::{Session, Wait};

use crate::error::RigError;
use crate::event::{emit, Events, JobEvent};
use crate::lease::{holder_name, LeaseKeeper, JOB_LEASE_TTL};

/// Deadlines of the rig's services. A capture includes rendering or exposure and transfer; an
/// estimate includes feature extraction on the workstation; a motion includes settling.
#[derive(Clone, Debug)]
pub struct Timeouts {
    /// `camera/capture`.
    pub capture: Duration,
    /// `estimator/estimate` and reference registrations.
    pub estimate: Duration,
    /// `platform/move` and `platform/state`.
    pub motion: Duration,
    /// `sim/truth`.
    pub truth: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            capture: Duration::from_secs(10),
            estimate: Duration::from_secs(20),
            motion: Duration::from_secs(30),
            truth: Duration::from_secs(2),
        }
    }
}

/// A query unanswered for this long is reported as a pause, and again after each further period;
/// longer than a capture or a motion takes over a slow link, far shorter than their deadlines.
pub const STALL_NOTICE: Duration = Duration::from_secs(2);
/// How long a reference registration waits for other estimators after the first registered it:
/// one that never answers holds the job up this long, not the whole timeout.
pub const REGISTRATION_GRACE: Duration = Duration::from_secs(3);

/// A rig as its job sees it over Zenoh: a [`RigIo`] whose every query has a deadline and whose
/// stalls are said (as [`JobEvent`]s and on `controller/status`).
pub struct ZenohRig {
    session: Session,
    rig: RigId,
    reference: ReferenceRegistration,
    timeouts: Timeouts,
    /// Whether the rig answers `sim/truth` (checked once, at the start).
    simulated: bool,
    /// Truth at each captured frame, by frame seq.
    truth: HashMap<u64, Truth>,
    /// Record the truth at every frame (an extra `sim/truth` query per capture) for reports.
    pub truth_per_frame: bool,
    /// The last status reported, republished with a "waiting" message while a query stalls.
    last_status: Arc<Mutex<Option<ControllerStatus>>>,
    /// Answers `controller/status` queries with `last_status` while the job runs (`acr status`).
    _status_queryable: Option<zenoh::query::Queryable<()>>,
    /// Who hears the job's events (statuses, stalls).
    pub events: Option<Events>,
    /// The lease the job holds, once taken.
    lease: Option<LeaseKeeper>,
    /// Show the job to ROS 2 tools (frames, estimates, statuses).
    pub ros2: Option<std::sync::Arc<acr_ros2::drivers::monitor::Monitor>>,
}

fn transport(operation: &'static str) -> impl Fn(QueryError) -> IoError {
    move |e| match e {
        QueryError::NoReply { timeout, .. } => {
            IoError::Timeout { operation, after_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX) }
        }
        other => IoError::Transport { operation, detail: other.to_string() },
    }
}

fn refused(operation: &'static str) -> impl Fn(AgentError) -> IoError {
    move |e| IoError::Refused { operation, code: e.code, message: e.message }
}

impl ZenohRig {
    /// The rig `rig` for a job registering `reference`; whether it is simulated is asked once,
    /// here, and `controller/status` queries are answered from now on.
    pub async fn new(session: Session, rig: &RigId, reference: ReferenceRegistration, timeouts: Timeouts) -> Self {
        let simulated = acr_net::any_alive(&session, AgentRole::Sim, Duration::from_millis(500)).await.unwrap_or(false);
        let last_status = Arc::new(Mutex::new(None));
        let status_queryable = serve_status(&session, rig, last_status.clone()).await;
        ZenohRig {
            session,
            rig: rig.clone(),
            reference,
            timeouts,
            simulated,
            truth: HashMap::new(),
            truth_per_frame: true,
            last_status,
            _status_queryable: status_queryable,
            events: None,
            lease: None,
            ros2: None,
        }
    }

    /// Await `reply` (a query to `whom` with deadline `limit`); each [`STALL_NOTICE`] without an
    /// answer, say that the job is waiting, and say when it resumes.
    async fn patiently<T>(
        &mut self,
        whom: &str,
        limit: Duration,
        reply: impl Future<Output = Result<T, QueryError>>,
    ) -> Result<T, QueryError> {
        let start = Instant::now();
        let mut reply = std::pin::pin!(reply);
        let mut stalled = false;
        loop {
            tokio::select! {
                out = &mut reply => {
                    // Only an answer resumes the job: a timeout or a transport error is no answer.
                    if stalled && out.is_ok() {
                        emit(&self.events, || JobEvent::Resumed { whom: whom.to_string(), after: start.elapsed() });
                    }
                    return out;
                }
                _ = tokio::time::sleep(STALL_NOTICE) => {
                    stalled = true;
                    let message = format!(
                        "waiting: no reply from {whom} for {:.0} s; still waiting (gives up after {} s)",
                        start.elapsed().as_secs_f64(),
                        limit.as_secs()
                    );
                    self.say_waiting(message).await;
                }
            }
        }
    }

    /// Say `message` (an event) and publish it as the job's status (the last state, with this
    /// message).
    async fn say_waiting(&mut self, message: String) {
        emit(&self.events, || JobEvent::Waiting { message: message.clone() });
        tracing::info!(%message, "job paused");
        let last = lock(&self.last_status).clone();
        if let Some(mut status) = last {
            status.stamp_ns = acr_protocol::now_ns();
            status.message = message;
            let _ = publish(&self.session, &keys::controller_status(&self.rig), &status).await;
        }
    }

    /// Register the job's reference with every estimator alive, so that whichever answers the
    /// next request knows it; returns the feature count (the first success).
    pub async fn register(&self) -> Result<u32, EstimateFailure> {
        let key = keys::estimator_reference(&self.reference.hash).map_err(|e| {
            EstimateFailure::Estimator(EstimateError::new(EstimateErrorCode::InvalidFrame, e.to_string()))
        })?;
        let answers = query_all::<_, ReferenceRegistered, EstimateError>(
            &self.session,
            &key,
            &self.reference,
            self.timeouts.estimate,
            Some(REGISTRATION_GRACE),
        )
        .await
        .map_err(|e| EstimateFailure::Io(transport("reference registration")(e)))?;
        let (mut registered, mut refused) = (None, Vec::new());
        for answer in answers {
            match answer {
                Ok(r) => registered = registered.or(Some(r)),
                Err(e) => {
                    tracing::warn!(error = %e, "an estimator refused the reference");
                    refused.push(e);
                }
            }
        }
        match registered {
            Some(r) => {
                tracing::info!(
                    features = r.features,
                    refused = refused.len(),
                    "reference registered; estimators that did not answer within {REGISTRATION_GRACE:?} of the \
                     first get it again when they answer unknown_reference"
                );
                Ok(r.features)
            }
            None => Err(EstimateFailure::Estimator(refused.into_iter().next().unwrap_or_else(|| {
                EstimateError::new(EstimateErrorCode::Internal, "no estimator answered the registration")
            }))),
        }
    }

    /// Ground truth relative to the reference, if the rig is simulated.
    pub async fn truth(&self) -> Option<Truth> {
        if !self.simulated {
            return None;
        }
        let key = keys::sim_truth(&self.rig);
        let req = TruthRequest { v: PROTOCOL_VERSION, rig: self.rig.clone(), reference: self.reference.hash.clone() };
        match query::<_, Truth, AgentError>(&self.session, &key, &req, self.timeouts.truth).await {
            Ok(Ok(t)) => Some(t),
            _ => None,
        }
    }

    /// Length of the camera's true path over the job: millimetres and degrees, summed over the
    /// steps between the frames captured (and the final pose).
    pub async fn true_path(&self) -> Option<(f64, f64)> {
        let mut seqs: Vec<_> = self.truth.keys().copied().collect();
        seqs.sort_unstable();
        let mut poses: Vec<_> = seqs.iter().map(|s| self.truth[s].ref_from_cur.to_isometry()).collect();
        poses.push(self.truth().await?.ref_from_cur.to_isometry());
        let steps = poses.windows(2).map(|w| w[0].inverse() * w[1]);
        Some(steps.fold((0.0, 0.0), |(mm, deg), s| {
            (mm + s.translation.vector.norm() * 1e3, deg + s.rotation.angle().to_degrees())
        }))
    }

    /// Fill the report's true errors from the truth recorded at each frame and now.
    pub async fn annotate(&self, report: &mut JobReport) {
        for record in &mut report.history {
            if let Some(t) = self.truth.get(&record.frame_seq) {
                let (mm, deg) = error_of(&t.ref_from_cur);
                record.true_error_mm = Some(mm);
                record.true_error_deg = Some(deg);
            }
        }
        if let Some(t) = self.truth().await {
            let (mm, deg) = error_of(&t.ref_from_cur);
            report.final_error_mm = Some(mm);
            report.final_error_deg = Some(deg);
            report.true_hand_from_camera = Some(t.hand_from_camera);
        }
    }
}

/// Answer `controller/status` queries (a [`StateRequest`]) with the latest status. Without the
/// queryable a job still runs; `acr status` then shows its rig's controller without its state.
async fn serve_status(
    session: &Session,
    rig: &RigId,
    last: Arc<Mutex<Option<ControllerStatus>>>,
) -> Option<zenoh::query::Queryable<()>> {
    let status_key = keys::controller_status(rig);
    let key = status_key.expr();
    let declared = session
        .declare_queryable(&key)
        .callback(move |query| {
            let sent = match acr_net::accept::<StateRequest>(&query, &status_key, acr_net::MAX_SMALL_REQUEST_BYTES) {
                // No status yet: no answer, as for a rig with no job.
                Ok(_) => match lock(&last).clone() {
                    Some(status) => query.reply(query.key_expr().clone(), acr_protocol::encode(&status)).wait(),
                    None => Ok(()),
                },
                Err(refusal) => query.reply_err(acr_protocol::encode(&refusal)).wait(),
            };
            if let Err(e) = sent {
                tracing::warn!(error = %e, "controller status reply failed");
            }
        })
        .await;
    match declared {
        Ok(q) => Some(q),
        Err(e) => {
            tracing::warn!(key, error = %e, "not answering controller status queries");
            None
        }
    }
}

/// Translation (mm) and rotation (deg) of a pose that should be the identity.
pub fn error_of(p: &acr_protocol::Pose) -> (f64, f64) {
    (p.distance() * 1e3, p.angle().to_degrees())
}

/// The platform's latest state (its `platform/state` queryable), for the last motion id.
pub async fn platform_state(session: &Session, rig: &RigId, timeout: Duration) -> Result<PlatformState, RigError> {
    let key = keys::platform_state(rig);
    let req = acr_protocol::StateRequest { v: PROTOCOL_VERSION, rig: rig.clone() };
    query::<_, PlatformState, AgentError>(session, &key, &req, timeout)
        .await?
        .map_err(|error| RigError::Platform { rig: rig.clone(), error })
}

impl RigIo for ZenohRig {
    async fn capture(&mut self, after_motion: u64) -> Result<Frame, IoError> {
        let key = keys::camera_capture(&self.rig);
        let req = CaptureRequest { v: PROTOCOL_VERSION, rig: self.rig.clone(), after_motion, with_depth: true };
        let (session, limit) = (self.session.clone(), self.timeouts.capture);
        let whom = format!("rig {} camera", self.rig);
        let frame = self
            .patiently(&whom, limit, query::<_, Frame, AgentError>(&session, &key, &req, limit))
            .await
            .map_err(transport("capture"))?
            .map_err(refused("capture"))?;
        if self.truth_per_frame {
            if let Some(t) = self.truth().await {
                self.truth.insert(frame.seq, t);
            }
        }
        if let Some(m) = &self.ros2 {
            m.frame(&frame).await;
        }
        Ok(frame)
    }

    async fn estimate(
        &mut self,
        frame: &Frame,
        method: Method,
        prediction: Option<&Prediction>,
    ) -> Result<Estimate, EstimateFailure> {
        let key = keys::estimator_estimate();
        let req = EstimateRequest {
            v: PROTOCOL_VERSION,
            reference: self.reference.hash.clone(),
            method,
            frame: frame.clone(),
            prediction: prediction.cloned(),
        };
        let mut registered_again = false;
        let (session, limit) = (self.session.clone(), self.timeouts.estimate);
        loop {
            let answer = self
                .patiently("the estimator", limit, query::<_, Estimate, EstimateError>(&session, &key, &req, limit))
                .await
                .map_err(|e| EstimateFailure::Io(transport("estimate")(e)))?;
            match answer {
                Ok(e) => {
                    if let Some(m) = &self.ros2 {
                        m.estimate(&e, frame.stamp_ns).await;
                    }
                    return Ok(e);
                }
                // The estimator restarted or a standby took over: register again, once.
                Err(e) if e.code == EstimateErrorCode::UnknownReference && !registered_again => {
                    tracing::info!("estimator lost the reference; registering again");
                    registered_again = true;
                    self.register().await?;
                }
                Err(e) => return Err(EstimateFailure::Estimator(e)),
            }
        }
    }

    async fn lease(&mut self, op: LeaseOp, job: u64) -> Result<Lease, IoError> {
        match (op, self.lease.take()) {
            (LeaseOp::Acquire, None) => {
                let holder = holder_name(&self.session, &format!("a job on rig {}", self.rig));
                let (lease, keeper) =
                    LeaseKeeper::acquire(&self.session, &self.rig, job, holder, JOB_LEASE_TTL).await?;
                self.lease = Some(keeper);
                Ok(lease)
            }
            (LeaseOp::Acquire | LeaseOp::Renew, Some(keeper)) => {
                let lease = keeper.refresh().await;
                self.lease = Some(keeper);
                lease
            }
            (LeaseOp::Release, Some(keeper)) => keeper.release().await,
            (LeaseOp::Renew | LeaseOp::Release, None) => Err(IoError::Refused {
                operation: "lease",
                code: acr_protocol::AgentErrorCode::NotHolder,
                message: format!("this job holds no lease on rig {}", self.rig),
            }),
        }
    }

    async fn execute(&mut self, command: MotionCommand) -> Result<MotionResult, IoError> {
        let key = keys::platform_move(&self.rig);
        let (session, limit) = (self.session.clone(), self.timeouts.motion);
        let whom = format!("rig {} platform", self.rig);
        self.patiently(&whom, limit, query::<_, MotionResult, AgentError>(&session, &key, &command, limit))
            .await
            .map_err(transport("motion"))?
            .map_err(refused("motion"))
    }

    async fn report(&mut self, status: &ControllerStatus) {
        *lock(&self.last_status) = Some(status.clone());
        emit(&self.events, || JobEvent::Status(status.clone()));
        if let Some(m) = &self.ros2 {
            m.status(status).await;
        }
        if let Err(e) = publish(&self.session, &keys::controller_status(&self.rig), status).await {
            tracing::warn!(error = %e, "status not published");
        }
    }
}

/// One frame from the rig's camera, taken after the platform's last acknowledged motion.
pub async fn capture_frame(
    session: &Session,
    rig: &RigId,
    with_depth: bool,
    timeouts: &Timeouts,
) -> Result<Frame, RigError> {
    // A camera with no platform (a replay with --no-platform, a camera on a tripod) has no motion
    // to wait for: without a live platform agent the frame is taken after motion 0.
    // (A platform in this very session has no token this session sees: its state is still asked.)
    let alive = acr_net::is_alive(session, AgentRole::Platform, &AgentId::from(rig), PLATFORM_SEEN).await;
    let after_motion = match alive {
        Ok(false) => match platform_state(session, rig, PLATFORM_SEEN).await {
            Ok(state) => state.last_motion,
            Err(_) => {
                tracing::info!(%rig, "no platform agent: capturing without waiting for a motion");
                0
            }
        },
        _ => platform_state(session, rig, timeouts.motion).await?.last_motion,
    };
    let key = keys::camera_capture(rig);
    let req = CaptureRequest { v: PROTOCOL_VERSION, rig: rig.clone(), after_motion, with_depth };
    query::<_, Frame, AgentError>(session, &key, &req, timeouts.capture)
        .await?
        .map_err(|error| RigError::Camera { rig: rig.clone(), error })
}

/// How long `capture_frame` looks for the rig's platform agent, and then asks it for its state,
/// before taking it for absent.
const PLATFORM_SEEN: Duration = Duration::from_secs(2);

/// How long the lease of a single motion (`acr move`) lives without a renewal.
const MOVE_LEASE_TTL: Duration = Duration::from_secs(5);

/// Send one hand motion (`before_from_after`) as a job of its own: under a short lease of the
/// rig (refused as `rig_busy` while a job holds it), with the next free motion id.
pub async fn send_motion(
    session: &Session,
    rig: &RigId,
    hand_motion: &nalgebra::Isometry3<f64>,
    timeouts: &Timeouts,
) -> Result<MotionResult, RigError> {
    let job = acr_protocol::random_id();
    let holder = holder_name(session, &format!("acr move on rig {rig}"));
    let (lease, keeper) = LeaseKeeper::acquire(session, rig, job, holder, MOVE_LEASE_TTL)
        .await
        .map_err(|error| RigError::Lease { rig: rig.clone(), error })?;
    let Some(id) = lease.last_motion.checked_add(1).filter(|id| *id <= acr_protocol::MAX_ID) else {
        return Err(RigError::MotionIdsExhausted { rig: rig.clone(), last: lease.last_motion });
    };
    let cmd = MotionCommand {
        v: PROTOCOL_VERSION,
        rig: rig.clone(),
        id,
        job,
        epoch: lease.epoch,
        hand_motion: acr_protocol::Pose::from_isometry(hand_motion),
        secret: lease.secret.clone(),
    };
    let answer = query::<_, MotionResult, AgentError>(session, &keys::platform_move(rig), &cmd, timeouts.motion).await;
    if let Err(e) = keeper.release().await {
        tracing::warn!(rig = %rig, error = %e, "the motion's lease was not released; it ends with its token");
    }
    answer?.map_err(|error| RigError::Platform { rig: rig.clone(), error })
}
