//! A sensor publisher process SIGKILLed while a Runtime consumes its input
//! through an [`InputPort`]: the input goes stale within `max_age_ms` and
//! the stack's `on_stale = "stop"` applies; a restarted publisher (new id)
//! is picked up by the same port after dead-node cleanup, its sequence
//! continues (not taken for a replay) and the input is fresh again.
//!
//! The Runtime runs on a simulated clock (1 ms cycles); a message is stamped
//! with the simulated time of the cycle that first sees it, so staleness
//! depends only on how many cycles pass without a new message.

use priostack_engine::config::Stack;
use priostack_engine::cycle::{Fault, InputSample, Runtime, Status};
use priostack_engine::io::{InputPort, Publisher};
use priostack_engine::wire::{self, MsgType, Stamper};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use priostack_transport_conformance::wait_until;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

const CHILD_ENV: &str = "PRIOSTACK_IOX2_RT_CHILD_TOPIC";
const LEN: usize = wire::bytes_len(8);
const READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let deps = exe.parent().expect("deps dir");
    let name = format!(
        "{}faulty{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    [
        deps.to_path_buf(),
        deps.parent().expect("profile").to_path_buf(),
    ]
    .into_iter()
    .find(|d| d.join(&name).is_file())
    .unwrap_or_else(|| panic!("plugin {name} not built next to {}", exe.display()))
}

fn runtime() -> Runtime {
    let dir = std::env::temp_dir().join(format!("priostack-iox2-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let text = format!(
        "plugin_path = [{:?}]\n[robot]\nurdf = {:?}\nbase = \"panda_link0\"\ntip = \"panda_tcp\"\nrate_hz = 1000.0\n\n[output]\ntransport = \"sim\"\ntopic = \"panda/command\"\n\n[inputs.skin]\ntransport = \"sim\"\ntopic = \"skin\"\nkind = \"bytes\"\nmax_age_ms = 50.0\non_stale = \"stop\"\n\n[[task]]\nname = \"ok\"\nplugin = \"faulty\"\nuses = [\"skin\"]\nparams = {{ fault = \"none\" }}\n",
        plugin_dir().display().to_string(),
        repo()
            .join("configs/robots/panda.urdf")
            .display()
            .to_string(),
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).expect("write stack");
    Runtime::new(Stack::load(&path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Runs only as the child of `a_killed_publisher_makes_the_input_stale_and_a_restart_recovers_it`.
#[test]
#[ignore = "child process of a_killed_publisher_makes_the_input_stale_and_a_restart_recovers_it"]
fn child_sensor() {
    let Ok(topic) = std::env::var(CHILD_ENV) else {
        return;
    };
    let id: u32 = std::env::var("PRIOSTACK_IOX2_RT_CHILD_ID")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let node = Iox2Node::new(&format!("priostack-rt-child-{}", std::process::id())).expect("node");
    let mut p = Iox2Publisher::open(&node, &topic, LEN).expect("publisher");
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

fn spawn(topic: &str, id: u32) -> Child {
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "child_sensor", "--ignored", "--nocapture"])
        .env(CHILD_ENV, topic)
        .env("PRIOSTACK_IOX2_RT_CHILD_ID", id.to_string())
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

/// Simulated cycles: the sequence last handed to the runtime and the
/// simulated time it was first seen.
struct Loop {
    k: u64,
    seen: Option<(u64, f64)>,
}

impl Loop {
    fn cycle(&mut self, rt: &mut Runtime, port: &mut InputPort) {
        let t = self.k as f64 * rt.dt();
        self.k += 1;
        port.poll();
        let s = port.sample();
        if let Some(s) = &s
            && self.seen.is_none_or(|(q, _)| s.sequence > q)
        {
            self.seen = Some((s.sequence, t));
        }
        let sample = s.map(|s| InputSample {
            sequence: s.sequence,
            stamp: self.seen.map_or(t, |(_, at)| at),
            data: s.data,
        });
        rt.step(t, &READY, &[sample]).expect("step");
    }

    /// Run cycles, each after a new message arrived (bounded wait).
    fn cycles_with_fresh_data(&mut self, rt: &mut Runtime, port: &mut InputPort, n: usize) {
        for _ in 0..n {
            let before = self.seen.map(|(q, _)| q);
            assert!(
                wait_until(|| {
                    port.poll();
                    port.sample().map(|s| s.sequence) > before
                }),
                "no new message from the publisher"
            );
            self.cycle(rt, port);
        }
    }
}

#[test]
fn a_killed_publisher_makes_the_input_stale_and_a_restart_recovers_it() {
    let topic = format!("priostack-test/{}/rt-killed", std::process::id());
    let node = Iox2Node::new(&format!("priostack-rt-parent-{}", std::process::id())).expect("node");
    let sub = Iox2Subscriber::open(&node, &topic, LEN, 2).expect("subscriber");
    let mut port = InputPort::new(Box::new(sub), MsgType::Bytes, 0);
    let mut rt = runtime();
    let mut lp = Loop { k: 0, seen: None };

    let mut child = spawn(&topic, 11);
    lp.cycles_with_fresh_data(&mut rt, &mut port, 20);
    assert_eq!(rt.status(), Status::Running);
    assert!(!rt.input_stale(0));
    let before_kill = lp.seen.expect("samples").0;

    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
    // Drain what the child sent before dying, then nothing more arrives.
    port.poll();
    lp.cycle(&mut rt, &mut port);
    let last = lp.seen.expect("samples");
    let mut stale_after = None;
    for i in 1..=100u64 {
        lp.cycle(&mut rt, &mut port);
        if rt.input_stale(0) && stale_after.is_none() {
            stale_after = Some(i);
        }
    }
    assert_eq!(lp.seen, Some(last), "nothing arrives after the kill");
    let n = stale_after.expect("the input goes stale after the kill");
    // max_age 50 ms at 1 kHz: stale on the cycle its age exceeds 50 ms.
    assert!((49..=52).contains(&n), "stale after {n} cycles");
    assert_ne!(rt.status(), Status::Running, "on_stale = stop");
    assert!(matches!(
        rt.stop_reason(),
        Some(Fault::StaleInput { input: 0, .. })
    ));

    // A new publisher process (new id) on the same topic; dead-node cleanup
    // frees the killed one's resources; the same port receives again.
    let cleaned = node.cleanup_dead_nodes();
    assert!(cleaned.cleanups >= 1, "{cleaned:?}");
    let mut child = spawn(&topic, 12);
    lp.cycles_with_fresh_data(&mut rt, &mut port, 5);
    assert!(!rt.input_stale(0), "fresh again after the restart");
    let after = lp.seen.expect("samples").0;
    assert!(after > before_kill, "sequence continues across the restart");
    assert_eq!(
        rt.faults().rejected_samples,
        0,
        "restart not taken for a replay"
    );
    assert_eq!(port.stats().duplicates, 0);
    // The stop is latched until reset; after reset the stack runs again.
    assert_ne!(rt.status(), Status::Running, "the safe stop is latched");
    rt.reset();
    lp.cycles_with_fresh_data(&mut rt, &mut port, 5);
    assert_eq!(rt.status(), Status::Running);
    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
}
