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
//!   publisher allocation and subscriber depth as priostack's ports.
//!
//! Publisher and subscriber share one process and thread: delivery is a
//! shared-memory enqueue, so one iteration is the whole path without
//! scheduler noise. After the group, the bench prints the ratio of the
//! criterion medians (read from criterion's `estimates.json`).
//!
//! `cargo bench -p priostack-iceoryx2 --bench input_path`

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::Criterion;
use iceoryx2::prelude::*;
use priostack_engine::cycle::SampleData;
use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, AlignedBuf, MsgType, Stamper};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber, SERVICE};

const TAXELS: usize = 1196;
const DEPTH: usize = 4;
const GROUP: &str = "iceoryx2_input_path";
/// Byte offset of `Header::sequence`.
const SEQUENCE_AT: usize = 16;

fn criterion_dir() -> PathBuf {
    // Where criterion writes (its own rule, with `cargo metadata` replaced by
    // the bench executable's location, target/<profile>/deps/<exe>).
    if let Some(d) = std::env::var_os("CRITERION_HOME") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(d).join("criterion");
    }
    let exe = std::env::current_exe().expect("bench executable");
    exe.ancestors()
        .nth(3)
        .map_or_else(|| PathBuf::from("target"), PathBuf::from)
        .join("criterion")
}

fn median_ns(dir: &std::path::Path, function: &str) -> Option<f64> {
    let p = dir.join(GROUP).join(function).join("new/estimates.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
    v["median"]["point_estimate"].as_f64()
}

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

fn benches(c: &mut Criterion) {
    let pid = std::process::id();
    let len = wire::tactile_len(TAXELS);
    let raw: Vec<u16> = (0..TAXELS).map(|i| 10_000 + i as u16).collect();
    let node = Iox2Node::new(&format!("priostack-bench-{pid}")).expect("node");

    let mut g = c.benchmark_group(GROUP);
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(50);

    {
        let topic = format!("priostack-bench/{pid}/publish");
        let sub = Iox2Subscriber::open(&node, &topic, len, DEPTH).expect("subscriber");
        let mut p = Iox2Publisher::open(&node, &topic, len).expect("publisher");
        let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
        let mut msg = encoded(&raw, 1);
        let mut seq = 1u64;
        g.bench_function("priostack_publish", |b| {
            b.iter(|| {
                seq += 1;
                msg.spare()[SEQUENCE_AT..SEQUENCE_AT + 8].copy_from_slice(&seq.to_le_bytes());
                p.publish(msg.as_bytes()).expect("publish");
                black_box(read_taxels(&mut port))
            })
        });
    }

    {
        let topic = format!("priostack-bench/{pid}/publish_with");
        let sub = Iox2Subscriber::open(&node, &topic, len, DEPTH).expect("subscriber");
        let mut p = Iox2Publisher::open(&node, &topic, len).expect("publisher");
        let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
        let mut s = Stamper::new(7);
        g.bench_function("priostack_publish_with", |b| {
            b.iter(|| {
                p.publish_with(len, &mut |buf| {
                    s.tactile(buf, 1, &raw).expect("fits");
                })
                .expect("publish");
                black_box(read_taxels(&mut port))
            })
        });
    }

    {
        let name = ServiceName::new(&format!("priostack-bench/{pid}/raw")).expect("name");
        let service = node
            .node()
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .payload_alignment(Alignment::new(SERVICE.payload_alignment).expect("power of two"))
            .history_size(SERVICE.history_size)
            .subscriber_max_buffer_size(SERVICE.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(SERVICE.subscriber_max_borrowed_samples)
            .max_publishers(SERVICE.max_publishers)
            .max_subscribers(SERVICE.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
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
        let msg = encoded(&raw, 1);
        g.bench_function("raw_iceoryx2", |b| {
            b.iter(|| {
                let sample = publisher.loan_slice_uninit(len).expect("loan");
                sample
                    .write_from_slice(msg.as_bytes())
                    .send()
                    .expect("send");
                loop {
                    if let Some(r) = subscriber.receive().expect("receive") {
                        break black_box(u64::from(r.payload()[len - 2]));
                    }
                }
            })
        });
    }
    g.finish();
}

fn main() {
    let dir = criterion_dir();
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c);
    c.final_summary();
    let base = median_ns(&dir, "raw_iceoryx2");
    for f in ["priostack_publish", "priostack_publish_with"] {
        match (median_ns(&dir, f), base) {
            (Some(ours), Some(raw)) => println!(
                "ratio {GROUP}: {f} {:.3} µs / raw_iceoryx2 {:.3} µs = {:.2}× (target ≤ 1.2×)",
                ours / 1e3,
                raw / 1e3,
                ours / raw
            ),
            _ => println!(
                "ratio {GROUP}: {f}: no criterion estimates under {}",
                dir.display()
            ),
        }
    }
}
