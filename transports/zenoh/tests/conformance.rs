//! The transport conformance suite against zenoh: two peer sessions of this
//! process connected over TCP on the loopback (a port the OS picks), so
//! every message crosses a real zenoh link.

use priostack_engine::io::{Publisher, Subscriber};
use priostack_transport_conformance::{TransportUnderTest, conformance_suite};
use priostack_zenoh::{ZPublisher, ZSubscriber, ZenohConfig, open_session};
use std::time::Duration;

struct Zenoh {
    subs: zenoh::Session,
    pubs: zenoh::Session,
}

impl Zenoh {
    fn new() -> Zenoh {
        // A free loopback port (the OS picks; zenoh reports its own
        // locators only with the unstable API).
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("free port")
            .port();
        let at = vec![format!("tcp/127.0.0.1:{port}")];
        let subs = open_session(&ZenohConfig {
            mode: Some("peer".into()),
            listen: at.clone(),
            ..ZenohConfig::default()
        })
        .expect("listening session");
        let pubs = open_session(&ZenohConfig {
            mode: Some("peer".into()),
            connect: at,
            ..ZenohConfig::default()
        })
        .expect("connecting session");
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
        // Subscriber declarations travel to the publishing peer.
        std::thread::sleep(Duration::from_millis(300));
    }
}

conformance_suite!(Zenoh::new());
