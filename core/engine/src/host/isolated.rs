//! Tasks whose plugin runs outside the controller's process
//! (`isolation = "process"`): what the runtime needs from such a task, and
//! what can go wrong with one.
//!
//! The engine does not start processes itself; a [`Spawner`] does
//! (`core/plugin_host` is the one priostack ships: a child
//! `priostack-plugin-host` process per task, talking over iceoryx2). The
//! runtime calls an [`IsolatedTask`] in two halves so that every isolated
//! task of a cycle works at once, in parallel with the in-process ones:
//! [`IsolatedTask::dispatch`] hands over the cycle's context and returns at
//! once, [`IsolatedTask::collect`] waits for the answer until the task's
//! deadline.

use super::call::{CallContext, OutputFault};
use crate::config::IsolationSection;
use priostack_abi::{PsStatus, PsTaskOutput};
use std::path::PathBuf;
use std::sync::Arc;

pub use super::Form;

/// What happened to an isolated task's process (no allocation: copied into
/// the runtime's [`Fault`](crate::cycle::Fault)).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProcessFault {
    /// Killed by a signal (its number; `SIGSEGV`, `SIGABRT`, …).
    Signal {
        /// Signal number.
        signal: i32,
        /// Peak resident memory of the process, MiB.
        peak_mb: u32,
    },
    /// Exited by itself.
    Exited {
        /// Exit status.
        code: i32,
        /// Peak resident memory of the process, MiB.
        peak_mb: u32,
    },
    /// No answer within `deadline_ms` of the call; the process was killed.
    Deadline {
        /// How long the runtime waited, µs.
        waited_us: u32,
    },
    /// The process used more than 90 % of its `memory_mb` address space (a
    /// leak) and was ended.
    Memory {
        /// Address space in use, MiB.
        used_mb: u32,
    },
    /// The process answered something that is not an answer to the call (a
    /// plugin that wrote over the host's memory); the process was killed.
    Protocol,
    /// A restart was attempted and failed (its reason went to stderr).
    Restart,
}

/// Why one call of an isolated task produced no usable output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IsolatedFault {
    /// The process crashed, exited, hung or misbehaved.
    Process(ProcessFault),
    /// The plugin's `update` returned an error status (its message is in the
    /// caller's message buffer).
    Plugin {
        /// Status code.
        status: PsStatus,
    },
    /// The plugin's output was unusable as the host in its process saw it:
    /// written past a buffer (a guard word changed) or more rows than its
    /// shape. Values are checked by the runtime after the copy.
    Output(OutputFault),
}

/// Name and version a plugin reported, and its library.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PluginIdentity {
    /// Plugin name from its table.
    pub name: String,
    /// Plugin version from its table.
    pub version: String,
    /// Library file.
    pub path: PathBuf,
}

/// How far a restart after a fault has come.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RestartState {
    /// No restart is under way (none allowed or none needed).
    None,
    /// A fresh process is starting.
    Pending,
    /// The fresh process is ready: the task runs again from the next cycle.
    Ready,
    /// The restart failed; no more will be tried.
    Failed,
}

/// One task whose plugin runs elsewhere. Calls come from the control thread
/// in the order dispatch, collect (every cycle the task runs); neither may
/// allocate.
pub trait IsolatedTask: Send {
    /// The plugin, as it reported itself.
    fn identity(&self) -> &PluginIdentity;
    /// Rows of the task's shape.
    fn max_rows(&self) -> usize;
    /// Output form of the task's shape.
    fn form(&self) -> Form;
    /// Hand over this cycle's context; returns without waiting.
    fn dispatch(&mut self, ctx: &CallContext<'_>) -> Result<(), IsolatedFault>;
    /// Wait for the answer to the last dispatch (at most the deadline, counted
    /// from the dispatch) and write it into `out`'s buffers; the plugin's
    /// error message, if any, into `message` (within its capacity).
    fn collect(
        &mut self,
        out: &mut PsTaskOutput,
        message: &mut String,
    ) -> Result<(), IsolatedFault>;
    /// After a fault of this task: end what is left of its process and, if
    /// restarts remain, begin one (without blocking the cycle).
    fn fail(&mut self);
    /// The state of a restart begun by [`IsolatedTask::fail`]; called every
    /// cycle while the task is out.
    fn poll_restart(&mut self) -> RestartState;
    /// Reset the plugin's internal state (off the cycle: may wait).
    fn reset(&mut self) -> Result<(), IsolatedFault>;
}

/// What a [`Spawner`] needs to start one isolated task: owned, so that a
/// restart can start the same task again from another thread.
#[derive(Clone, Debug)]
pub struct SpawnSpec {
    /// The stack file's path (for relative paths in it).
    pub stack_path: PathBuf,
    /// The stack file's text, exactly as the runtime loaded it.
    pub stack_text: Arc<str>,
    /// Index of the task in `[[task]]`.
    pub task_index: usize,
    /// Task name.
    pub task_name: String,
    /// The plugin library, found by the runtime (never loaded by it).
    pub plugin: PathBuf,
    /// Deadline, memory limit, restarts.
    pub isolation: IsolationSection,
    /// Joints.
    pub dof: usize,
    /// Links (frames in the context).
    pub links: usize,
    /// Most contacts the task's inputs can carry in one cycle.
    pub max_contacts: usize,
    /// Most obstacles likewise.
    pub max_obstacles: usize,
    /// Largest payload of each input the task uses, bytes, in `uses` order.
    pub input_bytes: Vec<usize>,
}

/// Why an isolated task could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// No plugin host program was found.
    #[error("no plugin host: {0}")]
    NoHost(String),
    /// The host process could not be started or set up.
    #[error("starting the plugin host: {0}")]
    Start(String),
    /// The plugin refused to start inside the host (load or create error);
    /// the host's own message.
    #[error("{0}")]
    Refused(String),
    /// The host died or did not answer while starting.
    #[error("the plugin host {0}")]
    Died(String),
}

/// Starts isolated tasks.
pub trait Spawner: Send + Sync {
    /// Start `spec`'s plugin in its own process; returns once it is ready to
    /// be called (its `create` succeeded).
    fn spawn(&self, spec: &SpawnSpec) -> Result<Box<dyn IsolatedTask>, SpawnError>;
}

/// The name of a signal (`SIGSEGV`), or `signal N`.
pub fn signal_name(signal: i32) -> String {
    const NAMES: [(i32, &str); 14] = [
        (1, "SIGHUP"),
        (2, "SIGINT"),
        (3, "SIGQUIT"),
        (4, "SIGILL"),
        (5, "SIGTRAP"),
        (6, "SIGABRT"),
        (7, "SIGBUS"),
        (8, "SIGFPE"),
        (9, "SIGKILL"),
        (11, "SIGSEGV"),
        (13, "SIGPIPE"),
        (15, "SIGTERM"),
        (24, "SIGXCPU"),
        (31, "SIGSYS"),
    ];
    NAMES
        .iter()
        .find(|(n, _)| *n == signal)
        .map_or_else(|| format!("signal {signal}"), |(_, s)| (*s).to_owned())
}

impl ProcessFault {
    /// What happened, for people.
    pub fn describe(&self, deadline_ms: f64, memory_mb: f64) -> String {
        match *self {
            ProcessFault::Signal { signal, peak_mb } => format!(
                "its process was killed by {} (peak memory {peak_mb} MiB of {memory_mb:.0})",
                signal_name(signal)
            ),
            ProcessFault::Exited { code, peak_mb } => format!(
                "its process exited with status {code} (peak memory {peak_mb} MiB of {memory_mb:.0})"
            ),
            ProcessFault::Deadline { waited_us } => format!(
                "no answer within its {deadline_ms} ms deadline (killed after {:.1} ms)",
                f64::from(waited_us) * 1e-3
            ),
            ProcessFault::Memory { used_mb } => format!(
                "its process used {used_mb} MiB of its {memory_mb:.0} MiB memory limit (a leak) and was ended"
            ),
            ProcessFault::Protocol => {
                "its process answered garbage (host memory overwritten?) and was killed".into()
            }
            ProcessFault::Restart => "its restart failed".into(),
        }
    }
}
