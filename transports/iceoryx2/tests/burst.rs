//! A sensor bursts far more messages than the subscriber's queue holds: the
//! publisher never waits (safe overflow), the subscriber keeps the newest
//! `depth`, one poll takes them all and leaves the newest current, and every
//! lost message is accounted for (iceoryx2's overflow drops by the sequence
//! gap, the ones received but superseded by `overwritten`).

use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use priostack_wire::port::SampleData;
use priostack_wire::port::{InputPort, Publisher, Subscriber};
use priostack_wire::{self as wire, MsgType, Stamper};

const LEN: usize = wire::bytes_len(8);
const DEPTH: usize = 4;
const BURST: u64 = 100;

fn payload(k: u64) -> [u8; 8] {
    k.to_le_bytes()
}

#[test]
fn a_burst_larger_than_the_queue_keeps_the_newest_and_counts_the_rest() {
    let topic = format!("priostack-test/{}/burst", std::process::id());
    let node = Iox2Node::new(&format!("priostack-burst-{}", std::process::id())).expect("node");
    let sub = Iox2Subscriber::open(&node, &topic, LEN, DEPTH).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Bytes, 0);
    let mut publisher = Iox2Publisher::open(&node, &topic, LEN).expect("publisher");
    let mut stamper = Stamper::new(7);

    for k in 1..=BURST {
        // Safe overflow: a full subscriber queue never makes this wait or fail.
        publisher
            .publish_with(LEN, &mut |buf| {
                stamper.bytes(buf, k, &payload(k)).expect("fits");
            })
            .unwrap_or_else(|e| panic!("publish {k} of the burst: {e}"));
    }

    // iceoryx2 delivers before `send` returns: one poll takes the whole queue.
    port.poll();
    let s = port.sample().expect("a sample after the burst");
    assert_eq!(s.sequence, BURST, "the newest message is current");
    let SampleData::Bytes(b) = s.data else {
        panic!("bytes input delivered {:?}", s.data);
    };
    assert_eq!(b, &payload(BURST)[..]);

    let st = port.stats();
    // The queue held the newest DEPTH: those were received, all but the
    // newest superseded within the poll.
    assert_eq!(st.transport.received, DEPTH as u64, "{st:?}");
    assert_eq!(st.transport.overwritten, DEPTH as u64 - 1, "{st:?}");
    assert_eq!(st.transport.refused, 0, "{st:?}");
    assert_eq!((st.undecodable, st.errors, st.duplicates), (0, 0, 0));
    // The rest was dropped by iceoryx2's overflow: the sequence gap.
    let dropped_by_iceoryx2 = s.sequence - st.transport.received;
    assert_eq!(dropped_by_iceoryx2, BURST - DEPTH as u64);

    // Nothing left: a poll on an empty queue returns at once, the newest
    // stays current.
    port.poll();
    assert_eq!(port.sample().expect("still current").sequence, BURST);
    assert_eq!(port.stats().transport.received, DEPTH as u64);

    // A second burst after the queue drained behaves the same.
    for k in BURST + 1..=2 * BURST {
        publisher
            .publish_with(LEN, &mut |buf| {
                stamper.bytes(buf, k, &payload(k)).expect("fits");
            })
            .unwrap_or_else(|e| panic!("publish {k} of the second burst: {e}"));
    }
    port.poll();
    assert_eq!(port.sample().expect("newest").sequence, 2 * BURST);
    let st = port.stats();
    assert_eq!(st.transport.received, 2 * DEPTH as u64, "{st:?}");
    assert_eq!(st.transport.overwritten, 2 * (DEPTH as u64 - 1), "{st:?}");
}

#[test]
fn a_raw_subscriber_poll_on_an_empty_queue_reports_nothing_new() {
    let topic = format!("priostack-test/{}/burst-empty", std::process::id());
    let node = Iox2Node::new(&format!("priostack-burst-e-{}", std::process::id())).expect("node");
    let mut sub = Iox2Subscriber::open(&node, &topic, LEN, DEPTH).expect("subscriber");
    assert!(!sub.poll().expect("poll"), "nothing was published");
    assert!(sub.current().is_none());
}
