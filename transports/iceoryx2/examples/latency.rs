//! Median latency of a tactile frame (1196 taxels) from `publish` to
//! `InputPort::sample()` over priostack's iceoryx2 transport, beside raw
//! iceoryx2 (loan, copy, send, receive, read the payload) of the same bytes.
//!
//! `cargo run --release -p priostack-iceoryx2 --example latency`
//!
//! Publisher and subscriber live in one process and thread: iceoryx2
//! delivery is a shared-memory enqueue, so the measured span is the whole
//! path (loan + write + send + receive + decode), without scheduler noise.

use iceoryx2::prelude::*;
use priostack_engine::cycle::SampleData;
use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, MsgType, Stamper};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use std::time::Instant;

const TAXELS: usize = 1196;
const N: usize = 20_000;
const WARMUP: usize = 1_000;

fn stats(name: &str, mut ns: Vec<u64>) {
    ns.sort_unstable();
    let q = |p: f64| ns[((ns.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    println!(
        "{name:<44} median {:7.2} µs   p90 {:7.2} µs   p99 {:7.2} µs   (n = {})",
        q(0.5),
        q(0.9),
        q(0.99),
        ns.len()
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let len = wire::tactile_len(TAXELS);
    let raw: Vec<u16> = (0..TAXELS).map(|i| 10_000 + i as u16).collect();
    let node = Iox2Node::new(&format!("priostack-latency-{}", std::process::id()))?;

    // priostack: Iox2Publisher -> Iox2Subscriber -> InputPort::sample().
    let topic = format!("priostack-latency/{}/port", std::process::id());
    let sub = Iox2Subscriber::open(&node, &topic, len, 4)?;
    let mut p = Iox2Publisher::open(&node, &topic, len)?;
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut s = Stamper::new(Stamper::fresh_id());
    let mut times = Vec::with_capacity(N);
    let mut check = 0u64;
    for i in 0..N + WARMUP {
        let t0 = Instant::now();
        p.publish_with(len, &mut |buf| {
            s.tactile(buf, wire::now_ns(), &raw).expect("fits");
        })?;
        let seq = loop {
            port.poll();
            if let Some(x) = port.sample()
                && let SampleData::Tactile(r) = x.data
            {
                check = check.wrapping_add(u64::from(r[TAXELS - 1]));
                break x.sequence;
            }
        };
        let dt = t0.elapsed().as_nanos() as u64;
        assert_eq!(seq, i as u64 + 1);
        if i >= WARMUP {
            times.push(dt);
        }
    }
    stats("priostack iceoryx2 publish -> InputPort", times);

    // Raw iceoryx2, same payload bytes and service settings.
    let name = ServiceName::new(&format!("priostack-latency/{}/raw", std::process::id()))?;
    let service = node
        .node()
        .service_builder(&name)
        .publish_subscribe::<[u8]>()
        .payload_alignment(Alignment::new(8).expect("power of two"))
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .open_or_create()?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()?;
    let subscriber = service.subscriber_builder().buffer_size(4).create()?;
    let mut msg = wire::AlignedBuf::with_capacity(len);
    let n = Stamper::new(1).tactile(msg.spare(), 0, &raw)?;
    msg.set_len(n);
    let mut times = Vec::with_capacity(N);
    for i in 0..N + WARMUP {
        let t0 = Instant::now();
        let sample = publisher.loan_slice_uninit(len)?;
        let sample = sample.write_from_slice(msg.as_bytes());
        sample.send()?;
        loop {
            if let Some(r) = subscriber.receive()? {
                check = check.wrapping_add(u64::from(r.payload()[len - 1]));
                break;
            }
        }
        let dt = t0.elapsed().as_nanos() as u64;
        if i >= WARMUP {
            times.push(dt);
        }
    }
    stats("raw iceoryx2 loan+copy+send -> receive", times);
    println!("(checksum {check})");
    Ok(())
}
