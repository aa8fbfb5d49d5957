//! The transport conformance suite against zenoh: two peer sessions of this
//! process connected over TCP on the loopback (a port the OS picks), so
//! every message crosses a real zenoh link; the child publishers of the
//! killed-publisher property connect to the same endpoint from their own
//! process.

use priostack_transport_conformance::{TransportUnderTest, conformance_suite, wait_until};
use priostack_wire::MsgType;
use priostack_wire::port::{Publisher, Subscriber};
use priostack_zenoh::{
    ZPublisher, ZSubscriber, ZenohConfig, loopback_pair_with_endpoint, open_session,
};
use std::time::Duration;
use zenoh::Wait;

/// The endpoint a child publisher connects to.
const CONNECT_ENV: &str = "PRIOSTACK_CONFORMANCE_ZENOH_CONNECT";

struct Zenoh {
    subs: zenoh::Session,
    pubs: zenoh::Session,
    endpoint: String,
}

impl Zenoh {
    fn new() -> Zenoh {
        let (subs, pubs, endpoint) =
            loopback_pair_with_endpoint().expect("two sessions on loopback");
        Zenoh {
            subs,
            pubs,
            endpoint,
        }
    }

    /// A child process's side: one session connected to the parent's.
    fn child() -> Zenoh {
        let endpoint = std::env::var(CONNECT_ENV).expect("the parent's endpoint");
        let session = open_session(&ZenohConfig {
            mode: Some("peer".into()),
            connect: vec![endpoint.clone()],
            ..ZenohConfig::default()
        })
        .expect("child session");
        Zenoh {
            subs: session.clone(),
            pubs: session,
            endpoint,
        }
    }
}

impl TransportUnderTest for Zenoh {
    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn publisher(&self, topic: &str, max_len: usize, _kind: MsgType) -> Box<dyn Publisher> {
        Box::new(ZPublisher::open(&self.pubs, topic, max_len).expect("zenoh publisher"))
    }

    fn subscriber(
        &self,
        topic: &str,
        max_len: usize,
        _depth: usize,
        _kind: MsgType,
    ) -> Box<dyn Subscriber> {
        Box::new(ZSubscriber::open(&self.subs, topic, max_len).expect("zenoh subscriber"))
    }

    fn settle(&self) {
        // Subscriber declarations travel to the publishing peer (300 ms was
        // once too short with a cold build running beside the suite).
        std::thread::sleep(Duration::from_millis(1000));
    }

    fn child_env(&self) -> Option<Vec<(String, String)>> {
        Some(vec![(CONNECT_ENV.to_owned(), self.endpoint.clone())])
    }

    fn await_child_gone(&self) {
        // Only this process's own connecting peer remains once zenoh has
        // noticed the killed child's closed TCP link.
        assert!(
            wait_until(|| self.subs.info().peers_zid().wait().count() <= 1),
            "the killed peer's link is still open"
        );
    }
}

conformance_suite!(Zenoh::new(), child: Zenoh::child());
