//! An in-process topic (one publisher, one subscriber, bounded queue) with the
//! same semantics as the real transports, for tests and in-process wiring.

use super::{Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats};
use crate::AlignedBuf;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

/// Publishing end of a local topic.
pub struct LocalPublisher {
    tx: SyncSender<Vec<u8>>,
    info: PortInfo,
}

/// Subscribing end of a local topic.
pub struct LocalSubscriber {
    rx: Receiver<Vec<u8>>,
    topic: String,
    current: AlignedBuf,
    has: bool,
    stats: SubscriberStats,
}

/// A topic carrying messages of up to `max_len` bytes, `depth` queued.
pub fn topic(name: &str, max_len: usize, depth: usize) -> (LocalPublisher, LocalSubscriber) {
    let (tx, rx) = sync_channel(depth.max(1));
    (
        LocalPublisher {
            tx,
            info: PortInfo::new("local", name, max_len),
        },
        LocalSubscriber {
            rx,
            topic: name.to_owned(),
            current: AlignedBuf::with_capacity(max_len),
            has: false,
            stats: SubscriberStats::default(),
        },
    )
}

impl Publisher for LocalPublisher {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        let mut v = vec![0; len];
        fill(&mut v);
        match self.tx.try_send(v) {
            // A full queue drops the newest, like a lossy link.
            Ok(()) | Err(TrySendError::Full(_)) => Ok(()),
            Err(TrySendError::Disconnected(_)) => Err(self.info.error("subscriber gone")),
        }
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}

impl Subscriber for LocalSubscriber {
    fn poll(&mut self) -> Result<bool, RecvError> {
        let mut new = false;
        while let Ok(m) = self.rx.try_recv() {
            self.stats.received += 1;
            if new {
                self.stats.overwritten += 1;
            }
            if self.current.set(&m) {
                new = true;
                self.has = true;
            } else {
                self.stats.refused += 1;
            }
        }
        Ok(new)
    }

    fn current(&self) -> Option<&[u8]> {
        self.has.then(|| self.current.as_bytes())
    }

    fn stats(&self) -> SubscriberStats {
        self.stats
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}
