//! The controller daemon (`acr controller`): serves `rig/{rig}/controller/job` for each of its
//! rigs. A [`JobRequest`] starts a relocalization job (one at a time per rig; progress on
//! `controller/status`), answered with a [`JobResult`] when the job ends. Each job id runs at most
//! once: it is written to its journal before the job's first motion. A job that fails, or
//! panics, is answered with the reason; the daemon and its other rigs go on.

use acr_protocol::sync::lock;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use acr_controller::{profile_path, StrategyConfig};
use acr_net::{accept, reply, reply_err};
use acr_protocol::keys::{self, AgentId, AgentRole};
use acr_protocol::{AgentError, AgentErrorCode, JobRequest, JobResult, RigId, PROTOCOL_VERSION};
use tracing::{info, warn, Instrument};
use zenoh::query::Query;
use zenoh::Session;

use crate::error::HandOverError;
use crate::journal::Journal;
use crate::runner::{relocalize, HandEyeProfile, JobSettings, JobSpec, Watch};

/// Largest JobRequest accepted: a reference image of 8192 x 8192 RGB and change.
const MAX_JOB_REQUEST_BYTES: usize = 8192 * 8192 * 3 + 64 * 1024;

/// What the daemon applies to every job it runs.
#[derive(Clone, Debug)]
pub struct DaemonConfig {
    /// Where rig hand-eye profiles live (see [`acr_controller::profile_path`]).
    pub profile_dir: Option<PathBuf>,
    /// How long a job waits for an estimator to come up.
    pub estimator_wait: Duration,
    /// The journal of job ids started.
    pub journal: PathBuf,
    /// Publish each job to ROS 2 tools, in this ROS graph.
    pub ros2: Option<acr_ros2::Graph>,
}

/// Serve jobs for every rig in `rigs` until the session closes.
pub async fn serve(session: &Session, rigs: &[RigId], config: &DaemonConfig) -> anyhow::Result<()> {
    let journal = Arc::new(Mutex::new(Journal::open(&config.journal)?));
    let mut tasks = tokio::task::JoinSet::new();
    for rig in rigs {
        let key = keys::controller_job(rig);
        let jobs = session.declare_queryable(key.expr()).await.map_err(|e| anyhow::anyhow!("{}: {e}", key.expr()))?;
        let alive = acr_net::declare_alive(session, AgentRole::Controller, &AgentId::from(rig)).await?;
        let span = tracing::error_span!("controller", rig = %rig);
        info!(parent: &span, key = %key.expr(), "controller serving jobs");
        let (session, rig, config, journal) = (session.clone(), rig.clone(), config.clone(), journal.clone());
        tasks.spawn(
            async move {
                let _alive = alive;
                while let Ok(query) = jobs.recv_async().await {
                    serve_job(&session, &rig, &key, query, &config, &journal).await;
                }
            }
            .instrument(span),
        );
    }
    while let Some(done) = tasks.join_next().await {
        if let Err(e) = done {
            warn!(error = %e, "a rig's job service ended");
        }
    }
    Ok(())
}

async fn serve_job(
    session: &Session,
    rig: &RigId,
    key: &keys::Key,
    query: Query,
    config: &DaemonConfig,
    journal: &Mutex<Journal>,
) {
    let req = match accept::<JobRequest>(&query, key, MAX_JOB_REQUEST_BYTES) {
        Ok(r) => r,
        Err(e) => {
            warn!(code = e.code.as_str(), error = %e.message, "job request refused");
            return answer(&query, Err(e)).await;
        }
    };
    let job = req.job;
    let started = lock(journal).start(job);
    match started {
        Ok(true) => {}
        Ok(false) => {
            let message = format!("job {job} was started before; a job runs at most once (send a new id)");
            warn!(job, "job id seen before: refused");
            return answer(&query, Err(AgentError::new(AgentErrorCode::JobSeen, message))).await;
        }
        Err(e) => return answer(&query, Err(AgentError::new(AgentErrorCode::Internal, format!("{e:#}")))).await,
    }
    info!(job, strategy = %req.strategy, "job started");
    let spec = match job_spec(req, config) {
        Ok(spec) => spec,
        Err(e) => return answer(&query, Err(AgentError::new(AgentErrorCode::JobFailed, format!("{e:#}")))).await,
    };
    // Its own task: a panic in the job is answered, not the end of the daemon.
    let (s, watch) = (session.clone(), Watch { ros2: config.ros2.clone(), ..Watch::default() });
    let run = tokio::spawn(async move { relocalize(&s, spec, &watch).await });
    let result = match run.await {
        Ok(Ok(o)) => {
            let r = &o.report;
            info!(job, converged = r.converged, iterations = r.iterations, "job ended");
            serde_json::to_string(r)
                .map(|report_json| JobResult {
                    v: PROTOCOL_VERSION,
                    rig: rig.clone(),
                    job,
                    converged: r.converged,
                    stop_reason: r.stop_reason.to_string(),
                    iterations: r.iterations,
                    final_afd_px: r.final_afd_px,
                    final_error_mm: r.final_error_mm,
                    final_error_deg: r.final_error_deg,
                    report_json,
                })
                .map_err(|e| AgentError::new(AgentErrorCode::Internal, format!("job {job}'s report: {e}")))
        }
        Ok(Err(e)) => Err(AgentError::new(AgentErrorCode::JobFailed, format!("job {job} on rig {rig} failed: {e:#}"))),
        Err(e) => Err(AgentError::new(AgentErrorCode::Internal, format!("job {job} on rig {rig} panicked: {e}"))),
    };
    answer(&query, result).await;
}

async fn answer(query: &Query, result: Result<JobResult, AgentError>) {
    let sent = match result {
        Ok(r) => reply(query, &r).await,
        Err(e) => reply_err(query, &e).await,
    };
    if let Err(e) = sent {
        warn!(error = %e, "job answer not sent (the client went away)");
    }
}

/// How long to look for the rig's controller daemon before handing it a job.
const DAEMON_LOOKUP: Duration = Duration::from_secs(5);

/// What became of a job handed to a daemon.
#[derive(Debug)]
pub enum Handed {
    /// The daemon ran it to its end.
    Ended(Box<JobResult>),
    /// The daemon refused it, or could not run it (the error says why; nothing of the job ran,
    /// or its failure is in the message).
    Refused(AgentError),
    /// The daemon went away (or its answer never came) while the job ran: the outcome is unknown.
    Unknown(String),
}

/// Hand `req` to its rig's controller daemon once, never again whatever happens, and wait for its
/// end for at most `limit`. The daemon's liveliness token is watched: if it goes away before the
/// answer, the job's outcome is [`Handed::Unknown`]. `Err` means no daemon was alive to hand it to.
pub async fn hand_over(session: &Session, req: &JobRequest, limit: Duration) -> Result<Handed, HandOverError> {
    let rig = &req.rig;
    let daemon = keys::alive(AgentRole::Controller, &AgentId::from(rig)).expr();
    if !acr_net::token_alive(session, &daemon, DAEMON_LOOKUP).await {
        return Err(HandOverError::NoDaemon { rig: rig.clone() });
    }
    // A token on the daemon's key went away: the daemon's, or only its job's own (which ends
    // before the answer is sent). Which it was is asked again below.
    let (gone_tx, mut gone) = tokio::sync::mpsc::unbounded_channel::<()>();
    let _watch = session
        .liveliness()
        .declare_subscriber(&daemon)
        .callback(move |sample| {
            if sample.kind() == zenoh::sample::SampleKind::Delete {
                let _ = gone_tx.send(());
            }
        })
        .await
        .map_err(|e| HandOverError::Watch { token: daemon.clone(), detail: e.to_string() })?;
    let key = keys::controller_job(rig);
    let start = std::time::Instant::now();
    let answer = acr_net::query_once::<_, JobResult, AgentError>(session, &key, req, limit);
    let mut answer = std::pin::pin!(answer);
    loop {
        tokio::select! {
            a = &mut answer => return Ok(match a {
                Ok(Ok(r)) => Handed::Ended(Box::new(r)),
                Ok(Err(e)) => Handed::Refused(e),
                // The query can end early without any reply (the router restarted, the link
                // dropped): say when, since the daemon may still be running the job.
                Err(acr_net::QueryError::NoReply { .. }) if start.elapsed() + Duration::from_secs(1) < limit => {
                    Handed::Unknown(format!(
                        "the request ended after {:.1} s without an answer (a router restart or a lost link?); \
                         the daemon may still be running the job: `acr status` shows it",
                        start.elapsed().as_secs_f64()
                    ))
                }
                Err(e) => Handed::Unknown(e.to_string()),
            }),
            Some(()) = gone.recv() => {
                if !acr_net::token_alive(session, &daemon, DAEMON_LOOKUP).await {
                    return Ok(Handed::Unknown("the controller daemon went away during the job".into()));
                }
            }
        }
    }
}

fn job_spec(req: JobRequest, config: &DaemonConfig) -> anyhow::Result<JobSpec> {
    let path = profile_path(config.profile_dir.as_deref(), &req.rig)?;
    let settings = JobSettings {
        strategy: req.strategy,
        config: StrategyConfig {
            afd_threshold_px: req.afd_threshold_px,
            max_iterations: req.max_iterations,
            ..StrategyConfig::default()
        },
        estimator_wait: config.estimator_wait,
        profile: HandEyeProfile::Use { path, warm_start: true },
    };
    Ok(JobSpec { rig: req.rig, job: req.job, reference: req.reference, intrinsics: req.reference_intrinsics, settings })
}
