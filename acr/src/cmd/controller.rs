//! `acr controller`: the controller as a daemon. It serves `rig/{rig}/controller/job` for each
//! rig given: a JobRequest starts a relocalization job (one at a time per rig; progress on
//! `controller/status`), answered with a JobResult when the job ends.

use std::path::PathBuf;
use std::process::ExitCode;

use acr_protocol::net::{reply, reply_err, request, ZenohArgs};
use acr_protocol::{keys, AgentError, JobRequest, JobResult, PROTOCOL_VERSION};
use clap::Args;
use tracing::{info, warn};
use zenoh::Session;

use super::relocalize::{relocalize, JobArgs, Profiles, Watch};

#[derive(Args, Debug)]
pub struct ControllerArgs {
    /// Rigs this controller drives (repeatable).
    #[arg(long = "rig", required = true)]
    pub rigs: Vec<String>,
    /// Where rig hand-eye profiles live (see `acr relocalize --help`).
    #[arg(long)]
    pub profile_dir: Option<PathBuf>,
    /// How long a job waits for an estimator to come up, seconds.
    #[arg(long, default_value_t = 60)]
    pub estimator_wait: u64,
}

pub async fn run(zenoh: &ZenohArgs, args: &ControllerArgs) -> anyhow::Result<ExitCode> {
    for rig in &args.rigs {
        keys::validate_rig_id(rig)?;
    }
    let session = zenoh.open().await?;
    let mut rigs = tokio::task::JoinSet::new();
    for rig in &args.rigs {
        let (session, rig, profile_dir, wait) =
            (session.clone(), rig.clone(), args.profile_dir.clone(), args.estimator_wait);
        rigs.spawn(async move { serve_jobs(&session, &rig, profile_dir, wait).await });
    }
    tokio::select! {
        _ = super::shutdown_signal() => {}
        Some(done) = rigs.join_next() => done??,
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}

async fn serve_jobs(
    session: &Session,
    rig: &str,
    profile_dir: Option<PathBuf>,
    estimator_wait: u64,
) -> anyhow::Result<()> {
    let key = keys::controller_job(rig)?;
    let jobs = session.declare_queryable(key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let _alive = acr_protocol::net::declare_alive(session, "controller", rig).await?;
    info!(rig, key = %key.expr(), "controller serving jobs");
    while let Ok(query) = jobs.recv_async().await {
        let req = match request::<JobRequest>(&query) {
            Ok(r) if r.rig == rig => r,
            Ok(r) => {
                reply_err(
                    &query,
                    &AgentError::new(format!("job for rig {:?} sent to the controller of {rig:?}", r.rig)),
                )
                .await?;
                continue;
            }
            Err(e) => {
                warn!(rig, error = %e, "malformed job request");
                reply_err(&query, &AgentError::new(format!("malformed JobRequest: {e}"))).await?;
                continue;
            }
        };
        let job = JobArgs {
            strategy: req.strategy.clone(),
            afd_threshold: req.afd_threshold_px,
            max_iterations: req.max_iterations,
            estimator_wait,
            forget_hand_eye: false,
            profile_dir: profile_dir.clone(),
        };
        info!(rig, strategy = %req.strategy, "job started");
        let outcome =
            relocalize(session, rig, req.reference, req.reference_intrinsics, &job, &Watch::default(), Profiles::Use)
                .await;
        match outcome {
            Ok(o) => {
                let r = &o.report;
                let result = JobResult {
                    v: PROTOCOL_VERSION,
                    rig: rig.to_string(),
                    converged: r.converged,
                    stop_reason: r.stop_reason.to_string(),
                    iterations: r.iterations,
                    final_afd_px: r.final_afd_px,
                    final_error_mm: r.final_error_mm,
                    final_error_deg: r.final_error_deg,
                    report_json: serde_json::to_string(r)?,
                };
                info!(rig, converged = r.converged, iterations = r.iterations, "job ended");
                reply(&query, &result).await?;
            }
            Err(e) => reply_err(&query, &AgentError::new(format!("job on rig {rig} failed: {e:#}"))).await?,
        }
    }
    Ok(())
}
