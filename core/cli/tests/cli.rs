//! The `priostack` binary as a user runs it.

#![allow(clippy::needless_range_loop)] // joint-indexed checks read clearer with indices

use std::process::Output;

mod common;
use common::{LOOPBACK_ANY_PORT, priostack, repo, text};

#[test]
fn check_lists_the_tasks_in_priority_order_with_versions() {
    let version = env!("CARGO_PKG_VERSION");
    for (stack, expected) in [
        (
            "configs/stacks/proxy_tact.toml",
            &["contact", "trajectory", "obstacle"][..],
        ),
        ("configs/stacks/tact.toml", &["contact", "trajectory"][..]),
    ] {
        let o = priostack(&["check", stack]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{stack}: {err}");
        let rows: Vec<(String, String)> = out
            .lines()
            .skip_while(|l| !l.starts_with("priority"))
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                (f[2].to_owned(), f[3].to_owned())
            })
            .collect();
        let plugins: Vec<&str> = rows.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(plugins, expected, "{stack}:\n{out}");
        assert!(rows.iter().all(|(_, v)| v == version), "{out}");
    }
}

#[test]
fn check_refuses_every_invalid_fixture_with_file_line_column() {
    let dir = repo().join("core/engine/tests/fixtures/stacks");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if !name.starts_with("invalid-") {
            continue;
        }
        n += 1;
        let first = std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_owned();
        let expect = first.trim_start_matches("# expect:").trim();
        let (line_col, _) = expect.split_once(": ").unwrap_or((expect, ""));
        let o = priostack(&["check", path.to_str().unwrap()]);
        let (_, err) = text(&o);
        assert!(!o.status.success(), "{name} accepted");
        assert!(
            err.contains(&format!("{name}:{line_col}:")),
            "{name}: expected `{name}:{line_col}:` in {err}"
        );
    }
    assert!(n >= 20, "fixtures found: {n}");
}

#[test]
fn check_names_a_missing_plugin_and_where_it_is_declared() {
    let dir = std::env::temp_dir().join(format!("priostack-cli-missing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // tact.toml with its relative paths made absolute and a typo in a plugin name.
    let body = std::fs::read_to_string(repo().join("configs/stacks/tact.toml"))
        .unwrap()
        .replace("\"../", &format!("\"{}/configs/", repo().display()))
        .replace("plugin = \"trajectory\"", "plugin = \"trajectroy\"");
    let stack = dir.join("typo.toml");
    std::fs::write(&stack, body).unwrap();
    let o = priostack(&["check", stack.to_str().unwrap()]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("typo.toml:")
            && err.contains("task `trajectory`")
            && err.contains("plugin `trajectroy` not found"),
        "{err}"
    );
}

#[test]
fn check_shows_the_ros2_keys_with_the_domain_of_the_environment() {
    let dir = std::env::temp_dir().join(format!("priostack-cli-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The shipped ROS 2 stack without its domain_id, in namespace /arm1.
    let body = std::fs::read_to_string(repo().join("configs/stacks/ros2_joint_velocity.toml"))
        .unwrap()
        .replace("\"../", &format!("\"{}/configs/", repo().display()))
        .replace("domain_id = 0 ", "namespace = \"arm1\" ")
        .replace("topic = \"/joint_states\"", "topic = \"joint_states\"");
    let stack = dir.join("ros2.toml");
    std::fs::write(&stack, body).unwrap();
    let o = common::priostack_command()
        .args(["check", stack.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", "7")
        .output()
        .unwrap();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("ROS 2: node /arm1/priostack, domain 7 (ROS_DOMAIN_ID)"),
        "{out}"
    );
    // A relative topic under the namespace, an absolute one as written.
    assert!(
        out.contains("in  /arm1/joint_states: sensor_msgs/msg/JointState (7/arm1/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e)"),
        "{out}"
    );
    assert!(
        out.contains("out /joint_velocity_controller/commands: std_msgs/msg/Float64MultiArray (7/joint_velocity_controller/commands/"),
        "{out}"
    );
    let o = common::priostack_command()
        .args(["check", stack.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", "x1")
        .output()
        .unwrap();
    let (_, err) = text(&o);
    assert!(
        !o.status.success() && err.contains("ROS_DOMAIN_ID `x1`"),
        "{err}"
    );
}

/// `priostack robot` of the Panda to its flange at `q`.
fn robot(q: &str) -> Output {
    priostack(&[
        "robot",
        "configs/robots/panda.urdf",
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--q",
        q,
    ])
}

fn robot_json(q: &str) -> serde_json::Value {
    let o = robot(q);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    serde_json::from_str(&out).unwrap()
}

#[test]
fn robot_prints_the_franka_flange_and_a_consistent_jacobian() {
    let doc = robot_json("0,0,0,0,0,0,0");
    let p: Vec<f64> = doc["frames"]["panda_link8"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in p.iter().zip([0.088, 0.0, 0.926]) {
        assert!((a - b).abs() < 1e-9, "flange at {p:?}");
    }
    // The printed Jacobian matches central differences of the printed positions.
    let q0 = [0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.4];
    let fmt = |q: &[f64]| {
        q.iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",")
    };
    let doc = robot_json(&fmt(&q0));
    let jac = doc["jacobian"].as_array().unwrap();
    let h = 1e-6;
    for j in 0..7 {
        let (mut qp, mut qm) = (q0, q0);
        qp[j] += h;
        qm[j] -= h;
        let pos = |d: &serde_json::Value| -> Vec<f64> {
            d["frames"]["panda_link8"]["position"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let (pp, pm) = (pos(&robot_json(&fmt(&qp))), pos(&robot_json(&fmt(&qm))));
        for r in 0..3 {
            let fd = (pp[r] - pm[r]) / (2.0 * h);
            let j_rc = jac[r][j].as_f64().unwrap();
            assert!(
                (fd - j_rc).abs() < 1e-6,
                "J[{r}][{j}] = {j_rc}, finite difference {fd}"
            );
        }
    }
}

#[test]
fn robot_refuses_a_wrong_joint_count() {
    let o = robot("0,0");
    let (_, err) = text(&o);
    assert!(
        !o.status.success() && err.contains("--q has 2 values") && err.contains("7 joints"),
        "{err}"
    );
}

#[test]
fn sim_and_experiment_write_their_outputs() {
    let out = std::env::temp_dir().join(format!("priostack-cli-sim-{}", std::process::id()));
    let o = priostack(&[
        "sim",
        "configs/stacks/proxy_tact.toml",
        "--start",
        "3",
        "--timeout",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (stdout, err) = text(&o);
    // 2 s is too short to finish: a timeout (exit code 5), outputs written.
    assert_eq!(o.status.code(), Some(5), "{err}");
    assert!(err.contains("timeout after 2 s"), "{err}");
    assert!(
        stdout.contains("t_c:") && stdout.contains("mean ‖e‖:"),
        "{stdout}"
    );
    for ext in ["png", "svg", "csv"] {
        let f = out.join(format!("proxy_tact_start3_seed1.{ext}"));
        assert!(
            f.metadata().map(|m| m.len() > 100).unwrap_or(false),
            "{} written",
            f.display()
        );
    }
    let csv = std::fs::read_to_string(out.join("proxy_tact_start3_seed1.csv")).unwrap();
    assert!(csv.lines().count() > 150, "2 s at 100 Hz recorded");

    let json = out.join("runs.json");
    let o = priostack(&[
        "experiment",
        "--starts",
        "3",
        "--reps",
        "2",
        "--timeout",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let (stdout, err) = text(&o);
    assert_eq!(o.status.code(), Some(5), "1 s runs time out: {err}");
    assert!(
        stdout.contains("| 3 | proxy_tact |") && stdout.contains("| 3 | tact |"),
        "{stdout}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let runs = doc["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    for key in [
        "stack", "start", "rep", "seed", "t", "t_c", "mean_e", "success",
    ] {
        assert!(
            runs.iter().all(|r| !r[key].is_null()),
            "every run has `{key}`"
        );
    }
    assert!(out.join("table.md").is_file() && out.join("table.csv").is_file());
}

#[test]
fn run_paces_the_stack_and_reports_cycle_statistics() {
    let o = priostack(&[
        "run",
        "--listen",
        LOOPBACK_ANY_PORT,
        "configs/stacks/tact.toml",
        "--in-process",
        "--seconds",
        "0.3",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let cycles: u64 = out
        .lines()
        .find_map(|l| {
            l.strip_prefix("ran ")
                .and_then(|r| r.split_whitespace().next())
                .and_then(|n| n.parse().ok())
        })
        .unwrap_or_else(|| panic!("no cycle count in {out}"));
    // Simulated time is exact whatever the machine's punctuality: 0.3 s at 1 kHz.
    assert_eq!(cycles, 301, "{out}");
    assert!(
        out.contains("cycle time: p50") && out.contains("status: Running"),
        "{out}"
    );
}

#[test]
fn a_scene_with_other_waypoints_than_the_stack_visits_is_refused_naming_both() {
    // The UR5 scene has its own waypoints; proxy_tact.toml visits pick_place's.
    for cmd in [
        &["sim", "configs/stacks/proxy_tact.toml"][..],
        &["experiment", "--stacks", "configs/stacks/proxy_tact.toml"][..],
        &[
            "run",
            "--listen",
            LOOPBACK_ANY_PORT,
            "--in-process",
            "configs/stacks/proxy_tact.toml",
            "--seconds",
            "1",
        ][..],
    ] {
        let mut args = cmd.to_vec();
        args.extend(["--scene", "configs/scenes/ur5_pick_place.toml"]);
        let o = priostack(&args);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{cmd:?}: {out}{err}");
        assert!(
            err.contains("task `trajectory`")
                && err.contains("pick_place.toml#waypoint")
                && err.contains("configs/scenes/ur5_pick_place.toml has other `waypoint` entries"),
            "{cmd:?}: {err}"
        );
    }
    // A scene with other clutter on the same path is fine (panda_free.toml:
    // pick_place.toml's waypoints and starts without the boxes), and so is
    // the scene the stack names.
    for scene in [
        "configs/scenes/panda_free.toml",
        "configs/scenes/pick_place.toml",
    ] {
        let o = priostack(&[
            "run",
            "--listen",
            LOOPBACK_ANY_PORT,
            "--in-process",
            "configs/stacks/proxy_tact.toml",
            "--seconds",
            "0.2",
            "--scene",
            scene,
        ]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{scene}: {out}{err}");
    }
}

#[test]
fn a_bad_foxglove_address_or_rate_or_a_taken_port_is_refused_naming_it() {
    for (args, expect) in [
        (
            &["--foxglove", "localhost:http"][..],
            "--foxglove \"localhost:http\": the port is not a number",
        ),
        (&["--foxglove", "::1"][..], "put an IPv6 host in brackets"),
        (
            &["--foxglove-rate", "0"][..],
            "--foxglove-rate 0: must be a positive number",
        ),
    ] {
        let mut a = vec!["sim", "configs/stacks/proxy_tact.toml", "--timeout", "1"];
        a.extend_from_slice(args);
        let o = priostack(&a);
        let (_, err) = text(&o);
        assert!(
            !o.status.success() && err.contains(expect),
            "{args:?}: {err}"
        );
    }
    // A port another program holds: the server's error names the address.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = priostack(&[
        "run",
        "--in-process",
        "configs/stacks/proxy_tact.toml",
        "--seconds",
        "1",
        "--foxglove",
        &addr,
    ]);
    let (_, err) = text(&o);
    assert!(
        !o.status.success()
            && err.contains(&format!("the Foxglove server on {addr} did not start")),
        "{err}"
    );
}
