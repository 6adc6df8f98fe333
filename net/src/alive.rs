//! Liveliness: an agent's token, and whether an agent (or any of a role) is alive.

use std::time::Duration;

use thiserror::Error;
use zenoh::Session;

use acr_protocol::keys::{self, AgentId, AgentRole};

/// A liveliness token Zenoh would not declare.
#[derive(Clone, Debug, Error, PartialEq)]
#[error("liveliness token {key}: {message}")]
pub struct TokenError {
    /// The token's key.
    pub key: String,
    /// Zenoh's words.
    pub message: String,
}

/// A liveliness query Zenoh would not send (not one that found nobody: that is `false`).
#[derive(Clone, Debug, Error, PartialEq)]
#[error("liveliness query {pattern}: {message}")]
pub struct LivelinessQueryError {
    /// The key or pattern asked about.
    pub pattern: String,
    /// Zenoh's words.
    pub message: String,
}

/// Why [`declare_sole`] declared no token.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum SoleError {
    /// Another live agent holds the token: this one must not start.
    #[error(
        "rig {rig} already has a live {role} agent (its liveliness token {key} is held): two would both act for the rig; stop that one first, or give this one another --rig"
    )]
    AlreadyHeld {
        /// The rig (the agent id).
        rig: String,
        /// The role whose token is held.
        role: AgentRole,
        /// The token's key.
        key: String,
    },
    /// Whether another agent holds the token could not be asked.
    #[error(transparent)]
    Query(#[from] LivelinessQueryError),
    /// The token could not be declared.
    #[error(transparent)]
    Token(#[from] TokenError),
}

/// Declare this agent's liveliness token; keep the returned token alive for as long as the agent.
pub async fn declare_alive(
    session: &Session,
    role: AgentRole,
    id: &AgentId,
) -> Result<zenoh::liveliness::LivelinessToken, TokenError> {
    let key = keys::alive(role, id);
    session
        .liveliness()
        .declare_token(key.expr())
        .await
        .map_err(|e| TokenError { key: key.expr(), message: e.to_string() })
}

/// How long a rig agent's token found at start may take to go before it counts as another live
/// agent: past the Zenoh lease (10 s), after which the router drops the token of an agent that
/// stopped without closing its session.
pub const DUPLICATE_WAIT: Duration = Duration::from_secs(12);
/// How long one liveliness check waits for an answer.
const CHECK_TIMEOUT: Duration = Duration::from_secs(1);
const CHECK_EVERY: Duration = Duration::from_millis(500);

/// [`declare_alive`] for the agents of a rig (its camera, platform, sim), of which each role
/// may have one: refuses, naming the other, when another live agent already holds the token.
/// A token that goes within [`DUPLICATE_WAIT`] (an agent that just stopped or crashed) is not
/// another agent.
pub async fn declare_sole(
    session: &Session,
    roles: &[AgentRole],
    id: &AgentId,
) -> Result<Vec<zenoh::liveliness::LivelinessToken>, SoleError> {
    let deadline = tokio::time::Instant::now() + DUPLICATE_WAIT;
    for &role in roles {
        let key = keys::alive(role, id);
        let mut noticed = false;
        while alive_on(session, &key.expr(), CHECK_TIMEOUT).await? {
            if tokio::time::Instant::now() >= deadline {
                return Err(SoleError::AlreadyHeld { rig: id.as_str().to_string(), role, key: key.expr() });
            }
            if !noticed {
                tracing::info!(rig = id.as_str(), %role, "another {role} agent's token is held: waiting up to {} s for it to go", DUPLICATE_WAIT.as_secs());
                noticed = true;
            }
            tokio::time::sleep(CHECK_EVERY).await;
        }
    }
    let mut tokens = Vec::with_capacity(roles.len());
    for &role in roles {
        tokens.push(declare_alive(session, role, id).await?);
    }
    Ok(tokens)
}

/// Whether at least one agent of `role` is alive.
pub async fn any_alive(session: &Session, role: AgentRole, timeout: Duration) -> Result<bool, LivelinessQueryError> {
    alive_on(session, &keys::alive_role_pattern(role), timeout).await
}

/// Whether agent `role`/`id` is alive.
pub async fn is_alive(
    session: &Session,
    role: AgentRole,
    id: &AgentId,
    timeout: Duration,
) -> Result<bool, LivelinessQueryError> {
    alive_on(session, &keys::alive(role, id).expr(), timeout).await
}

/// Whether the liveliness token `key` (or one matching it) is there, waiting at most `timeout`.
pub async fn token_alive(session: &Session, key: &str, timeout: Duration) -> bool {
    match alive_on(session, key, timeout).await {
        Ok(alive) => alive,
        Err(e) => {
            tracing::warn!(key, error = %e, "liveliness query failed");
            false
        }
    }
}

/// Whether the liveliness token `key` is there or appears within `timeout`. Unlike
/// [`token_alive`], whose query can end with no answer before a token declared a moment ago has
/// reached the router, this watches for the token (its current state, then its declaration), so
/// a holder that declared its token just before asking is seen. Only a token declared on `key`
/// itself counts: a wildcard token that covers it (`…/lease/*`) is not anyone's in particular.
pub async fn token_appears(session: &Session, key: &str, timeout: Duration) -> bool {
    let watch = match session.liveliness().declare_subscriber(key).history(true).await {
        Ok(w) => w,
        Err(e) => {
            tracing::warn!(key, error = %e, "liveliness subscriber failed");
            return false;
        }
    };
    let put = async {
        while let Ok(sample) = watch.recv_async().await {
            if sample.kind() == zenoh::sample::SampleKind::Put && sample.key_expr().as_str() == key {
                return true;
            }
        }
        false
    };
    tokio::time::timeout(timeout, put).await.unwrap_or(false)
}

/// Whether a liveliness token matches `pattern`, waiting at most `timeout` for one.
async fn alive_on(session: &Session, pattern: &str, timeout: Duration) -> Result<bool, LivelinessQueryError> {
    let replies = session
        .liveliness()
        .get(pattern)
        .timeout(timeout)
        .await
        .map_err(|e| LivelinessQueryError { pattern: pattern.to_string(), message: e.to_string() })?;
    Ok(replies.recv_async().await.is_ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ZenohArgs;

    /// A token declared while the check waits is seen (a holder that declared it just before
    /// asking, as far as the platform can tell); one that never comes is not, once the wait ends.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_token_that_appears_during_the_wait_is_seen() {
        let session = ZenohArgs::isolated().open().await.unwrap();
        let key = "acr/test/alive/late-token";
        assert!(!token_alive(&session, key, Duration::from_millis(300)).await, "not declared yet");
        let check = tokio::spawn({
            let session = session.clone();
            async move { token_appears(&session, key, Duration::from_secs(5)).await }
        });
        tokio::time::sleep(Duration::from_millis(300)).await;
        let _token = session.liveliness().declare_token(key).await.unwrap();
        assert!(check.await.unwrap(), "declared 0.3 s into a 5 s wait");
        assert!(token_appears(&session, key, Duration::from_secs(5)).await, "already there");
        assert!(!token_appears(&session, "acr/test/alive/never", Duration::from_millis(300)).await);
        session.close().await.unwrap();
    }

    /// A wildcard token covers the key but is nobody's token for it: not counted (a stranger
    /// could otherwise pass every holder's token check with one declaration).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_wildcard_token_does_not_count() {
        let session = ZenohArgs::isolated().open().await.unwrap();
        let _wildcard = session.liveliness().declare_token("acr/test/alive/lease/*").await.unwrap();
        let key = "acr/test/alive/lease/7";
        assert!(token_alive(&session, key, Duration::from_secs(2)).await, "the query does match it");
        assert!(!token_appears(&session, key, Duration::from_millis(500)).await, "but it is not the key's own token");
        let _own = session.liveliness().declare_token(key).await.unwrap();
        assert!(token_appears(&session, key, Duration::from_secs(5)).await, "the key's own token counts");
        session.close().await.unwrap();
    }
}
