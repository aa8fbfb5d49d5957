//! Process isolation for task plugins (`isolation = "process"` in a stack):
//! each such task's plugin runs in a child `priostack-plugin-host` process
//! under resource limits, and crosses to the controller through iceoryx2
//! shared memory. A crash, exit, hang, missed deadline, leak or garbage
//! answer of the child is a fault of that task, with its `on_error` policy;
//! the controller keeps running.
//!
//! - [`parent`]: the controller's side, [`ProcessSpawner`] (the engine's
//!   [`Spawner`](priostack_engine::host::isolated::Spawner)) and the
//!   isolated task it returns;
//! - [`child`]: the host's side, run by the `priostack-plugin-host` program;
//! - [`protocol`]: the request and response layouts.
//!
//! docs/ARCHITECTURE.md ("Contained plugins") shows where this sits in a
//! cycle, docs/SAFETY.md what it contains and what it does not.

pub mod child;
pub mod parent;
pub mod protocol;

pub use parent::{HOST_PROGRAM, ProcessSpawner};

use priostack_engine::config::Stack;
use priostack_engine::cycle::{BuildError, Runtime};

/// A runtime for `stack` whose isolated tasks run in plugin host processes
/// (found as [`ProcessSpawner::host_program`] says).
pub fn runtime(stack: Stack) -> Result<Runtime, BuildError> {
    Runtime::with_spawner(stack, &ProcessSpawner::default())
}
