//! What `priostack` does when a stranger's plugin misbehaves, as a user sees
//! it: exit codes, messages (each said once, naming the task and plugin),
//! the stall watchdog, and SIGINT/SIGTERM. The hostile plugins come from
//! tests/hostile/hostile.c.

mod common;
#[path = "../../../tests/hostile/mod.rs"]
mod hostile;

use common::{LOOPBACK_ANY_PORT, priostack, priostack_command, repo, stack_variant, text};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The directory of this build's plugin libraries.
fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

/// The paper's stack plus the hostile plugin of `fault`, written into `dir`.
fn stack_with(dir: &Path, fault: &str, plugins: &str, on_error: &str, after: u32) -> PathBuf {
    stack_with_extra(dir, fault, plugins, on_error, after, "")
}

/// [`stack_with`], with `extra` lines in the hostile task's entry.
fn stack_with_extra(
    dir: &Path,
    fault: &str,
    plugins: &str,
    on_error: &str,
    after: u32,
    extra: &str,
) -> PathBuf {
    let lib = hostile::build(&repo(), dir, fault);
    let text = hostile::paper_stack(
        &repo(),
        &plugin_dir(),
        plugins,
        &hostile::task(&lib, on_error, after, extra),
    );
    let path = dir.join(format!("{fault}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn code(o: &Output) -> i32 {
    o.status.code().unwrap_or(-1)
}

fn sim(stack: &Path, dir: &Path, timeout: &str) -> Output {
    priostack(&[
        "sim",
        stack.to_str().unwrap(),
        "--timeout",
        timeout,
        "--out",
        dir.join("out").to_str().unwrap(),
    ])
}

const ISOLATED: &str = "isolation = \"process\"\ndeadline_ms = 200\n";

#[test]
fn sim_exits_3_after_a_safe_stop_for_an_isolated_crash_and_says_why_once() {
    let dir = temp_dir("sim-segv");
    let o = sim(&stack_with(&dir, "segv", ISOLATED, "stop", 300), &dir, "3");
    let (out, err) = text(&o);
    assert_eq!(code(&o), 3, "{out}{err}");
    let why =
        "task `stranger` (plugin hostile_segv 0.1.0, isolated): its process was killed by SIGSEGV";
    assert!(
        out.contains(&format!("failure:    safe stop: {why}")),
        "{out}"
    );
    assert!(err.contains("(exit code 3)"), "{err}");
    assert_eq!(err.matches(why).count(), 1, "said once on stderr: {err}");
}

#[test]
fn sim_exits_4_when_it_finished_without_a_dropped_task() {
    let dir = temp_dir("sim-drop");
    // The drop happens early; the short reach still completes without it.
    let lib = hostile::build(&repo(), &dir, "error");
    let body = hostile::paper_stack(
        &repo(),
        &plugin_dir(),
        "",
        &hostile::task(&lib, "drop_task", 10, ""),
    )
    .replace("pick_place.toml#waypoint", "short_reach.toml#waypoint");
    let stack = dir.join("drop.toml");
    std::fs::write(&stack, body).unwrap();
    let o = sim(&stack, &dir, "120");
    let (out, err) = text(&o);
    assert_eq!(code(&o), 4, "{out}{err}");
    assert!(out.contains("success:    true"), "{out}");
    assert!(err.contains("without task `stranger`"), "{err}");
}

#[test]
fn sim_exits_5_on_its_timeout() {
    let dir = temp_dir("sim-timeout");
    let o = sim(&repo().join("configs/stacks/proxy_tact.toml"), &dir, "1");
    let (out, err) = text(&o);
    assert_eq!(code(&o), 5, "{out}{err}");
    assert!(err.contains("timeout after 1 s"), "{err}");
}

#[test]
fn an_in_process_hang_is_ended_by_the_stall_watchdog_in_sim_and_run() {
    let dir = temp_dir("hang");
    let stack = stack_with(&dir, "hang", "", "stop", 300);
    let said = "stalled in task `stranger` (plugin hostile_hang 0.1.0)";
    let o = sim(&stack, &dir, "3");
    let (out, err) = text(&o);
    assert_eq!(code(&o), 70, "{out}{err}");
    assert!(err.contains(said), "{err}");
    // Real time, in process: the default stall deadline (100 ms at 1 kHz).
    // Overruns of a loaded machine must not end the run before the hang.
    let tolerant = dir.join("hang-tolerant.toml");
    let base = std::fs::read_to_string(&stack).unwrap();
    std::fs::write(
        &tolerant,
        format!("{base}\n[limits]\nmax_overruns = 1000000\n"),
    )
    .unwrap();
    let o = priostack(&[
        "run",
        "--listen",
        LOOPBACK_ANY_PORT,
        "--in-process",
        tolerant.to_str().unwrap(),
        "--seconds",
        "5",
    ]);
    let (out, err) = text(&o);
    assert_eq!(code(&o), 70, "{out}{err}");
    assert!(
        err.contains(said) && err.contains("cycle 301 stalled"),
        "{err}"
    );
}

#[test]
fn overruns_in_real_time_name_the_slow_task() {
    let dir = temp_dir("slow");
    let stack = stack_with(&dir, "slow", "", "stop", 100);
    let json = dir.join("run.json");
    let o = priostack(&[
        "run",
        "--listen",
        LOOPBACK_ANY_PORT,
        "--in-process",
        stack.to_str().unwrap(),
        "--seconds",
        "5",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert_eq!(code(&o), 3, "{out}{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let reason = v["stop_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("consecutive cycle overruns")
            && reason.contains(
                "slowest task of the cycle before: task `stranger` (plugin hostile_slow 0.1.0)"
            ),
        "{reason}"
    );
}

#[test]
fn an_oversize_shape_is_refused_by_check_in_both_modes() {
    let dir = temp_dir("huge");
    for plugins in ["", ISOLATED] {
        let stack = stack_with(&dir, "huge_shape", plugins, "stop", 0);
        let o = priostack(&["check", stack.to_str().unwrap()]);
        let (out, err) = text(&o);
        assert_eq!(code(&o), 1, "{out}{err}");
        let why = "plugin hostile_huge_shape 0.1.0): invalid shape: max_rows = 4294967295 exceeds the host's limit of 4096 rows per task";
        assert_eq!(
            err.matches(why).count(),
            1,
            "said once ({plugins:?}): {err}"
        );
        assert!(
            err.starts_with(&format!("error: {}:", stack.display())),
            "{err}"
        );
    }
}

#[test]
fn a_missing_plugin_is_reported_once() {
    let dir = temp_dir("missing");
    let body = hostile::paper_stack(
        &repo(),
        &plugin_dir(),
        "",
        "[[task]]\nname = \"ghost\"\nplugin = \"no_such_plugin\"\n",
    );
    let stack = dir.join("missing.toml");
    std::fs::write(&stack, body).unwrap();
    let o = priostack(&["check", stack.to_str().unwrap()]);
    let (_, err) = text(&o);
    assert_eq!(code(&o), 1, "{err}");
    assert_eq!(
        err.matches("plugin `no_such_plugin` not found").count(),
        1,
        "{err}"
    );
}

/// Start `args`, wait until stdout has a line containing `ready`, send
/// `signal`, and return the output.
fn signalled(args: &[&str], ready: &str, signal: i32) -> Output {
    use std::io::{BufRead, BufReader};
    let mut child = priostack_command()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let ready = ready.to_owned();
    let reader = std::thread::spawn(move || {
        let mut lines = Vec::new();
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains(&ready) {
                let _ = tx.send(());
            }
            lines.push(line);
        }
        lines.join("\n")
    });
    rx.recv_timeout(Duration::from_secs(120))
        .expect("the program got going");
    // Let it run a little before the signal.
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, signal) };
    let mut out = child.wait_with_output().unwrap();
    out.stdout = reader.join().unwrap().into_bytes();
    out
}

#[test]
fn sigint_to_run_is_a_safe_stop_a_report_and_130() {
    let stack = repo().join("configs/stacks/proxy_tact.toml");
    let o = signalled(
        &[
            "run",
            "--listen",
            LOOPBACK_ANY_PORT,
            "--in-process",
            stack.to_str().unwrap(),
            "--seconds",
            "60",
        ],
        "running",
        libc::SIGINT,
    );
    let (out, err) = text(&o);
    assert_eq!(code(&o), 130, "{out}{err}");
    assert!(
        out.contains("status: Stopped") && out.contains("stop reason: stop requested"),
        "{out}"
    );
    assert!(err.contains("SIGINT: safe stop"), "{err}");
}

#[test]
fn sigterm_to_sim_is_a_safe_stop_and_143() {
    let dir = temp_dir("sigterm-sim");
    // `sim` prints nothing until it ends; start it and signal it after a second.
    let child = priostack_command()
        .args([
            "sim",
            repo()
                .join("configs/stacks/proxy_tact.toml")
                .to_str()
                .unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let o = child.wait_with_output().unwrap();
    let (out, err) = text(&o);
    assert_eq!(code(&o), 143, "{out}{err}");
    assert!(out.contains("failure:    stop requested"), "{out}");
}

#[test]
fn sigterm_to_sim_robot_brakes_the_arm_to_rest_and_143() {
    // Topics of its own, so that no other test's services are touched.
    let dir = temp_dir("sigterm-robot");
    let prefix = format!("sigrobot{}", std::process::id());
    let path = stack_variant(&dir, "proxy_tact.toml", &prefix, "iceoryx2");
    let o = signalled(
        &[
            "sim-robot",
            "--stack",
            path.to_str().unwrap(),
            "--transport",
            "iceoryx2",
            "--seconds",
            "60",
        ],
        "sim-robot:",
        libc::SIGTERM,
    );
    let (out, err) = text(&o);
    assert_eq!(code(&o), 143, "{out}{err}");
    assert!(
        out.contains("stopped by a signal, the arm braked to rest"),
        "{out}{err}"
    );
}

#[test]
fn a_run_whose_plugin_wrote_into_what_it_was_lent_replays_bit_for_bit() {
    // The recording holds what the sensors sent, not what a plugin scribbled
    // over: replay reproduces every command, the fault and the drop included.
    let dir = temp_dir("lent-replay");
    let stack = stack_with_extra(
        &dir,
        "write_lent",
        "",
        "drop_task",
        300,
        "uses = [\"skin\"]\n",
    );
    let file = dir.join("run.mcap");
    let o = priostack(&[
        "sim",
        stack.to_str().unwrap(),
        "--timeout",
        "1",
        "--record",
        file.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    // Dropped at cycle 300 and timed out at 1 s: exit 5 (timeout).
    assert_eq!(code(&o), 5, "{out}{err}");
    assert!(
        err.contains("timeout after 1 s; task `stranger` (dropped after a fault)"),
        "{err}"
    );
    let o = priostack(&["replay", file.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.contains("all commands bit-identical"), "{out}");
}
