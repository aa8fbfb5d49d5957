//! The Foxglove view from outside (`docs/FOXGLOVE.md`): recordings decoded
//! by Python `mcap` + `mcap-protobuf-support` against `priostack robot`, and
//! the live server of `run`, `sim` and `sim-robot` through a WebSocket client
//! written from the protocol (`examples/foxglove/ws_client.py`, `websockets`
//! from PyPI).

use super::{free_port, priostack, python, repo, start, temp_dir, text};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_priostack")
}

/// `check_recording.py` on `rec` with `expect` flags: its JSON summary.
fn check_recording(rec: &Path, expect: &[&str]) -> Value {
    let o = Command::new(python())
        .arg(repo().join("examples/foxglove/check_recording.py"))
        .arg(rec)
        .args(["--priostack", bin()])
        .args(expect)
        .output()
        .unwrap();
    let v: Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}\n{}", text(&o)));
    assert!(o.status.success() && v["ok"] == true, "{}", text(&o));
    v
}

fn replay_is_bit_identical(rec: &Path) {
    let o = priostack().arg("replay").arg(rec).output().unwrap();
    assert!(
        o.status.success()
            && String::from_utf8_lossy(&o.stdout).contains("all commands bit-identical"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_sim_recording_opens_with_the_arm_where_priostack_robot_puts_it_and_replays() {
    let dir = temp_dir("fg-sim");
    let rec = dir.join("proxy_tact.mcap");
    let o = priostack()
        .args([
            "sim",
            "configs/stacks/proxy_tact.toml",
            "--start",
            "2",
            "--out",
        ])
        .arg(&dir)
        .arg("--record")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let v = check_recording(
        &rec,
        &["--expect-obstacles", "--expect-contacts", "--expect-boxes"],
    );
    assert!(v["tf"]["max_error"].as_f64().unwrap() <= 1e-9, "{v}");
    assert_eq!(v["tf"]["tof_frames"].as_array().unwrap().len(), 8, "{v}");
    for fate in ["0", "2", "3", "4"] {
        assert!(
            v["points"]["by_fate"][fate].as_u64() > Some(0),
            "fate {fate}: {v}"
        );
    }
    assert_eq!(v["scene_boxes"], 3, "{v}");
    replay_is_bit_identical(&rec);
    // The README's picture comes from a recording like this one.
    let png = dir.join("frame.png");
    let o = Command::new(python())
        .arg(repo().join("scripts/foxglove_picture.py"))
        .arg(&rec)
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let pic: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        pic["contact_arrows"].as_u64() >= Some(1) && pic["points"].as_u64() > Some(0),
        "{pic}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let simulated = v["tf"]["checked_times"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .as_f64()
        .unwrap()
        / 1e9;
    println!(
        "{:.1} MB for {simulated:.1} s simulated: {:.1} MB per simulated minute",
        std::fs::metadata(&rec).unwrap().len() as f64 / 1e6,
        std::fs::metadata(&rec).unwrap().len() as f64 / 1e6 / simulated * 60.0
    );
}

#[test]
fn a_run_recording_carries_the_view_from_its_writer_thread_and_replays() {
    let dir = temp_dir("fg-run");
    let rec = dir.join("run.mcap");
    let o = priostack()
        .args([
            "run",
            "--in-process",
            "configs/stacks/proxy_tact.toml",
            "--start",
            "2",
        ])
        .args(["--seconds", "5", "--record"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let v = check_recording(&rec, &["--expect-obstacles"]);
    // 30 Hz of 5 s, give or take the first and the last.
    let tf = v["topics"]["/tf"].as_u64().unwrap();
    assert!((140..=160).contains(&tf), "{tf} transforms: {v}");
    replay_is_bit_identical(&rec);
}

/// Wait until something listens on `port`.
fn wait_for_port(port: u16, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "{what}: nothing listens on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `ws_client.py` against `port`: its JSON summary.
fn ws_client(port: u16, topics: &[&str], messages: u32, extra: &[&str]) -> (Value, Output) {
    let mut c = Command::new(python());
    c.arg(repo().join("examples/foxglove/ws_client.py"))
        .arg(format!("ws://127.0.0.1:{port}"))
        .args(["--messages", &messages.to_string(), "--timeout", "60"])
        .args(extra);
    for t in topics {
        c.args(["--topic", t]);
    }
    let o = c.output().unwrap();
    let v =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}\n{}", super::text(&o)));
    (v, o)
}

#[test]
fn the_live_views_of_run_sim_and_sim_robot_answer_a_websocket_client() {
    // `run`: transforms of every link, the ToF cloud, obstacles, a task's
    // numbers, the URDF and its meshes, and nothing else from the disk.
    let port = free_port();
    let run = start(
        {
            let mut c = priostack();
            c.args([
                "run",
                "--in-process",
                "configs/stacks/proxy_tact.toml",
                "--start",
                "2",
            ])
            .args([
                "--seconds",
                "40",
                "--foxglove",
                &format!("127.0.0.1:{port}"),
            ]);
            c
        },
        "priostack run --foxglove",
    );
    wait_for_port(port, "run");
    let mesh = "package://franka_description/meshes/collision/link0.stl";
    let (v, o) = ws_client(
        port,
        &[
            "/tf",
            "/priostack/tof/tof",
            "/priostack/obstacles",
            "/priostack/task/avoid",
            "/robot_description",
            "/priostack/monitor",
        ],
        2,
        &["--asset", mesh],
    );
    assert!(o.status.success() && v["ok"] == true, "{}", text(&o));
    assert_eq!(
        v["server"]["capabilities"],
        serde_json::json!(["time", "assets"]),
        "{v}"
    );
    let frames = v["topics"]["/tf"]["child_frame_ids"].as_array().unwrap();
    for f in [
        "panda_link1",
        "panda_link7",
        "panda_tcp",
        "tof/tof/0",
        "tof/tof/7",
    ] {
        assert!(frames.iter().any(|x| x == f), "{f} in {frames:?}");
    }
    assert_eq!(v["topics"]["/priostack/tof/tof"]["last_points"], 512, "{v}");
    let stl =
        std::fs::read(repo().join("configs/robots/franka_description/meshes/collision/link0.stl"))
            .unwrap();
    assert_eq!(v["asset"]["status"], "ok", "{v}");
    assert_eq!(v["asset"]["bytes"].as_u64(), Some(stl.len() as u64), "{v}");
    let (v, _) = ws_client(port, &[], 1, &["--asset", "file:///etc/passwd"]);
    assert_eq!(v["asset"]["status"], "error", "{v}");
    assert!(
        v["asset"]["error"]
            .as_str()
            .unwrap()
            .contains("not a mesh of the stack's URDF"),
        "{v}"
    );
    drop(run);

    // `sim`: paced to real time while a viewer may watch.
    let port = free_port();
    let sim = start(
        {
            let mut c = priostack();
            c.args([
                "sim",
                "configs/stacks/proxy_tact.toml",
                "--timeout",
                "40",
                "--out",
            ])
            .arg(temp_dir("fg-live-sim"))
            .args(["--foxglove", &format!("127.0.0.1:{port}")]);
            c
        },
        "priostack sim --foxglove",
    );
    wait_for_port(port, "sim");
    let (v, o) = ws_client(
        port,
        &["/tf", "/priostack/scene", "/priostack/contacts"],
        2,
        &[],
    );
    assert!(o.status.success() && v["ok"] == true, "{}", text(&o));
    assert!(
        v["topics"]["/priostack/scene"]["last_entities"].as_u64() == Some(3),
        "{v}"
    );
    drop(sim);

    // `sim-robot` (no controller): the plant's arm, boxes and raw returns.
    let dir = temp_dir("fg-live-robot");
    let stack = super::stack_variant(
        &dir,
        "proxy_tact.toml",
        &format!("fg{}", std::process::id()),
        "iceoryx2",
    );
    let port = free_port();
    let robot = start(
        {
            let mut c = priostack();
            c.args(["sim-robot", "--stack"]).arg(&stack).args([
                "--seconds",
                "40",
                "--foxglove",
                &format!("127.0.0.1:{port}"),
            ]);
            c
        },
        "priostack sim-robot --foxglove",
    );
    wait_for_port(port, "sim-robot");
    let (v, o) = ws_client(
        port,
        &["/tf", "/priostack/tof/tof", "/priostack/scene"],
        2,
        &[],
    );
    assert!(o.status.success() && v["ok"] == true, "{}", text(&o));
    assert_eq!(v["topics"]["/priostack/tof/tof"]["last_points"], 512, "{v}");
    let frames = v["topics"]["/tf"]["child_frame_ids"].as_array().unwrap();
    assert!(frames.iter().any(|x| x == "tof/tof/3"), "{frames:?}");
    drop(robot);
}
