//! The engine's in-process `io::local` topic as a [`TransportUnderTest`],
//! so the suite's reference semantics are checked on it too.
//!
//! A local topic is one channel created with both ends; this factory
//! creates it on first use of a topic name and hands out the subscriber
//! once. Publishers are handles onto the topic's one sender (dropping a
//! handle is a publisher restart, the channel stays), and a message
//! published while nobody has taken the subscriber is lost, as it would be
//! on a network with nobody listening.

use crate::TransportUnderTest;
use priostack_wire::MsgType;
use priostack_wire::port::local::{self, LocalPublisher, LocalSubscriber};
use priostack_wire::port::{Fill, PortInfo, Publisher, SendError, Subscriber};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

struct Topic {
    publisher: Arc<Mutex<LocalPublisher>>,
    subscriber: Option<LocalSubscriber>,
    subscribed: Arc<Mutex<bool>>,
}

/// Local topics by name.
#[derive(Default)]
pub struct LocalTransport {
    topics: Mutex<HashMap<String, Topic>>,
}

/// Queue depth of a topic created by its publisher.
const DEFAULT_DEPTH: usize = 8;

impl LocalTransport {
    /// No topics yet.
    pub fn new() -> LocalTransport {
        LocalTransport::default()
    }

    fn with_topic<R>(
        &self,
        name: &str,
        max_len: usize,
        depth: usize,
        f: impl FnOnce(&mut Topic) -> R,
    ) -> R {
        let mut topics = self.topics.lock().expect("local topics poisoned");
        let t = topics.entry(name.to_owned()).or_insert_with(|| {
            let (p, s) = local::topic(name, max_len, depth);
            Topic {
                publisher: Arc::new(Mutex::new(p)),
                subscriber: Some(s),
                subscribed: Arc::new(Mutex::new(false)),
            }
        });
        f(t)
    }
}

struct Handle {
    inner: Arc<Mutex<LocalPublisher>>,
    subscribed: Arc<Mutex<bool>>,
    info: PortInfo,
}

impl Publisher for Handle {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        if !*self.subscribed.lock().expect("poisoned") {
            return Ok(());
        }
        self.inner
            .lock()
            .expect("local publisher poisoned")
            .publish_with(len, fill)
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}

impl TransportUnderTest for LocalTransport {
    fn name(&self) -> &'static str {
        "local"
    }

    fn publisher(&self, topic: &str, max_len: usize, _kind: MsgType) -> Box<dyn Publisher> {
        self.with_topic(topic, max_len, DEFAULT_DEPTH, |t| {
            Box::new(Handle {
                inner: t.publisher.clone(),
                subscribed: t.subscribed.clone(),
                info: PortInfo::new("local", topic, max_len),
            })
        })
    }

    fn subscriber(
        &self,
        topic: &str,
        max_len: usize,
        depth: usize,
        _kind: MsgType,
    ) -> Box<dyn Subscriber> {
        self.with_topic(topic, max_len, depth, |t| {
            *t.subscribed.lock().expect("poisoned") = true;
            Box::new(t.subscriber.take().expect("one subscriber per local topic"))
        })
    }

    fn synchronous(&self) -> bool {
        true
    }

    fn subscriber_checks_len(&self) -> bool {
        // Both ends share the topic's one `max_len`.
        false
    }
}
