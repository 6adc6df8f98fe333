//! The platform agent over Zenoh: `platform/lease`, `platform/move` and `platform/state` for one
//! rig. Every query is acted on only when it comes on the agent's own key and names its rig; the
//! holder of a lease is watched through its liveliness token, and the lease ends when the token
//! goes away.
//!
//! Nothing a client sends holds the serving loop: motions and leases are answered by tasks of
//! their own, bounded in number ([`MOTIONS_IN_FLIGHT`], [`LEASES_IN_FLIGHT`]; the rest are
//! answered `busy` at once), and state is answered from the loop while a motion executes (the
//! driver runs outside the platform's lock). Motions still reach the driver one at a time
//! ([`Platform::turn`]).

use acr_protocol::sync::lock;
use std::collections::HashMap;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_net::{accept, publish, reply, reply_err, MAX_SMALL_REQUEST_BYTES};
use acr_protocol::keys::{self, Key};
use acr_protocol::{
    AgentError, AgentErrorCode, LeaseOp, LeaseRequest, MotionCommand, MotionOutcome, MotionResult, RefusalCode,
    StateRequest,
};
use tokio::sync::Semaphore;
use tracing::{info, warn, Instrument};
use zenoh::query::Query;

use crate::{Platform, PlatformDriver, Step};

/// How long a new acquisition waits to see the holder's liveliness token.
const TOKEN_WAIT: Duration = Duration::from_secs(2);

/// Motion queries answered at once at most: a refusal takes a moment, so only a flood fills them.
pub const MOTIONS_IN_FLIGHT: usize = 32;

/// Lease acquisitions waiting for their holder's token at once at most (2 s each):
/// a flood of token-less acquisitions is answered `busy`, and never delays motions or state.
pub const LEASES_IN_FLIGHT: usize = 4;

/// What every task of one rig's agent shares.
struct Agent<D> {
    session: zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: Box<dyn Fn(u64) + Send + Sync>,
    move_key: Key,
    state_key: Key,
    lease_key: Key,
    motions: Arc<Semaphore>,
    leases: Arc<Semaphore>,
    /// The liveliness watch of the lease's holder (at most one job's).
    watches: Mutex<HashMap<u64, zenoh::pubsub::Subscriber<()>>>,
    /// Jobs whose holder's token went away, from the watches' callbacks.
    gone: tokio::sync::mpsc::UnboundedSender<u64>,
}

/// Serve the rig's platform keys until the session closes. `on_executed` is told each newly
/// executed motion id (the camera uses it for freshness). Everything it logs is in a `platform`
/// span naming the rig.
pub async fn serve<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: impl Fn(u64) + Send + Sync + 'static,
) -> anyhow::Result<()> {
    let rig = lock(&platform).rig.clone();
    let span = tracing::error_span!("platform", rig = %rig);
    serve_rig(session, platform, Box::new(on_executed), &rig).instrument(span).await
}

async fn serve_rig<D: PlatformDriver + 'static>(
    session: &zenoh::Session,
    platform: Arc<Mutex<Platform<D>>>,
    on_executed: Box<dyn Fn(u64) + Send + Sync>,
    rig: &acr_protocol::RigId,
) -> anyhow::Result<()> {
    let (move_key, state_key, lease_key) =
        (keys::platform_move(rig), keys::platform_state(rig), keys::platform_lease(rig));
    let declare = |key: &Key| session.declare_queryable(key.expr());
    let moves = declare(&move_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", move_key.expr()))?;
    let states = declare(&state_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", state_key.expr()))?;
    let lease_queries = declare(&lease_key).await.map_err(|e| anyhow::anyhow!("{}: {e}", lease_key.expr()))?;
    let (gone_tx, mut gone) = tokio::sync::mpsc::unbounded_channel::<u64>();
    let agent = Arc::new(Agent {
        session: session.clone(),
        platform,
        on_executed,
        move_key,
        state_key,
        lease_key,
        motions: Arc::new(Semaphore::new(MOTIONS_IN_FLIGHT)),
        leases: Arc::new(Semaphore::new(LEASES_IN_FLIGHT)),
        watches: Mutex::new(HashMap::new()),
        gone: gone_tx,
    });
    info!(epoch = lock(&agent.platform).epoch(), "platform serving");
    let span = tracing::Span::current();
    loop {
        tokio::select! {
            q = moves.recv_async() => match q {
                Ok(q) => match agent.motions.clone().try_acquire_owned() {
                    Ok(permit) => {
                        let agent = agent.clone();
                        tokio::spawn(
                            async move {
                                agent.motion(q).await;
                                drop(permit)
                            }
                            .instrument(span.clone()),
                        );
                    }
                    Err(_) => answer_err(&q, &busy("motion commands", MOTIONS_IN_FLIGHT)).await,
                },
                Err(_) => break,
            },
            q = states.recv_async() => match q {
                Ok(q) => {
                    let answer = accept::<StateRequest>(&q, &agent.state_key, MAX_SMALL_REQUEST_BYTES)
                        .map(|_| lock(&agent.platform).state());
                    answer_with(&q, answer).await;
                }
                Err(_) => break,
            },
            q = lease_queries.recv_async() => match q {
                Ok(q) => {
                    let agent = agent.clone();
                    tokio::spawn(async move { agent.lease(q).await }.instrument(span.clone()));
                }
                Err(_) => break,
            },
            Some(job) = gone.recv() => {
                lock(&agent.watches).remove(&job);
                if lock(&agent.platform).token_gone(job) {
                    info!(job, "lease ended: its holder's token went away");
                }
            },
        }
    }
    Ok(())
}

/// The answer to a request over the bound of `what` in flight.
fn busy(what: &str, bound: usize) -> AgentError {
    AgentError::new(AgentErrorCode::Busy, format!("{bound} {what} in flight already: ask again"))
}

impl<D: PlatformDriver + 'static> Agent<D> {
    /// One motion query: answered at once unless it moves; a motion waits for its turn, then the
    /// driver runs on a blocking thread without the platform's lock.
    async fn motion(&self, query: Query) {
        let cmd = match accept::<MotionCommand>(&query, &self.move_key, MAX_SMALL_REQUEST_BYTES) {
            Ok(cmd) => cmd,
            Err(e) => {
                warn!(key = %query.key_expr(), code = e.code.as_str(), error = %e.message, "motion command refused");
                return answer_err(&query, &e).await;
            }
        };
        // Answered without the driver (a refusal, a repeat): nothing changed, no state to publish.
        let answered = lock(&self.platform).answer_at(&cmd, Instant::now());
        let (result, changed) = match answered {
            Some(result) => (result, false),
            None => (self.execute(&cmd).await, true),
        };
        log(&result);
        let executed = result.outcome == MotionOutcome::Executed;
        if let Err(e) = reply(&query, &result).await {
            warn!(id = result.id, error = %e, "motion result not sent");
        }
        if executed {
            (self.on_executed)(result.id);
        }
        if changed {
            let state = lock(&self.platform).state();
            if let Err(e) = publish(&self.session, &self.state_key, &state).await {
                warn!(error = %e, "state not published");
            }
        }
    }

    /// `cmd` in its turn: checked again (the rig may have changed while it waited), executed.
    async fn execute(&self, cmd: &MotionCommand) -> MotionResult {
        let turn = lock(&self.platform).turn();
        let _turn = turn.lock().await;
        let begun = Instant::now();
        let step = lock(&self.platform).begin_at(cmd, begun);
        let mut moving = match step {
            Step::Answer(result) => return result,
            Step::Move(moving) => moving,
        };
        let span = tracing::Span::current();
        match tokio::task::spawn_blocking(move || {
            let done = span.in_scope(|| moving.execute());
            (moving, done)
        })
        .await
        {
            Ok((moving, done)) => lock(&self.platform).finish_at(moving, done, begun),
            // The driver panicked mid-motion: nobody knows where the hand is.
            Err(e) => {
                let why = format!("the driver panicked mid-motion: {e}");
                lock(&self.platform).driver_lost(cmd, why, Instant::now())
            }
        }
    }

    /// One lease query. A new acquisition needs the holder's token to be there or to appear
    /// within [`TOKEN_WAIT`] (declared just before the request, it may not have reached the
    /// router yet), at most [`LEASES_IN_FLIGHT`] waiting at once; once granted, the token is
    /// watched and its going away ends the lease.
    async fn lease(&self, query: Query) {
        let req = match accept::<LeaseRequest>(&query, &self.lease_key, MAX_SMALL_REQUEST_BYTES) {
            Ok(r) => r,
            Err(e) => return answer_err(&query, &e).await,
        };
        let token = keys::lease_token(&req.rig, req.job).expr();
        let needs_token = lock(&self.platform).lease_needs_token(&req, Instant::now());
        let alive = match needs_token {
            Err(e) => return answer_err(&query, &e).await,
            Ok(false) => true,
            Ok(true) => {
                let Ok(_permit) = self.leases.clone().try_acquire_owned() else {
                    info!(job = req.job, "lease acquisition refused: too many in flight");
                    return answer_err(&query, &busy("lease acquisitions", LEASES_IN_FLIGHT)).await;
                };
                acr_net::token_appears(&self.session, &token, TOKEN_WAIT).await
            }
        };
        let answer = lock(&self.platform).lease_at(&req, Instant::now(), alive);
        match (&answer, req.op) {
            (Ok(_), LeaseOp::Acquire) => {
                self.watch(req.job, &token).await;
                info!(job = req.job, holder = %req.holder, "lease granted");
            }
            (Ok(_), LeaseOp::Release) => {
                lock(&self.watches).remove(&req.job);
                info!(job = req.job, "lease released");
            }
            (Ok(_), LeaseOp::Renew) => {}
            (Err(e), _) => info!(job = req.job, op = ?req.op, code = e.code.as_str(), "lease refused"),
        }
        answer_with(&query, answer).await;
    }

    /// Watch job `job`'s holder token (key `token` itself, not a wildcard over it), and nobody
    /// else's: the lease has one holder.
    async fn watch(&self, job: u64, token: &str) {
        {
            let mut watches = lock(&self.watches);
            watches.retain(|j, _| *j == job);
            if watches.contains_key(&job) {
                return;
            }
        }
        let (tx, exact) = (self.gone.clone(), token.to_string());
        let watch = self
            .session
            .liveliness()
            .declare_subscriber(token)
            .callback(move |sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete && sample.key_expr().as_str() == exact {
                    let _ = tx.send(job);
                }
            })
            .await;
        match watch {
            Ok(w) => {
                lock(&self.watches).insert(job, w);
            }
            Err(e) => warn!(token, error = %e, "the holder's token is not watched; the lease ends by expiry only"),
        }
    }
}

/// Log one motion's result (never its secret).
fn log(result: &MotionResult) {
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
