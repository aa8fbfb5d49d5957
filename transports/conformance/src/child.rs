//! Publishers in child processes, for the properties about a publisher that
//! dies: the test binary runs itself again as a child
//! (`--exact conformance_child_publisher --ignored`), which opens a publisher
//! with the transport's child factory and publishes an 8-byte `bytes`
//! message every millisecond until it is killed.

use crate::TransportUnderTest;
use priostack_wire::port::Publisher;
use priostack_wire::{self as wire, Stamper};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The child test every `conformance_suite!` expands.
pub const CHILD_TEST: &str = "conformance_child_publisher";
/// Topic the child publishes on.
pub const TOPIC_ENV: &str = "PRIOSTACK_CONFORMANCE_CHILD_TOPIC";
/// The child's publisher run id (`Header::publisher`).
pub const ID_ENV: &str = "PRIOSTACK_CONFORMANCE_CHILD_ID";
/// Bytes of the child's messages.
pub const LEN: usize = wire::bytes_len(8);

/// Spawn a child publisher on `topic` with run id `id` and the transport's
/// `env`; returns once it said it is publishing.
pub fn spawn(topic: &str, id: u32, env: &[(String, String)]) -> Child {
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", CHILD_TEST, "--ignored", "--nocapture"])
        .env(TOPIC_ENV, topic)
        .env(ID_ENV, id.to_string())
        .envs(env.iter().map(|(k, v)| (k, v)))
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn child publisher");
    let out = child.stdout.take().expect("child stdout");
    let ready = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.trim() == "ready");
    assert!(ready, "child publisher {id} never came up");
    child
}

/// SIGKILL and reap `child`.
pub fn kill(mut child: Child) {
    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
}

/// The child's side (a no-op in a normal test run): publish forever on the
/// topic of [`TOPIC_ENV`] through `make()`'s transport.
pub fn run<T: TransportUnderTest>(make: impl FnOnce() -> T) {
    let Ok(topic) = std::env::var(TOPIC_ENV) else {
        return;
    };
    let id: u32 = std::env::var(ID_ENV)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let tut = make();
    let mut p = tut.publisher(&topic, LEN, wire::MsgType::Bytes);
    tut.settle();
    let mut s = Stamper::new(id);
    println!("ready");
    loop {
        publish(p.as_mut(), &mut s);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// One 8-byte `bytes` message.
pub fn publish(p: &mut dyn Publisher, s: &mut Stamper) {
    p.publish_with(LEN, &mut |buf| {
        s.bytes(buf, 0, &[7; 8]).expect("fits");
    })
    .expect("publish");
}
