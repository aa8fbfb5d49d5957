//! A remote sensor's zenoh link is lost (its process SIGKILLed): the
//! subscriber's input goes stale under the InputPort's staleness check; a
//! new publisher process connects and the same subscriber receives again,
//! with no action on the subscribing side.
//!
//! Staleness is counted in simulated cycles (1 ms, max age 50 cycles), so
//! nothing depends on wall-clock time; the only waits are bounded waits for
//! delivery and for zenoh to notice the closed link.

use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, MsgType, Stamper};
use priostack_transport_conformance::wait_until;
use priostack_zenoh::{ZPublisher, ZSubscriber, ZenohConfig, open_session};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use zenoh::Wait;

const CHILD_ENV: &str = "PRIOSTACK_ZENOH_CHILD_ENDPOINT";
const KEY: &str = "priostack/panda/skin";
const LEN: usize = wire::bytes_len(8);
const MAX_AGE_CYCLES: u64 = 50;

/// Runs only as the child of `a_lost_sensor_link_goes_stale_and_a_new_publisher_is_received`.
#[test]
#[ignore = "child process of a_lost_sensor_link_goes_stale_and_a_new_publisher_is_received"]
fn child_sensor() {
    let Ok(endpoint) = std::env::var(CHILD_ENV) else {
        return;
    };
    let id: u32 = std::env::var("PRIOSTACK_ZENOH_CHILD_ID")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let session = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        connect: vec![endpoint],
        ..ZenohConfig::default()
    })
    .expect("session");
    let mut p = ZPublisher::open(&session, KEY, LEN).expect("publisher");
    let mut s = Stamper::new(id);
    println!("ready");
    loop {
        p.publish_with(LEN, &mut |buf| {
            s.bytes(buf, 0, &[7; 8]).expect("fits");
        })
        .expect("publish");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

fn spawn(endpoint: &str, id: u32) -> Child {
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "child_sensor", "--ignored", "--nocapture"])
        .env(CHILD_ENV, endpoint)
        .env("PRIOSTACK_ZENOH_CHILD_ID", id.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn child");
    let out = child.stdout.take().expect("stdout");
    let ready = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.trim() == "ready");
    assert!(ready, "child {id} never came up");
    child
}

/// The input as the cycle sees it: fresh while a new message arrived within
/// the last `MAX_AGE_CYCLES` cycles.
struct Staleness {
    last_seq: Option<u64>,
    age: u64,
}

impl Staleness {
    fn cycle(&mut self, port: &mut InputPort) -> bool {
        port.poll();
        let seq = port.sample().map(|s| s.sequence);
        if seq.is_some() && seq > self.last_seq {
            self.last_seq = seq;
            self.age = 0;
        } else {
            self.age += 1;
        }
        self.stale()
    }

    fn stale(&self) -> bool {
        self.last_seq.is_none() || self.age > MAX_AGE_CYCLES
    }

    fn wait_fresh(&mut self, port: &mut InputPort) {
        let before = self.last_seq;
        assert!(
            wait_until(|| {
                self.cycle(port);
                self.last_seq > before
            }),
            "no new message"
        );
        assert!(!self.stale());
    }
}

fn peers(session: &zenoh::Session) -> usize {
    session.info().peers_zid().wait().count()
}

#[test]
fn a_lost_sensor_link_goes_stale_and_a_new_publisher_is_received() {
    let port_no = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port_no}");
    let session = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        listen: vec![endpoint.clone()],
        ..ZenohConfig::default()
    })
    .expect("listening session");
    let sub = ZSubscriber::open(&session, KEY, LEN).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Bytes, 0);
    let mut st = Staleness {
        last_seq: None,
        age: 0,
    };
    assert!(st.cycle(&mut port), "stale before the first message");

    let mut child = spawn(&endpoint, 21);
    st.wait_fresh(&mut port);
    st.wait_fresh(&mut port);
    let before_kill = st.last_seq.expect("sample");

    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
    // zenoh notices the closed TCP link; after that nothing more can arrive.
    assert!(
        wait_until(|| peers(&session) == 0),
        "the killed peer's link is still open"
    );
    st.cycle(&mut port);
    let last = st.last_seq;
    let mut stale_after = None;
    for i in 1..=2 * MAX_AGE_CYCLES {
        if st.cycle(&mut port) && stale_after.is_none() {
            stale_after = Some(i);
        }
    }
    assert_eq!(st.last_seq, last, "nothing arrives after the link is lost");
    assert!(stale_after.is_some_and(|n| n <= MAX_AGE_CYCLES + 1));
    assert!(st.stale());

    // A new sensor process (new publisher id): the same subscriber receives
    // it without being re-created; the sequence continues.
    let mut child = spawn(&endpoint, 22);
    st.wait_fresh(&mut port);
    assert!(st.last_seq.expect("sample") > before_kill);
    let h = wire::header(port.peek().expect("bytes")).expect("header");
    assert_eq!(h.publisher, 22);
    assert_eq!(port.stats().duplicates, 0);
    assert_eq!(port.stats().errors, 0);
    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
}
