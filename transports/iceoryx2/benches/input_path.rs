//! The iceoryx2 input path beside raw iceoryx2, same payload, same run: a
//! tactile frame of 1196 taxels (the shipped Panda skin) as the engine
//! encodes it (2432 bytes), from publish to the taxels read on the
//! subscriber side.
//!
//! - `priostack_publish`: [`Publisher::publish`] of the encoded frame, then
//!   [`InputPort::poll`] + [`InputPort::sample`], as the control cycle does
//!   (only the 8-byte sequence is bumped between messages, else the port
//!   discards the frame as a duplicate);
//! - `priostack_publish_with`: the same, the frame encoded by [`Stamper`]
//!   straight into the loaned sample (what a driver does);
//! - `raw_iceoryx2`: what a careful user writes with the bare crate: loan an
//!   uninitialised slice, copy the already-encoded bytes in, send; receive on
//!   a subscriber and read the last byte. Same service settings, same
//!   publisher allocation and subscriber depth as priostack's ports;
//! - `raw_iceoryx2_latest`: the same, receiving as the port must (drain the
//!   queue, keep the newest sample): one more, empty, `receive` per message.
//!
//! Publisher and subscriber share one process and thread: delivery is a
//! shared-memory enqueue, so one iteration is the whole path without
//! scheduler noise. After the group, the bench runs the four variants again
//! in interleaved blocks (load from other jobs then hits all alike) and
//! prints the ratios of the criterion medians (criterion's
//! `estimates.json`) and of the interleaved medians, which it writes to
//! `<criterion>/iceoryx2_input_path/interleaved.json`.
//!
//! `cargo bench -p priostack-iceoryx2 --bench input_path`

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::Criterion;
use iceoryx2::prelude::*;
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use priostack_transport_conformance::bench;
use priostack_wire::port::SampleData;
use priostack_wire::port::{InputPort, Publisher};
use priostack_wire::{self as wire, AlignedBuf, MsgType, Stamper};

const TAXELS: usize = 1196;
const DEPTH: usize = 4;
const GROUP: &str = "iceoryx2_input_path";
/// priostack's two publish calls, then the two raw baselines.
const FUNCTIONS: [&str; 4] = [
    "priostack_publish",
    "priostack_publish_with",
    "raw_iceoryx2",
    "raw_iceoryx2_latest",
];
/// Byte offset of `Header::sequence`.
const SEQUENCE_AT: usize = 16;

fn encoded(raw: &[u16], sequence: u64) -> AlignedBuf {
    let mut msg = AlignedBuf::with_capacity(wire::tactile_len(raw.len()));
    let mut s = Stamper::new(7);
    let mut n = 0;
    for _ in 0..sequence {
        n = s.tactile(msg.spare(), 1, raw).expect("fits");
    }
    msg.set_len(n);
    msg
}

fn read_taxels(port: &mut InputPort) -> u64 {
    loop {
        port.poll();
        if let Some(x) = port.sample()
            && let SampleData::Tactile(r) = x.data
        {
            return u64::from(r[TAXELS - 1]) + x.sequence;
        }
    }
}

fn benches(c: &mut Criterion, dir: &Path) {
    let pid = std::process::id();
    let len = wire::tactile_len(TAXELS);
    let raw: Vec<u16> = (0..TAXELS).map(|i| 10_000 + i as u16).collect();
    let node = Iox2Node::new(&format!("priostack-bench-{pid}")).expect("node");

    let topic = format!("priostack-bench/{pid}/publish");
    let sub = Iox2Subscriber::open(&node, &topic, len, DEPTH).expect("subscriber");
    let mut p1 = Iox2Publisher::open(&node, &topic, len).expect("publisher");
    let mut port1 = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut msg1 = encoded(&raw, 1);
    let mut seq = 1u64;
    let mut publish = || {
        seq += 1;
        msg1.spare()[SEQUENCE_AT..SEQUENCE_AT + 8].copy_from_slice(&seq.to_le_bytes());
        p1.publish(msg1.as_bytes()).expect("publish");
        black_box(read_taxels(&mut port1));
    };

    let topic = format!("priostack-bench/{pid}/publish_with");
    let sub = Iox2Subscriber::open(&node, &topic, len, DEPTH).expect("subscriber");
    let mut p2 = Iox2Publisher::open(&node, &topic, len).expect("publisher");
    let mut port2 = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut stamper = Stamper::new(7);
    let mut publish_with = || {
        p2.publish_with(len, &mut |buf| {
            stamper.tactile(buf, 1, &raw).expect("fits");
        })
        .expect("publish");
        black_box(read_taxels(&mut port2));
    };

    let raw_service = |what: &str| {
        // The ports' own service settings, so that raw and ours meet the
        // same shared-memory layout.
        let service = node
            .service(&format!("priostack-bench/{pid}/{what}"))
            .expect("service");
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(len)
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .expect("publisher");
        let subscriber = service
            .subscriber_builder()
            .buffer_size(DEPTH)
            .create()
            .expect("subscriber");
        (service, publisher, subscriber)
    };
    let msg = encoded(&raw, 1);
    let (_s3, pub3, sub3) = raw_service("raw");
    let mut raw_once = || {
        let sample = pub3.loan_slice_uninit(len).expect("loan");
        sample
            .write_from_slice(msg.as_bytes())
            .send()
            .expect("send");
        loop {
            if let Some(r) = sub3.receive().expect("receive") {
                black_box(r.payload()[len - 2]);
                break;
            }
        }
    };
    // The same, but receiving like the port must: drain the queue and keep
    // the newest sample (one more, empty, `receive` per message).
    let (_s4, pub4, sub4) = raw_service("raw_latest");
    let mut latest = None;
    let mut raw_latest = || {
        let sample = pub4.loan_slice_uninit(len).expect("loan");
        sample
            .write_from_slice(msg.as_bytes())
            .send()
            .expect("send");
        loop {
            let mut new = false;
            while let Some(r) = sub4.receive().expect("receive") {
                latest = Some(r);
                new = true;
            }
            if new {
                let r = latest.as_ref().expect("received");
                black_box(r.payload()[len - 2]);
                break;
            }
        }
    };

    let mut g = c.benchmark_group(GROUP);
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(50);
    g.bench_function(FUNCTIONS[0], |b| b.iter(&mut publish));
    g.bench_function(FUNCTIONS[1], |b| b.iter(&mut publish_with));
    g.bench_function(FUNCTIONS[2], |b| b.iter(&mut raw_once));
    g.bench_function(FUNCTIONS[3], |b| b.iter(&mut raw_latest));
    g.finish();

    if bench::timing_requested() {
        let med = bench::interleaved(
            &mut [
                &mut publish,
                &mut publish_with,
                &mut raw_once,
                &mut raw_latest,
            ],
            201,
            2000,
        );
        let pairs = [(0, 2), (0, 3), (1, 2), (1, 3)];
        bench::report(dir, GROUP, &FUNCTIONS, &med, &pairs, 1.2);
    }
}

fn main() {
    let dir = bench::criterion_dir();
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c, &dir);
    c.final_summary();
}
