//! What can go wrong in a cycle, the counters monitoring reports, and the
//! names faults are described with. No allocation: a [`Fault`] holds
//! indices, and [`Names::describe`] renders it off the cycle.

use super::Runtime;
use crate::compose::LevelStats;
use crate::config::{Isolation, IsolationSection};
pub use crate::host::call::OutputFault;
pub use crate::host::isolated::ProcessFault;
use priostack_abi::PsStatus;

/// What went wrong (no allocation: names are looked up when rendering).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// A plugin's update returned an error status or panicked.
    TaskError {
        /// Task index.
        task: usize,
        /// Status code.
        status: PsStatus,
    },
    /// A plugin filled more rows than its shape, or a non-finite / out-of-range value.
    TaskOutput {
        /// Task index.
        task: usize,
        /// What was wrong.
        what: OutputFault,
    },
    /// A plugin wrote into the joint positions, velocities or link frames it
    /// was lent (read-only by the ABI contract). Its copy was discarded; what
    /// the runtime and other tasks see is unchanged.
    InputsWritten {
        /// Task index.
        task: usize,
    },
    /// The process of an isolated task (`isolation = "process"`) crashed,
    /// exited, hung past its deadline, leaked or answered garbage.
    Process {
        /// Task index.
        task: usize,
        /// What happened.
        what: ProcessFault,
    },
    /// An input is older than its `max_age_ms`.
    StaleInput {
        /// Input index.
        input: usize,
        /// Its age, seconds (infinite when never received).
        age: f64,
    },
    /// A sample was refused (out of order, replayed, wrong size, bad values).
    RejectedSample {
        /// Input index.
        input: usize,
        /// Why.
        why: SampleFault,
    },
    /// Joint positions given to the cycle are not finite or of the wrong length.
    BadState,
    /// The composed command was not finite.
    BadCommand,
    /// Stop requested by the caller.
    Requested,
    /// `limits.max_overruns` consecutive cycles started late.
    Overruns {
        /// Consecutive overruns when the stop began.
        consecutive: u32,
        /// The task whose `update` took longest in the cycle before, and how
        /// long (ns): the likely culprit.
        slowest: Option<(usize, u64)>,
    },
}

/// Kinds of refused samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleFault {
    /// Sequence number not newer than the last accepted one.
    OutOfOrder,
    /// Timestamp older than the last accepted one, in the future, or already
    /// older than the input's `max_age_ms` when it arrived (history a late
    /// subscriber must not act on).
    BadStamp,
    /// Payload does not match the input's kind or calibration.
    Malformed,
}

/// Fault counters, for monitoring.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Plugin errors and panics.
    pub task_errors: u64,
    /// Rejected plugin outputs.
    pub bad_outputs: u64,
    /// Cycles with at least one stale input.
    pub stale_cycles: u64,
    /// Refused samples.
    pub rejected_samples: u64,
    /// Cycles where the saturator changed the command.
    pub saturated_cycles: u64,
    /// Safe stops begun.
    pub safe_stops: u64,
    /// Cycles that started more than a period late (see [`Runtime::note_tick`]).
    pub overruns: u64,
    /// Stacks taken over by [`Runtime::swap`].
    pub swaps: u64,
}

/// Per-task state after the last cycle, for monitoring.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskReport {
    /// Rows filled.
    pub rows: usize,
    /// Largest row activation.
    pub activation: f64,
    /// Composer statistics of the task's level.
    pub stats: LevelStats,
    /// The plugin's own residual (for example ‖e‖).
    pub residual: f64,
    /// The plugin's phase.
    pub phase: u32,
    /// The plugin's flags.
    pub flags: u32,
    /// True when the task ran this cycle.
    pub ran: bool,
    /// True when the task is out: dropped after a fault (until a restart,
    /// if it has any, brings it back).
    pub dropped: bool,
    /// Fresh processes started for this isolated task after faults.
    pub restarts: u32,
    /// Share of its output that reached the composer (1 normally; ramping
    /// to 0 once dropped or disabled).
    pub weight: f64,
    /// True when switched off ([`Runtime::set_task_enabled`]): it still
    /// runs, its weight ramps to 0.
    ///
    /// [`Runtime::set_task_enabled`]: crate::cycle::Runtime::set_task_enabled
    pub disabled: bool,
}

/// Why [`Runtime::swap`] refused a new stack (the old one keeps running).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SwapError {
    /// The running stack is in a latched safe stop.
    #[error("stack swap refused: the running stack is in a safe stop (reset first)")]
    Stopped,
    /// The new stack drives other joints.
    #[error(
        "stack swap refused: the new stack's joints are [{found}], the running one's [{expected}]"
    )]
    Robot {
        /// Joints of the running stack.
        expected: String,
        /// Joints of the new one.
        found: String,
    },
    /// The caller cannot feed that many inputs.
    #[error("stack swap refused: the new stack declares more than {0} inputs")]
    Inputs(usize),
    /// The new stack runs at another rate.
    #[error(
        "stack swap refused: the new stack runs at {found} Hz, the running one at {expected} Hz"
    )]
    Rate {
        /// Rate of the running stack.
        expected: f64,
        /// Rate of the new one.
        found: f64,
    },
}

/// Why a cycle call itself was refused (programming errors of the caller).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CycleError {
    /// `samples` must have one entry per input.
    #[error("cycle got {got} samples but the stack declares {expected} inputs")]
    SampleCount {
        /// Inputs declared.
        expected: usize,
        /// Entries given.
        got: usize,
    },
}

/// The names faults (and monitoring snapshots) are rendered with, copied
/// once from a runtime so that rendering never touches it.
#[derive(Clone, Debug, Default)]
pub struct Names {
    /// (task, plugin, plugin version) in priority order.
    pub tasks: Vec<(String, String, String)>,
    /// (input, kind).
    pub inputs: Vec<(String, String)>,
    /// Robot link names by index.
    pub links: Vec<String>,
    /// `max_age_ms` per input (for stale-input messages).
    pub max_age_ms: Vec<f64>,
    /// Where each task's plugin runs, with its deadline and memory limit.
    pub isolation: Vec<IsolationSection>,
    /// Raw counts per newton of each skin input, where declared.
    pub counts_per_newton: Vec<Option<f64>>,
}

impl Names {
    /// The names of `rt`'s stack.
    pub fn of(rt: &Runtime) -> Names {
        Names {
            tasks: rt
                .task_plugins_versions()
                .map(|(t, p, v)| (t.to_owned(), p.to_owned(), v.to_owned()))
                .collect(),
            inputs: rt
                .input_names()
                .zip(rt.input_kinds())
                .map(|(n, k)| (n.to_owned(), k.as_str().to_owned()))
                .collect(),
            links: rt.model().link_names().to_vec(),
            max_age_ms: rt
                .input_names()
                .map(|n| rt.stack().inputs[n].max_age_ms)
                .collect(),
            isolation: rt.stack().tasks.iter().map(|t| t.isolation).collect(),
            counts_per_newton: rt.input_counts_per_newton().collect(),
        }
    }

    /// A human-readable description of `fault`, naming the task or input.
    pub fn describe(&self, fault: &Fault) -> String {
        let isolated = |i: usize| {
            self.isolation
                .get(i)
                .is_some_and(|s| s.isolation == Isolation::Process)
        };
        let task = |i: usize| {
            let how = if isolated(i) { ", isolated" } else { "" };
            self.tasks.get(i).map_or_else(
                || format!("task #{i}"),
                |(t, p, v)| format!("task `{t}` (plugin {p} {v}{how})"),
            )
        };
        let input = |i: usize| {
            self.inputs
                .get(i)
                .map_or_else(|| format!("input #{i}"), |(n, _)| format!("input `{n}`"))
        };
        match *fault {
            Fault::TaskError { task: t, status } => {
                let kind = if status == priostack_abi::PS_ERR_PANIC {
                    "panicked"
                } else {
                    "failed"
                };
                format!("{}: update {kind} (status {status})", task(t))
            }
            Fault::TaskOutput { task: t, what } => {
                format!("{}: output rejected: {what:?}", task(t))
            }
            Fault::InputsWritten { task: t } => format!(
                "{}: wrote into the joint state or link frames it was lent (read-only)",
                task(t)
            ),
            Fault::Process { task: t, what } => {
                let (deadline, memory) = self
                    .isolation
                    .get(t)
                    .map_or((0.0, 0.0), |s| (s.deadline_ms, s.memory_mb));
                format!("{}: {}", task(t), what.describe(deadline, memory))
            }
            Fault::StaleInput { input: i, age } => {
                let max = self.max_age_ms.get(i).copied().unwrap_or(0.0);
                if age.is_finite() {
                    format!(
                        "{}: stale ({:.0} ms old, max_age_ms = {max:.0})",
                        input(i),
                        age * 1e3
                    )
                } else {
                    format!("{}: no sample received (max_age_ms = {max:.0})", input(i))
                }
            }
            Fault::RejectedSample { input: i, why } => {
                format!("{}: sample refused: {why:?}", input(i))
            }
            Fault::BadState => "joint state not finite or of the wrong length".into(),
            Fault::BadCommand => "composed command not finite".into(),
            Fault::Requested => "stop requested".into(),
            Fault::Overruns {
                consecutive,
                slowest,
            } => {
                let culprit = slowest.map_or_else(String::new, |(t, ns)| {
                    format!(
                        "; the slowest task of the cycle before: {}, {:.2} ms",
                        task(t),
                        ns as f64 * 1e-6
                    )
                });
                format!("{consecutive} consecutive cycle overruns (limits.max_overruns){culprit}")
            }
        }
    }
}

/// Copy `message` into `into`, cut at a character boundary to `into`'s
/// capacity: keeping a plugin's message never allocates.
pub fn keep_message(into: &mut String, message: &str) {
    let mut end = message.len().min(into.capacity());
    while !message.is_char_boundary(end) {
        end -= 1;
    }
    into.clear();
    into.push_str(&message[..end]);
}
