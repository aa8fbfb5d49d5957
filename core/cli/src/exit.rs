//! The exit codes of `priostack` (also in `priostack --help` and the README):
//!
//! | code | meaning |
//! |---|---|
//! | 0 | finished as asked (goal reached, `--seconds` or `--cycles` run out) |
//! | 1 | an error: bad input, a file or plugin that cannot be loaded, a transport failure |
//! | 2 | bad command line |
//! | 3 | ended in a safe stop after a fault (the reason is printed) |
//! | 4 | finished, but a task was dropped after a fault (`on_error = "drop_task"`) |
//! | 5 | timed out (`sim --timeout`, a run that never reached its goal) |
//! | 70 | a cycle stalled (stall watchdog: braking commands published, then exit) |
//! | 130, 143 | stopped by SIGINT / SIGTERM, after a safe stop |

/// Ended in a safe stop after a fault.
pub const SAFE_STOP: u8 = 3;
/// Finished with a task dropped.
pub const TASK_DROPPED: u8 = 4;
/// Timed out.
pub const TIMEOUT: u8 = 5;
/// The stall watchdog ended the process.
pub const STALL: i32 = 70;

/// The table above, for `--help`.
pub const HELP: &str = "Exit codes: 0 finished as asked; 1 error (bad input, load or transport \
failure); 2 bad command line; 3 safe stop after a fault; 4 finished with a task dropped after a \
fault; 5 timed out; 70 a cycle stalled (the stall watchdog braked and exited); 130/143 stopped by \
SIGINT/SIGTERM after a safe stop.";

/// A command that ran to its end, but not the end asked for: its report is
/// printed already; `main` exits with `code`.
#[derive(Debug, thiserror::Error)]
#[error("{what}")]
pub struct Ended {
    /// The exit code.
    pub code: u8,
    /// One line: how it ended.
    pub what: String,
}

impl Ended {
    /// End with `code`, described by `what`.
    pub fn error(code: u8, what: impl Into<String>) -> anyhow::Error {
        anyhow::Error::new(Ended {
            code,
            what: what.into(),
        })
    }
}

/// The message of `e` with its causes, each said once: a cause whose text
/// the message already contains (errors that print their source) is not
/// repeated.
pub fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// How a run of `rt` ended, as an exit: a signal's code after a requested
/// stop, [`SAFE_STOP`] after a fault's safe stop, [`TASK_DROPPED`] when a
/// task was dropped on the way, else success.
pub fn of_runtime(rt: &priostack_engine::cycle::Runtime, requested: bool) -> anyhow::Result<()> {
    use priostack_engine::cycle::Status;
    if requested {
        return Err(
            crate::signals::ended().unwrap_or_else(|| Ended::error(SAFE_STOP, "stop requested"))
        );
    }
    if rt.status() != Status::Running
        && let Some(f) = rt.stop_reason()
    {
        return Err(Ended::error(
            SAFE_STOP,
            format!("safe stop: {}", rt.describe_fault(&f)),
        ));
    }
    let dropped: Vec<&str> = rt
        .task_names()
        .zip(rt.task_reports())
        .filter(|(_, r)| r.dropped)
        .map(|(n, _)| n)
        .collect();
    finished_without(&dropped)
}

/// What the stall watchdog does last: say what stalled, and exit with
/// [`STALL`] (the control thread cannot be taken back).
pub fn on_stall(stall: &priostack_engine::control::Stall) {
    eprintln!(
        "priostack: {}; {} braking commands published; exiting (exit code {STALL})",
        stall.description, stall.braking_commands
    );
    std::process::exit(STALL);
}

/// How a lockstep run ended, as an exit (see [`of_runtime`]; a timeout is
/// [`TIMEOUT`]).
pub fn of_run(r: &priostack_sim::experiment::RunResult) -> anyhow::Result<()> {
    use priostack_sim::experiment::Ending;
    let failure = r.failure.clone().unwrap_or_default();
    match r.ending {
        Ending::Requested => {
            Err(crate::signals::ended()
                .unwrap_or_else(|| Ended::error(SAFE_STOP, "stop requested")))
        }
        Ending::SafeStop => Err(Ended::error(SAFE_STOP, failure)),
        Ending::Timeout if !r.dropped.is_empty() => Err(Ended::error(
            TIMEOUT,
            format!("{failure}; {}", dropped_text(&r.dropped)),
        )),
        Ending::Timeout => Err(Ended::error(TIMEOUT, failure)),
        Ending::Done => finished_without(&r.dropped),
    }
}

/// Success, or [`TASK_DROPPED`] naming the tasks in `dropped`.
fn finished_without<S: AsRef<str>>(dropped: &[S]) -> anyhow::Result<()> {
    if dropped.is_empty() {
        return Ok(());
    }
    Err(Ended::error(
        TASK_DROPPED,
        format!("finished without {}", dropped_text(dropped)),
    ))
}

/// "task `a`, `b` (dropped after a fault)".
fn dropped_text<S: AsRef<str>>(dropped: &[S]) -> String {
    let names: Vec<String> = dropped
        .iter()
        .map(|d| format!("`{}`", d.as_ref()))
        .collect();
    format!("task {} (dropped after a fault)", names.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer: {source}")]
    struct Outer {
        source: std::io::Error,
    }

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let e = anyhow::Error::new(Outer {
            source: std::io::Error::other("the inner reason"),
        });
        assert_eq!(message(&e), "outer: the inner reason");
        let e = anyhow::Error::new(std::io::Error::other("low")).context("high");
        assert_eq!(message(&e), "high: low");
    }
}
