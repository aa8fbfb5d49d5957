//! The transport conformance suite against zenoh: two peer sessions of this
//! process connected over TCP on the loopback (a port the OS picks), so
//! every message crosses a real zenoh link.

use priostack_engine::io::{Publisher, Subscriber};
use priostack_transport_conformance::{TransportUnderTest, conformance_suite};
use priostack_zenoh::{ZPublisher, ZSubscriber, loopback_pair};
use std::time::Duration;

struct Zenoh {
    subs: zenoh::Session,
    pubs: zenoh::Session,
}

impl Zenoh {
    fn new() -> Zenoh {
        let (subs, pubs) = loopback_pair().expect("two sessions on loopback");
        Zenoh { subs, pubs }
    }
}

impl TransportUnderTest for Zenoh {
    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn publisher(&self, topic: &str, max_len: usize) -> Box<dyn Publisher> {
        Box::new(ZPublisher::open(&self.pubs, topic, max_len).expect("zenoh publisher"))
    }

    fn subscriber(&self, topic: &str, max_len: usize, _depth: usize) -> Box<dyn Subscriber> {
        Box::new(ZSubscriber::open(&self.subs, topic, max_len).expect("zenoh subscriber"))
    }

    fn settle(&self) {
        // Subscriber declarations travel to the publishing peer (300 ms was
        // once too short with a cold build running beside the suite).
        std::thread::sleep(Duration::from_millis(1000));
    }
}

conformance_suite!(Zenoh::new());
