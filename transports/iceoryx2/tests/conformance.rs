//! The transport conformance suite against iceoryx2 (shared memory), and
//! what only iceoryx2 has: a publisher process killed with SIGKILL leaves
//! its node and port behind; opening the topic again removes them, so the
//! dead publisher's slot is free again.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber, SERVICE, Svc};
use priostack_transport_conformance::{TransportUnderTest, child, conformance_suite, wait_until};
use priostack_wire::port::{InputPort, Publisher, Subscriber};
use priostack_wire::{self as wire, MsgType, Stamper};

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

    fn publisher(&self, topic: &str, max_len: usize, _kind: MsgType) -> Box<dyn Publisher> {
        Box::new(Iox2Publisher::open(&self.node, topic, max_len).expect("iceoryx2 publisher"))
    }

    fn subscriber(
        &self,
        topic: &str,
        max_len: usize,
        depth: usize,
        _kind: MsgType,
    ) -> Box<dyn Subscriber> {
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

    fn child_env(&self) -> Option<Vec<(String, String)>> {
        // Shared memory needs no address: the service name is the topic.
        Some(Vec::new())
    }
}

conformance_suite!(Iox2::new());

#[test]
fn killed_publisher_is_cleaned_up() {
    let topic = format!("priostack-test/{}/killed", std::process::id());
    let node = Iox2Node::new(&format!("priostack-parent-{}", std::process::id())).expect("node");
    let sub = Iox2Subscriber::open(&node, &topic, child::LEN, 2).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Bytes, 0);

    let child = child::spawn(&topic, 1, &[]);
    assert!(wait_until(|| {
        port.poll();
        port.sample().is_some()
    }));
    assert_eq!(wire::header(port.peek().unwrap()).unwrap().publisher, 1);

    let child_name = format!("priostack-test-{}", child.id());
    child::kill(child);

    // The child's node is dead now; removing it frees its publisher slot.
    // Any other process opening an iceoryx2 port (a test running beside this
    // one) cleans dead nodes too and may have got there first: then the
    // child's node must be gone from the list.
    let cleaned = node.cleanup_dead_nodes();
    let mut child_left = false;
    Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = &state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == child_name)
        {
            child_left = true;
        }
        CallbackProgression::Continue
    })
    .expect("list nodes");
    assert!(
        cleaned.cleanups >= 1 || !child_left,
        "{cleaned:?}, dead child node still listed: {child_left}"
    );
    // All slots are usable again: the killed one would otherwise block one.
    let mut pubs: Vec<Iox2Publisher> = (0..SERVICE.max_publishers)
        .map(|i| {
            Iox2Publisher::open(&node, &topic, child::LEN)
                .unwrap_or_else(|e| panic!("publisher {i} after the kill: {e}"))
        })
        .collect();
    let before = port.sample().unwrap().sequence;
    child::publish(&mut pubs[0], &mut Stamper::new(2));
    assert!(wait_until(|| {
        port.poll();
        port.sample().is_some_and(|x| x.sequence > before)
    }));
    let h = wire::header(port.peek().unwrap()).unwrap();
    assert_eq!((h.publisher, h.sequence), (2, 1));
    assert_eq!(port.stats().transport.refused, 0);
}
