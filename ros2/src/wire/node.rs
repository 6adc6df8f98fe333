//! A ROS 2 node over a Zenoh session, as rmw_zenoh makes one: a node token, and for each
//! publisher or subscription an endpoint token (so `ros2 node list` and `ros2 topic list / info /
//! echo` see acr), a Zenoh publisher putting CDR with the 33-byte attachment, or a Zenoh subscriber
//! handing over each sample's payload. No ROS install: only the keys of [`crate::wire::keys`].

use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

use thiserror::Error;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use crate::wire::attachment::Attachment;
use crate::wire::cdr::CdrError;
use crate::wire::keys::{self, Distro, Domain, EndpointKind, Namespace, NodeIdentity, NodeName, Qos, TopicName};
use crate::wire::msg::RosMessage;

/// Entity ids (nodes and endpoints alike) are unique within a process, as rmw_zenoh's are
/// within a context: a token then never repeats, nor does a GID.
static NEXT_ENTITY: AtomicU64 = AtomicU64::new(0);

fn next_entity() -> u64 {
    NEXT_ENTITY.fetch_add(1, Ordering::Relaxed)
}

/// Why a node, publisher or subscription could not do what was asked.
#[derive(Debug, Error)]
pub enum NodeError {
    /// Zenoh refused a declaration or a put.
    #[error("zenoh: {what} {key}: {detail}")]
    Zenoh {
        /// What was declared or done.
        what: &'static str,
        /// The key or topic.
        key: String,
        /// Zenoh's error.
        detail: String,
    },
    /// A message that cannot be written as CDR.
    #[error("encoding a {message} for {topic}: {source}")]
    Encode {
        /// The message type.
        message: &'static str,
        /// The topic.
        topic: String,
        /// Why.
        source: CdrError,
    },
}

fn zenoh_err<'a>(what: &'static str, key: &'a str) -> impl Fn(zenoh::Error) -> NodeError + 'a {
    move |e| NodeError::Zenoh { what, key: key.to_string(), detail: e.to_string() }
}

/// Where a node lives in the ROS graph.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    /// The ROS domain.
    pub domain: Domain,
    /// The rmw_zenoh dialect.
    pub distro: Distro,
    /// The node's namespace.
    pub namespace: Namespace,
}

/// A node: its token is declared while it lives.
pub struct Node {
    session: Session,
    identity: NodeIdentity,
    _token: LivelinessToken,
}

impl Node {
    /// Declare node `name` in `graph` on `session`: its token, so ROS 2 tools see it.
    pub async fn declare(session: &Session, graph: &Graph, name: NodeName) -> Result<Node, NodeError> {
        let identity = NodeIdentity {
            domain: graph.domain,
            distro: graph.distro,
            zid: session.zid().to_string(),
            node_id: next_entity(),
            namespace: graph.namespace.clone(),
            name,
        };
        let key = identity.node_token();
        let token = session.liveliness().declare_token(&key).await.map_err(zenoh_err("node token", &key))?;
        tracing::debug!(token = %key, "ROS 2 node declared");
        Ok(Node { session: session.clone(), identity, _token: token })
    }

    /// Who the node is in the ROS graph.
    pub fn identity(&self) -> &NodeIdentity {
        &self.identity
    }

    /// The node's namespace, for resolving relative topic names.
    pub fn namespace(&self) -> &Namespace {
        &self.identity.namespace
    }

    async fn endpoint<M: RosMessage>(
        &self,
        kind: EndpointKind,
        topic: &TopicName,
        qos: Qos,
    ) -> Result<(LivelinessToken, [u8; 16]), NodeError> {
        let token = self.identity.endpoint_token::<M>(next_entity(), kind, topic, qos);
        let gid = keys::gid(&token);
        let declared =
            self.session.liveliness().declare_token(&token).await.map_err(zenoh_err("endpoint token", &token))?;
        Ok((declared, gid))
    }

    /// A publisher of `M` on `topic`: puts are best effort (dropped under congestion, as
    /// rmw_zenoh's are for a keep-last history).
    pub async fn publisher<M: RosMessage>(&self, topic: &TopicName, qos: Qos) -> Result<Publisher<M>, NodeError> {
        let key = keys::data_key::<M>(self.identity.domain, self.identity.distro, topic);
        let (token, gid) = self.endpoint::<M>(EndpointKind::Publisher, topic, qos).await?;
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .await
            .map_err(zenoh_err("publisher", &key))?;
        Ok(Publisher {
            publisher,
            gid,
            seq: AtomicI64::new(0),
            topic: topic.clone(),
            _token: token,
            _message: PhantomData,
        })
    }

    /// Subscribe to `M` on `topic` (from publishers of any distribution): `on_sample` gets each
    /// sample's payload, attachment and arrival time, on Zenoh's thread, so it must be quick.
    pub async fn subscribe<M: RosMessage>(
        &self,
        topic: &TopicName,
        qos: Qos,
        on_sample: impl Fn(Received) + Send + Sync + 'static,
    ) -> Result<Subscription, NodeError> {
        let key = keys::data_key_any_hash::<M>(self.identity.domain, topic);
        let (token, _gid) = self.endpoint::<M>(EndpointKind::Subscription, topic, qos).await?;
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample: Sample| on_sample(Received::of(&sample)))
            .await
            .map_err(zenoh_err("subscriber", &key))?;
        Ok(Subscription { _subscriber: subscriber, _token: token })
    }
}

/// One sample as it arrived.
pub struct Received {
    /// The CDR payload, header included.
    pub payload: Vec<u8>,
    /// The rmw_zenoh attachment, if the sample carried a readable one.
    pub attachment: Option<Attachment>,
    /// Arrival time on this machine, ns since the epoch.
    pub received_ns: u64,
}

impl Received {
    fn of(sample: &Sample) -> Self {
        let attachment = sample.attachment().and_then(|a| Attachment::decode(&a.to_bytes()).ok());
        Received { payload: sample.payload().to_bytes().into_owned(), attachment, received_ns: acr_protocol::now_ns() }
    }
}

/// A subscription: declared until dropped.
pub struct Subscription {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _token: LivelinessToken,
}

/// A publisher of `M`: each put carries the next sequence number, the time and this
/// publisher's GID.
pub struct Publisher<M> {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    seq: AtomicI64,
    topic: TopicName,
    _token: LivelinessToken,
    _message: PhantomData<fn(&M)>,
}

impl<M: RosMessage> Publisher<M> {
    /// The topic published on.
    pub fn topic(&self) -> &TopicName {
        &self.topic
    }

    /// The publisher's GID, as its attachments and token carry it.
    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }

    fn attachment(&self) -> [u8; crate::wire::attachment::LEN] {
        let now = i64::try_from(acr_protocol::now_ns()).unwrap_or(i64::MAX);
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        Attachment { sequence_number: seq, source_timestamp_ns: now, gid: self.gid }.encode()
    }

    fn payload(&self, msg: &M) -> Result<Vec<u8>, NodeError> {
        msg.encode().map_err(|source| NodeError::Encode { message: M::TYPE, topic: self.topic.to_string(), source })
    }

    fn put_err(&self) -> impl Fn(zenoh::Error) -> NodeError + '_ {
        move |e| NodeError::Zenoh { what: "put", key: self.topic.to_string(), detail: e.to_string() }
    }

    /// Publish `msg`, blocking this thread until Zenoh has taken it (for driver threads).
    pub fn put_blocking(&self, msg: &M) -> Result<(), NodeError> {
        let payload = self.payload(msg)?;
        self.publisher.put(payload).attachment(self.attachment().to_vec()).wait().map_err(self.put_err())
    }

    /// Publish `msg`.
    pub async fn put(&self, msg: &M) -> Result<(), NodeError> {
        let payload = self.payload(msg)?;
        self.publisher.put(payload).attachment(self.attachment().to_vec()).await.map_err(self.put_err())
    }

    /// Whether any subscriber matches (so encoding a large message is worth it).
    pub async fn matched(&self) -> bool {
        self.publisher.matching_status().await.map(|s| s.matching()).unwrap_or(true)
    }
}
