//! `acr status`: the agents alive on the network, in a table: rigs with their camera, platform,
//! sim and controller (and the running job), estimators with their load.

use std::process::ExitCode;
use std::time::Duration;

use acr_net::survey::{survey, RigSurvey};
use acr_net::ZenohArgs;
use acr_protocol::keys::AgentRole;
use clap::Args;

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// How long to wait for each round of answers, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub wait: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr status`: the exit code says how it ended.
pub async fn run(args: &StatusArgs) -> anyhow::Result<ExitCode> {
    let wait = Duration::try_from_secs_f64(args.wait).map_err(|e| anyhow::anyhow!("--wait {}: {e}", args.wait))?;
    let session = args.zenoh.open().await?;
    let found = survey(&session, wait).await;
    session.close().await.map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    let found = found?;
    if found.rigs.is_empty() && found.estimators.is_empty() {
        println!("no acr agent answered within {:.1} s", wait.as_secs_f64());
        return Ok(ExitCode::SUCCESS);
    }
    if !found.rigs.is_empty() {
        println!(
            "{:<16} {:<8} {:<9} {:<4} {:>8} {:>11}  controller",
            "rig", "camera", "platform", "sim", "motions", "last motion"
        );
        for (rig, r) in &found.rigs {
            let up = |role| if r.roles.contains(&role) { "up" } else { "-" };
            let (executed, last) = match &r.platform {
                Some(Ok(s)) => (s.motions_executed.to_string(), s.last_motion.to_string()),
                Some(Err(_)) => ("?".into(), "?".into()),
                None => ("-".into(), "-".into()),
            };
            println!(
                "{:<16} {:<8} {:<9} {:<4} {:>8} {:>11}  {}",
                rig.as_str(),
                up(AgentRole::Camera),
                up(AgentRole::Platform),
                up(AgentRole::Sim),
                executed,
                last,
                controller(r)
            );
        }
    }
    if !found.estimators.is_empty() {
        if !found.rigs.is_empty() {
            println!();
        }
        println!(
            "{:<16} {:>7} {:>6} {:>7} {:>7} {:>10} {:>9}",
            "estimator", "workers", "queue", "waiting", "working", "references", "answered"
        );
        for (id, status) in &found.estimators {
            match status {
                Some(s) => println!(
                    "{:<16} {:>7} {:>6} {:>7} {:>7} {:>10} {:>9}",
                    id.as_str(),
                    s.workers,
                    s.queue_capacity,
                    s.queued,
                    s.working,
                    s.references,
                    s.answered
                ),
                None => println!("{:<16} alive, did not answer the status query", id.as_str()),
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The controller column: the running job in words, or whether a controller is there at all.
fn controller(r: &RigSurvey) -> String {
    match (&r.job, r.roles.contains(&AgentRole::Controller)) {
        (Some(s), _) => {
            let afd = s.afd_px.map(|a| format!(", AFD {a:.2} px")).unwrap_or_default();
            format!("{}: {}, iteration {}{afd}", s.strategy, s.state, s.iteration)
        }
        (None, true) => "up, no job running".into(),
        (None, false) => "-".into(),
    }
}
