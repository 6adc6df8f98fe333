//! One relocalization job on one rig: register the reference with every estimator, run the
//! strategy's loop over [`ZenohRig`] (recorded when a recorder is given), fill in the truth of
//! simulated rigs, keep the rig's hand-eye profile.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use acr_controller::{
    load_profile, save_profile, strategy_by_name, AcrDx, JobConfig, JobReport, RigIo, Strategy, StrategyConfig,
};
use acr_protocol::keys::{self, AgentId, AgentRole};
use acr_protocol::{
    reference_hash, ControllerStatus, Intrinsics, JobState, Pose, ReferenceRegistered, ReferenceRegistration, RgbImage,
    RigId, PROTOCOL_VERSION,
};
use acr_record::report::{write_job_pictures, JobPictures, ReportError};
use acr_record::tap::Tap;
use acr_record::{Recorder, Role};
use tracing::Instrument;
use zenoh::Session;

use crate::error::WriteJsonError;
use crate::event::{emit, Events, JobEvent};
use crate::rig_io::{Timeouts, ZenohRig};

/// What a job is: which rig, where to (the reference), and how ([`JobSettings`]).
#[derive(Clone, Debug)]
pub struct JobSpec {
    /// The rig to move.
    pub rig: RigId,
    /// The job's id (1..=2^53 - 1): its lease and every motion carry it.
    pub job: u64,
    /// The reference image and the intrinsics of the camera that took it.
    pub reference: RgbImage,
    /// The intrinsics of the camera that took the reference.
    pub intrinsics: Intrinsics,
    /// How the job runs.
    pub settings: JobSettings,
}

/// How a job runs, whatever its rig and reference.
#[derive(Clone, Debug)]
pub struct JobSettings {
    /// One of [`acr_controller::STRATEGY_NAMES`].
    pub strategy: String,
    /// The strategy's settings (thresholds, iteration limit).
    pub config: StrategyConfig,
    /// How long to wait for an estimator to come up.
    pub estimator_wait: Duration,
    /// The rig's hand-eye profile (acr-dx).
    pub profile: HandEyeProfile,
}

/// Whether a job reads and writes the rig's hand-eye profile.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HandEyeProfile {
    /// Save what the job learns at `path`; warm-start acr-dx from it unless `warm_start` is false.
    Use {
        /// The rig's profile file ([`acr_controller::profile_path`]).
        path: PathBuf,
        /// Whether acr-dx starts from the saved transform.
        warm_start: bool,
    },
    /// Neither load nor save: benchmark episodes and demos stay independent.
    Ignore,
}

impl JobSettings {
    /// The job's strategy; acr-dx starts from the rig's saved hand-eye transform when there is one.
    fn strategy(&self, events: &Option<Events>) -> anyhow::Result<Box<dyn Strategy>> {
        let cfg = self.config.clone();
        let path = match &self.profile {
            HandEyeProfile::Use { path, warm_start: true } if self.strategy == AcrDx::NAME => path,
            _ => return Ok(strategy_by_name(&self.strategy, &cfg)?),
        };
        Ok(match load_profile(path)? {
            Some(x) => {
                emit(events, || JobEvent::WarmStart { path: path.clone(), hand_eye: x.clone() });
                Box::new(AcrDx::with_hand_eye(cfg, x))
            }
            None => Box::new(AcrDx::new(cfg)),
        })
    }
}

/// How a job is watched: its events as it goes, a recording, ROS 2 tools.
#[derive(Clone, Default)]
pub struct Watch {
    /// Who hears the job's [`JobEvent`]s (the command line prints them as progress lines).
    pub events: Option<Events>,
    /// Record the job's messages.
    pub recorder: Option<Recorder>,
    /// Publish the job to ROS 2 tools (docs/ros2.md), in this ROS graph.
    pub ros2: Option<acr_ros2::Graph>,
}

/// A finished job: the controller's report (with truth for sim rigs), for sim rigs the camera's
/// true path length (mm, degrees), and what the report pictures are drawn from.
pub struct Outcome {
    /// The controller's report.
    pub report: JobReport,
    /// The camera's true path length (mm, degrees), for sim rigs.
    pub path: Option<(f64, f64)>,
    /// The reference image.
    pub reference: RgbImage,
    /// The job's first frame (before its first motion) and its last.
    pub initial: Option<RgbImage>,
    /// The job's last frame.
    pub last: Option<RgbImage>,
    /// `ref_from_cur` of each estimate acted on.
    pub estimates: Vec<Pose>,
}

/// What [`Outcome::write_report`] wrote beside summary.json.
#[derive(Debug)]
pub struct ReportFiles {
    /// The pictures written, or why they are incomplete (the ones before the failure are written).
    pub pictures: Result<Vec<PathBuf>, ReportError>,
}

impl Outcome {
    /// Write summary.json and the pictures into `dir`: `Err` when summary.json is not written; a
    /// picture that cannot be drawn (no font) is in the answer and the rest still written.
    pub fn write_report(&self, dir: &Path) -> Result<ReportFiles, WriteJsonError> {
        write_json(&dir.join("summary.json"), &self.report)?;
        let pictures = JobPictures {
            reference: &self.reference,
            initial: self.initial.as_ref(),
            last: self.last.as_ref(),
            report: &self.report,
            estimates: &self.estimates,
        };
        Ok(ReportFiles { pictures: write_job_pictures(dir, &pictures) })
    }
}

/// Write `value` as pretty JSON, creating the folder; atomically, so a crash never leaves half
/// a summary.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), WriteJsonError> {
    let mut text = serde_json::to_vec_pretty(value)?;
    text.push(b'\n');
    acr_protocol::files::write_atomic(path, &text)
        .map_err(|error| WriteJsonError::Write { path: path.to_path_buf(), error })
}

/// Run one job to its end, in a tracing span of its own (`job{rig, job}`).
pub async fn relocalize(session: &Session, spec: JobSpec, watch: &Watch) -> anyhow::Result<Outcome> {
    let span = tracing::error_span!("job", rig = %spec.rig, job = spec.job);
    run(session, spec, watch).instrument(span).await
}

async fn run(session: &Session, spec: JobSpec, watch: &Watch) -> anyhow::Result<Outcome> {
    let settings = &spec.settings;
    let mut strategy = settings.strategy(&watch.events)?;
    let rig = &spec.rig;
    // Others see that this rig has a controller at work (undeclared when the job ends).
    let _alive = acr_net::declare_alive(session, AgentRole::Controller, &AgentId::from(rig)).await?;
    let timeouts = Timeouts::default();
    let hash = reference_hash(&spec.intrinsics, &spec.reference);
    let registration = ReferenceRegistration {
        v: PROTOCOL_VERSION,
        hash: hash.clone(),
        intrinsics: spec.intrinsics.clone(),
        image: spec.reference.clone(),
    };
    let reference_key = keys::estimator_reference(&hash)?;
    if let Some(recorder) = &watch.recorder {
        recorder.message(&reference_key, Role::Request, &registration);
    }
    let mut zenoh_rig = ZenohRig::new(session.clone(), rig, registration, timeouts.clone()).await;
    zenoh_rig.events = watch.events.clone();
    if let Some(graph) = &watch.ros2 {
        let monitor = acr_ros2::drivers::monitor::Monitor::start(session, graph, rig).await?;
        monitor.reference(&spec.reference).await;
        zenoh_rig.ros2 = Some(std::sync::Arc::new(monitor));
    }
    let mut io = Tap::new(zenoh_rig, rig, watch.recorder.clone());
    wait_for_estimator(session, &mut io, rig, spec.job, &settings.strategy, settings.estimator_wait).await?;
    let features = io.inner.register().await.map_err(|e| anyhow::anyhow!("registering the reference: {e}"))?;
    if let Some(recorder) = &watch.recorder {
        recorder.message(&reference_key, Role::Reply, &ReferenceRegistered { v: PROTOCOL_VERSION, hash, features });
    }
    emit(&watch.events, || JobEvent::ReferenceRegistered { features });
    let mut report = acr_controller::run_job(&mut io, rig, strategy.as_mut(), &JobConfig::job(spec.job)).await;
    io.inner.annotate(&mut report).await;
    if let (Some(x), HandEyeProfile::Use { path, .. }) = (&report.hand_eye, &settings.profile) {
        save_profile(path, x)?;
        emit(&watch.events, || JobEvent::ProfileSaved { path: path.clone(), hand_eye: x.clone() });
    }
    let path = io.inner.true_path().await;
    Ok(Outcome {
        report,
        path,
        reference: spec.reference,
        initial: io.first_frame,
        last: io.last_frame,
        estimates: io.estimates,
    })
}

async fn wait_for_estimator(
    session: &Session,
    io: &mut impl RigIo,
    rig: &RigId,
    job: u64,
    strategy: &str,
    wait: Duration,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + wait;
    let mut said = false;
    while !acr_net::any_alive(session, AgentRole::Estimator, Duration::from_millis(500)).await? {
        if Instant::now() > deadline {
            anyhow::bail!("no estimator alive after {wait:?}");
        }
        if !said {
            said = true;
            io.report(&ControllerStatus {
                v: PROTOCOL_VERSION,
                rig: rig.clone(),
                stamp_ns: acr_protocol::now_ns(),
                job,
                strategy: strategy.to_string(),
                state: JobState::WaitingForEstimator,
                iteration: 0,
                afd_px: None,
                estimate: None,
                rotation_bound_rad: None,
                translation_bound_m: None,
                motion: None,
                message: "no estimator is alive; waiting".into(),
            })
            .await;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    Ok(())
}
