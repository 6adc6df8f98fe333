//! Liveliness: an agent's token, and whether an agent (or any of a role) is alive.

use std::time::Duration;

use zenoh::Session;

use acr_protocol::keys::{self, AgentId, AgentRole};

/// Declare this agent's liveliness token; keep the returned token alive for as long as the agent.
pub async fn declare_alive(
    session: &Session,
    role: AgentRole,
    id: &AgentId,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    let key = keys::alive(role, id);
    session
        .liveliness()
        .declare_token(key.expr())
        .await
        .map_err(|e| anyhow::anyhow!("liveliness token {}: {e}", key.expr()))
}

/// Whether at least one agent of `role` is alive.
pub async fn any_alive(session: &Session, role: AgentRole, timeout: Duration) -> anyhow::Result<bool> {
    alive_on(session, &keys::alive_role_pattern(role), timeout).await
}

/// Whether agent `role`/`id` is alive.
pub async fn is_alive(session: &Session, role: AgentRole, id: &AgentId, timeout: Duration) -> anyhow::Result<bool> {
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

/// Whether a liveliness token matches `pattern`, waiting at most `timeout` for one.
async fn alive_on(session: &Session, pattern: &str, timeout: Duration) -> anyhow::Result<bool> {
    let replies = session
        .liveliness()
        .get(pattern)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("liveliness query {pattern}: {e}"))?;
    Ok(replies.recv_async().await.is_ok())
}
