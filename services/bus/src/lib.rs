//! The typed Zenoh bus every bvip process talks through.
//!
//! - [`keys`]: the one place key expressions are built (`bvip/<robot_id>/<topic>`) and the catalog of every
//!   topic and query service with its message type.
//! - [`Bus`]: a Zenoh session plus typed [`Publisher`], [`Subscriber`], [`Queryable`] and [`Querier`]
//!   wrappers that encode and decode protobuf and stamp each payload's encoding with the message's full
//!   name (`application/protobuf;bvip.v1.LeashState`).
//! - A payload that does not decode as the expected type is logged, counted in [`BusMetrics`] and skipped:
//!   receivers never panic and keep receiving.
//! - [`BusConfig`]: a Zenoh JSON5 file plus overrides, so one binary runs alone, in containers, or split
//!   across robot and laptop; mutual TLS from one host's certificate bundle.
//! - [`acl`]: the access control a router enforces on the robot-laptop link, from the catalog.

pub mod acl;
mod codec;
pub mod config;
pub mod keys;
mod metrics;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bvip_msgs::BusMessage;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::handlers::FifoChannelHandler;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{self, Query, Reply};
use zenoh::sample::Sample;

pub use codec::{DecodeError, encoding_for};
pub use config::{AccessControlConfig, BusConfig, Identities, Mode};
pub use keys::{
    Access, CatalogEntry, EntryKind, Host, Keys, Publishers, Role, Service, Topic, TopicQos,
    catalog, topics,
};
pub use metrics::{BusMetrics, MetricsSnapshot};
pub use zenoh::liveliness::LivelinessToken;

/// Errors of the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// A robot id, service or instance name that is not one plain key chunk.
    #[error("invalid {what} `{value}`: use a non-empty name of ASCII letters, digits, `-` and `_`")]
    InvalidName {
        /// Which name.
        what: &'static str,
        /// The rejected value.
        value: String,
    },
    /// The session configuration is unusable.
    #[error("bus configuration: {0}")]
    Config(String),
    /// Zenoh failed to do what was asked.
    #[error("zenoh failed to {action} `{key}`: {source}")]
    Zenoh {
        /// What was being done.
        action: &'static str,
        /// On which key expression.
        key: String,
        /// Zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// The subscriber, queryable or session was closed.
    #[error("`{0}` is closed")]
    Closed(String),
    /// A query got no reply in time.
    #[error("no reply to the query on `{key}` within {timeout:?}")]
    NoReply {
        /// The service key.
        key: String,
        /// How long we waited.
        timeout: Duration,
    },
    /// A query was answered with an error.
    #[error("`{key}` answered with an error: {message}")]
    Remote {
        /// The service key.
        key: String,
        /// The error text of the reply.
        message: String,
    },
    /// A reply did not decode.
    #[error("reply on `{key}`: {source}")]
    BadReply {
        /// The service key.
        key: String,
        /// Why it did not decode.
        #[source]
        source: DecodeError,
    },
}

fn zenoh_err(action: &'static str, key: &str) -> impl FnOnce(zenoh::Error) -> BusError {
    let key = key.to_owned();
    move |source| BusError::Zenoh {
        action,
        key,
        source,
    }
}

/// One process's connection to the bus.
pub struct Bus {
    session: zenoh::Session,
    keys: Keys,
    express: bool,
    metrics: Arc<BusMetrics>,
}

impl Bus {
    /// Opens a Zenoh session as `config` says.
    pub async fn open(config: &BusConfig) -> Result<Self, BusError> {
        let keys = Keys::new(&config.robot_id)?;
        let zconfig = config.to_zenoh()?;
        let session = zenoh::open(zconfig)
            .await
            .map_err(zenoh_err("open a session for", keys.prefix().as_str()))?;
        Ok(Self {
            session,
            keys,
            express: config.express,
            metrics: Arc::default(),
        })
    }

    /// The key builder of this bus's robot.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The underlying Zenoh session, for tools that need untyped access (`bvip echo`, benchmarks).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Traffic counters of this bus.
    pub fn metrics(&self) -> &BusMetrics {
        &self.metrics
    }

    /// A publisher on `topic`.
    pub async fn publisher<M: BusMessage>(
        &self,
        topic: Topic<M>,
    ) -> Result<Publisher<M>, BusError> {
        self.publisher_on(self.keys.topic(&topic), topic.qos).await
    }

    /// A publisher on one instance of a per-instance topic (e.g. `heartbeat/<service>`).
    pub async fn publisher_instance<M: BusMessage>(
        &self,
        topic: Topic<M>,
        instance: &str,
    ) -> Result<Publisher<M>, BusError> {
        self.publisher_on(self.keys.topic_instance(&topic, instance)?, topic.qos)
            .await
    }

    /// A Zenoh publisher on `key` with `encoding`, sent as `qos` says (for tools that publish
    /// messages they know only by name, as `bvip pub`).
    pub async fn raw_publisher(
        &self,
        key: String,
        encoding: Encoding,
        qos: TopicQos,
    ) -> Result<zenoh::pubsub::Publisher<'static>, BusError> {
        let (priority, congestion, express) = match qos {
            TopicQos::Control => (
                Priority::InteractiveHigh,
                CongestionControl::Drop,
                self.express,
            ),
            TopicQos::Bulk => (Priority::Data, CongestionControl::Block, false),
            TopicQos::Safety => (Priority::RealTime, CongestionControl::Block, true),
            TopicQos::Telemetry => (Priority::DataLow, CongestionControl::Drop, false),
        };
        self.session
            .declare_publisher(key.clone())
            .encoding(encoding)
            .priority(priority)
            .congestion_control(congestion)
            .express(express)
            .await
            .map_err(zenoh_err("declare a publisher on", &key))
    }

    async fn publisher_on<M: BusMessage>(
        &self,
        key: String,
        qos: TopicQos,
    ) -> Result<Publisher<M>, BusError> {
        let inner = self
            .raw_publisher(key.clone(), encoding_for::<M>(), qos)
            .await?;
        Ok(Publisher {
            inner,
            key,
            metrics: self.metrics.clone(),
            _message: std::marker::PhantomData,
        })
    }

    /// A subscriber to `topic` (every instance, for a per-instance topic).
    pub async fn subscriber<M: BusMessage>(
        &self,
        topic: Topic<M>,
    ) -> Result<Subscriber<M>, BusError> {
        let key = self.keys.topic(&topic);
        let inner = self
            .session
            .declare_subscriber(key.clone())
            .await
            .map_err(zenoh_err("declare a subscriber on", &key))?;
        Ok(Subscriber {
            inner,
            key,
            expected: encoding_for::<M>(),
            metrics: self.metrics.clone(),
            decode_errors: AtomicU64::new(0),
            _message: std::marker::PhantomData,
        })
    }

    /// A subscriber to every topic of this robot, undecoded: for the tools that list, count or record
    /// them all.
    pub async fn every_topic(
        &self,
    ) -> Result<pubsub::Subscriber<FifoChannelHandler<Sample>>, BusError> {
        let key = self.keys.all_topics();
        self.session
            .declare_subscriber(key.clone())
            .await
            .map_err(zenoh_err("declare a subscriber on", &key))
    }

    /// A queryable answering `service`.
    pub async fn queryable<Req: BusMessage, Rep: BusMessage>(
        &self,
        service: Service<Req, Rep>,
    ) -> Result<Queryable<Req, Rep>, BusError> {
        let key = self.keys.service(&service);
        let inner = self
            .session
            .declare_queryable(key.clone())
            .await
            .map_err(zenoh_err("declare a queryable on", &key))?;
        Ok(Queryable {
            inner,
            key,
            expected: encoding_for::<Req>(),
            reply_encoding: encoding_for::<Rep>(),
            metrics: self.metrics.clone(),
            _types: std::marker::PhantomData,
        })
    }

    /// A querier calling `service`, waiting at most `timeout` for a reply.
    pub async fn querier<Req: BusMessage, Rep: BusMessage>(
        &self,
        service: Service<Req, Rep>,
        timeout: Duration,
    ) -> Result<Querier<Req, Rep>, BusError> {
        let key = self.keys.service(&service);
        let inner = self
            .session
            .declare_querier(key.clone())
            .timeout(timeout)
            .await
            .map_err(zenoh_err("declare a querier on", &key))?;
        Ok(Querier {
            inner,
            key,
            timeout,
            request_encoding: encoding_for::<Req>(),
            expected: encoding_for::<Rep>(),
            metrics: self.metrics.clone(),
            _types: std::marker::PhantomData,
        })
    }

    /// Declares `service` alive (`bvip/<robot_id>/@alive/<service>`) until the token is dropped.
    pub async fn liveliness_token(&self, service: &str) -> Result<LivelinessToken, BusError> {
        let key = self.keys.alive(service)?;
        self.session
            .liveliness()
            .declare_token(key.clone())
            .await
            .map_err(zenoh_err("declare a liveliness token on", &key))
    }

    /// Names of the services of this robot that are alive now, sorted.
    pub async fn alive_services(&self, timeout: Duration) -> Result<Vec<String>, BusError> {
        let key = self.keys.alive_all();
        let replies = self
            .session
            .liveliness()
            .get(key.clone())
            .timeout(timeout)
            .await
            .map_err(zenoh_err("query liveliness on", &key))?;
        let mut names = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result()
                && let Some(name) = sample.key_expr().as_str().rsplit('/').next()
            {
                names.push(name.to_owned());
            }
        }
        names.sort();
        names.dedup();
        Ok(names)
    }

    /// Closes the session, undeclaring everything it declared.
    pub async fn close(self) -> Result<(), BusError> {
        let key = self.keys.prefix();
        self.session
            .close()
            .await
            .map_err(zenoh_err("close the session of", &key))
    }
}

/// Polls `check` every 10 ms until it is true or `limit` has passed; returns its last answer.
async fn poll_until<F, Fut>(limit: Duration, mut check: F) -> bool
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        if check().await {
            return true;
        }
        if tokio::time::Instant::now() >= deadline {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Publishes messages of type `M` on one key.
pub struct Publisher<M> {
    inner: pubsub::Publisher<'static>,
    key: String,
    metrics: Arc<BusMetrics>,
    _message: std::marker::PhantomData<fn(M)>,
}

impl<M: BusMessage> Publisher<M> {
    /// Encodes and publishes `message`.
    pub async fn put(&self, message: &M) -> Result<(), BusError> {
        self.inner
            .put(ZBytes::from(message.encode_to_vec()))
            .await
            .map_err(zenoh_err("publish on", &self.key))?;
        self.metrics.count_published();
        Ok(())
    }

    /// True when at least one subscriber matches this publisher now.
    pub async fn has_subscribers(&self) -> bool {
        self.inner
            .matching_status()
            .await
            .is_ok_and(|status| status.matching())
    }

    /// Waits until a subscriber matches, at most `limit`; true if one did.
    pub async fn wait_for_subscribers(&self, limit: Duration) -> bool {
        poll_until(limit, || self.has_subscribers()).await
    }

    /// The key this publisher publishes on.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// A received message with the key it arrived on.
#[derive(Debug, Clone)]
pub struct Received<M> {
    /// The decoded message.
    pub message: M,
    /// The key it was published on (tells instances of a per-instance topic apart).
    pub key: KeyExpr<'static>,
}

/// Receives messages of type `M`; payloads that fail to decode are logged, counted and skipped.
pub struct Subscriber<M> {
    inner: pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    expected: Encoding,
    metrics: Arc<BusMetrics>,
    decode_errors: AtomicU64,
    _message: std::marker::PhantomData<fn() -> M>,
}

impl<M: BusMessage> Subscriber<M> {
    /// The next message that decodes; errors only when the subscriber is closed.
    pub async fn recv(&self) -> Result<Received<M>, BusError> {
        loop {
            let sample = self
                .inner
                .recv_async()
                .await
                .map_err(|_| BusError::Closed(self.key.clone()))?;
            if let Some(received) = self.accept(sample) {
                return Ok(received);
            }
        }
    }

    /// The next message already waiting, if any (skipping undecodable ones).
    pub fn try_recv(&self) -> Result<Option<Received<M>>, BusError> {
        loop {
            match self.inner.try_recv() {
                Ok(Some(sample)) => {
                    if let Some(received) = self.accept(sample) {
                        return Ok(Some(received));
                    }
                }
                Ok(None) => return Ok(None),
                Err(_) => return Err(BusError::Closed(self.key.clone())),
            }
        }
    }

    fn accept(&self, sample: Sample) -> Option<Received<M>> {
        match codec::decode::<M>(&self.expected, sample.encoding(), sample.payload()) {
            Ok(message) => {
                self.metrics.count_received();
                Some(Received {
                    message,
                    key: sample.key_expr().clone(),
                })
            }
            Err(err) => {
                self.decode_errors.fetch_add(1, Ordering::Relaxed);
                self.metrics.count_decode_error();
                tracing::warn!(
                    key = %sample.key_expr(),
                    encoding = %sample.encoding(),
                    bytes = sample.payload().len(),
                    error = %err,
                    "dropped a payload that is not a valid message"
                );
                None
            }
        }
    }

    /// Payloads this subscriber dropped because they did not decode.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors.load(Ordering::Relaxed)
    }

    /// The key expression subscribed to.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Answers queries of type `Req` with `Rep`.
pub struct Queryable<Req, Rep> {
    inner: query::Queryable<FifoChannelHandler<Query>>,
    key: String,
    expected: Encoding,
    reply_encoding: Encoding,
    metrics: Arc<BusMetrics>,
    _types: std::marker::PhantomData<fn(Req) -> Rep>,
}

/// One received query: read [`Request::message`], then [`Request::reply`] or [`Request::reply_error`].
pub struct Request<Req, Rep> {
    /// The decoded request (the default message when the query carried no payload).
    pub message: Req,
    query: Query,
    reply_encoding: Encoding,
    metrics: Arc<BusMetrics>,
    _reply: std::marker::PhantomData<fn(Rep)>,
}

impl<Req: BusMessage, Rep: BusMessage> Queryable<Req, Rep> {
    /// The next query whose request decodes; undecodable ones are answered with an error, counted and
    /// skipped. Errors only when the queryable is closed.
    pub async fn recv(&self) -> Result<Request<Req, Rep>, BusError> {
        loop {
            let query = self
                .inner
                .recv_async()
                .await
                .map_err(|_| BusError::Closed(self.key.clone()))?;
            let decoded = match query.payload() {
                None => Ok(Req::default()),
                Some(payload) => {
                    let encoding = query.encoding().cloned().unwrap_or_default();
                    codec::decode::<Req>(&self.expected, &encoding, payload)
                }
            };
            match decoded {
                Ok(message) => {
                    self.metrics.count_received();
                    return Ok(Request {
                        message,
                        query,
                        reply_encoding: self.reply_encoding.clone(),
                        metrics: self.metrics.clone(),
                        _reply: std::marker::PhantomData,
                    });
                }
                Err(err) => {
                    self.metrics.count_decode_error();
                    tracing::warn!(key = %self.key, error = %err, "rejected an undecodable query");
                    if let Err(e) = query.reply_err(format!("bad request: {err}")).await {
                        tracing::warn!(key = %self.key, error = %e, "could not answer a bad query");
                    }
                }
            }
        }
    }

    /// The key expression served.
    pub fn key(&self) -> &str {
        &self.key
    }
}

impl<Req, Rep: BusMessage> Request<Req, Rep> {
    /// Answers with `reply`.
    pub async fn reply(self, reply: &Rep) -> Result<(), BusError> {
        let key = self.query.key_expr().clone();
        self.query
            .reply(key.clone(), ZBytes::from(reply.encode_to_vec()))
            .encoding(self.reply_encoding)
            .await
            .map_err(zenoh_err("reply on", key.as_str()))?;
        self.metrics.count_published();
        Ok(())
    }

    /// Answers with an error text the caller receives as [`BusError::Remote`].
    pub async fn reply_error(self, message: &str) -> Result<(), BusError> {
        let key = self.query.key_expr().clone();
        self.query
            .reply_err(message.to_owned())
            .encoding(Encoding::TEXT_PLAIN)
            .await
            .map_err(zenoh_err("reply an error on", key.as_str()))
    }
}

/// Calls a query service.
pub struct Querier<Req, Rep> {
    inner: query::Querier<'static>,
    key: String,
    timeout: Duration,
    request_encoding: Encoding,
    expected: Encoding,
    metrics: Arc<BusMetrics>,
    _types: std::marker::PhantomData<fn(Req) -> Rep>,
}

impl<Req: BusMessage, Rep: BusMessage> Querier<Req, Rep> {
    /// True when at least one queryable serves this querier's key now.
    pub async fn has_queryables(&self) -> bool {
        self.inner
            .matching_status()
            .await
            .is_ok_and(|status| status.matching())
    }

    /// Waits until a queryable serves the key, at most `limit`; true if one does. A query sent before
    /// the service's declaration has reached this process gets no reply at all.
    pub async fn wait_for_queryables(&self, limit: Duration) -> bool {
        poll_until(limit, || self.has_queryables()).await
    }

    /// Sends `request` and returns the first reply.
    pub async fn get(&self, request: &Req) -> Result<Rep, BusError> {
        let replies = self
            .inner
            .get()
            .payload(ZBytes::from(request.encode_to_vec()))
            .encoding(self.request_encoding.clone())
            .await
            .map_err(zenoh_err("query", &self.key))?;
        self.metrics.count_published();
        match replies.recv_async().await {
            Ok(reply) => self.decode_reply(reply),
            Err(_) => Err(BusError::NoReply {
                key: self.key.clone(),
                timeout: self.timeout,
            }),
        }
    }

    fn decode_reply(&self, reply: Reply) -> Result<Rep, BusError> {
        match reply.result() {
            Ok(sample) => {
                let rep = codec::decode::<Rep>(&self.expected, sample.encoding(), sample.payload())
                    .map_err(|source| {
                        self.metrics.count_decode_error();
                        BusError::BadReply {
                            key: self.key.clone(),
                            source,
                        }
                    })?;
                self.metrics.count_received();
                Ok(rep)
            }
            Err(err) => Err(BusError::Remote {
                key: self.key.clone(),
                message: String::from_utf8_lossy(&err.payload().to_bytes()).into_owned(),
            }),
        }
    }
}
