//! The plugin authoring kit end to end: a generated template (Rust and C)
//! builds, passes its own test and loads through the host; the out-of-tree
//! example crate builds with Cargo on its own and `priostack check` loads
//! it; the second robot's stack runs to completion in `priostack sim`; the
//! shipped stacks of the new plugins check.
//!
//! Out-of-tree builds share one target folder next to this build's
//! (`target/oot`), so reruns are incremental; `--offline` works because every
//! dependency is already in Cargo's registry cache.

use priostack_testkit::Conformance;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{plugin_dirs_with, repo};

fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

/// `target/oot`, shared by the out-of-tree builds.
fn oot_target() -> PathBuf {
    profile_dir().parent().unwrap().join("oot")
}

fn priostack(args: &[&str], plugin_path: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_priostack"))
        .args(args)
        .current_dir(repo())
        .env("PRIOSTACK_PLUGIN_PATH", plugin_path)
        .output()
        .expect("run priostack")
}

fn ok(o: &Output, what: &str) -> String {
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "{what} failed:\n{out}\n{err}");
    out
}

fn cargo(manifest_dir: &Path, args: &[&str]) -> Output {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    Command::new(cargo)
        .args(args)
        .args(["--offline", "--target-dir"])
        .arg(oot_target())
        .current_dir(manifest_dir)
        // The outer build's settings must not leak into the lab's build.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .output()
        .expect("run cargo")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn new_plugin_templates_build_pass_their_tests_and_load() {
    let tmp = temp_dir("new-plugin");
    // Rust.
    let dir = tmp.join("my_task");
    let out = ok(
        &priostack(
            &["new-plugin", "my_task", "--dir", dir.to_str().unwrap()],
            "",
        ),
        "new-plugin rust",
    );
    assert!(out.contains("wrote Rust plugin `my_task`"), "{out}");
    // `build` puts the cdylib in target/oot/debug (`test` leaves it in deps/).
    ok(
        &cargo(&dir, &["build"]),
        "cargo build of the generated crate",
    );
    let o = cargo(&dir, &["test"]);
    let log = ok(&o, "cargo test of the generated crate") + &String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("2 passed"), "{log}");
    let lib = oot_target().join("debug").join(format!(
        "{}my_task{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    let r = Conformance::new(&lib)
        .params("gain = 1.0\njoint = \"panda_joint2\"\ntarget = 0.1")
        .assert();
    assert_eq!((r.name.as_str(), r.version.as_str()), ("my_task", "0.1.0"));
    // Its stack loads it.
    let libdir = lib.parent().unwrap();
    let out = ok(
        &priostack(
            &["check", dir.join("stack.toml").to_str().unwrap()],
            &plugin_dirs_with(&[libdir]),
        ),
        "check of the template's stack",
    );
    assert!(out.contains("my_task"), "{out}");

    // C.
    let dir = tmp.join("c_task");
    ok(
        &priostack(
            &[
                "new-plugin",
                "c_task",
                "--lang",
                "c",
                "--dir",
                dir.to_str().unwrap(),
            ],
            "",
        ),
        "new-plugin c",
    );
    let make = Command::new("make")
        .arg("test")
        .current_dir(&dir)
        .output()
        .expect("run make");
    let out = ok(&make, "make test of the generated C project");
    assert!(out.contains("ok"), "{out}");
    let r = Conformance::new(dir.join("libc_task.so"))
        .params("gain = 1.0\njoint = 2\ntarget = -0.2")
        .assert();
    assert_eq!(r.name, "c_task");

    // Refusals.
    let o = priostack(&["new-plugin", "Bad-Name"], "");
    assert!(!o.status.success());
    let o = priostack(&["new-plugin", "again", "--dir", dir.to_str().unwrap()], "");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not empty"),
        "refuses to overwrite"
    );
}

#[test]
fn out_of_tree_lab_plugin_builds_and_checks() {
    let lab = repo().join("examples/lab_plugin");
    ok(
        &cargo(&lab, &["build"]),
        "cargo build of examples/lab_plugin",
    );
    let o = cargo(&lab, &["test"]);
    let log = ok(&o, "cargo test of examples/lab_plugin") + &String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("1 passed"), "{log}");
    let libdir = oot_target().join("debug");
    let out = ok(
        &priostack(
            &["check", "examples/lab_plugin/stack.toml"],
            &plugin_dirs_with(&[&libdir]),
        ),
        "priostack check examples/lab_plugin/stack.toml",
    );
    assert!(
        out.contains("conveyor_plane") && out.contains("lab_tcp_x") && out.contains("0.2.0"),
        "{out}"
    );
}

/// `examples/embed_rust`, a lab's own program with its own in-memory robot,
/// builds out of tree against the engine and runs the paper's stack through
/// the engine's `ControlLoop` for 5 s of simulated time.
#[test]
fn embed_rust_example_runs_the_paper_stack_through_the_control_loop() {
    let dir = repo().join("examples/embed_rust");
    ok(
        &cargo(&dir, &["build", "--locked"]),
        "cargo build of examples/embed_rust",
    );
    let exe = oot_target().join("debug/embed_rust");
    let o = Command::new(&exe)
        .args(["configs/stacks/proxy_tact.toml", "5"])
        .current_dir(repo())
        .env("PRIOSTACK_PLUGIN_PATH", plugin_dirs_with(&[]))
        .output()
        .expect("run embed_rust");
    let out = ok(&o, "examples/embed_rust");
    println!("{out}");
    // 1 kHz for 5 s of simulated time: cycles at t = 0 .. 5 s inclusive.
    assert!(
        out.contains("5001 cycles, 5.000 s simulated, end: time_limit, status: Running"),
        "{out}"
    );
    let q_line = out.lines().find(|l| l.starts_with("q = ")).unwrap();
    assert_ne!(
        q_line, "q = [1.3, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]",
        "the arm moved"
    );
    assert!(
        out.contains("sample age at command (joints): p50 0.00 ms"),
        "{out}"
    );
}

#[test]
fn ur5_stack_runs_to_completion_in_sim() {
    let out_dir = temp_dir("ur5-sim");
    let out = ok(
        &priostack(
            &[
                "sim",
                "configs/stacks/ur5_trajectory_posture.toml",
                "--scene",
                "configs/scenes/ur5_pick_place.toml",
                "--timeout",
                "120",
                "--out",
                out_dir.to_str().unwrap(),
            ],
            &plugin_dirs_with(&[]),
        ),
        "priostack sim of the UR5 stack",
    );
    assert!(out.contains("success:    true"), "{out}");
    // S → A → B → C → S: four waypoints reached.
    assert!(out.contains("waypoints:  4"), "{out}");
    assert!(
        out_dir
            .join("ur5_trajectory_posture_start1_seed1.csv")
            .is_file()
    );
}

#[test]
fn stacks_of_the_new_plugins_check() {
    for (stack, tasks) in [
        (
            "configs/stacks/ur5_trajectory_posture.toml",
            &["joint_limits", "trajectory", "posture"][..],
        ),
        (
            "configs/stacks/panda_orientation.toml",
            &["joint_limits", "trajectory", "orientation", "posture"][..],
        ),
        (
            "configs/stacks/panda_keepout.toml",
            &["keepout", "trajectory", "posture"][..],
        ),
    ] {
        let out = ok(&priostack(&["check", stack], &plugin_dirs_with(&[])), stack);
        for t in tasks {
            assert!(out.contains(t), "{stack}: {t} missing in\n{out}");
        }
    }
}

#[test]
fn panda_stacks_of_the_new_plugins_run_to_completion_in_sim() {
    let out_dir = temp_dir("panda-new-sim");
    for stack in [
        "configs/stacks/panda_orientation.toml",
        "configs/stacks/panda_keepout.toml",
    ] {
        let out = ok(
            &priostack(
                &[
                    "sim",
                    stack,
                    "--scene",
                    "configs/scenes/panda_free.toml",
                    "--start",
                    "3",
                    "--timeout",
                    "120",
                    "--out",
                    out_dir.to_str().unwrap(),
                ],
                &plugin_dirs_with(&[]),
            ),
            stack,
        );
        assert!(
            out.contains("success:    true") && out.contains("waypoints:  4"),
            "{stack}: {out}"
        );
    }
}
