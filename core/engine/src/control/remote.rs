//! Changes to a running loop requested from outside the control thread
//! (`priostack ctl`): a new stack to swap in, a task to switch off or on, a
//! stop. The requester prepares everything that allocates or may take long
//! (parsing and validating a stack, loading and creating its plugins) on its
//! own thread and hands the finished change over through a bounded
//! lock-free queue; the loop's [`RemoteHook`] applies at most one change per
//! cycle at the cycle boundary (before the inputs are read) and hands back
//! the result, and for a swap the old runtime, to be dropped (its plugins
//! unloaded) off the control thread. The control thread neither allocates
//! nor waits for any of it.

use super::Hook;
use crate::cycle::{Runtime, Status, SwapError};

/// Requests that may wait for the control thread at once; more are refused
/// by [`RemoteTx::submit`] (the requester answers "busy").
pub const QUEUE: usize = 4;

/// One change.
pub enum Change {
    /// Swap in this runtime (built off the control thread, its robot and
    /// rate already checked against the running one's).
    Swap(Box<Runtime>),
    /// Switch task `task` off (`on` false) or on.
    Enable {
        /// Task index in priority order.
        task: usize,
        /// On or off.
        on: bool,
    },
    /// Begin a safe stop.
    Stop,
}

/// What became of a change.
#[derive(Debug, PartialEq)]
pub enum Outcome {
    /// Applied at the boundary before cycle `cycle` (the first cycle
    /// computed with it), at controller time `time` (the last cycle's).
    Applied {
        /// The first cycle with the change.
        cycle: u64,
        /// Controller time, s.
        time: f64,
    },
    /// Refused by the runtime; nothing changed.
    Refused(SwapError),
    /// The task index does not exist.
    NoTask(usize),
}

struct Request {
    id: u64,
    change: Change,
    /// Where the old runtime of a swap goes (allocated by the requester, so
    /// that the control thread never allocates to hand it back).
    old: Box<Option<Runtime>>,
}

/// The answer to one request.
pub struct Reply {
    /// The id [`RemoteTx::submit`] returned.
    pub id: u64,
    /// What happened.
    pub outcome: Outcome,
    /// The runtime a swap replaced (drop it on the requester's thread), or
    /// the runtime of a refused swap.
    pub old: Box<Option<Runtime>>,
}

/// The requester's end.
pub struct RemoteTx {
    requests: rtrb::Producer<Request>,
    replies: rtrb::Consumer<Reply>,
    next: u64,
}

/// The loop's end: a [`Hook`] applying requests at cycle boundaries.
pub struct RemoteHook {
    requests: rtrb::Consumer<Request>,
    replies: rtrb::Producer<Reply>,
}

/// A connected pair.
pub fn channel() -> (RemoteTx, RemoteHook) {
    let (rq_tx, rq_rx) = rtrb::RingBuffer::new(QUEUE);
    // As many reply slots as requests can be in flight: a reply never
    // finds the queue full.
    let (rp_tx, rp_rx) = rtrb::RingBuffer::new(QUEUE);
    (
        RemoteTx {
            requests: rq_tx,
            replies: rp_rx,
            next: 1,
        },
        RemoteHook {
            requests: rq_rx,
            replies: rp_tx,
        },
    )
}

impl RemoteTx {
    /// Queue `change`; its request id, or the change back when [`QUEUE`]
    /// requests are already waiting.
    pub fn submit(&mut self, change: Change) -> Result<u64, Change> {
        let id = self.next;
        let req = Request {
            id,
            change,
            old: Box::new(None),
        };
        match self.requests.push(req) {
            Ok(()) => {
                self.next += 1;
                Ok(id)
            }
            Err(rtrb::PushError::Full(req)) => Err(req.change),
        }
    }

    /// The next reply, if one is waiting.
    pub fn reply(&mut self) -> Option<Reply> {
        self.replies.pop().ok()
    }
}

impl RemoteHook {
    fn apply(runtime: &mut Runtime, change: Change, old: &mut Option<Runtime>) -> Outcome {
        let applied = |rt: &Runtime| Outcome::Applied {
            cycle: rt.cycles() + 1,
            time: rt.time(),
        };
        match change {
            Change::Swap(next) => match runtime.swap(*next) {
                Ok(prev) => {
                    *old = Some(prev);
                    applied(runtime)
                }
                Err(e) => Outcome::Refused(e),
            },
            Change::Enable { task, on } => {
                if runtime.set_task_enabled(task, on) {
                    applied(runtime)
                } else {
                    Outcome::NoTask(task)
                }
            }
            Change::Stop => {
                if runtime.status() == Status::Running {
                    runtime.request_stop();
                }
                applied(runtime)
            }
        }
    }
}

impl Hook for RemoteHook {
    fn before_cycle(&mut self, runtime: &mut Runtime) {
        // One change per cycle: each is applied on a cycle of its own.
        let Ok(mut req) = self.requests.pop() else {
            return;
        };
        let outcome = match req.change {
            // A refused swap hands its runtime back for dropping off-thread.
            Change::Swap(next) if runtime.status() != Status::Running => {
                *req.old = Some(*next);
                Outcome::Refused(SwapError::Stopped)
            }
            change => RemoteHook::apply(runtime, change, &mut req.old),
        };
        // Cannot fail: one reply slot per request slot.
        let _ = self.replies.push(Reply {
            id: req.id,
            outcome,
            old: req.old,
        });
    }
}
