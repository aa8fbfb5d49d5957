//! `priostack ctl` against a running `priostack run` (the paper's stack,
//! `sim-robot` over iceoryx2 as the robot, three processes): swaps
//! mid-motion, a parameter change, a task switched off and on, refusals
//! that keep the old stack running, and a remote stop.

use super::*;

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
    let record = dir.join("run.mcap");
    let log = dir.join("commands.csv");
    let (run, robot) = run_and_robot(
        &stack,
        &endpoint,
        &summary,
        &["--record".as_ref(), record.as_os_str()],
        "iceoryx2",
        &[
            "--exit-after-idle",
            "3",
            "--seconds",
            "120",
            "--command-log",
            log.to_str().unwrap(),
        ],
    );
    (stack, endpoint, run, robot, summary)
}

/// What the robot received, every step checked against qdd_max·dt.
fn check_commands(dir: &Path) -> Vec<(u64, u32, Vec<f64>)> {
    let rows = command_log(&dir.join("commands.csv"));
    assert_steps_within_qdd_max(&rows);
    rows
}

/// `priostack replay DIR/run.mcap` reproduces every command bit for bit.
fn replays_bit_for_bit(dir: &Path) {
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
}

#[test]
fn ctl_swaps_retunes_and_toggles_a_moving_controller_which_completes_and_replays() {
    // The same reach first without changes (remote writes off: every write
    // refused, status answered), for its duration.
    let dir0 = temp_dir("ctl-ro");
    let prefix0 = format!("e2e{}ctlro", std::process::id());
    let (stack0, endpoint0, run0, robot0, summary0) = controller(&dir0, &prefix0, false);
    let s = wait_for_controller(&endpoint0, &prefix0);
    assert_eq!(task_names(&s), ["contact", "trajectory", "avoid"]);
    for args in [
        vec!["swap", stack0.to_str().unwrap()],
        vec!["set", "trajectory.gain", "1.0"],
        vec!["disable", "avoid"],
        vec!["stop"],
    ] {
        let (ok, a) = ctl(&endpoint0, &prefix0, &args);
        assert!(!ok, "{args:?}: {a}");
        assert!(
            a["error"].as_str().unwrap().contains("allow_remote_writes"),
            "{a}"
        );
    }
    let run0 = run0.finish(Duration::from_secs(120));
    let _ = robot0.finish(Duration::from_secs(60));
    assert!(run0.status.success(), "{}", text(&run0));
    let base = run_json(&summary0);
    assert_eq!(base["end"], "done");
    let base_t = base["time_s"].as_f64().unwrap();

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
    assert_eq!(s["tasks"].as_array().unwrap()[2]["enabled"], false, "{s}");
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

    // The motion completes, faster than without the changes (peak velocity
    // 0.03 instead of 0.02 m/s): the parameter change moved the arm.
    let run = run.finish(Duration::from_secs(120));
    let _ = robot.finish(Duration::from_secs(60));
    assert!(run.status.success(), "{}", text(&run));
    let s = run_json(&summary);
    assert_eq!(s["end"], "done", "{s:#}");
    assert_eq!(s["faults"]["swaps"], 4, "{s:#}");
    assert_eq!(s["faults"]["task_errors"], 0, "{s:#}");
    assert_eq!(s["faults"]["bad_outputs"], 0, "{s:#}");
    let t = s["time_s"].as_f64().unwrap();
    assert!(
        t < 0.9 * base_t,
        "{t} s with the changes, {base_t} s without"
    );
    // q̇ continuous across every change; moving when the first took effect.
    let rows = check_commands(&dir);
    let at_swap = rows
        .iter()
        .find(|r| r.0 >= c1)
        .expect("commands after the first swap");
    assert!(
        at_swap.2.iter().any(|v| v.abs() > 1e-4),
        "moving at the swap: {at_swap:?}"
    );
    // The recording holds every change at the cycle it took effect; the
    // replay applies them there and reproduces every command bit for bit.
    replays_bit_for_bit(&dir);
}

#[test]
fn ctl_stop_is_a_safe_stop_that_replays_and_a_vanished_client_changes_nothing_else() {
    let dir = temp_dir("ctl-stop");
    let prefix = format!("e2e{}ctlstop", std::process::id());
    let (stack, endpoint, run, robot, summary) = controller(&dir, &prefix, true);
    wait_for_controller(&endpoint, &prefix);
    // A client that goes away before its answer (it waits 1 ms): the
    // controller applies the swap or never sees the request, and answers the
    // next one either way.
    let o = priostack()
        .args([
            "ctl",
            "--connect",
            &endpoint,
            "--prefix",
            &prefix,
            "--timeout",
            "0.001",
        ])
        .args(["swap", stack.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "no answer within 1 ms: {}",
        text(&o)
    );
    std::thread::sleep(Duration::from_millis(500));
    let (ok, s) = ctl(&endpoint, &prefix, &["status"]);
    assert!(ok, "{s}");
    assert!(
        s["changes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["ok"] == true),
        "{s}"
    );
    let (ok, a) = ctl(&endpoint, &prefix, &["stop"]);
    assert!(ok, "{a}");
    let run = run.finish(Duration::from_secs(60));
    let _ = robot.finish(Duration::from_secs(60));
    assert_eq!(run.status.code(), Some(3), "{}", text(&run));
    let s = run_json(&summary);
    assert_eq!(s["status"], "Stopped", "{s:#}");
    assert!(
        s["stop_reason"].as_str().unwrap().contains("requested"),
        "{s:#}"
    );
    check_commands(&dir);
    replays_bit_for_bit(&dir);
}
