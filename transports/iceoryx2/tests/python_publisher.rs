//! A Python publisher (the `iceoryx2` 0.10 package from PyPI) and a
//! priostack subscriber share a topic: the service settings and the `[u8]`
//! payload type match, and the frames decode in place.
//!
//! Needs a Python with `iceoryx2` 0.10 installed:
//! `PRIOSTACK_PYTHON=/path/to/python cargo test -p priostack-iceoryx2
//!  --test python_publisher -- --ignored`

use priostack_iceoryx2::{Iox2Node, Iox2Subscriber};
use priostack_transport_conformance::wait_until;
use priostack_wire::port::InputPort;
use priostack_wire::port::SampleData;
use priostack_wire::{self as wire, MsgType};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

const TAXELS: usize = 1196;
const COUNT: u64 = 20;

#[test]
#[ignore = "needs PRIOSTACK_PYTHON pointing to a Python with iceoryx2 0.10"]
fn python_publisher_reaches_a_rust_input_port() {
    let python = std::env::var("PRIOSTACK_PYTHON").expect("PRIOSTACK_PYTHON");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/publish_tactile.py"
    );
    let topic = format!("priostack-test/{}/python", std::process::id());
    let node = Iox2Node::new(&format!("priostack-py-{}", std::process::id())).expect("node");
    let len = wire::tactile_len(TAXELS);
    // The Rust side creates the service first: Python must open it as is.
    let sub = Iox2Subscriber::open(&node, &topic, len, 4).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut child = Command::new(python)
        .args([script, &topic, &TAXELS.to_string(), &COUNT.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn python");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    assert_eq!(lines.next().and_then(Result::ok).as_deref(), Some("ready"));
    let mut last = 0;
    assert!(
        wait_until(|| {
            port.poll();
            if let Some(x) = port.sample() {
                let SampleData::Tactile(raw) = x.data else {
                    panic!("not tactile")
                };
                assert_eq!(raw.len(), TAXELS);
                let seq = x.sequence;
                assert!(seq >= last, "{seq} after {last}");
                assert_eq!(raw[0] as u64, 10_000 + seq);
                assert_eq!(raw[TAXELS - 1] as u64, 10_000 + seq + TAXELS as u64 - 1);
                last = seq;
            }
            last == COUNT
        }),
        "last frame {last} of {COUNT}; stats {:?}, error {:?}",
        port.stats(),
        port.last_error()
    );
    assert_eq!(port.stats().undecodable, 0);
    let h = wire::header(port.peek().expect("bytes")).expect("header");
    assert_eq!(h.publisher, 4242);
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(b"\n")
        .expect("release child");
    assert!(child.wait().expect("python exit").success());
}
