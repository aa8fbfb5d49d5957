//! The zenoh input path beside raw zenoh, same payload, same run: a tactile
//! frame of 1196 taxels (the shipped Panda skin) as the engine encodes it
//! (2432 bytes), from publish to the taxels read on the subscriber side.
//!
//! - `priostack_publish`: [`Publisher::publish`] of the encoded frame on a
//!   [`ZPublisher`], then [`InputPort::poll`] + [`InputPort::sample`] until
//!   the frame is there, as the control cycle does (only the 8-byte sequence
//!   is bumped between messages, else the port discards it as a duplicate);
//! - `raw_zenoh`: what a careful user writes with the bare crate: a
//!   publisher with the same QoS (congestion control Drop, express, priority
//!   RealTime) `put`s the same bytes; the subscriber callback reads the
//!   payload's last byte and counts the arrival, the sender spins on the
//!   count.
//!
//! Two peer sessions of this process, connected over TCP on the loopback.
//! After the group, the bench runs both again in interleaved blocks (load
//! from other jobs then hits both alike) and prints the ratio of the
//! criterion medians (criterion's `estimates.json`) and of the interleaved
//! medians, which it writes to `<criterion>/zenoh_input_path/interleaved.json`.
//!
//! `cargo bench -p priostack-zenoh --bench input_path`

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use criterion::Criterion;
use priostack_transport_conformance::bench;
use priostack_wire::port::SampleData;
use priostack_wire::port::{InputPort, Publisher};
use priostack_wire::{self as wire, AlignedBuf, MsgType, Stamper};
use priostack_zenoh::{ZPublisher, ZSubscriber, loopback_pair};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const TAXELS: usize = 1196;
const GROUP: &str = "zenoh_input_path";
const FUNCTIONS: [&str; 2] = ["priostack_publish", "raw_zenoh"];
/// Byte offset of `Header::sequence`.
const SEQUENCE_AT: usize = 16;

fn benches(c: &mut Criterion, dir: &Path) {
    let pid = std::process::id();
    let len = wire::tactile_len(TAXELS);
    let raw: Vec<u16> = (0..TAXELS).map(|i| 10_000 + i as u16).collect();
    let mut msg = AlignedBuf::with_capacity(len);
    let n = Stamper::new(7).tactile(msg.spare(), 1, &raw).expect("fits");
    msg.set_len(n);

    let (subs, pubs) = loopback_pair().expect("two sessions on loopback");

    let key = format!("priostack/bench/{pid}/port");
    let sub = ZSubscriber::open(&subs, &key, len).expect("subscriber");
    let mut p = ZPublisher::open(&pubs, &key, len).expect("publisher");
    while !p.matched() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut seq = 1u64;
    let mut ours_msg = msg.clone();
    let mut ours = || {
        seq += 1;
        ours_msg.spare()[SEQUENCE_AT..SEQUENCE_AT + 8].copy_from_slice(&seq.to_le_bytes());
        p.publish(ours_msg.as_bytes()).expect("publish");
        // Sequences map one to one (one publisher run, none lost while
        // waiting for each).
        loop {
            port.poll();
            if let Some(x) = port.sample()
                && x.sequence == seq
                && let SampleData::Tactile(r) = x.data
            {
                black_box(r[TAXELS - 1]);
                break;
            }
            std::hint::spin_loop();
        }
    };

    let key = format!("priostack/bench/{pid}/raw");
    let got = Arc::new(AtomicU64::new(0));
    let g2 = got.clone();
    let _sub = subs
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let b = sample.payload().to_bytes();
            black_box(b[b.len() - 2]);
            g2.fetch_add(1, Ordering::Release);
        })
        .wait()
        .expect("raw subscriber");
    let publisher = pubs
        .declare_publisher(key)
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .priority(Priority::RealTime)
        .wait()
        .expect("raw publisher");
    while !publisher
        .matching_status()
        .wait()
        .is_ok_and(|s| s.matching())
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut sent = 0u64;
    let mut raw_put = || {
        publisher.put(msg.as_bytes()).wait().expect("put");
        sent += 1;
        while got.load(Ordering::Acquire) < sent {
            std::hint::spin_loop();
        }
    };

    let mut g = c.benchmark_group(GROUP);
    g.measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(40);
    g.bench_function(FUNCTIONS[0], |b| b.iter(&mut ours));
    g.bench_function(FUNCTIONS[1], |b| b.iter(&mut raw_put));
    g.finish();

    if bench::timing_requested() {
        let med = bench::interleaved(&mut [&mut ours, &mut raw_put], 41, 200);
        bench::report(dir, GROUP, &FUNCTIONS, &med, &[(0, 1)], 1.1);
    }
}

fn main() {
    let dir = bench::criterion_dir();
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c, &dir);
    c.final_summary();
}
