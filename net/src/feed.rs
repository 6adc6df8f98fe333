//! Best-effort publishing: one message on a key, or a feed that sends only while somebody
//! subscribes.

use thiserror::Error;
use zenoh::Session;

use acr_protocol::keys::Key;
use acr_protocol::{encode, Message};

/// What Zenoh refused of a publication (a subscriber missing a best-effort message is no error).
#[derive(Clone, Debug, Error, PartialEq)]
pub enum PublishError {
    /// The message was not sent.
    #[error("publish on {key}: {message}")]
    Put {
        /// The key published on.
        key: String,
        /// Zenoh's words.
        message: String,
    },
    /// The publisher of a [`Feed`] could not be declared.
    #[error("publisher on {key}: {message}")]
    Declare {
        /// The key of the feed.
        key: String,
        /// Zenoh's words.
        message: String,
    },
    /// Whether anybody subscribes could not be learnt.
    #[error("matching on {key}: {message}")]
    Matching {
        /// The key of the feed.
        key: String,
        /// Zenoh's words.
        message: String,
    },
}

/// Publish `msg` on `key` (best effort: monitors want the latest, not a backlog).
pub async fn publish<M: Message>(session: &Session, key: &Key, msg: &M) -> Result<(), PublishError> {
    session
        .put(key.expr(), encode(msg))
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .await
        .map_err(|e| PublishError::Put { key: key.expr(), message: e.to_string() })
}

/// A publisher of one key that encodes and sends a message only while somebody subscribes to it:
/// a 1.5 MB frame that nobody watches costs nothing (measured: sending it anyway added 6 ms of
/// transport and slowed the estimate beside it, `acr bench overhead`). Best effort, like
/// [`publish`]: a subscriber that has just appeared may miss a message.
pub struct Feed {
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl Feed {
    /// A feed of `key` (nothing is sent until a message is published and somebody subscribes).
    pub async fn declare(session: &Session, key: &Key) -> Result<Feed, PublishError> {
        let publisher = session
            .declare_publisher(key.expr())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .await
            .map_err(|e| PublishError::Declare { key: key.expr(), message: e.to_string() })?;
        Ok(Feed { publisher })
    }

    /// Publish `msg` if anybody subscribes; whether it was sent.
    pub async fn publish<M: Message>(&self, msg: &M) -> Result<bool, PublishError> {
        let key = || self.publisher.key_expr().to_string();
        let status = self
            .publisher
            .matching_status()
            .await
            .map_err(|e| PublishError::Matching { key: key(), message: e.to_string() })?;
        if !status.matching() {
            return Ok(false);
        }
        self.publisher.put(encode(msg)).await.map_err(|e| PublishError::Put { key: key(), message: e.to_string() })?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use acr_protocol::decode;
    use acr_protocol::keys;

    use super::*;
    use crate::ZenohArgs;

    /// A feed sends only while a subscriber matches: nothing before one exists, the message once
    /// one does (within the bound the declaration takes to be seen, here in one session).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_feed_sends_only_while_somebody_subscribes() {
        let session = ZenohArgs::isolated().open().await.unwrap();
        let rig = acr_protocol::RigId::from_static("feed-test");
        let key = keys::platform_state(&rig);
        let feed = Feed::declare(&session, &key).await.unwrap();
        let msg = acr_protocol::StateRequest { v: acr_protocol::PROTOCOL_VERSION, rig };
        assert!(!feed.publish(&msg).await.unwrap(), "nobody subscribes yet");
        let subscriber = session.declare_subscriber(key.expr()).await.unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        while !feed.publish(&msg).await.unwrap() {
            assert!(Instant::now() < deadline, "the subscriber was never matched");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let sample = tokio::time::timeout(Duration::from_secs(5), subscriber.recv_async()).await.unwrap().unwrap();
        assert_eq!(decode::<acr_protocol::StateRequest>(&sample.payload().to_bytes()).unwrap(), msg);
        session.close().await.unwrap();
    }
}
