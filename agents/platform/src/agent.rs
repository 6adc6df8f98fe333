//! The platform agent over Zenoh: `platform/lease`, `platform/move` and `platform/state` for one
//! rig. Every query is acted on only when it comes on the agent's own key and names its rig; the
//! holder of a lease is watched through its liveliness token, and the lease ends when the token
//! goes away.

use acr_protocol::sync::lock;
use std::collections::HashMap;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_net::{accept, publish, reply, reply_err, MAX_SMALL_REQUEST_BYTES};
use acr_protocol::keys::{self, Key};
use acr_protocol::{AgentError, LeaseOp, LeaseRequest, MotionCommand, MotionOutcome, RefusalCode, StateRequest};
use tracing::{info, warn, Instrument};
use zenoh::query::Query;

use crate::{Platform, PlatformDriver};

/// How long an acquisition waits to see the holder's liveliness token.
const TOKEN_WAIT: Duration = Duration::from_secs(2);

/// Serve the rig's platform keys until the session closes. `on_executed` is told each newly
/// executed motion id (the camera uses it for freshness). Everything it logs is in a `platform`
/// span naming the rig.
pub async fn serve<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: impl Fn(u64) + Send + 'static,
) -> anyhow::Result<()> {
    let rig = lock(&platform).rig.clone();
    let span = tracing::error_span!("platform", rig = %rig);
    serve_rig(session, platform, on_executed, &rig).instrument(span).await
}

async fn serve_rig<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: impl Fn(u64) + Send + 'static,
    rig: &acr_protocol::RigId,
) -> anyhow::Result<()> {
    let (move_key, state_key, lease_key) =
        (keys::platform_move(rig), keys::platform_state(rig), keys::platform_lease(rig));
    let declare = |key: &Key| session.declare_queryable(key.expr());
    let moves = declare(&move_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", move_key.expr()))?;
    let states = declare(&state_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", state_key.expr()))?;
    let leases = declare(&lease_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", lease_key.expr()))?;
    // Jobs whose holder's token went away, from the liveliness subscribers' callbacks.
    let (gone_tx, mut gone) = tokio::sync::mpsc::unbounded_channel::<u64>();
    let mut watches: HashMap<u64, zenoh::pubsub::Subscriber<()>> = HashMap::new();
    info!(epoch = lock(&platform).epoch(), "platform serving");
    loop {
        tokio::select! {
            q = moves.recv_async() => match q {
                Ok(q) => {
                    if let Some(id) = motion(&q, &move_key, &platform).await {
                        on_executed(id);
                    }
                    let state = lock(&platform).state();
                    if let Err(e) = publish(session, &state_key, &state).await {
                        warn!(error = %e, "state not published");
                    }
                }
                Err(_) => break,
            },
            q = states.recv_async() => match q {
                Ok(q) => {
                    let answer = accept::<StateRequest>(&q, &state_key, MAX_SMALL_REQUEST_BYTES)
                        .map(|_| lock(&platform).state());
                    answer_with(&q, answer).await;
                }
                Err(_) => break,
            },
            q = leases.recv_async() => match q {
                Ok(q) => lease(session, &q, &lease_key, &platform, &gone_tx, &mut watches).await,
                Err(_) => break,
            },
            Some(job) = gone.recv() => {
                watches.remove(&job);
                if lock(&platform).token_gone(job) {
                    info!(job, "lease ended: its holder's token went away");
                }
            },
        }
    }
    Ok(())
}

/// One motion query: the executed id, if it moved.
async fn motion<D: PlatformDriver + 'static>(
    query: &Query,
    key: &Key,
    platform: &Arc<Mutex<Platform<D>>>,
) -> Option<u64> {
    let cmd = match accept::<MotionCommand>(query, key, MAX_SMALL_REQUEST_BYTES) {
        Ok(cmd) => cmd,
        Err(e) => {
            warn!(key = %query.key_expr(), code = e.code.as_str(), error = %e.message, "motion command refused");
            answer_err(query, &e).await;
            return None;
        }
    };
    let (p, span) = (platform.clone(), tracing::Span::current());
    let result = match tokio::task::spawn_blocking(move || span.in_scope(|| lock(&p).handle(&cmd))).await {
        Ok(r) => r,
        Err(e) => {
            // The driver panicked mid-motion: nobody knows where the hand is.
            answer_err(query, &AgentError::new(acr_protocol::AgentErrorCode::Driver, format!("driver panicked: {e}")))
                .await;
            return None;
        }
    };
    let (id, job) = (result.id, result.job);
    match result.outcome {
        MotionOutcome::Executed => info!(id, job, "motion executed"),
        MotionOutcome::AlreadyExecuted => info!(id, job, "repeated motion id: not moved again"),
        // Too soon for the rate limit: the controller sends it again when the limit allows.
        MotionOutcome::Refused if result.refusal == Some(RefusalCode::RateExceeded) => {
            info!(id, job, retry_after_ms = ?result.retry_after_ms, "motion too soon for the rate limit")
        }
        MotionOutcome::Refused | MotionOutcome::Unknown => {
            let code = result.refusal.map_or("", RefusalCode::as_str);
            warn!(id, job, outcome = ?result.outcome, code, reason = %result.reason, "motion not executed")
        }
    }
    let executed = (result.outcome == MotionOutcome::Executed).then_some(id);
    if let Err(e) = reply(query, &result).await {
        warn!(id, error = %e, "motion result not sent");
    }
    executed
}

/// One lease query. An acquisition needs the holder's token to be there or to appear within
/// [`TOKEN_WAIT`] (declared just before the request, it may not have reached the router yet);
/// once granted, the token is watched and its going away ends the lease.
async fn lease<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    query: &Query,
    key: &Key,
    platform: &Arc<Mutex<Platform<D>>>,
    gone_tx: &tokio::sync::mpsc::UnboundedSender<u64>,
    watches: &mut HashMap<u64, zenoh::pubsub::Subscriber<()>>,
) {
    let req = match accept::<LeaseRequest>(query, key, MAX_SMALL_REQUEST_BYTES) {
        Ok(r) => r,
        Err(e) => return answer_err(query, &e).await,
    };
    let token = keys::lease_token(&req.rig, req.job).expr();
    let alive = req.op != LeaseOp::Acquire || acr_net::token_appears(session, &token, TOKEN_WAIT).await;
    let answer = lock(platform).lease_at(&req, Instant::now(), alive);
    if let (Ok(_), LeaseOp::Acquire) = (&answer, req.op) {
        if let std::collections::hash_map::Entry::Vacant(slot) = watches.entry(req.job) {
            let tx = gone_tx.clone();
            let job = req.job;
            let watch = session
                .liveliness()
                .declare_subscriber(&token)
                .callback(move |sample| {
                    if sample.kind() == zenoh::sample::SampleKind::Delete {
                        let _ = tx.send(job);
                    }
                })
                .await;
            match watch {
                Ok(w) => {
                    slot.insert(w);
                }
                Err(e) => warn!(token, error = %e, "the holder's token is not watched; the lease ends by expiry only"),
            }
        }
        info!(job = req.job, holder = %req.holder, "lease granted");
    }
    if let (Ok(_), LeaseOp::Release) = (&answer, req.op) {
        watches.remove(&req.job);
        info!(job = req.job, "lease released");
    }
    answer_with(query, answer).await;
}

async fn answer_with<M: acr_protocol::Message>(query: &Query, answer: Result<M, AgentError>) {
    match answer {
        Ok(m) => {
            if let Err(e) = reply(query, &m).await {
                warn!(key = %query.key_expr(), error = %e, "reply not sent");
            }
        }
        Err(e) => answer_err(query, &e).await,
    }
}

async fn answer_err(query: &Query, e: &AgentError) {
    if let Err(e) = reply_err(query, e).await {
        warn!(key = %query.key_expr(), error = %e, "error reply not sent");
    }
}
