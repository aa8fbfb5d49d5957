//! `priostack ctl` against a running `priostack run` (the paper's stack,
//! `sim-robot` over iceoryx2 as the robot, three processes): swaps
//! mid-motion, a parameter change, a task switched off and on, refusals
//! that keep the old stack running, and a remote stop.

use super::*;
use priostack_engine::compose::franka_panda_limits;

/// `priostack ctl --json ARGS` against the controller: (accepted, answer).
fn ctl(endpoint: &str, prefix: &str, args: &[&str]) -> (bool, Value) {
    let o = priostack()
        .args(["ctl", "--connect", endpoint, "--prefix", prefix, "--json"])
        .args(args)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let v: Value = serde_json::from_str(out.lines().last().unwrap_or("null"))
        .unwrap_or_else(|e| panic!("ctl {args:?}: {e}\n{}", text(&o)));
    (o.status.success(), v)
}

/// Wait until the controller answers `status`.
fn wait_for_controller(endpoint: &str, prefix: &str) -> Value {
    let t0 = Instant::now();
    loop {
        let o = priostack()
            .args([
                "ctl",
                "--connect",
                endpoint,
                "--prefix",
                prefix,
                "--json",
                "--timeout",
                "2",
                "status",
            ])
            .output()
            .unwrap();
        if o.status.success() {
            return serde_json::from_slice(&o.stdout).unwrap();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no ctl answer: {}",
            text(&o)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn task_names(status: &Value) -> Vec<String> {
    status["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap().to_owned())
        .collect()
}

/// The controller and the simulated robot (logging every command it
/// receives to `DIR/commands.csv`), with remote writes `writes`.
fn controller(
    dir: &Path,
    prefix: &str,
    writes: bool,
) -> (PathBuf, String, Running, Running, PathBuf) {
    let stack = stack_variant(dir, "proxy_tact.toml", prefix, "iceoryx2");
    let text = std::fs::read_to_string(&stack).unwrap().replace(
        "[monitor]\n",
        &format!("[monitor]\nallow_remote_writes = {writes}\n"),
    );
    std::fs::write(&stack, text).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let summary = dir.join("run.json");
    let mut run = priostack();
    run.args(["run", stack.to_str().unwrap(), "--listen", &endpoint])
        .args([
            "--json",
            summary.to_str().unwrap(),
            "--startup-timeout",
            "30",
        ])
        .arg("--record")
        .arg(dir.join("run.mcap"));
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
        .args([
            "--transport",
            "iceoryx2",
            "--exit-after-idle",
            "3",
            "--seconds",
            "120",
        ])
        .arg("--command-log")
        .arg(dir.join("commands.csv"));
    let robot = start(robot, "sim-robot");
    (stack, endpoint, run, robot, summary)
}

#[test]
fn ctl_swaps_retunes_toggles_and_stops_a_running_controller() {
    let dir = temp_dir("ctl");
    let prefix = format!("e2e{}ctl", std::process::id());
    let (stack, endpoint, run, robot, summary) = controller(&dir, &prefix, true);
    // Tact with Proxy-Tact's inputs (a swap keeps the loop's ports).
    let tact = stack_variant(&dir, "tact_same_inputs.toml", &prefix, "iceoryx2");
    let proxy = std::fs::read_to_string(&stack).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        proxy.replace("peak_velocity = 0.02", "peak_velocity = \"fast\""),
    )
    .unwrap();
    let bad_line = proxy[..proxy.find("peak_velocity = 0.02").unwrap()]
        .lines()
        .count();

    let s0 = wait_for_controller(&endpoint, &prefix);
    assert_eq!(task_names(&s0), ["contact", "trajectory", "avoid"]);

    let (ok, a) = ctl(&endpoint, &prefix, &["swap", tact.to_str().unwrap()]);
    assert!(ok, "{a}");
    let c1 = a["cycle"].as_u64().unwrap();
    let (_, s) = ctl(&endpoint, &prefix, &["status"]);
    assert_eq!(task_names(&s), ["contact", "trajectory"]);
    let (ok, a) = ctl(&endpoint, &prefix, &["swap", stack.to_str().unwrap()]);
    assert!(ok, "{a}");
    assert!(a["cycle"].as_u64().unwrap() > c1, "{a}");

    // One parameter, validated by the task's own Params when re-created.
    let (ok, a) = ctl(
        &endpoint,
        &prefix,
        &["set", "trajectory.peak_velocity", "0.03"],
    );
    assert!(ok, "{a}");
    let (ok, a) = ctl(
        &endpoint,
        &prefix,
        &["set", "trajectory.peak_velocity", "\"fast\""],
    );
    assert!(
        !ok && a["error"].as_str().unwrap().contains("peak_velocity"),
        "{a}"
    );
    let (ok, a) = ctl(&endpoint, &prefix, &["set", "nosuch.gain", "1"]);
    assert!(
        !ok && a["error"].as_str().unwrap().contains("no task `nosuch`"),
        "{a}"
    );

    // A stack error keeps its file:line:column; the old stack runs on.
    let (ok, a) = ctl(&endpoint, &prefix, &["swap", bad.to_str().unwrap()]);
    let e = a["error"].as_str().unwrap();
    assert!(
        !ok && e.contains(&format!("bad.toml:{bad_line}:")),
        "line {bad_line}: {a}"
    );

    let (ok, a) = ctl(&endpoint, &prefix, &["disable", "avoid"]);
    assert!(ok, "{a}");
    let (_, s) = ctl(&endpoint, &prefix, &["status"]);
    let avoid_on = s["tasks"].as_array().unwrap()[2]["enabled"].clone();
    assert_eq!(avoid_on, false, "{s}");
    let (ok, a) = ctl(&endpoint, &prefix, &["enable", "avoid"]);
    assert!(ok, "{a}");
    // The Python example: eclipse-zenoh alone.
    let py = Command::new(python())
        .arg(repo().join("examples/ctl_python/ctl.py"))
        .args([
            "--connect",
            &endpoint,
            "--prefix",
            &prefix,
            "--set",
            "trajectory.gain=2.5",
        ])
        .output()
        .unwrap();
    assert!(py.status.success(), "ctl.py: {}", text(&py));

    // Every request is in the change log, refusals with their reason.
    let (_, s) = ctl(&endpoint, &prefix, &["status"]);
    let log = s["changes"].as_array().unwrap();
    let requests: Vec<&str> = log.iter().map(|c| c["request"].as_str().unwrap()).collect();
    assert_eq!(
        requests,
        [
            "swap", "swap", "set", "set", "set", "swap", "disable", "enable", "set"
        ],
        "{s}"
    );
    assert_eq!(
        log.iter().map(|c| c["ok"] == true).collect::<Vec<_>>(),
        [true, true, true, false, false, false, true, true, true]
    );

    let (ok, a) = ctl(&endpoint, &prefix, &["stop"]);
    assert!(ok, "{a}");
    let run = run.finish(Duration::from_secs(60));
    let _ = robot.finish(Duration::from_secs(60));
    let s = run_json(&summary);
    assert_eq!(s["status"], "Stopped", "{s:#}\n{}", text(&run));
    assert!(
        s["stop_reason"].as_str().unwrap().contains("requested"),
        "{s:#}"
    );
    // What the robot received: every change of q̇ from one command to the
    // next within qdd_max·dt, across the swaps, the switches and the stop;
    // the arm was moving when the first swap took effect.
    let rows: Vec<(u64, Vec<f64>)> = std::fs::read_to_string(dir.join("commands.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[1].parse().unwrap(),
                f[4..].iter().map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect();
    let (qdd, dt) = (franka_panda_limits().qdd_max, 1e-3);
    for w in rows.windows(2) {
        let cycles = w[1].0.saturating_sub(w[0].0).max(1) as f64;
        for (j, limit) in qdd.iter().enumerate() {
            let dv = (w[1].1[j] - w[0].1[j]).abs();
            assert!(
                dv <= limit * dt * cycles * (1.0 + 1e-9) + 1e-12,
                "joint {j}: {dv} rad/s over {cycles} cycles at command {}",
                w[1].0
            );
        }
    }
    let at_swap = rows
        .iter()
        .find(|r| r.0 >= c1)
        .expect("commands after the first swap");
    assert!(
        at_swap.1.iter().any(|v| v.abs() > 1e-4),
        "moving at the swap: {at_swap:?}"
    );
    // The recording holds every change at the cycle it took effect; the
    // replay applies them there and reproduces every command bit for bit.
    let rep = priostack()
        .args(["replay"])
        .arg(dir.join("run.mcap"))
        .output()
        .unwrap();
    assert!(rep.status.success(), "replay: {}", text(&rep));
    assert!(
        String::from_utf8_lossy(&rep.stdout).contains("all commands bit-identical"),
        "{}",
        text(&rep)
    );
    // Four swaps (two stacks, two parameters); no fault on the way.
    assert_eq!(s["faults"]["task_errors"], 0, "{s:#}");
    assert_eq!(s["faults"]["bad_outputs"], 0, "{s:#}");
    assert_eq!(s["faults"]["swaps"], 4, "{s:#}");
}

#[test]
fn without_allow_remote_writes_only_status_is_answered() {
    let dir = temp_dir("ctl-ro");
    let prefix = format!("e2e{}ctlro", std::process::id());
    let (stack, endpoint, run, robot, summary) = controller(&dir, &prefix, false);
    let s = wait_for_controller(&endpoint, &prefix);
    assert_eq!(task_names(&s), ["contact", "trajectory", "avoid"]);
    for args in [
        vec!["swap", stack.to_str().unwrap()],
        vec!["set", "trajectory.gain", "1.0"],
        vec!["disable", "avoid"],
        vec!["stop"],
    ] {
        let (ok, a) = ctl(&endpoint, &prefix, &args);
        assert!(!ok, "{args:?}: {a}");
        assert!(
            a["error"].as_str().unwrap().contains("allow_remote_writes"),
            "{a}"
        );
    }
    // The motion completes untouched.
    let run = run.finish(Duration::from_secs(120));
    let _ = robot.finish(Duration::from_secs(60));
    assert!(run.status.success(), "{}", text(&run));
    assert_eq!(run_json(&summary)["end"], "done");
}
