//! One ROS 2 node on zenoh, as rmw_zenoh makes it: a session, the node's
//! liveliness token, and publishers and subscribers that announce
//! themselves with tokens of their own, attach rmw_zenoh's attachment to
//! every sample and key their data by domain, topic, type and type hash.
//!
//! Contract: [`Ros2Node::publisher`] puts CDR bytes on the topic's key
//! (transient-local publishers keep the last `depth` samples in a zenoh-ext
//! cache that late `AdvancedSubscriber`s, as rmw_zenoh's transient-local
//! subscriptions are, query on joining); [`Ros2Node::subscriber`] listens on
//! the topic under any type hash and hands each sample over with what is
//! wrong with it (another type hash, no or a malformed attachment) for the
//! node to report, never to panic on.
//!
//! Key design decision: zenoh runs its own threads; our nodes stay
//! synchronous (`zenoh::Wait`, FIFO channels with `recv_timeout`), like the
//! rest of rigcal's nodes.

use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};
use std::time::Duration;

use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;
use zenoh::{Session, Wait};
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig};

use crate::attachment::{gid_of, Attachment, AttachmentError};
use crate::names::{self, EntityKind, NameError, Qos, RosType};
use crate::session::{open_session, SessionError};
use crate::type_hashes::{TypeHashError, TypeHashes};
use rigcal_pipeline::kinds::zenoh_session::ZenohSessionParams;

/// What went wrong talking ROS 2 over zenoh.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// The session.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A topic or type name.
    #[error(transparent)]
    Name(#[from] NameError),
    /// A type hash.
    #[error(transparent)]
    TypeHash(#[from] TypeHashError),
    /// zenoh refused to declare something or to send.
    #[error("zenoh: {what} on {key}: {why}")]
    Zenoh {
        /// What was asked.
        what: &'static str,
        /// The key expression.
        key: String,
        /// zenoh's message.
        why: String,
    },
}

fn zerr<'k>(what: &'static str, key: &'k str) -> impl FnOnce(zenoh::Error) -> Ros2Error + 'k {
    move |e| Ros2Error::Zenoh {
        what,
        key: key.to_string(),
        why: e.to_string(),
    }
}

/// Declares the liveliness token `key` (a node's, a publisher's or a
/// subscriber's: what `ros2 node list` and `ros2 topic list` read).
fn declare_token(session: &Session, key: &str) -> Result<LivelinessToken, Ros2Error> {
    session
        .liveliness()
        .declare_token(key.to_string())
        .wait()
        .map_err(zerr("liveliness token", key))
}

/// A ROS 2 node on a zenoh session.
pub struct Ros2Node {
    session: Session,
    domain: u32,
    name: String,
    zid: String,
    hashes: TypeHashes,
    next_id: AtomicU32,
    _token: LivelinessToken,
}

impl Ros2Node {
    /// Opens a session of `zenoh` and declares node `name` in `domain`.
    pub fn open(
        zenoh: &ZenohSessionParams,
        domain: u32,
        name: &str,
        hashes: TypeHashes,
    ) -> Result<Self, Ros2Error> {
        let session = open_session(zenoh)?;
        Self::on_session(session, domain, name, hashes)
    }

    /// Declares node `name` on an open `session`.
    pub fn on_session(
        session: Session,
        domain: u32,
        name: &str,
        hashes: TypeHashes,
    ) -> Result<Self, Ros2Error> {
        let zid = session.zid().to_string();
        let key = names::node_token(domain, &zid, 0, 0, EntityKind::Node, name);
        let token = declare_token(&session, &key)?;
        Ok(Self {
            session,
            domain,
            name: name.to_string(),
            zid,
            hashes,
            next_id: AtomicU32::new(1),
            _token: token,
        })
    }

    /// Withdraws the node's tokens and closes the session, sending what is
    /// still queued first.
    pub fn close(self) {
        let Self {
            session, _token, ..
        } = self;
        drop(_token);
        if let Err(e) = session.close().wait() {
            eprintln!("zenoh: closing the session: {e}");
        }
    }

    /// The zenoh session (for its id, or to declare more).
    pub fn session(&self) -> &Session {
        &self.session
    }

    fn endpoint(
        &self,
        kind: EntityKind,
        topic: &str,
        ty: &str,
        qos: Qos,
    ) -> Result<(RosType, String, String), Ros2Error> {
        names::check_topic(topic)?;
        let ty = RosType::new(ty)?;
        let hash = self.hashes.get(&ty.name)?.to_string();
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let token = names::endpoint_token(
            self.domain,
            &self.zid,
            0,
            id,
            kind,
            &self.name,
            topic,
            &ty,
            &hash,
            qos,
        );
        Ok((ty, hash, token))
    }

    /// A publisher of `ty` on `topic`.
    pub fn publisher(&self, topic: &str, ty: &str, qos: Qos) -> Result<Ros2Publisher, Ros2Error> {
        let (ty, hash, token_key) = self.endpoint(EntityKind::Publisher, topic, ty, qos)?;
        let key = names::topic_key(self.domain, topic, &ty, &hash);
        let inner = if qos.transient_local {
            let p = self
                .session
                .declare_publisher(key.clone())
                .cache(CacheConfig::default().max_samples(qos.depth.max(1) as usize))
                .publisher_detection()
                .wait()
                .map_err(zerr("advanced publisher", &key))?;
            PublisherKind::Latched(p)
        } else {
            let p = self
                .session
                .declare_publisher(key.clone())
                .wait()
                .map_err(zerr("publisher", &key))?;
            PublisherKind::Volatile(p)
        };
        let token = declare_token(&self.session, &token_key)?;
        Ok(Ros2Publisher {
            inner,
            key,
            gid: gid_of(&token_key),
            seq: AtomicI64::new(1),
            _token: token,
        })
    }

    /// Watches the publishers of `ty` on `topic` (any type hash): every
    /// `MP` token of the domain for that topic and type, those already
    /// there included.
    pub fn watch_publishers(&self, topic: &str, ty: &str) -> Result<PublisherWatch, Ros2Error> {
        names::check_topic(topic)?;
        let ty = RosType::new(ty)?;
        let key = format!(
            "@ros2_lv/{}/*/*/*/MP/*/*/*/{}/{}/*/*",
            self.domain,
            names::mangle(topic),
            names::mangle(&ty.dds_name())
        );
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .wait()
            .map_err(zerr("liveliness subscriber", &key))?;
        Ok(PublisherWatch { sub })
    }

    /// A subscriber of `ty` on `topic`, hearing every type hash.
    pub fn subscriber(
        &self,
        topic: &str,
        ty: &str,
        depth: u32,
    ) -> Result<Ros2Subscriber, Ros2Error> {
        let qos = Qos {
            depth,
            transient_local: false,
        };
        let (ty, hash, token_key) = self.endpoint(EntityKind::Subscriber, topic, ty, qos)?;
        let key = names::topic_key_any_hash(self.domain, topic, &ty);
        let sub = self
            .session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(zerr("subscriber", &key))?;
        let token = declare_token(&self.session, &token_key)?;
        Ok(Ros2Subscriber {
            sub,
            topic: topic.to_string(),
            ty: ty.name,
            hash,
            _token: token,
        })
    }
}

/// A ROS 2 publisher of a watched topic appearing or going away.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GraphEvent {
    /// Its liveliness token appeared (or was there when the watch began).
    Appeared {
        /// The publishing node's name.
        node: String,
        /// Its zenoh session id.
        zid: String,
    },
    /// Its token was withdrawn: the publisher, its node or its session (a
    /// lost link, a killed process) is gone.
    Gone {
        /// The publishing node's name.
        node: String,
        /// Its zenoh session id.
        zid: String,
    },
}

/// Watches the ROS 2 graph for the publishers of one topic and type (their
/// `MP` liveliness tokens, as `ros2 topic info` counts them).
pub struct PublisherWatch {
    sub: Subscriber<FifoChannelHandler<Sample>>,
}

impl PublisherWatch {
    /// The next change, without waiting.
    pub fn try_recv(&self) -> Option<GraphEvent> {
        let sample = self.sub.try_recv().ok().flatten()?;
        let key = sample.key_expr().as_str();
        let chunks: Vec<&str> = key.split('/').collect();
        let (zid, node) = match chunks.as_slice() {
            [_, _, zid, _, _, _, _, _, node, ..] => (zid.to_string(), node.replace('%', "/")),
            _ => (key.to_string(), String::new()),
        };
        Some(match sample.kind() {
            zenoh::sample::SampleKind::Put => GraphEvent::Appeared { node, zid },
            zenoh::sample::SampleKind::Delete => GraphEvent::Gone { node, zid },
        })
    }
}

enum PublisherKind {
    Volatile(Publisher<'static>),
    Latched(AdvancedPublisher<'static>),
}

/// A ROS 2 publisher: CDR in, a sample with rmw_zenoh's attachment out.
pub struct Ros2Publisher {
    inner: PublisherKind,
    key: String,
    gid: [u8; 16],
    seq: AtomicI64,
    _token: LivelinessToken,
}

impl Ros2Publisher {
    /// Puts one CDR message (encapsulation header included).
    pub fn put(&self, cdr: Vec<u8>) -> Result<(), Ros2Error> {
        let attachment = Attachment {
            sequence_number: self.seq.fetch_add(1, Ordering::Relaxed),
            source_timestamp: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as i64),
            source_gid: self.gid,
        }
        .to_bytes()
        .to_vec();
        let r = match &self.inner {
            PublisherKind::Volatile(p) => p.put(cdr).attachment(attachment).wait(),
            PublisherKind::Latched(p) => p.put(cdr).attachment(attachment).wait(),
        };
        r.map_err(zerr("put", &self.key))
    }

    /// The data key expression.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// One sample as a subscriber received it.
#[derive(Debug)]
pub struct Received {
    /// The key it came on.
    pub key: String,
    /// The CDR bytes.
    pub payload: Vec<u8>,
    /// Its attachment: `Ok(None)` when it has none.
    pub attachment: Result<Option<Attachment>, AttachmentError>,
    /// `Some(hash)` when its type hash is not ours (another definition of
    /// the type: the payload must not be decoded as ours).
    pub foreign_hash: Option<String>,
}

/// A ROS 2 subscriber.
pub struct Ros2Subscriber {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    topic: String,
    ty: String,
    hash: String,
    _token: LivelinessToken,
}

impl Ros2Subscriber {
    /// The next sample, waiting at most `timeout`; `None` when none came
    /// (or the session closed).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received> {
        let sample = self.sub.recv_timeout(timeout).ok().flatten()?;
        Some(self.received(sample))
    }

    /// A sample already there, without waiting.
    pub fn try_recv(&self) -> Option<Received> {
        let sample = self.sub.try_recv().ok().flatten()?;
        Some(self.received(sample))
    }

    fn received(&self, sample: Sample) -> Received {
        let key = sample.key_expr().as_str().to_string();
        let got = key.rsplit('/').next().unwrap_or("");
        let foreign_hash = (got != self.hash).then(|| got.to_string());
        let attachment = match sample.attachment() {
            None => Ok(None),
            Some(a) => Attachment::parse(&a.to_bytes()).map(Some),
        };
        Received {
            key,
            payload: sample.payload().to_bytes().into_owned(),
            attachment,
            foreign_hash,
        }
    }

    /// The topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }
    /// The type.
    pub fn type_name(&self) -> &str {
        &self.ty
    }
    /// The type hash expected.
    pub fn type_hash(&self) -> &str {
        &self.hash
    }
}
