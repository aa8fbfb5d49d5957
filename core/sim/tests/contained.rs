//! Contained plugins: hostile C plugins (tests/hostile/hostile.c, written
//! against the C header alone) added to the paper's stack, run in lockstep
//! with the simulator, in process and isolated (`isolation = "process"`).
//! Every fault ends in a refusal, a safe stop that decelerates within the
//! acceleration limits, or the task dropped while the rest runs on; the
//! runtime keeps stepping and names the plugin.

mod common;
#[path = "../../../tests/hostile/mod.rs"]
mod hostile;

use common::{plugin_dir, repo, temp_dir};
use priostack_engine::config::Stack;
use priostack_engine::cycle::{BuildError, Fault, OutputFault, ProcessFault, Runtime, Status};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use std::path::{Path, PathBuf};

fn hostile(dir: &Path, fault: &str) -> PathBuf {
    hostile::build(&repo(""), dir, fault)
}

/// The paper's stack with `plugins` and a fourth `task`, written into `dir`.
fn paper_stack(dir: &Path, plugins: &str, task: &str) -> Stack {
    let path = dir.join("stack.toml");
    std::fs::write(
        &path,
        hostile::paper_stack(&repo(""), &plugin_dir(), plugins, task),
    )
    .unwrap();
    Stack::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A fourth task running the hostile plugin of `fault` after `after` updates.
fn stranger(dir: &Path, fault: &str, on_error: &str, after: u32) -> String {
    hostile::task(&hostile(dir, fault), on_error, after, "")
}

/// The isolation every test uses: a deadline with room for a loaded CI
/// machine, a small address space so that a leak shows within a second.
const ISOLATED: &str = "isolation = \"process\"\ndeadline_ms = 200\nmemory_mb = 256\n";

fn lockstep(rt: Runtime) -> Lockstep {
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    Lockstep::new(rt, scene, 0, SimConfig::default()).unwrap()
}

/// What a run of `cycles` lockstep periods produced.
struct Run {
    ls: Lockstep,
    /// Cycle at which the runtime left `Running`, if it did.
    stopped_at: Option<u64>,
    /// Largest per-cycle command change relative to the acceleration limit
    /// (≤ 1 means within it).
    worst_acceleration: f64,
}

/// Step `cycles` times; every command must be finite and within the
/// acceleration limits of the previous one.
fn run(rt: Runtime, cycles: u64) -> Run {
    let mut ls = lockstep(rt);
    let (qdd, dt) = (ls.runtime.limits().qdd_max.clone(), ls.runtime.dt());
    let mut last = vec![0.0; qdd.len()];
    let mut worst: f64 = 0.0;
    let mut stopped_at = None;
    for c in 0..cycles {
        let info = ls.step().unwrap();
        let cmd = ls.runtime.command();
        assert!(cmd.iter().all(|v| v.is_finite()), "cycle {c}: {cmd:?}");
        for j in 0..cmd.len() {
            worst = worst.max((cmd[j] - last[j]).abs() / (qdd[j] * dt));
        }
        last.copy_from_slice(cmd);
        if info.status != Status::Running && stopped_at.is_none() {
            stopped_at = Some(c);
        }
    }
    Run {
        ls,
        stopped_at,
        worst_acceleration: worst,
    }
}

fn describe(rt: &Runtime) -> String {
    rt.stop_reason()
        .or(rt.last_fault())
        .map(|f| rt.describe_fault(&f))
        .unwrap_or_default()
}

/// `fault`'s plugin isolated with `on_error = "stop"`: a safe stop for
/// `expect`, decelerating within limits to zero, the plugin named.
fn isolated_stop(fault: &str, expect: impl Fn(&Fault) -> bool, words: &str) {
    isolated_stop_within(fault, expect, words, 10);
}

/// [`isolated_stop`], the stop beginning within `within` cycles of the
/// misbehaviour.
fn isolated_stop_within(fault: &str, expect: impl Fn(&Fault) -> bool, words: &str, within: u64) {
    let dir = temp_dir(&format!("contained-{fault}"));
    let stack = paper_stack(&dir, ISOLATED, &stranger(&dir, fault, "stop", 300));
    let rt = priostack_plugin_host::runtime(stack).unwrap_or_else(|e| panic!("{e}"));
    let r = run(rt, 1500);
    let rt = &r.ls.runtime;
    let reason = rt.stop_reason().expect("a safe stop");
    assert!(expect(&reason), "{fault}: stopped for {reason:?}");
    let text = describe(rt);
    assert!(
        text.contains(&format!("plugin hostile_{fault} 0.1.0, isolated")) && text.contains(words),
        "{fault}: `{text}`"
    );
    let at = r.stopped_at.expect("stopped");
    assert!(
        (300..300 + within).contains(&at),
        "{fault}: stopped at cycle {at}"
    );
    assert!(
        r.worst_acceleration <= 1.0 + 1e-9,
        "{fault}: {}",
        r.worst_acceleration
    );
    assert_eq!(rt.status(), Status::Stopped, "{fault}: the stop completes");
    assert!(rt.command().iter().all(|&v| v == 0.0));
    // The controller kept cycling all along.
    assert_eq!(rt.cycles(), 1500);
}

fn is_process(f: &Fault, what: impl Fn(&ProcessFault) -> bool) -> bool {
    matches!(f, Fault::Process { task: 3, what: w } if what(w))
}

#[test]
fn isolated_abort_is_a_safe_stop_naming_sigabrt() {
    isolated_stop(
        "abort",
        |f| is_process(f, |w| matches!(w, ProcessFault::Signal { signal: 6, .. })),
        "killed by SIGABRT",
    );
}

#[test]
fn isolated_null_dereference_is_a_safe_stop_naming_sigsegv() {
    isolated_stop(
        "segv",
        |f| is_process(f, |w| matches!(w, ProcessFault::Signal { signal: 11, .. })),
        "killed by SIGSEGV",
    );
}

#[test]
fn isolated_exit_is_a_safe_stop_with_its_status() {
    isolated_stop(
        "exit",
        |f| is_process(f, |w| matches!(w, ProcessFault::Exited { code: 3, .. })),
        "exited with status 3",
    );
}

#[test]
fn isolated_infinite_loop_misses_its_deadline_and_is_killed() {
    isolated_stop(
        "hang",
        |f| {
            is_process(
                f,
                |w| matches!(w, ProcessFault::Deadline { waited_us } if *waited_us >= 200_000),
            )
        },
        "no answer within its 200 ms deadline",
    );
}

#[test]
fn isolated_leak_ends_at_its_memory_limit() {
    // 1 MiB per update: about 230 updates to 90 % of 256 MiB.
    isolated_stop_within(
        "leak",
        |f| {
            is_process(
                f,
                |w| matches!(w, ProcessFault::Memory { used_mb } if *used_mb <= 256),
            )
        },
        "of its 256 MiB memory limit",
        400,
    );
}

#[test]
fn isolated_write_into_what_it_was_lent_kills_only_its_own_process() {
    // The request is mapped read-only in the host: the write is a SIGSEGV
    // there, and nothing the controller holds changed.
    isolated_stop(
        "write_lent",
        |f| is_process(f, |w| matches!(w, ProcessFault::Signal { signal: 11, .. })),
        "killed by SIGSEGV",
    );
}

#[test]
fn isolated_overflow_is_caught_by_the_guard_words_in_its_process() {
    isolated_stop(
        "overflow",
        |f| {
            matches!(
                f,
                Fault::TaskOutput {
                    task: 3,
                    what: OutputFault::Overflow
                }
            )
        },
        "Overflow",
    );
}

#[test]
fn isolated_error_text_reaches_the_stop_reason() {
    isolated_stop(
        "error",
        |f| matches!(f, Fault::TaskError { task: 3, .. }),
        "the sensor it needs is not calibrated",
    );
}

#[test]
fn isolated_nan_is_refused_by_the_controller_after_the_copy() {
    isolated_stop(
        "nan",
        |f| {
            matches!(
                f,
                Fault::TaskOutput {
                    task: 3,
                    what: OutputFault::NonFiniteReference
                }
            )
        },
        "NonFiniteReference",
    );
}

#[test]
fn a_huge_shape_is_refused_at_start_naming_the_plugin_in_both_modes() {
    let dir = temp_dir("contained-huge");
    for plugins in ["", ISOLATED] {
        let stack = paper_stack(&dir, plugins, &stranger(&dir, "huge_shape", "stop", 0));
        let err = match priostack_plugin_host::runtime(stack) {
            Ok(_) => panic!("a 2^32-1-row shape must be refused ({plugins:?})"),
            Err(e) => e,
        };
        let text = err.to_string();
        assert!(
            matches!(err, BuildError::Create { .. } | BuildError::Isolated { .. }),
            "{err:?}"
        );
        assert!(
            text.contains("hostile_huge_shape")
                && text.contains("exceeds the host's limit of 4096 rows"),
            "{text}"
        );
    }
}

#[test]
fn isolated_crash_with_drop_task_fades_the_task_out_and_the_stack_runs_on() {
    let dir = temp_dir("contained-drop");
    let stack = paper_stack(&dir, ISOLATED, &stranger(&dir, "segv", "drop_task", 300));
    let rt = priostack_plugin_host::runtime(stack).unwrap();
    let r = run(rt, 1000);
    let rt = &r.ls.runtime;
    assert_eq!(r.stopped_at, None, "{}", describe(rt));
    assert!(r.worst_acceleration <= 1.0 + 1e-9);
    let report = rt.task_report(3).unwrap();
    assert!(report.dropped && report.weight == 0.0, "{report:?}");
    assert!(matches!(
        rt.last_fault(),
        Some(Fault::Process {
            task: 3,
            what: ProcessFault::Signal { signal: 11, .. }
        })
    ));
    // The others still run, isolated as they are.
    for t in 0..3 {
        assert!(rt.task_report(t).unwrap().ran, "task {t}");
    }
}

#[test]
fn an_isolated_task_with_restarts_comes_back_and_ends_when_they_run_out() {
    let dir = temp_dir("contained-restart");
    let task = hostile::task(&hostile(&dir, "abort"), "drop_task", 200, "restart = 1\n");
    let stack = paper_stack(&dir, ISOLATED, &task);
    let rt = priostack_plugin_host::runtime(stack).unwrap();
    let mut ls = lockstep(rt);
    let mut dropped_at = Vec::new();
    let mut back = None;
    let mut was_dropped = false;
    for c in 0..3000u64 {
        ls.step().unwrap();
        let r = *ls.runtime.task_report(3).unwrap();
        if r.dropped && !was_dropped {
            dropped_at.push(c);
        }
        if !r.dropped && was_dropped {
            back = Some((c, r.restarts));
        }
        was_dropped = r.dropped;
        if dropped_at.len() == 2 {
            break;
        }
        // Restarting takes wall time; the lockstep must not outrun it.
        if r.dropped && dropped_at.len() == 1 && back.is_none() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
    assert_eq!(ls.runtime.status(), Status::Running);
    let (c, restarts) = back.expect("the task came back");
    assert_eq!(restarts, 1);
    assert_eq!(
        dropped_at.len(),
        2,
        "crashed again 200 updates after its restart"
    );
    assert!(dropped_at[1] >= c + 200, "{dropped_at:?} back at {c}");
}

#[test]
fn the_paper_stack_isolated_commands_exactly_what_it_commands_in_process() {
    let dir = temp_dir("contained-same");
    let mut commands = Vec::new();
    for plugins in ["", ISOLATED] {
        let stack = paper_stack(&dir, plugins, "");
        let rt = priostack_plugin_host::runtime(stack).unwrap();
        let mut ls = lockstep(rt);
        let mut bits = Vec::new();
        for _ in 0..2000 {
            ls.step().unwrap();
            bits.extend(ls.runtime.command().iter().map(|v| v.to_bits()));
        }
        assert_eq!(
            ls.runtime.status(),
            Status::Running,
            "{}",
            describe(&ls.runtime)
        );
        commands.push(bits);
    }
    assert!(commands[0].iter().any(|&b| b != 0), "the arm moves");
    assert!(
        commands[0] == commands[1],
        "isolation changed a command bit"
    );
}

#[test]
fn in_process_writes_into_lent_state_and_input_bytes_are_caught_and_change_nothing() {
    let dir = temp_dir("contained-lent");
    // The hostile plugin uses the skin so that it is lent its bytes too.
    let task = hostile::task(
        &hostile(&dir, "write_lent"),
        "drop_task",
        300,
        "uses = [\"skin\"]\n",
    );
    let stack = paper_stack(&dir, "", &task);
    let r = run(priostack_plugin_host::runtime(stack).unwrap(), 600);
    let rt = &r.ls.runtime;
    assert!(
        matches!(rt.last_fault(), Some(Fault::InputsWritten { task: 3 })),
        "{:?}",
        rt.last_fault()
    );
    assert!(rt.task_report(3).unwrap().dropped);
    assert!(r.worst_acceleration <= 1.0 + 1e-9);
    // The copies it wrote into were its own: the saturator's memory of the
    // last command was never exposed, so nothing jumped.
    assert_eq!(r.stopped_at, None);
}
