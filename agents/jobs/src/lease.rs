//! Holding a rig's lease from a client (a job, `acr move`): the holder's liveliness token, the
//! acquisition, a renewal every third of the lease's time to live while it is held, and the
//! release. Dropping a [`LeaseKeeper`] stops the renewals and takes the token away, so the
//! platform ends the lease even if the release never reaches it.

use std::time::Duration;

use acr_controller::IoError;
use acr_net::{query, QueryError};
use acr_protocol::{
    keys, AgentError, AgentErrorCode, Lease, LeaseOp, LeaseRequest, LeaseSecret, RigId, PROTOCOL_VERSION,
};
use tracing::Instrument;
use zenoh::Session;

/// A job's lease lives this long without a renewal or a motion.
pub const JOB_LEASE_TTL: Duration = Duration::from_secs(10);
/// How long a lease query may take.
const LEASE_QUERY: Duration = Duration::from_secs(5);
/// How long an acquisition is asked again while the platform is busy (over its token wait, 2 s).
const BUSY_PATIENCE: Duration = Duration::from_secs(6);
/// The pause between those asks.
const BUSY_PAUSE: Duration = Duration::from_millis(250);

/// Who holds a lease, for people: the program, the process and the Zenoh session.
pub fn holder_name(session: &Session, what: &str) -> String {
    format!("{what} (pid {}, session {})", std::process::id(), session.zid())
}

/// A lease being held: its token and its renewals.
pub struct LeaseKeeper {
    session: Session,
    request: LeaseRequest,
    token: Option<zenoh::liveliness::LivelinessToken>,
    renewals: Option<tokio::task::JoinHandle<()>>,
}

impl LeaseKeeper {
    /// Declare the holder's token for `job` on `rig` and take the lease, renewed from now on.
    pub async fn acquire(
        session: &Session,
        rig: &RigId,
        job: u64,
        holder: String,
        ttl: Duration,
    ) -> Result<(Lease, LeaseKeeper), IoError> {
        let token_key = keys::lease_token(rig, job).expr();
        let token = session.liveliness().declare_token(&token_key).await.map_err(|e| IoError::Transport {
            operation: "lease",
            detail: format!("declaring the holder's token {token_key}: {e}"),
        })?;
        let request = LeaseRequest {
            v: PROTOCOL_VERSION,
            rig: rig.clone(),
            op: LeaseOp::Acquire,
            job,
            holder,
            ttl_ms: u64::try_from(ttl.as_millis()).unwrap_or(u64::MAX),
            secret: LeaseSecret::default(),
        };
        let lease = acquire_patiently(session, &request).await?;
        // Renewals, the release and a refresh prove the holder with the secret granted to it.
        let request = LeaseRequest { secret: lease.secret.clone(), ..request };
        let (s, renew) = (session.clone(), LeaseRequest { op: LeaseOp::Renew, ..request.clone() });
        let span = tracing::error_span!("lease", rig = %rig, job);
        let renewals = tokio::spawn(
            async move {
                loop {
                    tokio::time::sleep(ttl / 3).await;
                    if let Err(e) = ask(&s, &renew).await {
                        tracing::warn!(error = %e, "lease not renewed");
                        if matches!(e, IoError::Refused { .. }) {
                            return;
                        }
                    }
                }
            }
            .instrument(span),
        );
        let keeper = LeaseKeeper { session: session.clone(), request, token: Some(token), renewals: Some(renewals) };
        Ok((lease, keeper))
    }

    /// The lease as the platform granted it last, asked again (an acquisition with its secret:
    /// the same lease, renewed).
    pub async fn refresh(&self) -> Result<Lease, IoError> {
        ask(&self.session, &self.request).await
    }

    /// Give the lease up: stop renewing, release it, take the token away.
    pub async fn release(mut self) -> Result<Lease, IoError> {
        if let Some(r) = self.renewals.take() {
            r.abort();
        }
        let release = LeaseRequest { op: LeaseOp::Release, ..self.request.clone() };
        let answer = ask(&self.session, &release).await;
        if let Some(token) = self.token.take() {
            if let Err(e) = token.undeclare().await {
                tracing::warn!(error = %e, "the holder's token was not undeclared; it goes with the session");
            }
        }
        answer
    }
}

impl Drop for LeaseKeeper {
    fn drop(&mut self) {
        if let Some(r) = self.renewals.take() {
            r.abort();
        }
    }
}

/// An acquisition, asked again while the platform answers `busy` (its few token checks in
/// flight are taken, a flood of others' acquisitions: each ends within the platform's token
/// wait), for at most [`BUSY_PATIENCE`].
async fn acquire_patiently(session: &Session, request: &LeaseRequest) -> Result<Lease, IoError> {
    let deadline = tokio::time::Instant::now() + BUSY_PATIENCE;
    loop {
        match ask(session, request).await {
            Err(IoError::Refused { code: AgentErrorCode::Busy, .. }) if tokio::time::Instant::now() < deadline => {
                tokio::time::sleep(BUSY_PAUSE).await;
            }
            answer => return answer,
        }
    }
}

async fn ask(session: &Session, request: &LeaseRequest) -> Result<Lease, IoError> {
    match query::<_, Lease, AgentError>(session, &keys::platform_lease(&request.rig), request, LEASE_QUERY).await {
        Ok(Ok(lease)) => Ok(lease),
        Ok(Err(e)) => Err(IoError::Refused { operation: "lease", code: e.code, message: e.message }),
        Err(QueryError::NoReply { timeout, .. }) => Err(IoError::Timeout {
            operation: "lease",
            after_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
        }),
        Err(other) => Err(IoError::Transport { operation: "lease", detail: other.to_string() }),
    }
}
