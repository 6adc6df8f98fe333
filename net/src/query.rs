//! Typed queries with timeouts (retried while no queryable answers yet), and the serving side:
//! decoding and accepting a request, replying with a message or a typed error.

use std::time::{Duration, Instant};

use thiserror::Error;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::Session;

use acr_protocol::keys::Key;
use acr_protocol::{decode, encode, AgentError, AgentErrorCode, DecodeError, Message};

/// The payload of the error reply Zenoh itself sends when a query times out.
const ZENOH_TIMEOUT: &[u8] = b"Timeout";
/// Pause between attempts of a query that found no queryable.
const RETRY_PAUSE: Duration = Duration::from_millis(100);

/// A query that got no usable answer (an agent's typed refusal is an answer: `Ok(Err(e))`).
#[derive(Debug, Error)]
pub enum QueryError {
    /// Nobody answered before the deadline (or, for [`query_once`], to its one sending).
    #[error("no agent answered on {key} within {timeout:?}")]
    NoReply {
        /// The key asked on.
        key: String,
        /// How long the query waited.
        timeout: Duration,
    },
    /// An answer came that is not the message (or error) expected.
    #[error("reply on {key} could not be decoded: {source}")]
    Decode {
        /// The key asked on.
        key: String,
        /// Why the answer is not the message.
        source: DecodeError,
    },
    /// Zenoh would not send the query.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// A reply Zenoh would not send.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum ReplyError {
    /// A message reply ([`reply`]).
    #[error("reply on {key}: {message}")]
    Reply {
        /// The query's key.
        key: String,
        /// Zenoh's words.
        message: String,
    },
    /// An error reply ([`reply_err`]).
    #[error("error reply on {key}: {message}")]
    ErrorReply {
        /// The query's key.
        key: String,
        /// Zenoh's words.
        message: String,
    },
}

/// Send `request` on `key` and wait for the first reply, retrying while nobody answers, until
/// `timeout`. `Ok(Ok(r))` is a reply, `Ok(Err(e))` a typed error reply.
pub async fn query<Q: Message, R: Message, E: Message>(
    session: &Session,
    key: &Key,
    request: &Q,
    timeout: Duration,
) -> Result<Result<R, E>, QueryError> {
    let mut answers = gather(session, key, request, timeout, QueryTarget::BestMatching, Until::First, true).await?;
    Ok(answers.remove(0))
}

/// Send `request` on `key` once, never again, and wait up to `timeout` for the first reply: for
/// requests that must not reach an agent twice (a job). `NoReply` then means that nobody answered
/// this one sending, which may or may not have been received.
pub async fn query_once<Q: Message, R: Message, E: Message>(
    session: &Session,
    key: &Key,
    request: &Q,
    timeout: Duration,
) -> Result<Result<R, E>, QueryError> {
    let mut answers = gather(session, key, request, timeout, QueryTarget::BestMatching, Until::First, false).await?;
    Ok(answers.remove(0))
}

/// Send `request` on `key` to every queryable that matches (e.g. every estimator, so that any of
/// them can serve the next request) and collect their answers until each has replied or
/// `timeout` passes; with `grace`, stop waiting `grace` after the first good (`Ok`) answer, so
/// that one agent that never answers holds nobody up. Retries while nobody answers at all, like
/// [`query`].
pub async fn query_all<Q: Message, R: Message, E: Message>(
    session: &Session,
    key: &Key,
    request: &Q,
    timeout: Duration,
    grace: Option<Duration>,
) -> Result<Vec<Result<R, E>>, QueryError> {
    gather(session, key, request, timeout, QueryTarget::All, Until::All { grace }, true).await
}

/// When [`gather`] stops collecting the answers of one sending.
#[derive(Clone, Copy)]
enum Until {
    /// At the first answer.
    First,
    /// When every queryable answered or the deadline passed; with `grace`, also `grace` after
    /// the first good answer.
    All { grace: Option<Duration> },
}

/// The answers to one query (at least one: without any it is sent again until `timeout`, when
/// `retry`), collected [`Until`] `until`.
async fn gather<Q: Message, R: Message, E: Message>(
    session: &Session,
    key: &Key,
    request: &Q,
    timeout: Duration,
    target: QueryTarget,
    until: Until,
    retry: bool,
) -> Result<Vec<Result<R, E>>, QueryError> {
    let expr = key.expr();
    let payload = encode(request);
    let deadline = Instant::now() + timeout;
    loop {
        let remaining = deadline.saturating_duration_since(Instant::now());
        if remaining.is_zero() {
            return Err(QueryError::NoReply { key: expr, timeout });
        }
        let replies = session
            .get(&expr)
            .payload(payload.clone())
            .target(target)
            .consolidation(ConsolidationMode::None)
            .timeout(remaining)
            .await
            .map_err(|e| QueryError::Zenoh(e.to_string()))?;
        let mut answers = Vec::new();
        // Replies end at the query's deadline, or `grace` after the first good one.
        let mut stop_at: Option<Instant> = None;
        loop {
            let next = replies.recv_async();
            let Ok(Ok(reply)) = tokio::time::timeout_at(stop_at.unwrap_or(deadline).into(), next).await else { break };
            let decode_err = |source| QueryError::Decode { key: expr.clone(), source };
            let answer = match reply.result() {
                Ok(sample) => Ok(decode::<R>(&sample.payload().to_bytes()).map_err(decode_err)?),
                // Zenoh's own word that the query timed out (in this session or at a router): no
                // agent's answer, and never parsed as one.
                Err(err) if err.payload().to_bytes().as_ref() == ZENOH_TIMEOUT => continue,
                Err(err) => Err(decode::<E>(&err.payload().to_bytes()).map_err(decode_err)?),
            };
            let good = answer.is_ok();
            answers.push(answer);
            match until {
                Until::First => return Ok(answers),
                Until::All { grace: Some(grace) } if good && stop_at.is_none() => {
                    stop_at = Some((Instant::now() + grace).min(deadline));
                }
                Until::All { .. } => {}
            }
        }
        if !answers.is_empty() {
            return Ok(answers);
        }
        if !retry {
            return Err(QueryError::NoReply { key: expr, timeout });
        }
        tokio::time::sleep(RETRY_PAUSE.min(deadline.saturating_duration_since(Instant::now()))).await;
    }
}

/// Decode a query's payload as `Q`.
pub fn request<Q: Message>(query: &Query) -> Result<Q, DecodeError> {
    match query.payload() {
        Some(p) => decode::<Q>(&p.to_bytes()),
        None => Err(DecodeError::Empty),
    }
}

/// Largest payload of a request that carries no image (commands, leases, state and capture
/// requests): anything bigger is refused before it is decoded.
pub const MAX_SMALL_REQUEST_BYTES: usize = 64 * 1024;

/// The request of `query` as an agent serving `key` may act on it, or the [`AgentError`] to
/// answer with: asked on `key` itself (a wildcard query reaching this queryable is refused: an
/// agent acts only when addressed by its own key), at most `max_bytes` long, a valid `Q`, and,
/// for a message naming a rig, naming the key's rig.
pub fn accept<Q: Message>(query: &Query, key: &Key, max_bytes: usize) -> Result<Q, AgentError> {
    let asked = query.key_expr().as_str();
    if asked != key.expr() {
        return Err(AgentError::new(
            AgentErrorCode::WrongKey,
            format!("{} is served on {} only, not through {asked}", Q::NAME, key.expr()),
        ));
    }
    let Some(payload) = query.payload() else {
        return Err(AgentError::undecodable(Q::NAME, &DecodeError::Empty));
    };
    if payload.len() > max_bytes {
        return Err(AgentError::new(
            AgentErrorCode::TooLarge,
            format!("{} of {} bytes; at most {max_bytes} are accepted here", Q::NAME, payload.len()),
        ));
    }
    let msg: Q = decode(&payload.to_bytes()).map_err(|e| AgentError::undecodable(Q::NAME, &e))?;
    if let (Some(named), Some(ours)) = (msg.rig(), key.rig()) {
        if named != ours {
            return Err(AgentError::new(
                AgentErrorCode::WrongRig,
                format!("{} for rig {named} sent on rig {ours}'s key", Q::NAME),
            ));
        }
    }
    Ok(msg)
}

/// Reply to `query` with a message on the query's own key.
pub async fn reply<R: Message>(query: &Query, msg: &R) -> Result<(), ReplyError> {
    query
        .reply(query.key_expr().clone(), encode(msg))
        .await
        .map_err(|e| ReplyError::Reply { key: query.key_expr().to_string(), message: e.to_string() })
}

/// Reply to `query` with a typed error message.
pub async fn reply_err<E: Message>(query: &Query, msg: &E) -> Result<(), ReplyError> {
    query
        .reply_err(encode(msg))
        .await
        .map_err(|e| ReplyError::ErrorReply { key: query.key_expr().to_string(), message: e.to_string() })
}
