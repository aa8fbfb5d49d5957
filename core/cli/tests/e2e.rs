//! End-to-end: `priostack sim-robot` and `priostack run` as two processes
//! over real iceoryx2 shared memory (or zenoh), monitoring over zenoh on
//! loopback, and the Python examples (eclipse-zenoh and iceoryx2 from PyPI)
//! as clients. These run in real time; nextest runs them one at a time
//! (`.config/nextest.toml`).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
#[path = "../../../tests/hostile/mod.rs"]
mod hostile;
use common::{priostack_command as priostack, python, repo, stack_variant};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("priostack-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `--rt-priority` arguments for the real-time processes where this machine
/// allows SCHED_FIFO (as a real arm's controller would run), else none: the
/// 2-core test machines are shared with the rest of the suite.
fn rt_args(priority: &str) -> Vec<String> {
    let allowed = Command::new("chrt")
        .args(["-f", "1", "true"])
        .status()
        .is_ok_and(|s| s.success());
    if allowed {
        vec!["--rt-priority".into(), priority.into()]
    } else {
        vec![]
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child whose output is drained by a thread (so full pipes never block it).
struct Running {
    pid: u32,
    what: &'static str,
    handle: Option<std::thread::JoinHandle<Output>>,
}

fn start(mut cmd: Command, what: &'static str) -> Running {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {what}: {e}"));
    let pid = child.id();
    Running {
        pid,
        what,
        handle: Some(std::thread::spawn(move || {
            child.wait_with_output().unwrap()
        })),
    }
}

impl Running {
    /// Wait for the exit, killing the process after `limit`.
    fn finish(mut self, limit: Duration) -> Output {
        let started = Instant::now();
        let h = self.handle.take().unwrap();
        while !h.is_finished() {
            if started.elapsed() > limit {
                kill(self.pid);
                let o = h.join().unwrap();
                panic!(
                    "{} did not finish within {limit:?}\n{}",
                    self.what,
                    text(&o)
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        h.join().unwrap()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            kill(self.pid);
            let _ = h.join();
        }
    }
}

fn kill(pid: u32) {
    let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The three processes of an end-to-end run: `priostack run` listening on
/// `endpoint` (its JSON summary to `summary`), `sim-robot` on `transport`
/// with `robot_args` (both at SCHED_FIFO 20 where allowed), and the Python
/// monitoring client subscribed for `client_timeout` seconds (its summary
/// to `client_summary`).
struct Rig {
    run: Running,
    robot: Running,
    client: Running,
}

/// `sim-robot --command-log`'s file: (sequence, flags, q̇) per command.
fn command_log(path: &Path) -> Vec<(u64, u32, Vec<f64>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[1].parse().unwrap(),
                f[3].parse().unwrap(),
                f[4..].iter().map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect()
}

/// Every change of q̇ from one logged command to the next within the
/// Panda's `qdd_max·dt` per cycle between them.
fn assert_steps_within_qdd_max(rows: &[(u64, u32, Vec<f64>)]) {
    let (qdd, dt) = (
        priostack_engine::compose::franka_panda_limits().qdd_max,
        1e-3,
    );
    for w in rows.windows(2) {
        let cycles = w[1].0.saturating_sub(w[0].0).max(1) as f64;
        for (j, limit) in qdd.iter().enumerate() {
            let dv = (w[1].2[j] - w[0].2[j]).abs();
            assert!(
                dv <= limit * dt * cycles * (1.0 + 1e-9) + 1e-12,
                "joint {j}: {dv} rad/s over {cycles} cycles at command {} ({:?} -> {:?})",
                w[1].0,
                w[0].2,
                w[1].2
            );
        }
    }
}

/// `priostack run STACK` listening on `endpoint` (its JSON summary to
/// `summary`, then `run_extra`) and `sim-robot` on `transport` with
/// `robot_args`, both at SCHED_FIFO 20 where allowed.
fn run_and_robot(
    stack: &Path,
    endpoint: &str,
    summary: &Path,
    run_extra: &[&std::ffi::OsStr],
    transport: &str,
    robot_args: &[&str],
) -> (Running, Running) {
    let mut run = priostack();
    run.args(["run", stack.to_str().unwrap(), "--listen", endpoint])
        .args([
            "--json",
            summary.to_str().unwrap(),
            "--startup-timeout",
            "30",
        ])
        .args(run_extra)
        .args(rt_args("20"));
    let run = start(run, "run");
    let mut robot = priostack();
    robot
        .args([
            "sim-robot",
            "--stack",
            stack.to_str().unwrap(),
            "--start",
            "1",
        ])
        .args(["--transport", transport])
        .args(robot_args)
        .args(rt_args("20"));
    if transport == "zenoh" {
        robot.args(["--connect", endpoint]);
    }
    (run, start(robot, "sim-robot"))
}

#[allow(clippy::too_many_arguments)]
fn rig(
    stack: &Path,
    prefix: &str,
    endpoint: &str,
    summary: &Path,
    transport: &str,
    robot_args: &[&str],
    client_summary: &Path,
    client_timeout: &str,
) -> Rig {
    let (run, robot) = run_and_robot(stack, endpoint, summary, &[], transport, robot_args);
    let mut client = Command::new(python());
    client
        .arg(repo().join("examples/monitor_python/monitor.py"))
        .args(["--connect", endpoint, "--prefix", prefix])
        .args(["--timeout", client_timeout])
        .args(["--summary", client_summary.to_str().unwrap()]);
    let client = start(client, "monitor.py");
    Rig { run, robot, client }
}

/// A reach from start 1 and back to completion (the paper's stack on a short
/// waypoint file), sim-robot and run as two processes, sensors and commands
/// on `transport`, monitoring over zenoh with the Python client subscribed.
fn reach_and_back(transport: &str) {
    let dir = temp_dir(transport);
    let prefix = format!("e2e{}{transport}", std::process::id());
    let stack = stack_variant(&dir, "proxy_tact.toml", &prefix, transport);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let summary = dir.join("run.json");

    // The controller listens; the simulated robot and the clients connect.
    let client_summary = dir.join("client.json");
    let Rig { run, robot, client } = rig(
        &stack,
        &prefix,
        &endpoint,
        &summary,
        transport,
        &["--exit-after-idle", "3", "--seconds", "120"],
        &client_summary,
        "20",
    );

    let run = run.finish(Duration::from_secs(120));
    let robot = robot.finish(Duration::from_secs(60));
    let client = client.finish(Duration::from_secs(60));
    assert!(run.status.success(), "run failed\n{}", text(&run));
    assert!(robot.status.success(), "sim-robot failed\n{}", text(&robot));

    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    println!("run summary: {s}");
    assert_eq!(
        s["done"],
        true,
        "the pick-and-place completed\n{}",
        text(&run)
    );
    assert_eq!(s["status"], "Running", "no safe stop\n{}", text(&run));
    assert_eq!(s["faults"]["task_errors"], 0);
    assert_eq!(s["faults"]["bad_outputs"], 0);
    // S→A→S of configs/scenes/short_reach.toml: about 10 s at the paper's
    // peak speed (waypoints 6 cm apart, 1 s dwell at each).
    let t = s["time_s"].as_f64().unwrap();
    assert!(
        (5.0..30.0).contains(&t),
        "run took {t} s of controller time"
    );
    // Every input's sample ages were measured at command time.
    for input in ["joints", "skin", "tof"] {
        let a = &s["sample_age_ms"][input];
        assert!(a["count"].as_u64().unwrap() > 1000, "{input}: {a}");
        assert!(a["max"].as_f64().unwrap() < 1000.0, "{input}: {a}");
    }

    // The Python client decoded the stack query and the state stream.
    let c: Value = serde_json::from_str(&std::fs::read_to_string(&client_summary).unwrap())
        .unwrap_or_else(|e| panic!("client summary: {e}\n{}", text(&client)));
    assert_eq!(
        c["stack_tasks"],
        serde_json::json!(["contact", "trajectory", "avoid"]),
        "{}",
        text(&client)
    );
    assert_eq!(c["task_names"], c["stack_tasks"]);
    assert!(
        c["states"].as_u64().unwrap() > 200,
        "50 Hz over the run\n{}",
        text(&client)
    );
    assert_eq!(c["last_status"], "running");
    println!("client: {c}");
    println!("{}", String::from_utf8_lossy(&run.stdout));
}

#[test]
fn reach_over_iceoryx2_with_zenoh_monitoring() {
    reach_and_back("iceoryx2");
}

#[test]
fn reach_over_zenoh() {
    reach_and_back("zenoh");
}

/// A stranger's plugin, isolated, segfaults three seconds into the reach:
/// the controller names it, stops safely and keeps publishing; what
/// `sim-robot` receives (its command log) decelerates within the Panda's
/// acceleration limits to zero, flagged as a safe stop; the Python
/// monitoring client saw the reason, naming the plugin.
#[test]
fn an_isolated_plugin_segfaulting_mid_motion_brakes_the_robot_within_limits() {
    use priostack_engine::wire::COMMAND_FLAG_STOPPING;
    let dir = temp_dir("segv");
    let prefix = format!("e2e{}segv", std::process::id());
    let stack = stack_variant(&dir, "proxy_tact.toml", &prefix, "iceoryx2");
    let lib = hostile::build(&repo(), &dir, "segv");
    // 200 ms: the same VM-stall margin as the inputs' ages above.
    let task = hostile::task(
        &lib,
        "stop",
        3000,
        "isolation = \"process\"\ndeadline_ms = 200\n",
    );
    let text_ = std::fs::read_to_string(&stack)
        .unwrap()
        .replace("[composer]", &format!("{task}\n[composer]"));
    std::fs::write(&stack, text_).unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let summary = dir.join("run.json");
    let log = dir.join("commands.csv");

    let client_summary = dir.join("client.json");
    let Rig { run, robot, client } = rig(
        &stack,
        &prefix,
        &endpoint,
        &summary,
        "iceoryx2",
        &[
            "--exit-after-idle",
            "2",
            "--seconds",
            "60",
            "--command-log",
            log.to_str().unwrap(),
        ],
        &client_summary,
        "5",
    );

    let run = run.finish(Duration::from_secs(90));
    let robot = robot.finish(Duration::from_secs(60));
    let client = client.finish(Duration::from_secs(60));
    assert_eq!(run.status.code(), Some(3), "a safe stop\n{}", text(&run));
    assert!(robot.status.success(), "sim-robot failed\n{}", text(&robot));
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["status"], "Stopped", "{s}");
    let reason = s["stop_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("task `stranger` (plugin hostile_segv 0.1.0, isolated)")
            && reason.contains("SIGSEGV"),
        "{reason}"
    );

    // What the robot received.
    let rows = command_log(&log);
    let first_stop = rows
        .iter()
        .position(|r| r.1 & COMMAND_FLAG_STOPPING != 0)
        .expect("stopping commands reached the robot");
    assert!(
        rows[..first_stop]
            .iter()
            .any(|r| r.2.iter().any(|v| v.abs() > 1e-4)),
        "the arm was moving before the crash"
    );
    assert_steps_within_qdd_max(&rows[first_stop.saturating_sub(1)..]);
    let last = rows.last().unwrap();
    assert!(
        last.1 & COMMAND_FLAG_STOPPING != 0 && last.2.iter().all(|v| *v == 0.0),
        "{last:?}"
    );

    let c: Value = serde_json::from_str(&std::fs::read_to_string(&client_summary).unwrap())
        .unwrap_or_else(|e| panic!("client summary: {e}\n{}", text(&client)));
    assert!(
        c["stop_reasons"].as_array().is_some_and(|r| r
            .iter()
            .any(|r| r.as_str().unwrap_or("").contains("hostile_segv"))),
        "{c}"
    );
}

/// A lab's Python driver publishes tactile frames over iceoryx2 (package
/// `iceoryx2` from PyPI); the controller consumes them: the pressed taxels
/// appear as a contact in the monitoring stream read by `priostack monitor`.
#[test]
fn driver_frames_become_contacts_in_monitoring() {
    let py = python();
    let dir = temp_dir("driver");
    let prefix = format!("e2e{}driver", std::process::id());
    // The simulated robot serves joint state and ToF (and its own skin, on a
    // topic nobody reads); the controller reads the skin from the driver.
    let robot_stack = stack_variant(&dir, "proxy_tact.toml", &prefix, "iceoryx2");
    let robot_text = std::fs::read_to_string(&robot_stack).unwrap();
    let skin_topic = format!("{prefix}/driver/skin");
    let run_stack = dir.join("driver_stack.toml");
    std::fs::write(
        &run_stack,
        robot_text.replace(
            &format!("topic = \"{prefix}/panda/skin\""),
            &format!("topic = \"{skin_topic}\""),
        ),
    )
    .unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());

    // As many taxels as the shipped skin calibration has.
    let skin = {
        use priostack_engine::perception::{CalibrationFile, SkinCalibration};
        let model = priostack_engine::robot::RobotModel::from_urdf_file(
            &repo().join("configs/robots/panda.urdf"),
            "panda_link0",
            "panda_tcp",
        )
        .unwrap();
        SkinCalibration::load(&repo().join("configs/skins/panda.toml"), &|n| {
            model.link_index(n)
        })
        .unwrap()
    };
    let taxels = skin.len().to_string();
    let mut driver = Command::new(&py);
    driver
        .arg(repo().join("examples/sensor_driver_python/driver.py"))
        .args([
            "--topic",
            &skin_topic,
            "--taxels",
            &taxels,
            "--seconds",
            "14",
        ])
        .args(["--press-after", "4", "--first", "0", "--count", "12"]);
    let driver = start(driver, "driver.py");
    std::thread::sleep(Duration::from_millis(1500));
    let mut robot = priostack();
    robot
        .args(["sim-robot", "--stack", robot_stack.to_str().unwrap()])
        .args([
            "--transport",
            "iceoryx2",
            "--exit-after-idle",
            "2",
            "--seconds",
            "60",
        ]);
    let robot = start(robot, "sim-robot");
    let mut run = priostack();
    run.args(["run", run_stack.to_str().unwrap(), "--listen", &endpoint])
        .args(["--seconds", "10", "--startup-timeout", "30"]);
    let run = start(run, "run");
    let mut monitor = priostack();
    monitor
        .args([
            "monitor",
            "--json",
            "--connect",
            &endpoint,
            "--prefix",
            &prefix,
        ])
        .args(["--count", "350", "--timeout", "20"]);
    let monitor = start(monitor, "monitor");

    let monitor = monitor.finish(Duration::from_secs(60));
    let run = run.finish(Duration::from_secs(60));
    let _ = robot.finish(Duration::from_secs(60));
    let driver = driver.finish(Duration::from_secs(60));
    assert!(run.status.success(), "run failed\n{}", text(&run));
    assert!(driver.status.success(), "driver failed\n{}", text(&driver));
    assert!(
        monitor.status.success(),
        "monitor failed\n{}",
        text(&monitor)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&monitor.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    // First the stack query's answer, then state messages.
    assert_eq!(
        lines[0]["stack"]["tasks"][0]["name"],
        "contact",
        "{}",
        text(&monitor)
    );
    let states = &lines[1..];
    assert!(states.len() >= 300, "{} states", states.len());
    let touched: Vec<&Value> = states
        .iter()
        .filter(|s| !s["contacts"].as_array().unwrap().is_empty())
        .collect();
    assert!(
        !touched.is_empty(),
        "no contact from the driver's pressed taxels\n{}",
        text(&run)
    );
    let c = &touched[0]["contacts"][0];
    assert_eq!(c["input"], "skin");
    assert!(c["link"].as_str().unwrap().starts_with("panda_"), "{c}");
    // 12 taxels × 600 counts above the baseline, less the activation threshold.
    assert!(c["force"].as_f64().unwrap() > 1000.0, "{c}");
}

/// A zenoh client session to `endpoint`, retried until the controller
/// listens.
fn zenoh_client(endpoint: &str) -> zenoh::Session {
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", r#""client""#.to_owned()),
        ("connect/endpoints", format!(r#"["{endpoint}"]"#)),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let started = Instant::now();
    loop {
        match zenoh::open(c.clone()).wait() {
            Ok(s) => return s,
            Err(e) if started.elapsed() > Duration::from_secs(30) => {
                panic!("cannot connect to {endpoint}: {e}")
            }
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

fn run_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Issue 6, item 15: a monitoring client that reads far slower than states
/// are published, and one that floods the controller's queryables and keys,
/// change nothing in the control: the runs with them command exactly what
/// the run without them commanded (the in-process simulator is deterministic
/// in controller time), never safe-stop, offer every cycle's snapshot and
/// drop (and count) what the monitoring thread could not send. Timing
/// figures of every run are printed, not asserted; where the machine allows
/// SCHED_FIFO, the hostile run is repeated with `--rt-priority`.
#[test]
fn slow_and_flooding_monitoring_clients_leave_the_control_alone() {
    let dir = temp_dir("hostile");
    let prefix = format!("e2e{}hostile", std::process::id());
    let shipped = stack_variant(&dir, "proxy_tact.toml", &prefix, "iceoryx2");
    // A state message every cycle: the heaviest monitoring a stack can ask for.
    let stack_text = std::fs::read_to_string(&shipped).unwrap();
    assert!(
        stack_text.contains("rate_hz = 50.0"),
        "monitor rate line moved"
    );
    let stack = dir.join("every_cycle.toml");
    std::fs::write(
        &stack,
        stack_text.replace("rate_hz = 50.0", "rate_hz = 1000.0"),
    )
    .unwrap();
    let run_cmd = |name: &str, endpoint: &str, rt: Option<&str>| {
        let json = dir.join(format!("{name}.json"));
        let mut run = priostack();
        run.args(["run", stack.to_str().unwrap(), "--in-process"])
            .args(["--start", "1", "--seconds", "4", "--listen", endpoint])
            .args(["--json", json.to_str().unwrap()]);
        if let Some(p) = rt {
            run.args(["--rt-priority", p]);
        }
        (start(run, "run --in-process"), json)
    };

    // Without clients.
    let (quiet, quiet_json) = run_cmd("quiet", &format!("tcp/127.0.0.1:{}", free_port()), None);
    let out = quiet.finish(Duration::from_secs(120));
    assert!(out.status.success(), "quiet run failed\n{}", text(&out));
    let quiet = run_json(&quiet_json);

    // With a slow reader and a flooder connected for the whole run.
    let mut variants = vec![("with clients", None)];
    if !rt_args("10").is_empty() {
        variants.push(("with clients, SCHED_FIFO 10", Some("10")));
    }
    let mut results = vec![("without clients", quiet.clone())];
    for (k, (name, rt)) in variants.into_iter().enumerate() {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let (run, json) = run_cmd(&format!("hostile{k}"), &endpoint, rt);
        let (out, clients) = hostile_clients(&prefix, &endpoint, run);
        assert!(out.status.success(), "{name}: run failed\n{}", text(&out));
        let result = run_json(&json);
        let sent = result["monitor"]["sent"].as_u64().unwrap();
        println!(
            "{name}: slow client decoded {} states; flooder got {} query replies and made {} puts",
            clients.seen, clients.replies, clients.puts
        );
        // The clients really were there and really were hostile, and the
        // controller did not wait for the slow reader.
        assert!(clients.seen > 0, "{name}: the slow client got no state");
        assert!(clients.replies >= 50, "{name}: {} replies", clients.replies);
        assert!(clients.puts >= 1000, "{name}: {} puts", clients.puts);
        assert!(
            clients.seen < sent,
            "{name}: the slow client received all {sent} states: it was not slow"
        );
        if rt.is_some() {
            assert_eq!(result["scheduling"], "SCHED_FIFO", "{result}");
        }
        results.push((name, result));
    }
    for (name, r) in &results {
        println!(
            "{name}: {} cycles, cycle p50 {} µs p99 {} µs max {} µs, {} deadline misses, \
             monitoring sent {} dropped {} ({})",
            r["cycles"],
            r["cycle_us"]["p50"],
            r["cycle_us"]["p99"],
            r["cycle_us"]["max"],
            r["deadline_misses"],
            r["monitor"]["sent"],
            r["monitor"]["dropped"],
            r["scheduling"]
        );
    }
    // Nothing changed in the control.
    let offered = |r: &Value| {
        r["monitor"]["sent"].as_u64().unwrap() + r["monitor"]["dropped"].as_u64().unwrap()
    };
    for (name, r) in &results {
        assert_eq!(r["status"], "Running", "{name}: {r}");
        assert!(r["stop_reason"].is_null(), "{name}: {r}");
        for f in [
            "task_errors",
            "bad_outputs",
            "stale_cycles",
            "rejected_samples",
        ] {
            assert_eq!(r["faults"][f], 0, "{name}: {f}: {r}");
        }
        assert_eq!(r["cycles"], quiet["cycles"], "{name}");
        assert_eq!(r["time_s"], quiet["time_s"], "{name}");
        assert_eq!(
            r["q_final"], quiet["q_final"],
            "{name}: the arm ended elsewhere with clients connected"
        );
        assert_eq!(r["command_final"], quiet["command_final"], "{name}");
        // Every cycle offered a snapshot; each was sent or dropped and counted.
        assert_eq!(offered(r), r["cycles"].as_u64().unwrap(), "{name}");
    }
}

/// What the hostile clients saw.
struct ClientCounts {
    seen: u64,
    replies: u64,
    puts: u64,
}

/// Connect a slow state reader and a flooder to the controller at
/// `endpoint` and keep them at it until `run` exits.
fn hostile_clients(prefix: &str, endpoint: &str, run: Running) -> (Output, ClientCounts) {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use zenoh::Wait;

    let stop = Arc::new(AtomicBool::new(false));
    let slow_seen = Arc::new(AtomicU64::new(0));
    let slow = zenoh_client(endpoint);
    let seen = Arc::clone(&slow_seen);
    let slow_sub = slow
        .declare_subscriber(format!("{prefix}/state"))
        .callback(move |s| {
            let v: Option<Value> = serde_json::from_slice(&s.payload().to_bytes()).ok();
            if v.is_some_and(|v| v["schema"] == "priostack.monitor/1") {
                seen.fetch_add(1, Ordering::Relaxed);
            }
            // A reader at 20 states/s against 1000 published per second.
            std::thread::sleep(Duration::from_millis(50));
        })
        .wait()
        .unwrap();
    let flood = zenoh_client(endpoint);
    let replies = Arc::new(AtomicU64::new(0));
    let puts = Arc::new(AtomicU64::new(0));
    let mut flooders = Vec::new();
    for key in ["stack", "health"] {
        let (s, stop, replies) = (flood.clone(), Arc::clone(&stop), Arc::clone(&replies));
        let key = format!("{prefix}/{key}");
        flooders.push(std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if let Ok(rx) = s.get(&key).wait() {
                    while let Ok(r) = rx.recv() {
                        if r.result().is_ok() {
                            replies.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
        }));
    }
    {
        let (s, stop, puts) = (flood.clone(), Arc::clone(&stop), Arc::clone(&puts));
        let keys = ["state", "command", "stack", "config/gains", "reload"]
            .map(|k| format!("{prefix}/{k}"));
        flooders.push(std::thread::spawn(move || {
            let junk = vec![0xffu8; 512];
            while !stop.load(Ordering::Relaxed) {
                for k in &keys {
                    if s.put(k, junk.clone()).wait().is_ok() {
                        puts.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }));
    }
    let out = run.finish(Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    for f in flooders {
        f.join().unwrap();
    }
    drop(slow_sub);
    let counts = ClientCounts {
        seen: slow_seen.load(Ordering::Relaxed),
        replies: replies.load(Ordering::Relaxed),
        puts: puts.load(Ordering::Relaxed),
    };
    (out, counts)
}

#[path = "e2e/ros2.rs"]
mod ros2;

#[path = "e2e/ctl.rs"]
mod ctl;

#[path = "e2e/mujoco.rs"]
mod mujoco;

#[path = "e2e/foxglove.rs"]
mod foxglove;
