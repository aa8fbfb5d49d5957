//! What a stall watchdog sees of a running cycle: when the current step
//! began, which task is running, how many steps finished, and the last
//! command, in atomics the control thread writes without waiting and any
//! other thread reads (see [`crate::control::StallWatchdog`]).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

/// A cycle's progress, shared with watchdogs.
#[derive(Debug)]
pub struct CycleProbe {
    epoch: Instant,
    /// ns since `epoch` when the running step began; 0 between steps.
    started_ns: AtomicU64,
    /// Index + 1 of the task being run; 0 when none is.
    task: AtomicUsize,
    /// Steps finished.
    steps: AtomicU64,
    /// The last command, as f64 bits.
    command: Box<[AtomicU64]>,
}

/// One reading of a [`CycleProbe`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProbeReading {
    /// Steps finished.
    pub steps: u64,
    /// How long the running step has been running, ns (`None` between steps).
    pub running_ns: Option<u64>,
    /// The task being run, if any.
    pub task: Option<usize>,
}

impl CycleProbe {
    /// A probe for a `dof`-joint command.
    pub fn new(dof: usize) -> CycleProbe {
        CycleProbe {
            epoch: Instant::now(),
            started_ns: AtomicU64::new(0),
            task: AtomicUsize::new(0),
            steps: AtomicU64::new(0),
            command: (0..dof).map(|_| AtomicU64::new(0)).collect(),
        }
    }

    /// ns since the probe was made (never 0).
    pub fn now_ns(&self) -> u64 {
        (self.epoch.elapsed().as_nanos() as u64).max(1)
    }

    pub(super) fn begin_step(&self) {
        self.started_ns.store(self.now_ns(), Ordering::Release);
    }

    pub(super) fn end_step(&self, command: &[f64]) {
        for (a, v) in self.command.iter().zip(command) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        self.steps.fetch_add(1, Ordering::Release);
        self.started_ns.store(0, Ordering::Release);
    }

    pub(super) fn enter_task(&self, task: usize) {
        self.task.store(task + 1, Ordering::Release);
    }

    pub(super) fn leave_task(&self) {
        self.task.store(0, Ordering::Release);
    }

    /// What the control thread is doing now.
    pub fn read(&self) -> ProbeReading {
        let started = self.started_ns.load(Ordering::Acquire);
        let task = self.task.load(Ordering::Acquire);
        ProbeReading {
            steps: self.steps.load(Ordering::Acquire),
            running_ns: (started != 0).then(|| self.now_ns().saturating_sub(started)),
            task: task.checked_sub(1),
        }
    }

    /// The last command the runtime computed (written at the end of every step).
    pub fn command(&self, out: &mut [f64]) {
        for (o, a) in out.iter_mut().zip(self.command.iter()) {
            *o = f64::from_bits(a.load(Ordering::Relaxed));
        }
    }
}
