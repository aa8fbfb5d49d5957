//! The transport conformance suite against iceoryx2 (shared memory).

use priostack_engine::io::{Publisher, Subscriber};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use priostack_transport_conformance::{TransportUnderTest, conformance_suite};

struct Iox2 {
    node: Iox2Node,
}

impl Iox2 {
    fn new() -> Iox2 {
        let name = format!("priostack-test-{}", std::process::id());
        Iox2 {
            node: Iox2Node::new(&name).expect("iceoryx2 node"),
        }
    }
}

impl TransportUnderTest for Iox2 {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn publisher(&self, topic: &str, max_len: usize) -> Box<dyn Publisher> {
        Box::new(Iox2Publisher::open(&self.node, topic, max_len).expect("iceoryx2 publisher"))
    }

    fn subscriber(&self, topic: &str, max_len: usize, depth: usize) -> Box<dyn Subscriber> {
        Box::new(
            Iox2Subscriber::open(&self.node, topic, max_len, depth).expect("iceoryx2 subscriber"),
        )
    }

    fn zero_copy(&self) -> bool {
        true
    }

    fn synchronous(&self) -> bool {
        true
    }
}

conformance_suite!(Iox2::new());
