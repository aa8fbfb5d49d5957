//! priostack's same-host transport: the engine's [`Subscriber`] and
//! [`Publisher`] over iceoryx2 shared memory, read in place.
//!
//! Every topic is one iceoryx2 publish-subscribe service whose payload is a
//! `[u8]` slice (type name `"u8"`, dynamic size, element size 1) with an
//! 8-byte payload alignment, so a wire message (`priostack_wire`)
//! decodes in place and any iceoryx2 binding that speaks the same settings
//! (Python: `iox2.Slice[ctypes.c_uint8]`, see [`SERVICE`]) can publish it.
//!
//! - [`Iox2Subscriber`] keeps the newest iceoryx2 sample loaned:
//!   [`Subscriber::current`] returns the sample's payload, i.e. the bytes in
//!   shared memory, never a copy;
//! - [`Iox2Publisher`] copies a finished message into an uninitialised loan
//!   (`publish`), or loans a zero-filled slice for the caller to write into
//!   (`publish_with`), and sends it; its data segment is sized once (`initial_max_slice_len`
//!   = `max_len`, static allocation) so nothing grows on the hot path;
//! - opening either removes the resources of dead nodes first, so a topic
//!   whose publisher was SIGKILLed can be reopened.

use iceoryx2::node::CleanupState;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use priostack_wire::ALIGN;
use priostack_wire::port::{
    Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats,
};

/// The iceoryx2 service flavour: inter-process, with thread-safe ports
/// (the engine's ports must be `Send`). Same shared-memory resources as
/// `ipc::Service`, so it talks to `ipc` peers (Python's `ServiceType.Ipc`).
pub type Svc = ipc_threadsafe::Service;

const TRANSPORT: &str = "iceoryx2";

/// The service settings every priostack topic uses; a foreign publisher
/// (Python, C++) must create/open the service with the same values.
#[derive(Clone, Copy, Debug)]
pub struct ServiceSettings {
    /// Payload alignment in bytes (wire messages need 8).
    pub payload_alignment: usize,
    /// Samples a late-joining subscriber receives on connect.
    pub history_size: usize,
    /// Upper bound of a subscriber's queue depth.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once (the current one + the next).
    pub subscriber_max_borrowed_samples: usize,
    /// Publishers per topic (a restarted publisher can appear while the
    /// old one's resources are still registered).
    pub max_publishers: usize,
    /// Subscribers per topic.
    pub max_subscribers: usize,
}

/// The settings of every priostack iceoryx2 service.
pub const SERVICE: ServiceSettings = ServiceSettings {
    payload_alignment: 8,
    history_size: 1,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 2,
    max_publishers: 4,
    max_subscribers: 8,
};

/// Why opening a node, subscriber or publisher failed.
#[derive(Debug, thiserror::Error)]
pub enum Iox2Error {
    /// The node could not be created.
    #[error("iceoryx2 node `{name}`: {message}")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's reason.
        message: String,
    },
    /// The topic is not a valid iceoryx2 service name.
    #[error("iceoryx2 topic `{topic}`: not a valid service name ({message})")]
    ServiceName {
        /// Topic.
        topic: String,
        /// iceoryx2's reason.
        message: String,
    },
    /// The service exists with incompatible settings, or could not be created.
    #[error("iceoryx2 topic `{topic}`: cannot open or create the service: {message}")]
    Service {
        /// Topic.
        topic: String,
        /// iceoryx2's reason.
        message: String,
    },
    /// The port could not be created.
    #[error("iceoryx2 topic `{topic}`: cannot create the {port}: {message}")]
    Port {
        /// Topic.
        topic: String,
        /// "publisher" / "subscriber".
        port: &'static str,
        /// iceoryx2's reason.
        message: String,
    },
    /// The requested queue depth exceeds [`SERVICE`]'s bound.
    #[error("iceoryx2 topic `{topic}`: subscriber depth {depth} exceeds the maximum {max}")]
    Depth {
        /// Topic.
        topic: String,
        /// Requested depth.
        depth: usize,
        /// [`ServiceSettings::subscriber_max_buffer_size`].
        max: usize,
    },
}

/// One iceoryx2 node; ports are opened on it.
pub struct Iox2Node {
    node: Node<Svc>,
}

impl Iox2Node {
    /// A node named `name` (shown by `iox2 node list`).
    pub fn new(name: &str) -> Result<Iox2Node, Iox2Error> {
        let err = |message: String| Iox2Error::Node {
            name: name.to_owned(),
            message,
        };
        // iceoryx2 logs at info by default ("no config file loaded"): keep
        // only warnings and errors unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Error);
        let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            // The host decides about signals; iceoryx2 must not swallow them.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| err(format!("{e:?}")))?;
        let iox = Iox2Node { node };
        iox.cleanup_dead_nodes();
        Ok(iox)
    }

    /// Remove the resources of every dead node (a SIGKILLed process) and
    /// deregister its ports from their services. Touches the file system:
    /// call it off the control cycle.
    pub fn cleanup_dead_nodes(&self) -> CleanupState {
        self.node.try_cleanup_dead_nodes()
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    /// The publish-subscribe service of `topic` with priostack's settings
    /// ([`SERVICE`]), opened or created (after cleaning up dead nodes). Raw
    /// iceoryx2 code that must meet priostack's ports uses this too.
    pub fn service(&self, topic: &str) -> Result<PortFactory<Svc, [u8], ()>, Iox2Error> {
        // A killed peer may still be registered in the service; this keeps
        // its slot from blocking a restarted publisher.
        self.cleanup_dead_nodes();
        let name = ServiceName::new(topic).map_err(|e| Iox2Error::ServiceName {
            topic: topic.to_owned(),
            message: format!("{e:?}"),
        })?;
        let alignment = Alignment::new(SERVICE.payload_alignment).ok_or(Iox2Error::Service {
            topic: topic.to_owned(),
            message: "invalid payload alignment".into(),
        })?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .payload_alignment(alignment)
            .history_size(SERVICE.history_size)
            .subscriber_max_buffer_size(SERVICE.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(SERVICE.subscriber_max_borrowed_samples)
            .max_publishers(SERVICE.max_publishers)
            .max_subscribers(SERVICE.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| Iox2Error::Service {
                topic: topic.to_owned(),
                message: format!("{e:?}"),
            })
    }
}

/// Subscribing end of a topic: holds the newest sample in shared memory.
pub struct Iox2Subscriber {
    topic: String,
    max_len: usize,
    // Declared first so it is dropped (released to the publisher) before the
    // port that loaned it.
    current: Option<Sample<Svc, [u8], ()>>,
    // Address and length of `current`'s payload, cached at `poll` so that
    // `current()` does not take the port's lock.
    view: (usize, usize),
    port: IoxSubscriber<Svc, [u8], ()>,
    _service: PortFactory<Svc, [u8], ()>,
    stats: SubscriberStats,
}

impl Iox2Subscriber {
    /// Subscribe to `topic` (creating the service if nobody has yet) for
    /// messages of up to `max_len` bytes, `depth` queued (at most
    /// [`ServiceSettings::subscriber_max_buffer_size`]).
    pub fn open(
        node: &Iox2Node,
        topic: &str,
        max_len: usize,
        depth: usize,
    ) -> Result<Iox2Subscriber, Iox2Error> {
        if depth > SERVICE.subscriber_max_buffer_size {
            return Err(Iox2Error::Depth {
                topic: topic.to_owned(),
                depth,
                max: SERVICE.subscriber_max_buffer_size,
            });
        }
        let service = node.service(topic)?;
        let port = service
            .subscriber_builder()
            .buffer_size(depth.max(1))
            .create()
            .map_err(|e| Iox2Error::Port {
                topic: topic.to_owned(),
                port: "subscriber",
                message: format!("{e:?}"),
            })?;
        Ok(Iox2Subscriber {
            topic: topic.to_owned(),
            max_len,
            current: None,
            view: (0, 0),
            port,
            _service: service,
            stats: SubscriberStats::default(),
        })
    }

    /// The shared-memory address range `[start, end)` of the current sample's
    /// payload, straight from the iceoryx2 sample (for zero-copy checks).
    pub fn sample_region(&self) -> Option<(usize, usize)> {
        let s = self.current.as_ref()?;
        let p = s.payload();
        Some((p.as_ptr() as usize, p.as_ptr() as usize + p.len()))
    }
}

impl Subscriber for Iox2Subscriber {
    fn poll(&mut self) -> Result<bool, RecvError> {
        let mut new = false;
        loop {
            match self.port.receive() {
                Ok(Some(sample)) => {
                    self.stats.received += 1;
                    let p = sample.payload();
                    let (addr, len) = (p.as_ptr() as usize, p.len());
                    if len > self.max_len || !addr.is_multiple_of(ALIGN) {
                        // Dropping returns it to the publisher at once.
                        self.stats.refused += 1;
                        continue;
                    }
                    if new {
                        self.stats.overwritten += 1;
                    }
                    self.view = (addr, len);
                    // Replacing releases the older sample.
                    self.current = Some(sample);
                    new = true;
                }
                Ok(None) => return Ok(new),
                Err(e) => {
                    return Err(RecvError::Transport {
                        transport: TRANSPORT,
                        topic: self.topic.clone(),
                        message: format!("{e:?}"),
                    });
                }
            }
        }
    }

    fn current(&self) -> Option<&[u8]> {
        self.current.as_ref()?;
        let (addr, len) = self.view;
        // SAFETY: `view` is the payload of `self.current`, a sample that stays
        // loaned (its shared memory mapped and not reused by the publisher)
        // until it is replaced or dropped, which needs `&mut self`; the
        // returned borrow is tied to `&self`. The payload is initialised bytes
        // written by the publisher before sending.
        Some(unsafe { std::slice::from_raw_parts(addr as *const u8, len) })
    }

    fn stats(&self) -> SubscriberStats {
        self.stats
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}

/// Publishing end of a topic: writes each message straight into a loaned
/// shared-memory sample.
pub struct Iox2Publisher {
    info: PortInfo,
    port: IoxPublisher<Svc, [u8], ()>,
    _service: PortFactory<Svc, [u8], ()>,
}

impl Iox2Publisher {
    /// Publish on `topic` messages of up to `max_len` bytes.
    pub fn open(node: &Iox2Node, topic: &str, max_len: usize) -> Result<Iox2Publisher, Iox2Error> {
        let service = node.service(topic)?;
        let port = service
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            // Sized once: a larger message is refused, never a reallocation.
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| Iox2Error::Port {
                topic: topic.to_owned(),
                port: "publisher",
                message: format!("{e:?}"),
            })?;
        Ok(Iox2Publisher {
            info: PortInfo::new(TRANSPORT, topic, max_len),
            port,
            _service: service,
        })
    }

    fn transport_error(&self, e: impl std::fmt::Debug) -> SendError {
        self.info.error(format!("{e:?}"))
    }
}

impl Publisher for Iox2Publisher {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        // `loan_slice` zero-fills so that `fill`, safe code, only ever sees
        // initialised bytes; `publish` (a finished message, what the runtime
        // and sim-robot send) skips the fill with one copy into an
        // uninitialised loan.
        let mut sample = self
            .port
            .loan_slice(len)
            .map_err(|e| self.transport_error(e))?;
        fill(sample.payload_mut());
        sample.send().map_err(|e| self.transport_error(e))?;
        Ok(())
    }

    fn send(&mut self, msg: &[u8]) -> Result<(), SendError> {
        // One copy into the uninitialised loan, as a hand-written iceoryx2
        // publisher does.
        let sample = self
            .port
            .loan_slice_uninit(msg.len())
            .map_err(|e| self.transport_error(e))?
            .write_from_slice(msg);
        sample.send().map_err(|e| self.transport_error(e))?;
        Ok(())
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}
