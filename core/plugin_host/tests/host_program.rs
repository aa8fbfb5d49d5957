//! The `priostack-plugin-host` program on its own, as a controller that is
//! not priostack's (or a confused user) might start it: whatever it is
//! given, it answers one status line and exits non-zero, never hangs.

use std::io::Write;
use std::process::{Command, Stdio};

fn host() -> Command {
    Command::new(env!("CARGO_BIN_EXE_priostack-plugin-host"))
}

/// Start the host with `args`, write `stdin`, return (exit code, stdout, stderr).
fn answer(args: &[&str], stdin: &str) -> (i32, String, String) {
    let mut child = host()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the host program starts");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write stdin");
    let out = child.wait_with_output().expect("the host exits");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const ARGS: [&str; 10] = [
    "--stack",
    "/nonexistent/stack.toml",
    "--task",
    "0",
    "--plugin",
    "/nonexistent/lib.so",
    "--service",
    "priostack/test/host-program",
    "--memory-mb",
    "256",
];

#[test]
fn a_stack_that_is_not_one_is_refused_on_one_line_with_its_location() {
    let (code, out, _) = answer(&ARGS, "this is = not [ toml");
    assert_eq!(code, 2, "{out}");
    assert_eq!(out.lines().count(), 1, "{out:?}");
    assert!(
        out.starts_with("error /nonexistent/stack.toml:1:"),
        "{out:?}"
    );
}

#[test]
fn a_task_index_past_the_stack_is_refused() {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/robots/panda.urdf"
    );
    let stack = format!(
        "[robot]\nurdf = {urdf:?}\nbase = \"panda_link0\"\ntip = \"panda_tcp\"\n[[task]]\nname = \"t\"\nplugin = \"p\"\n[output]\ntransport = \"sim\"\ntopic = \"c\"\n"
    );
    let mut args = ARGS;
    args[3] = "7";
    let (code, out, _) = answer(&args, &stack);
    assert_eq!(code, 2);
    assert_eq!(out, "error the stack has no task #7\n");
}

#[test]
fn missing_arguments_are_a_usage_error() {
    let (code, out, err) = answer(&["--task", "0"], "");
    assert_eq!(code, 2, "{out}{err}");
    assert!(err.contains("--stack"), "{err}");
}
