//! Median latency of a tactile frame (1196 taxels) from `publish` to
//! `InputPort::sample()` over priostack's zenoh transport, beside raw zenoh
//! (`put` to a callback that has the payload) of the same bytes.
//!
//! `cargo run --release -p priostack-zenoh --example latency`
//!
//! Two peer sessions of this process connected over TCP on the loopback;
//! the measuring thread publishes and then spins until the message is there.

use priostack_engine::cycle::SampleData;
use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, MsgType, Stamper};
use priostack_zenoh::{ZPublisher, ZSubscriber, ZenohConfig, open_session};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const TAXELS: usize = 1196;
const N: usize = 10_000;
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
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let at = vec![format!("tcp/127.0.0.1:{port}")];
    let subs = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        listen: at.clone(),
        ..ZenohConfig::default()
    })?;
    let pubs = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        connect: at,
        ..ZenohConfig::default()
    })?;

    // priostack: ZPublisher -> ZSubscriber -> InputPort::sample().
    let key = format!("priostack/latency/{}/port", std::process::id());
    let sub = ZSubscriber::open(&subs, &key, len)?;
    let mut p = ZPublisher::open(&pubs, &key, len)?;
    while !p.matched() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut s = Stamper::new(Stamper::fresh_id());
    let mut times = Vec::with_capacity(N);
    let mut check = 0u64;
    for i in 0..N + WARMUP {
        let t0 = Instant::now();
        p.publish_with(len, &mut |buf| {
            s.tactile(buf, wire::now_ns(), &raw).expect("fits");
        })?;
        let want = i as u64 + 1;
        loop {
            port.poll();
            if let Some(x) = port.sample()
                && x.sequence == want
                && let SampleData::Tactile(r) = x.data
            {
                check = check.wrapping_add(u64::from(r[TAXELS - 1]));
                break;
            }
            std::hint::spin_loop();
        }
        let dt = t0.elapsed().as_nanos() as u64;
        if i >= WARMUP {
            times.push(dt);
        }
    }
    stats("priostack zenoh publish -> InputPort", times);

    // Raw zenoh: put the same bytes, the callback counts arrivals.
    let key = format!("priostack/latency/{}/raw", std::process::id());
    let got = Arc::new(AtomicU64::new(0));
    let g = got.clone();
    let _sub = subs
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let b = sample.payload().to_bytes();
            std::hint::black_box(b[b.len() - 1]);
            g.fetch_add(1, Ordering::Release);
        })
        .wait()
        .map_err(|e| e.to_string())?;
    let publisher = pubs
        .declare_publisher(key)
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .priority(Priority::RealTime)
        .wait()
        .map_err(|e| e.to_string())?;
    while !publisher
        .matching_status()
        .wait()
        .map_err(|e| e.to_string())?
        .matching()
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut msg = wire::AlignedBuf::with_capacity(len);
    let n = Stamper::new(1).tactile(msg.spare(), 0, &raw)?;
    msg.set_len(n);
    let mut times = Vec::with_capacity(N);
    for i in 0..N + WARMUP {
        let t0 = Instant::now();
        publisher
            .put(msg.as_bytes())
            .wait()
            .map_err(|e| e.to_string())?;
        while got.load(Ordering::Acquire) < i as u64 + 1 {
            std::hint::spin_loop();
        }
        let dt = t0.elapsed().as_nanos() as u64;
        if i >= WARMUP {
            times.push(dt);
        }
    }
    stats("raw zenoh put -> subscriber callback", times);
    println!("(checksum {check})");
    Ok(())
}
