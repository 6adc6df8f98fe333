//! The controller daemon (`acr controller`): serves `rig/{rig}/controller/job` for each of its
//! rigs. A [`JobRequest`] starts a relocalization job (one at a time per rig; progress on
//! `controller/status`), answered with a [`JobResult`] when the job ends.

use std::path::PathBuf;
use std::time::Duration;

use acr_controller::{profile_path, StrategyConfig};
use acr_net::{reply, reply_err, request};
use acr_protocol::keys::{self, AgentId, AgentRole};
use acr_protocol::{AgentError, JobRequest, JobResult, RigId, PROTOCOL_VERSION};
use tracing::{info, warn};
use zenoh::Session;

use crate::runner::{relocalize, HandEyeProfile, JobSettings, JobSpec, Watch};

/// What the daemon applies to every job it runs.
#[derive(Clone, Debug)]
pub struct DaemonConfig {
    /// Where rig hand-eye profiles live (see [`acr_controller::profile_path`]).
    pub profile_dir: Option<PathBuf>,
    /// How long a job waits for an estimator to come up.
    pub estimator_wait: Duration,
    /// Publish each job to ROS 2 tools, in this ROS graph.
    pub ros2: Option<acr_ros2::Graph>,
}

/// Serve jobs for every rig in `rigs` until the session closes or one rig's service fails.
pub async fn serve(session: &Session, rigs: &[RigId], config: &DaemonConfig) -> anyhow::Result<()> {
    let mut tasks = tokio::task::JoinSet::new();
    for rig in rigs {
        let (session, rig, config) = (session.clone(), rig.clone(), config.clone());
        tasks.spawn(async move { serve_rig(&session, &rig, &config).await });
    }
    while let Some(done) = tasks.join_next().await {
        done??;
    }
    Ok(())
}

async fn serve_rig(session: &Session, rig: &RigId, config: &DaemonConfig) -> anyhow::Result<()> {
    let key = keys::controller_job(rig);
    let jobs = session.declare_queryable(key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let _alive = acr_net::declare_alive(session, AgentRole::Controller, &AgentId::from(rig)).await?;
    info!(rig = %rig, key = %key.expr(), "controller serving jobs");
    while let Ok(query) = jobs.recv_async().await {
        let req = match request::<JobRequest>(&query) {
            Ok(r) if &r.rig == rig => r,
            Ok(r) => {
                let message = format!("job for rig {} sent to the controller of {rig}", r.rig);
                reply_err(&query, &AgentError::new(message)).await?;
                continue;
            }
            Err(e) => {
                warn!(rig = %rig, error = %e, "malformed job request");
                reply_err(&query, &AgentError::new(format!("malformed JobRequest: {e}"))).await?;
                continue;
            }
        };
        info!(rig = %rig, strategy = %req.strategy, "job started");
        let outcome = match job_spec(req, config) {
            Ok(spec) => relocalize(session, spec, &Watch { ros2: config.ros2.clone(), ..Watch::default() }).await,
            Err(e) => Err(e),
        };
        match outcome {
            Ok(o) => {
                let r = &o.report;
                let result = JobResult {
                    v: PROTOCOL_VERSION,
                    rig: rig.clone(),
                    converged: r.converged,
                    stop_reason: r.stop_reason.to_string(),
                    iterations: r.iterations,
                    final_afd_px: r.final_afd_px,
                    final_error_mm: r.final_error_mm,
                    final_error_deg: r.final_error_deg,
                    report_json: serde_json::to_string(r)?,
                };
                info!(rig = %rig, converged = r.converged, iterations = r.iterations, "job ended");
                reply(&query, &result).await?;
            }
            Err(e) => reply_err(&query, &AgentError::new(format!("job on rig {rig} failed: {e:#}"))).await?,
        }
    }
    Ok(())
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
    Ok(JobSpec { rig: req.rig, reference: req.reference, intrinsics: req.reference_intrinsics, settings })
}
