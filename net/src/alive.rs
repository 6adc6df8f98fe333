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
) -> anyhow::Result<Vec<zenoh::liveliness::LivelinessToken>> {
    let deadline = tokio::time::Instant::now() + DUPLICATE_WAIT;
    for &role in roles {
        let key = keys::alive(role, id);
        let mut noticed = false;
        while alive_on(session, &key.expr(), CHECK_TIMEOUT).await? {
            if tokio::time::Instant::now() >= deadline {
                anyhow::bail!(
                    "rig {} already has a live {role} agent (its liveliness token {} is held): two would both act for the rig; stop that one first, or give this one another --rig",
                    id.as_str(),
                    key.expr()
                );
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
