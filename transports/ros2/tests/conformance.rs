//! The transport conformance suite against the ROS 2 transport: priostack
//! messages carried as ROS 2 messages (tactile frames as
//! `std_msgs/msg/UInt16MultiArray`, bytes as `UInt8MultiArray`) between two
//! ROS 2 nodes of this process, each on its own zenoh session: the
//! subscribing node's session listens on a loopback port (standing in for
//! rmw_zenoh's router) and the publishing node connects to it as a peer,
//! so every message crosses a real zenoh link with rmw_zenoh's key
//! expressions, attachments and CDR. The child publishers of the
//! killed-publisher property are peers connecting to the same endpoint.

use priostack_ros2::{Ros2Config, Ros2Node, Ros2Publisher, Ros2Subscriber};
use priostack_transport_conformance::{TransportUnderTest, conformance_suite, wait_until};
use priostack_wire::MsgType;
use priostack_wire::port::{Publisher, Subscriber};
use priostack_zenoh::{ZenohConfig, open_session};
use std::time::Duration;
use zenoh::Wait;

/// The endpoint a child publisher connects to.
const CONNECT_ENV: &str = "PRIOSTACK_CONFORMANCE_ROS2_CONNECT";

struct Ros2 {
    subs: Ros2Node,
    pubs: Ros2Node,
    endpoint: String,
}

/// A node on a peer session connected to `endpoint`, as rmw_zenoh's nodes
/// are (a client would forward every put to the listening session, so that
/// a late joiner could receive messages that were in flight when it
/// subscribed: older than the newest).
fn client(endpoint: &str, node: &str) -> Ros2Node {
    Ros2Node::open(&Ros2Config {
        mode: "peer".into(),
        connect: vec![endpoint.to_owned()],
        node: node.into(),
        ..Ros2Config::default()
    })
    .expect("client node")
}

impl Ros2 {
    fn new() -> Ros2 {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("free port")
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let session = open_session(&ZenohConfig {
            mode: Some("peer".into()),
            listen: vec![endpoint.clone()],
            ..ZenohConfig::default()
        })
        .expect("listening session");
        let subs = Ros2Node::with_session(
            session,
            &Ros2Config {
                node: "conformance_subscriber".into(),
                ..Ros2Config::default()
            },
        )
        .expect("subscribing node");
        let pubs = client(&endpoint, "conformance_publisher");
        Ros2 {
            subs,
            pubs,
            endpoint,
        }
    }

    fn child() -> Ros2 {
        let endpoint = std::env::var(CONNECT_ENV).expect("the parent's endpoint");
        let node = client(&endpoint, "conformance_child");
        Ros2 {
            subs: node.clone(),
            pubs: node,
            endpoint,
        }
    }
}

/// Conformance topics are not ROS names (`-`, digits first): keep letters,
/// digits and `/`, map the rest to `_`, prefix parts that start with a digit.
fn ros_name(topic: &str) -> String {
    topic
        .split('/')
        .map(|part| {
            let p: String = part
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            if p.starts_with(|c: char| c.is_ascii_digit()) {
                format!("n{p}")
            } else {
                p
            }
        })
        .collect::<Vec<_>>()
        .join("/")
}

impl TransportUnderTest for Ros2 {
    fn name(&self) -> &'static str {
        "ros2"
    }

    fn publisher(&self, topic: &str, max_len: usize, kind: MsgType) -> Box<dyn Publisher> {
        Box::new(
            Ros2Publisher::open(&self.pubs, &ros_name(topic), kind, max_len)
                .expect("ROS 2 publisher"),
        )
    }

    fn subscriber(
        &self,
        topic: &str,
        max_len: usize,
        _depth: usize,
        kind: MsgType,
    ) -> Box<dyn Subscriber> {
        Box::new(
            Ros2Subscriber::sensor(&self.subs, &ros_name(topic), kind, max_len)
                .expect("ROS 2 subscriber"),
        )
    }

    fn keeps_publisher_id(&self) -> bool {
        false
    }

    fn settle(&self) {
        std::thread::sleep(Duration::from_millis(1000));
    }

    fn child_env(&self) -> Option<Vec<(String, String)>> {
        Some(vec![(CONNECT_ENV.to_owned(), self.endpoint.clone())])
    }

    fn await_child_gone(&self) {
        // Clients are not peers: count the sessions that still hold a
        // liveliness token of this domain other than the two nodes here.
        let session = self.subs.session();
        assert!(
            wait_until(|| {
                let nodes = session
                    .liveliness()
                    .get("@ros2_lv/0/*/*/*/NN/**")
                    .wait()
                    .map(|r| r.iter().count())
                    .unwrap_or(usize::MAX);
                nodes <= 2
            }),
            "the killed client's node token is still alive"
        );
    }
}

conformance_suite!(Ros2::new(), child: Ros2::child());
