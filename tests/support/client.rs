//! The test's own Zenoh client session, for checks made directly in the protocol, and the
//! messages it sends.

use std::time::Duration;

use super::{rig_id, wait_listening};

/// The test's own Zenoh session, a client of the router or listening agent on `port`, with its
/// own runtime: for checks made directly in the protocol. Every query is bounded by its timeout.
pub struct Client {
    runtime: tokio::runtime::Runtime,
    session: Option<zenoh::Session>,
}

impl Client {
    /// Once something listens on `port` (at most 20 s).
    pub fn connect(port: u16) -> Client {
        wait_listening(port, "the agent or router to connect to");
        let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
        let zenoh = acr_net::ZenohArgs {
            mode: Some("client".into()),
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            no_multicast_scouting: true,
            ..Default::default()
        };
        let session = runtime.block_on(zenoh.open()).expect("a client session");
        Client { runtime, session: Some(session) }
    }

    /// Query `key` with `request`: the reply, or the agent's typed error reply. Panics when nobody
    /// answers within `timeout`.
    pub fn ask<Q: acr_protocol::Message, R: acr_protocol::Message>(
        &self,
        key: &acr_protocol::keys::Key,
        request: &Q,
        timeout: Duration,
    ) -> Result<R, acr_protocol::AgentError> {
        let session = self.session.as_ref().expect("open");
        self.runtime
            .block_on(acr_net::query::<_, R, acr_protocol::AgentError>(session, key, request, timeout))
            .unwrap_or_else(|e| panic!("{}: {e}", key.expr()))
    }
}

impl Client {
    /// Take `rig`'s lease for `job` (its token declared on this session, renewed while held):
    /// the lease and its keeper, which gives it up when dropped.
    pub fn lease(&self, rig: &str, job: u64) -> (acr_protocol::Lease, acr_jobs::lease::LeaseKeeper) {
        let session = self.session.as_ref().expect("open");
        let _guard = self.runtime.enter();
        self.runtime
            .block_on(acr_jobs::lease::LeaseKeeper::acquire(
                session,
                &rig_id(rig),
                job,
                format!("test client {job}"),
                Duration::from_secs(10),
            ))
            .unwrap_or_else(|e| panic!("lease of {rig} for job {job}: {e}"))
    }

    /// Query the raw key expression `expr` (a wildcard, say) and collect every answer until
    /// `timeout`: replies decoded as `R`, error replies as AgentError.
    pub fn ask_all<Q: acr_protocol::Message, R: acr_protocol::Message>(
        &self,
        expr: &str,
        request: &Q,
        timeout: Duration,
    ) -> Vec<Result<R, acr_protocol::AgentError>> {
        let session = self.session.as_ref().expect("open");
        self.runtime.block_on(async {
            let replies = session
                .get(expr)
                .payload(acr_protocol::encode(request))
                .target(zenoh::query::QueryTarget::All)
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(timeout)
                .await
                .expect("a query");
            let mut out = Vec::new();
            while let Ok(reply) = replies.recv_async().await {
                out.push(match reply.result() {
                    Ok(sample) => Ok(acr_protocol::decode(&sample.payload().to_bytes()).expect("a reply")),
                    Err(err) => Err(acr_protocol::decode(&err.payload().to_bytes()).expect("a typed error")),
                });
            }
            out
        })
    }

    /// A lease request as a client in another language would make it, with no token declared.
    pub fn lease_request(rig: &str, op: acr_protocol::LeaseOp, job: u64) -> acr_protocol::LeaseRequest {
        acr_protocol::LeaseRequest {
            v: acr_protocol::PROTOCOL_VERSION,
            rig: rig_id(rig),
            op,
            job,
            holder: format!("test client {job}"),
            ttl_ms: 10_000,
            secret: acr_protocol::LeaseSecret::default(),
        }
    }
}

/// Motion `id` under `lease`, by `hand_motion`.
pub fn command(lease: &acr_protocol::Lease, id: u64, hand_motion: acr_protocol::Pose) -> acr_protocol::MotionCommand {
    acr_protocol::MotionCommand {
        v: acr_protocol::PROTOCOL_VERSION,
        rig: lease.rig.clone(),
        id,
        job: lease.job,
        epoch: lease.epoch,
        hand_motion,
        secret: lease.secret.clone(),
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        if let Some(session) = self.session.take() {
            let _ = self.runtime.block_on(async { session.close().await });
        }
    }
}
