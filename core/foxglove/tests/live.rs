//! The live view costs the control thread nothing: the Proxy-Tact loop on
//! the built-in plant runs once without a view and once with the view's hook,
//! its WebSocket server, a client subscribed (`examples/foxglove/ws_client.py`,
//! the `websockets` package from PyPI) and a second client that subscribes
//! and then stops reading, and every cycle's allocations on the control
//! thread are counted. The cycle times of both halves are printed
//! (`docs/PERFORMANCE.md`, "Foxglove view"), not asserted.
#![cfg(all(target_os = "linux", target_env = "gnu"))]

use priostack_alloc_count::{counted, interposed};
use priostack_engine::config::Stack;
use priostack_engine::control::{ControlLoop, LoopConfig, OnState};
use priostack_engine::cycle::Runtime;
use priostack_foxglove::{Statics, View, ViewThread};
use priostack_sim::{Scene, SimConfig, SimPlant};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn runtime() -> Runtime {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    let mut stack = Stack::load(&repo("configs/stacks/proxy_tact.toml")).unwrap();
    stack
        .plugin_path
        .insert(0, deps.parent().unwrap().to_path_buf());
    stack.plugin_path.insert(0, deps);
    Runtime::new(stack).unwrap()
}

fn sim_loop(rt: Runtime) -> (ControlLoop, SimPlant) {
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let plant = SimPlant::new(&rt, scene, 1, SimConfig::default()).unwrap();
    let subs = plant.subscribers(&rt);
    let cmd = plant.command_publisher();
    let lp = ControlLoop::new(
        rt,
        subs,
        cmd,
        Box::new(OnState::new(Duration::from_secs(5))),
    )
    .unwrap()
    .with_config(LoopConfig {
        until_done: false,
        ..LoopConfig::default()
    });
    (lp, plant)
}

/// Cycles of `lp` until the plant reaches `until` s: per-cycle time (ns)
/// and the control thread's allocations.
fn measure(lp: &mut ControlLoop, plant: &SimPlant, until: f64) -> (Vec<u64>, usize) {
    let mut times = Vec::with_capacity(200_000);
    let mut allocs = 0;
    while plant.with_sim(|s| s.time()) < until {
        let tick = lp.wait().unwrap();
        let started = Instant::now();
        let (end, n) = counted(|| lp.cycle(tick));
        times.push(started.elapsed().as_nanos() as u64);
        assert_eq!(end.unwrap(), None, "runs on");
        allocs += n;
    }
    (times, allocs)
}

fn quantile(v: &mut [u64], q: f64) -> f64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
}

fn python() -> PathBuf {
    let o = Command::new("bash")
        .arg(repo("scripts/python-env.sh"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
}

#[test]
fn a_live_view_with_a_client_costs_the_control_thread_no_allocation() {
    assert!(interposed(), "the counting allocator is in use");
    let python = python();

    // Without a view.
    let (mut lp, plant) = sim_loop(runtime());
    measure(&mut lp, &plant, 1.0);
    let (mut off, off_allocs) = measure(&mut lp, &plant, 11.0);
    drop((lp, plant));

    // With the view at 100 Hz, its server and a client.
    let (mut lp, plant) = sim_loop(runtime());
    let mut view = View::new(Statics::of_runtime(lp.runtime()));
    let server = view.serve("127.0.0.1", 0).unwrap();
    let (url, subscriptions) = (server.url(), server.subscriptions());
    let (tx, rx) = priostack_engine::monitor::channel(lp.runtime(), 100.0, 4);
    let sent = tx.counters();
    lp.add_hook(Box::new(tx));
    let thread = ViewThread::of_monitor(view, rx).unwrap();
    let topics = [
        "/tf",
        "/priostack/tof/tof",
        "/priostack/obstacles",
        "/priostack/task/avoid",
    ];
    let mut client = Command::new(&python);
    client
        .arg(repo("examples/foxglove/ws_client.py"))
        .arg(&url)
        .args(["--messages", "50", "--timeout", "120"])
        .stdout(Stdio::piped());
    for t in topics {
        client.args(["--topic", t]);
    }
    let client = client.spawn().unwrap();
    let mut stalled = Command::new(&python);
    stalled
        .arg(repo("examples/foxglove/ws_client.py"))
        .arg(&url)
        .args(["--stall", "5", "--timeout", "120"])
        .stdout(Stdio::piped());
    for t in topics {
        stalled.args(["--topic", t]);
    }
    let stalled = stalled.spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while subscriptions.load(Ordering::Relaxed) < 2 * topics.len() {
        assert!(Instant::now() < deadline, "the client did not subscribe");
        std::thread::sleep(Duration::from_millis(20));
    }
    measure(&mut lp, &plant, 1.0);
    let (mut on, on_allocs) = measure(&mut lp, &plant, 11.0);
    // Let the client have its messages, then stop.
    let out = client.wait_with_output().unwrap();
    drop(thread.finish());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(report["ok"], true, "{report}");
    for t in topics {
        assert!(
            report["topics"][t]["count"].as_u64() >= Some(50),
            "{t}: {report}"
        );
    }
    let out = stalled.wait_with_output().unwrap();
    let hung: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(hung["ok"] == true && hung["stalled"] == true, "{hung}");
    let frames = report["topics"]["/tf"]["child_frame_ids"]
        .as_array()
        .unwrap();
    for link in &lp.runtime().model().link_names()[1..] {
        assert!(frames.iter().any(|f| f == link), "{link} in {frames:?}");
    }

    assert_eq!(off_allocs, 0, "without the view");
    assert_eq!(on_allocs, 0, "with the view, its server and a client");
    let (n_off, n_on) = (off.len(), on.len());
    let (p50_off, p99_off) = (quantile(&mut off, 0.5), quantile(&mut off, 0.99));
    let (p50_on, p99_on) = (quantile(&mut on, 0.5), quantile(&mut on, 0.99));
    println!(
        "view off: {n_off} cycles, p50 {p50_off:.1} µs, p99 {p99_off:.1} µs, 0 allocations\n\
         view on (a client reading, one stalled): {n_on} cycles, p50 {p50_on:.1} µs, p99 {p99_on:.1} µs, 0 allocations; \
         {} snapshots sent to the view, {} dropped (the view was behind); p50 ratio on/off {:.3}",
        sent.sent(),
        sent.dropped(),
        p50_on / p50_off
    );
}
