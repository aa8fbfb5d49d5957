//! ROS 2 over rmw_zenoh, end to end, with no ROS installed: a zenoh router
//! standing in for `rmw_zenohd`, the Python "ROS 2 robot" of
//! `examples/ros2_robot_python` (rmw_zenoh's key expressions, attachments
//! and liveliness tokens as docs/ROS2.md states them; CDR and type
//! hashes from PyPI `rosbags`, GIDs from PyPI `xxhash`) and `priostack run`
//! on a `ros2` stack, three processes on loopback. The robot integrates
//! the commands it receives, so the loop is closed through ROS 2 messages.

use super::*;

/// The router (Python zenoh in router mode) on a free loopback port; ready
/// once the port accepts connections.
fn router() -> (Running, String) {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut cmd = Command::new(python());
    cmd.arg(repo().join("examples/ros2_robot_python/router.py"))
        .args(["--listen", &endpoint]);
    let r = start(cmd, "router.py");
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            up.elapsed() < Duration::from_secs(30),
            "the router never listened"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (r, endpoint)
}

/// The ROS 2 robot, connected to `endpoint`, writing its summary to `summary`.
fn ros_robot(endpoint: &str, summary: &Path, extra: &[&str]) -> Running {
    let mut cmd = Command::new(python());
    cmd.current_dir(repo().join("examples/ros2_robot_python"))
        .arg("robot.py")
        .args([
            "--connect",
            endpoint,
            "--summary",
            summary.to_str().unwrap(),
        ])
        .args(["--seconds", "240"])
        .args(extra);
    start(cmd, "robot.py")
}

/// SIGTERM the robot (it then writes its summary) and read the summary.
fn robot_summary(robot: Running, summary: &Path) -> Value {
    let _ = Command::new("kill")
        .args(["-TERM", &robot.pid.to_string()])
        .status();
    let out = robot.finish(Duration::from_secs(30));
    assert!(out.status.success(), "robot.py failed\n{}", text(&out));
    serde_json::from_str(&std::fs::read_to_string(summary).unwrap())
        .unwrap_or_else(|e| panic!("robot summary: {e}\n{}", text(&out)))
}

fn priostack_run(stack: &Path, endpoint: &str, summary: &Path, startup_timeout: &str) -> Running {
    let mut run = priostack();
    run.args(["run", stack.to_str().unwrap(), "--ros2-router", endpoint])
        .args(["--json", summary.to_str().unwrap()])
        .args(["--startup-timeout", startup_timeout]);
    start(run, "priostack run")
}

/// `priostack run STACK` against the router at `endpoint`, then the
/// robot's summary: (run's output, run's JSON summary, robot summary).
fn run_stack(
    stack: &Path,
    endpoint: &str,
    summary: &Path,
    robot: Running,
    robot_json: &Path,
) -> (Output, Value, Value) {
    let mut run = priostack();
    run.args(["run", stack.to_str().unwrap(), "--ros2-router", endpoint])
        .args([
            "--json",
            summary.to_str().unwrap(),
            "--startup-timeout",
            "30",
        ]);
    let out = start(run, "priostack run").finish(Duration::from_secs(150));
    let r = robot_summary(robot, robot_json);
    assert!(
        out.status.success(),
        "priostack run failed\n{}\nrobot: {r:#}",
        text(&out)
    );
    (out, run_json(summary), r)
}

/// Taxels of the shipped skin calibration.
fn taxels() -> usize {
    std::fs::read_to_string(repo().join("configs/skins/panda.toml"))
        .unwrap()
        .matches("{ id = ")
        .count()
}

fn as_strs(v: &Value) -> Vec<&str> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default()
}

/// What every closed loop over ROS 2 shows from the robot's side.
fn check_robot_side(r: &Value) {
    assert!(r["commands"].as_u64().unwrap() > 1000, "{r:#}");
    assert_eq!(r["command_errors"], Value::Array(vec![]), "{r:#}");
    assert_eq!(r["nonfinite_commands"], 0, "{r:#}");
    // The 33-byte attachment of rmw_zenoh >= 0.2.4, sequences increasing.
    assert_eq!(r["attachment_sizes"], serde_json::json!([33]), "{r:#}");
    assert_eq!(r["command_sequences_increasing"], true, "{r:#}");
    // Every GID on the commands is XXH3-128 of one of priostack's publisher
    // tokens on that topic, as rmw_zenoh computes it.
    let from_tokens = as_strs(&r["gids_from_tokens"]);
    let gids = as_strs(&r["command_gids"]);
    assert!(
        !gids.is_empty() && gids.iter().all(|g| from_tokens.contains(g)),
        "{r:#}"
    );
    // `ros2 node list` / `ros2 topic list -t` as rmw_zenoh's graph cache
    // would build them from the liveliness tokens.
    assert!(as_strs(&r["nodes"]).contains(&"/priostack"), "{r:#}");
    let topics = &r["topics"];
    for (t, ty) in [
        ("/joint_states", "sensor_msgs/msg/JointState"),
        (
            "/joint_velocity_controller/commands",
            "std_msgs/msg/Float64MultiArray",
        ),
        ("/priostack/stopping", "std_msgs/msg/Bool"),
        ("/priostack/monitor", "std_msgs/msg/String"),
    ] {
        assert_eq!(as_strs(&topics[t]), [ty], "{t}: {r:#}");
    }
    let tokens = as_strs(&r["command_tokens"]);
    assert!(
        tokens
            .iter()
            .all(|t| t.contains("/priostack/%joint_velocity_controller%commands/")),
        "{tokens:?}"
    );
    // The monitoring JSON as std_msgs/msg/String, and the stop flag.
    assert!(r["monitor"].as_u64().unwrap() > 10, "{r:#}");
    assert_eq!(r["monitor_schema"], "priostack.monitor/1");
    assert_eq!(r["stopping"], serde_json::json!([false]), "{r:#}");
    // Franka's joint velocity limits (docs/ARCHITECTURE.md appendix).
    assert!(r["max_abs_qdot"].as_f64().unwrap() <= 2.61, "{r:#}");
}

#[test]
fn a_ros2_robot_closes_the_loop_with_the_paper_stack() {
    let dir = temp_dir("ros2-paper");
    let stack = stack_variant(&dir, "ros2_proxy_tact.toml", "e2e-ros2", "ros2");
    let (_router, endpoint) = router();
    let robot_json = dir.join("robot.json");
    let n = taxels().to_string();
    let robot = ros_robot(
        &endpoint,
        &robot_json,
        &[
            "--skin-topic",
            "/skin/raw",
            "--taxels",
            &n,
            "--tof-topic",
            "/tof_ring/zones",
        ],
    );
    let (out, s, r) = run_stack(&stack, &endpoint, &dir.join("run.json"), robot, &robot_json);
    assert_eq!(s["end"], "done", "{s:#}\n{}", text(&out));
    for input in ["joints", "skin", "tof"] {
        let p = &s["inputs"][input];
        assert!(p["received"].as_u64().unwrap() > 10, "{input}: {p:#}");
        assert_eq!(p["refused"], 0, "{input}: {p:#}");
        assert_eq!(p["undecodable"], 0, "{input}: {p:#}");
    }
    check_robot_side(&r);
    let topics = &r["topics"];
    assert_eq!(
        as_strs(&topics["/skin/raw"]),
        ["std_msgs/msg/UInt16MultiArray"]
    );
    assert_eq!(
        as_strs(&topics["/tof_ring/zones"]),
        ["sensor_msgs/msg/PointCloud2"]
    );
    // The unloaded skin and the empty ring: no contact, no obstacle.
    assert_eq!(s["faults"]["rejected_samples"], 0, "{s:#}");
}

#[test]
fn bad_ros2_messages_are_refused_and_counted_and_the_motion_completes() {
    let dir = temp_dir("ros2-bad");
    let stack = stack_variant(&dir, "ros2_joint_velocity.toml", "e2e-ros2-bad", "ros2");
    let (_router, endpoint) = router();
    let robot_json = dir.join("robot.json");
    let robot = ros_robot(
        &endpoint,
        &robot_json,
        &[
            "--inject",
            "wrong_hash,truncated,nan,missing_joint,no_attachment,duplicate,backwards",
        ],
    );
    let (out, s, r) = run_stack(&stack, &endpoint, &dir.join("run.json"), robot, &robot_json);
    assert_eq!(s["end"], "done", "{s:#}\n{}", text(&out));
    let injected = r["injected"].as_u64().unwrap();
    assert!(injected > 70, "{r:#}");
    let p = &s["inputs"]["joints"];
    // Five of the seven kinds are refused by the ROS 2 subscriber itself
    // (wrong hash, truncated CDR, NaN, a missing chain joint, no
    // attachment): each about a seventh of the injections, all while the
    // controller ran.
    let refused = p["refused"].as_u64().unwrap();
    assert!(
        refused >= 5 * (injected / 7) / 2,
        "{refused} of {injected}: {p:#}"
    );
    let last = p["last_refusal"].as_str().unwrap();
    assert!(last.starts_with("ROS 2 topic `/joint_states`: "), "{last}");
    // Duplicates are discarded by the port, sequences going backwards
    // refused by the cycle.
    assert!(p["duplicates"].as_u64().unwrap() > 0, "{p:#}");
    assert!(
        s["faults"]["rejected_samples"].as_u64().unwrap() > 0,
        "{s:#}"
    );
    // Monitoring counts them too.
    let m = &r["monitor_inputs"][0]["port"];
    assert!(m["refused"].as_u64().unwrap() > 0, "{r:#}");
    // Every kind was logged (the first of each run of refusals).
    let stderr = String::from_utf8_lossy(&out.stderr);
    for why in [
        "RIHS01_0000",
        "truncated",
        "is NaN",
        "no joint `panda_joint4`",
        "no rmw_zenoh attachment",
    ] {
        assert!(
            stderr.contains(why),
            "no refusal mentioning {why:?} logged:\n{stderr}"
        );
    }
    check_robot_side(&r);
}

#[test]
fn a_simulators_clock_in_the_header_is_refused_with_the_fix_and_source_stamps_run() {
    let dir = temp_dir("ros2-simclock");
    let stack = stack_variant(&dir, "ros2_joint_velocity.toml", "e2e-ros2-clock", "ros2");
    let (_router, endpoint) = router();
    let robot_json = dir.join("robot.json");
    // A Gazebo-like publisher: header.stamp from 0, the attachment's
    // source timestamp on the wall clock (rmw_zenoh's).
    let robot = ros_robot(&endpoint, &robot_json, &["--sim-clock"]);
    let out = priostack_run(&stack, &endpoint, &dir.join("refused.json"), "3")
        .finish(Duration::from_secs(60));
    // Refused from the first stamped state on (its first, stamped 0, reads
    // as "unset" and takes the source timestamp): the input goes stale and
    // the run stops, and what it printed names the cause and the fix.
    assert!(!out.status.success(), "{}", text(&out));
    let all = text(&out);
    assert!(
        all.contains("refused by the transport")
            && all.contains("use_sim_time")
            && all.contains("stamps = \"source\""),
        "{all}"
    );
    let text_of = std::fs::read_to_string(&stack).unwrap();
    std::fs::write(
        &stack,
        text_of.replace("[ros2]\n", "[ros2]\nstamps = \"source\"\n"),
    )
    .unwrap();
    let (out, s, r) = run_stack(&stack, &endpoint, &dir.join("run.json"), robot, &robot_json);
    assert_eq!(s["end"], "done", "{s:#}\n{}", text(&out));
    assert_eq!(s["inputs"]["joints"]["refused"], 0, "{s:#}");
    // (The robot's summary spans both runs: only its command count here.)
    assert!(r["commands"].as_u64().unwrap() > 1000, "{r:#}");
}
