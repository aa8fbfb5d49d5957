//! A publisher process killed with SIGKILL leaves its node and port behind;
//! opening the topic again removes them, so the topic keeps working and the
//! dead publisher's slot is free again.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, MsgType, Stamper};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber, SERVICE, Svc};
use priostack_transport_conformance::wait_until;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const CHILD_ENV: &str = "PRIOSTACK_IOX2_CHILD_TOPIC";
const LEN: usize = wire::bytes_len(8);

fn send(p: &mut dyn Publisher, s: &mut Stamper, v: u8) {
    p.publish_with(LEN, &mut |buf| {
        s.bytes(buf, 1, &[v; 8]).expect("fits");
    })
    .expect("publish");
}

/// Runs only as the child of `killed_publisher_is_cleaned_up`.
#[test]
#[ignore = "child process of killed_publisher_is_cleaned_up"]
fn child_publisher() {
    let Ok(topic) = std::env::var(CHILD_ENV) else {
        return;
    };
    let node = Iox2Node::new(&format!("priostack-child-{}", std::process::id())).expect("node");
    let mut p = Iox2Publisher::open(&node, &topic, LEN).expect("publisher");
    send(&mut p, &mut Stamper::new(1), 1);
    println!("ready");
    loop {
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

#[test]
fn killed_publisher_is_cleaned_up() {
    let topic = format!("priostack-test/{}/killed", std::process::id());
    let node = Iox2Node::new(&format!("priostack-parent-{}", std::process::id())).expect("node");
    let sub = Iox2Subscriber::open(&node, &topic, LEN, 2).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Bytes, 0);

    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "child_publisher", "--ignored", "--nocapture"])
        .env(CHILD_ENV, &topic)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn child");
    let out = child.stdout.take().expect("stdout");
    let ready = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.trim() == "ready");
    assert!(ready, "child never published");
    assert!(wait_until(|| {
        port.poll();
        port.sample().is_some()
    }));
    assert_eq!(wire::header(port.peek().unwrap()).unwrap().publisher, 1);

    let child_name = format!("priostack-child-{}", child.id());
    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");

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
            Iox2Publisher::open(&node, &topic, LEN)
                .unwrap_or_else(|e| panic!("publisher {i} after the kill: {e}"))
        })
        .collect();
    let before = port.sample().unwrap().sequence;
    send(&mut pubs[0], &mut Stamper::new(2), 2);
    assert!(wait_until(|| {
        port.poll();
        port.sample().is_some_and(|x| x.sequence > before)
    }));
    let h = wire::header(port.peek().unwrap()).unwrap();
    assert_eq!((h.publisher, h.sequence), (2, 1));
    assert_eq!(port.stats().transport.refused, 0);
}
