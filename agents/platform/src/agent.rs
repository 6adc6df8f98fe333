//! The platform agent over Zenoh: `platform/move` and `platform/state` for one rig.

use std::sync::{Arc, Mutex};

use acr_net::{publish, reply, reply_err, request};
use acr_protocol::{keys, AgentError, MotionCommand, MotionOutcome, RefusalCode, StateRequest};
use tracing::{info, warn};

use crate::{Platform, PlatformDriver};

/// Serve `platform/move` and `platform/state` (queryable and publisher) until the session closes.
/// `on_executed` is told each newly executed motion id (the camera uses it for freshness).
pub async fn serve<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: impl Fn(u64) + Send + 'static,
) -> anyhow::Result<()> {
    let rig = lock(&platform).rig.clone();
    let move_key = keys::platform_move(&rig);
    let state_key = keys::platform_state(&rig);
    let moves = session.declare_queryable(move_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let states = session.declare_queryable(state_key.expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    info!(rig = %rig, key = %move_key.expr(), "platform serving");
    loop {
        let query = tokio::select! {
            q = moves.recv_async() => match q { Ok(q) => q, Err(_) => break },
            q = states.recv_async() => match q {
                Ok(q) => {
                    match request::<StateRequest>(&q) {
                        Ok(_) => { let s = lock(&platform).state(); reply(&q, &s).await? }
                        Err(e) => reply_err(&q, &AgentError::new(format!("malformed StateRequest: {e}"))).await?,
                    }
                    continue;
                }
                Err(_) => break,
            },
        };
        let cmd: MotionCommand = match request(&query) {
            Ok(cmd) => cmd,
            Err(e) => {
                warn!(rig = %rig, error = %e, "malformed motion command");
                reply_err(&query, &AgentError::new(format!("malformed MotionCommand: {e}"))).await?;
                continue;
            }
        };
        if cmd.rig != rig {
            reply_err(&query, &AgentError::new(format!("command for rig {:?} sent to rig {rig:?}", cmd.rig))).await?;
            continue;
        }
        let platform = platform.clone();
        let result = tokio::task::spawn_blocking(move || lock(&platform).handle(&cmd)).await?;
        match result.outcome {
            MotionOutcome::Executed => {
                info!(rig = %rig, id = result.id, "motion executed");
                on_executed(result.id);
            }
            MotionOutcome::AlreadyExecuted => info!(rig = %rig, id = result.id, "repeated motion id: not moved again"),
            MotionOutcome::Refused => {
                let code = result.refusal.map_or("", RefusalCode::as_str);
                warn!(rig = %rig, id = result.id, code, reason = %result.reason, "motion refused")
            }
            MotionOutcome::Unknown => {
                warn!(rig = %rig, id = result.id, reason = %result.reason, "motion outcome unknown")
            }
        }
        reply(&query, &result).await?;
        publish(session, &state_key, &result.state).await?;
    }
    Ok(())
}

/// A poisoned lock means a driver panicked mid-motion; the state is still the last consistent one.
pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
