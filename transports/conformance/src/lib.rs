//! One conformance suite for every priostack transport: the semantics of
//! `priostack_wire::port` (latest sample, order through [`InputPort`], type
//! checks, publisher restart, late joiner, size limits, zero copy) checked
//! the same way against the in-process `local` topic, iceoryx2 and zenoh.
//!
//! A transport's test file implements [`TransportUnderTest`] and expands
//! [`conformance_suite!`] once; every property becomes its own `#[test]`.
//! Topics are unique per process and call (pid + counter), so the tests can
//! run in parallel, within one process or one process each (nextest).
//! Waiting for delivery is a bounded retry loop ([`wait_until`]); nothing
//! asserts a duration.

pub mod bench;
pub mod child;

use priostack_wire::port::SampleData;
use priostack_wire::port::{InputPort, Publisher, SendError, Subscriber};
use priostack_wire::{self as wire, DecodeError, MsgType, Stamper};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

pub mod local;

/// How long a test waits for a message that should arrive.
pub const DELIVERY_TIMEOUT: Duration = Duration::from_secs(5);

/// Taxels of the tactile frames the suite sends (one end-effector patch).
pub const TAXELS: usize = 64;

/// A transport, as the suite sees it.
pub trait TransportUnderTest {
    /// For messages.
    fn name(&self) -> &'static str;
    /// A publisher on `topic` for messages of type `kind` (a typed
    /// transport, ROS 2, declares the topic's type; the others ignore it).
    fn publisher(&self, topic: &str, max_len: usize, kind: MsgType) -> Box<dyn Publisher>;
    /// A subscriber on `topic`, for an input of type `kind`.
    fn subscriber(
        &self,
        topic: &str,
        max_len: usize,
        depth: usize,
        kind: MsgType,
    ) -> Box<dyn Subscriber>;
    /// Whether the subscriber's message carries the publisher's own run id
    /// ([`wire::Header::publisher`]); ROS 2 derives it from the publisher's
    /// GID instead, so only a change of run is preserved.
    fn keeps_publisher_id(&self) -> bool {
        true
    }
    /// Let discovery happen after ports were created (default: nothing).
    fn settle(&self) {}
    /// Whether [`Subscriber::current`] is the transport's own memory (shared
    /// memory), not a copy.
    fn zero_copy(&self) -> bool {
        false
    }
    /// Whether a published message is queued at the subscriber before
    /// `publish` returns (in-process and shared-memory transports), so one
    /// poll sees all of them.
    fn synchronous(&self) -> bool {
        false
    }
    /// Whether a subscriber refuses (and counts) messages longer than its
    /// own `max_len` that a larger publisher sent.
    fn subscriber_checks_len(&self) -> bool {
        true
    }
    /// What a publisher in another process needs to reach this transport's
    /// subscribers (environment for the child factory of
    /// [`conformance_suite!`]); `None` for a transport that cannot cross
    /// processes.
    fn child_env(&self) -> Option<Vec<(String, String)>> {
        None
    }
    /// Wait until the transport has noticed that a killed child publisher is
    /// gone (zenoh: its link closed), so that nothing more can arrive.
    fn await_child_gone(&self) {}
}

/// A topic name no other test (in this or another process) uses.
pub fn unique_topic(tut: &dyn TransportUnderTest, what: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "priostack-conformance/{}/{}/{}/{}",
        tut.name(),
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed),
        what
    )
}

/// Retry `cond` (with short sleeps) until it holds or [`DELIVERY_TIMEOUT`]
/// passes; returns whether it held.
pub fn wait_until(mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    loop {
        if cond() {
            return true;
        }
        if start.elapsed() > DELIVERY_TIMEOUT {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The taxel values of frame `k` (distinct per frame, so a sample's data
/// tells which message it is).
pub fn taxels(k: u64) -> Vec<u16> {
    (0..TAXELS as u64)
        .map(|i| (10_000 + 37 * k + i) as u16)
        .collect()
}

/// Bytes of one tactile frame of the suite.
pub const TACTILE_LEN: usize = wire::tactile_len(TAXELS);

/// Publish tactile frame `k` with `stamper`, written in place.
pub fn send_tactile(p: &mut dyn Publisher, s: &mut Stamper, k: u64) {
    let raw = taxels(k);
    p.publish_with(TACTILE_LEN, &mut |buf| {
        let n = s
            .tactile(buf, 1_000 + k, &raw)
            .expect("tactile frame fits the loaned buffer");
        assert_eq!(n, TACTILE_LEN);
    })
    .unwrap_or_else(|e| panic!("publish frame {k}: {e}"));
}

/// Which frame the port's current sample is (`None` before the first).
fn current_frame(port: &InputPort) -> Option<(u64, u64)> {
    let s = port.sample()?;
    let SampleData::Tactile(raw) = s.data else {
        panic!("{}: tactile port delivered {:?}", port.topic(), s.data);
    };
    let k = u64::from(raw[0]).checked_sub(10_000)? / 37;
    assert_eq!(raw, &taxels(k)[..], "{}: corrupted frame", port.topic());
    Some((s.sequence, k))
}

fn tactile_port(sub: Box<dyn Subscriber>) -> InputPort {
    InputPort::new(sub, MsgType::Tactile, 0)
}

/// Poll until frame `k` is current; returns every (sequence, frame) newly
/// observed on the way.
fn poll_until_frame(port: &mut InputPort, k: u64) -> Vec<(u64, u64)> {
    let mut seen: Vec<(u64, u64)> = Vec::new();
    let ok = wait_until(|| {
        port.poll();
        if let Some(f) = current_frame(port)
            && seen.last() != Some(&f)
        {
            seen.push(f);
        }
        seen.last().map(|f| f.1) == Some(k)
    });
    assert!(
        ok,
        "{}: frame {k} never arrived (seen {seen:?}; {:?}; last refusal: {:?})",
        port.topic(),
        port.stats(),
        port.last_refusal()
    );
    seen
}

fn assert_increasing(topic: &str, seen: &[(u64, u64)]) {
    for w in seen.windows(2) {
        assert!(
            w[1].0 > w[0].0 && w[1].1 > w[0].1,
            "{topic}: not strictly increasing: {seen:?}"
        );
    }
}

/// Publish k messages, poll: the newest is current; every received message
/// is either surfaced or counted as overwritten; a synchronous transport
/// surfaces the newest on the first poll and counts the k-1 others.
pub fn latest_sample(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "latest");
    let sub = tut.subscriber(&topic, TACTILE_LEN, 8, MsgType::Tactile);
    let mut p = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut port = tactile_port(sub);
    let mut s = Stamper::new(7);
    const K: u64 = 5;
    for k in 1..=K {
        send_tactile(p.as_mut(), &mut s, k);
    }
    let seen = poll_until_frame(&mut port, K);
    assert_increasing(&topic, &seen);
    assert_eq!(seen.last(), Some(&(K, K)));
    let st = port.stats().transport;
    assert_eq!(st.refused, 0);
    assert_eq!(st.received, K, "{topic}: {st:?}");
    assert_eq!(
        st.received,
        seen.len() as u64 + st.overwritten,
        "{topic}: received = surfaced + overwritten ({st:?}, seen {seen:?})"
    );
    if tut.synchronous() {
        assert_eq!(seen, [(K, K)], "{topic}: one poll takes the newest");
        assert_eq!(st.overwritten, K - 1);
    }
    // Nothing new: the same sample stays current.
    port.poll();
    assert_eq!(current_frame(&port), Some((K, K)));
}

/// Sequence numbers and stamps of the wire header come through the port
/// unchanged, message after message.
pub fn sequence_preserved(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "sequence");
    let sub = tut.subscriber(&topic, TACTILE_LEN, 4, MsgType::Tactile);
    let mut p = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut port = tactile_port(sub);
    let mut s = Stamper::new(11);
    for k in 1..=4 {
        send_tactile(p.as_mut(), &mut s, k);
        poll_until_frame(&mut port, k);
        let x = port.sample().expect("sample after arrival");
        assert_eq!(x.sequence, k, "{topic}");
        // `send_tactile` stamps 1000 + k ns; the port's epoch is 0.
        assert!(
            (x.stamp - (1_000 + k) as f64 * 1e-9).abs() < 1e-15,
            "{topic}"
        );
        let h = wire::header(port.peek().expect("bytes")).expect("header");
        assert_eq!(h.sequence, k, "{topic}");
        if tut.keeps_publisher_id() {
            assert_eq!(h.publisher, 11, "{topic}");
        }
    }
    assert_eq!(port.stats().undecodable, 0);
}

/// A tactile message on a ToF port is refused: `WrongType`, no sample.
pub fn type_mismatch_refused(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "mismatch");
    let sub = tut.subscriber(&topic, TACTILE_LEN, 4, MsgType::Tof);
    let mut p = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut port = InputPort::new(sub, MsgType::Tof, 0);
    let mut s = Stamper::new(3);
    send_tactile(p.as_mut(), &mut s, 1);
    assert!(
        wait_until(|| {
            port.poll();
            port.stats().undecodable > 0
        }),
        "{topic}: message never arrived"
    );
    assert!(port.sample().is_none());
    assert!(port.peek().is_none());
    assert_eq!(
        port.last_error(),
        Some(&DecodeError::WrongType {
            expected: MsgType::Tof,
            found: MsgType::Tactile
        })
    );
    assert_eq!(port.stats().undecodable, 1);
}

/// A publisher that goes away and comes back (new id, sequences from 1) is
/// picked up by the same subscriber, with sequences still increasing.
pub fn publisher_restart(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "restart");
    let sub = tut.subscriber(&topic, TACTILE_LEN, 4, MsgType::Tactile);
    let mut port = tactile_port(sub);
    let mut a = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut sa = Stamper::new(100);
    for k in 1..=3 {
        send_tactile(a.as_mut(), &mut sa, k);
    }
    poll_until_frame(&mut port, 3);
    let before = port.sample().expect("sample").sequence;
    let run_a = wire::header(port.peek().expect("bytes"))
        .expect("header")
        .publisher;
    drop(a);
    let mut b = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut sb = Stamper::new(200);
    // Frames of the new run: 10, 11 (sequences 1, 2 in their header).
    send_tactile(b.as_mut(), &mut sb, 10);
    poll_until_frame(&mut port, 10);
    let after = port.sample().expect("sample").sequence;
    assert!(after > before, "{topic}: {after} after {before}");
    let h = wire::header(port.peek().expect("bytes")).expect("header");
    assert_eq!(h.sequence, 1, "{topic}");
    if tut.keeps_publisher_id() {
        assert_eq!(h.publisher, 200, "{topic}");
    } else {
        assert_ne!(h.publisher, run_a, "{topic}: the new run has a new id");
    }
    send_tactile(b.as_mut(), &mut sb, 11);
    poll_until_frame(&mut port, 11);
    assert_eq!(port.sample().expect("sample").sequence, after + 1);
    assert_eq!(port.stats().undecodable, 0);
}

/// A subscriber created after k messages gets the newest of them or only
/// later ones, never an older one; then it receives new ones.
pub fn late_joiner(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "late");
    let mut p = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    let mut s = Stamper::new(5);
    const K: u64 = 4;
    for k in 1..=K {
        send_tactile(p.as_mut(), &mut s, k);
    }
    let sub = tut.subscriber(&topic, TACTILE_LEN, 4, MsgType::Tactile);
    tut.settle();
    let mut port = tactile_port(sub);
    // Whatever arrived without new publishing must be frame K.
    for _ in 0..20 {
        port.poll();
        if let Some((_, k)) = current_frame(&port) {
            assert_eq!(k, K, "{topic}: late joiner got an older frame");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let early = current_frame(&port);
    send_tactile(p.as_mut(), &mut s, K + 1);
    send_tactile(p.as_mut(), &mut s, K + 2);
    let mut seen: Vec<_> = early.into_iter().collect();
    for f in poll_until_frame(&mut port, K + 2) {
        if seen.last() != Some(&f) {
            seen.push(f);
        }
    }
    assert!(seen.iter().all(|f| f.1 >= K), "{topic}: {seen:?}");
    assert_increasing(&topic, &seen);
    assert_eq!(seen.last().map(|f| f.1), Some(K + 2));
}

/// The publisher refuses a message longer than it was opened for (without
/// calling `fill`), accepts one of exactly that length; a subscriber opened
/// for less refuses and counts a longer message and keeps working.
pub fn oversized_refused(tut: &dyn TransportUnderTest) {
    let topic = unique_topic(tut, "oversized");
    const SUB_MAX: usize = wire::bytes_len(64);
    const PUB_MAX: usize = wire::bytes_len(128);
    let sub = tut.subscriber(&topic, SUB_MAX, 4, MsgType::Bytes);
    let mut p = tut.publisher(&topic, PUB_MAX, MsgType::Bytes);
    tut.settle();
    let mut port = InputPort::new(sub, MsgType::Bytes, 0);
    let mut called = false;
    let r = p.publish_with(PUB_MAX + 1, &mut |_| called = true);
    assert!(!called, "{topic}: fill called for a refused message");
    match r {
        Err(SendError::TooLarge { len, max, .. }) => {
            assert_eq!((len, max), (PUB_MAX + 1, PUB_MAX));
        }
        other => panic!("{topic}: expected TooLarge, got {other:?}"),
    }
    let mut s = Stamper::new(9);
    let mut send = |p: &mut dyn Publisher, n: usize| {
        let data: Vec<u8> = (0..n as u8).collect();
        p.publish_with(wire::bytes_len(n), &mut |buf| {
            s.bytes(buf, 1, &data).expect("fits");
        })
    };
    if tut.subscriber_checks_len() {
        send(p.as_mut(), 128).expect("exactly the publisher's maximum");
        assert!(
            wait_until(|| {
                port.poll();
                port.stats().transport.refused > 0
            }),
            "{topic}: oversized message neither refused nor delivered"
        );
        assert!(port.sample().is_none());
        assert_eq!(port.stats().transport.refused, 1);
    }
    send(p.as_mut(), 64).expect("fits");
    assert!(
        wait_until(|| {
            port.poll();
            port.sample().is_some()
        }),
        "{topic}: message after the refused one never arrived"
    );
    let Some(SampleData::Bytes(b)) = port.sample().map(|x| x.data) else {
        panic!("{topic}: no bytes sample");
    };
    assert_eq!(b, &(0..64u8).collect::<Vec<_>>()[..]);
}

/// For zero-copy transports: the slice a plugin reads lies inside the
/// subscriber's current message (offset 40, no copy by the port) and that
/// message lies in a shared mapping of this process (`/proc/self/maps`
/// flag `s`), not in a private (heap) one.
pub fn zero_copy(tut: &dyn TransportUnderTest) {
    if !tut.zero_copy() {
        return;
    }
    let topic = unique_topic(tut, "zerocopy");
    let sub = tut.subscriber(&topic, TACTILE_LEN, 2, MsgType::Tactile);
    let mut p = tut.publisher(&topic, TACTILE_LEN, MsgType::Tactile);
    tut.settle();
    let mut port = tactile_port(sub);
    let mut s = Stamper::new(1);
    send_tactile(p.as_mut(), &mut s, 1);
    poll_until_frame(&mut port, 1);
    let SampleData::Tactile(raw) = port.sample().expect("sample").data else {
        unreachable!("checked by poll_until_frame")
    };
    let whole = port.peek().expect("bytes");
    let start = whole.as_ptr() as usize;
    assert_eq!(raw.as_ptr() as usize, start + 40, "{topic}: port copied");
    let m = mapping_of(start).unwrap_or_else(|| panic!("{topic}: {start:#x} in no mapping"));
    assert!(
        m.shared && start + whole.len() <= m.end,
        "{topic}: message at {start:#x} is in {m:?}, not in a shared mapping"
    );
}

/// Polls without a new message after which the property calls an input
/// stale (a 50 ms `max_age_ms` at 1 kHz).
pub const STALE_POLLS: u64 = 50;

/// The input as a cycle sees it: fresh while a new message arrived within
/// the last [`STALE_POLLS`] polls (counted, not timed: nothing here depends
/// on how punctual the machine is).
struct Staleness {
    last_seq: Option<u64>,
    age: u64,
}

impl Staleness {
    fn poll(&mut self, port: &mut InputPort) -> bool {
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
        self.last_seq.is_none() || self.age > STALE_POLLS
    }

    fn wait_fresh(&mut self, port: &mut InputPort, what: &str) {
        let before = self.last_seq;
        assert!(
            wait_until(|| {
                self.poll(port);
                self.last_seq > before
            }),
            "{}: {what}: no new message",
            port.topic()
        );
        assert!(!self.stale());
    }
}

/// A publisher process killed with SIGKILL: its input goes stale after
/// [`STALE_POLLS`] polls without a message; a new publisher process (new run
/// id) is received by the same subscriber, not re-created, and its sequence
/// continues (not taken for a replay).
pub fn killed_publisher(tut: &dyn TransportUnderTest) {
    let Some(env) = tut.child_env() else {
        // One process is all an in-process topic has: nothing to kill.
        assert_eq!(tut.name(), "local", "only the local topic stays in-process");
        return;
    };
    let topic = unique_topic(tut, "killed");
    let sub = tut.subscriber(&topic, child::LEN, 4, MsgType::Bytes);
    let mut port = InputPort::new(sub, MsgType::Bytes, 0);
    let mut st = Staleness {
        last_seq: None,
        age: 0,
    };
    assert!(st.poll(&mut port), "stale before the first message");
    let first = child::spawn(&topic, 21, &env);
    st.wait_fresh(&mut port, "first publisher");
    st.wait_fresh(&mut port, "first publisher");
    let before_kill = st.last_seq.expect("sample");
    child::kill(first);
    tut.await_child_gone();
    // Drain what arrived before the death; after that nothing can.
    st.poll(&mut port);
    let last = st.last_seq;
    let mut stale_after = None;
    for i in 1..=2 * STALE_POLLS {
        if st.poll(&mut port) && stale_after.is_none() {
            stale_after = Some(i);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    assert_eq!(
        st.last_seq, last,
        "{topic}: a message after the publisher died"
    );
    assert!(
        stale_after.is_some_and(|n| n <= STALE_POLLS + 1),
        "{topic}: stale after {stale_after:?} polls"
    );
    let second = child::spawn(&topic, 22, &env);
    st.wait_fresh(&mut port, "restarted publisher");
    assert!(
        st.last_seq.expect("sample") > before_kill,
        "{topic}: the sequence continues across the restart"
    );
    let h = wire::header(port.peek().expect("bytes")).expect("header");
    if tut.keeps_publisher_id() {
        assert_eq!(h.publisher, 22, "{topic}: the new run is the one received");
    }
    assert_eq!(port.stats().duplicates, 0);
    assert_eq!(port.stats().errors, 0);
    child::kill(second);
}

/// One line of `/proc/self/maps`.
#[derive(Debug)]
pub struct Mapping {
    /// First address.
    pub start: usize,
    /// One past the last address.
    pub end: usize,
    /// Mapped shared (`s`), as shared memory is, not private (`p`).
    pub shared: bool,
    /// Backing file, if any (`/dev/shm/...` for POSIX shared memory).
    pub path: String,
}

/// The mapping of this process containing `addr` (Linux).
pub fn mapping_of(addr: usize) -> Option<Mapping> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines().find_map(|line| {
        let mut it = line.split_whitespace();
        let (a, b) = it.next()?.split_once('-')?;
        let (start, end) = (
            usize::from_str_radix(a, 16).ok()?,
            usize::from_str_radix(b, 16).ok()?,
        );
        let perms = it.next()?;
        let path = it.nth(3).unwrap_or("").to_owned();
        (start <= addr && addr < end).then(|| Mapping {
            start,
            end,
            shared: perms.ends_with('s'),
            path,
        })
    })
}

/// Expands to one `#[test]` per property of the suite, each building its
/// transport with `$factory` (an expression yielding a
/// [`TransportUnderTest`]), and the child-publisher entry point, whose
/// transport is `$child` (default: `$factory`).
#[macro_export]
macro_rules! conformance_suite {
    ($factory:expr, child: $child:expr) => {
        /// The suite's properties, one `#[test]` each.
        mod conformance {
            $crate::conformance_suite!(@properties $factory;
                latest_sample, sequence_preserved, type_mismatch_refused, publisher_restart,
                late_joiner, oversized_refused, zero_copy, killed_publisher);
        }
        /// Runs only as the child of `conformance::killed_publisher`.
        #[test]
        #[ignore = "child process of conformance::killed_publisher"]
        fn conformance_child_publisher() {
            $crate::child::run(|| $child);
        }
    };
    ($factory:expr) => {
        $crate::conformance_suite!($factory, child: $factory);
    };
    (@properties $factory:expr; $($property:ident),*) => {
        #[allow(unused_imports)]
        use super::*;
        $(
            #[test]
            fn $property() {
                $crate::$property(&$factory);
            }
        )*
    };
}
