//! Recording a running [`ControlLoop`](priostack_engine::control::ControlLoop):
//! a [`RecordingHook`] copies each cycle (new samples only) into a bounded
//! queue that a writer thread drains into a [`Recorder`]. A full queue drops
//! the cycle and counts it (the replay will then report the gap); the control
//! thread never waits for the disk.

use crate::{CycleRecord, RecordError, Recorder};
use priostack_engine::control::{CycleView, Hook, LoopSummary};
use priostack_engine::cycle::{Fault, Runtime, Status};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::JoinHandle;

/// Cycles the queue holds before the newest is dropped.
const QUEUE: usize = 4096;

enum ToWriter {
    Cycle(Box<CycleRecord>),
    Monitor(f64, Value),
    Change(f64, Value),
}

/// Sees every monitoring state a server publishes (see [`Recording::monitor_tap`]).
pub type MonitorTap = Box<dyn FnMut(&Value) + Send>;

/// The loop's side of a recording.
pub struct RecordingHook {
    tx: Option<SyncSender<ToWriter>>,
    last_sequences: Vec<Option<u64>>,
    dropped: Arc<AtomicU64>,
    /// What the last cycle's runtime looked like, to notice changes made
    /// from outside the cycle (swaps, task switches, requested stops).
    swaps: u64,
    disabled: Vec<bool>,
    running: bool,
}

/// The caller's side: a monitoring tap into the same file, and the end.
pub struct Recording {
    path: PathBuf,
    tx: Option<SyncSender<ToWriter>>,
    thread: JoinHandle<Result<u64, RecordError>>,
    dropped: Arc<AtomicU64>,
}

/// What a finished recording holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordingReport {
    /// Cycles written.
    pub cycles: u64,
    /// Cycles dropped because the writer was behind.
    pub dropped: u64,
}

/// Create `path` for `runtime`'s stack and start its writer thread.
pub fn start(path: &Path, runtime: &Runtime) -> Result<(RecordingHook, Recording), RecordError> {
    let mut recorder = Recorder::create(path, runtime)?;
    let (tx, rx) = sync_channel::<ToWriter>(QUEUE);
    let thread = std::thread::Builder::new()
        .name("priostack-record".into())
        .spawn(move || -> Result<u64, RecordError> {
            while let Ok(m) = rx.recv() {
                match m {
                    ToWriter::Cycle(c) => recorder.write(&c)?,
                    ToWriter::Monitor(t, v) => recorder.record_monitor(t, &v)?,
                    ToWriter::Change(t, v) => recorder.record_change(t, &v)?,
                }
            }
            let n = recorder.cycles();
            recorder.finish()?;
            Ok(n)
        })
        .map_err(|source| RecordError::Write {
            path: path.to_path_buf(),
            message: format!("cannot start the writer thread: {source}"),
        })?;
    let dropped = Arc::new(AtomicU64::new(0));
    Ok((
        RecordingHook {
            tx: Some(tx.clone()),
            last_sequences: vec![None; runtime.input_names().count()],
            dropped: dropped.clone(),
            swaps: runtime.faults().swaps,
            disabled: runtime.task_reports().map(|t| t.disabled).collect(),
            running: runtime.status() == Status::Running,
        },
        Recording {
            path: path.to_path_buf(),
            tx: Some(tx),
            thread,
            dropped,
        },
    ))
}

impl RecordingHook {
    /// The changes applied before this cycle from outside it, as
    /// `/priostack/change` messages (allocates, on the cycles that have
    /// one only: a swap copies the new stack's text).
    fn changes(&mut self, rt: &Runtime, out: &mut Vec<Value>) {
        let cycle = rt.cycles();
        if rt.faults().swaps != self.swaps {
            self.swaps = rt.faults().swaps;
            out.push(serde_json::json!({"cycle": cycle, "kind": "swap",
                "path": rt.stack().path.display().to_string(), "text": rt.stack().text}));
            self.disabled.clear();
            self.disabled
                .extend(std::iter::repeat_n(false, rt.task_reports().count()));
        }
        for (i, t) in rt.task_reports().enumerate() {
            if self.disabled.get(i).is_some_and(|d| *d != t.disabled) {
                self.disabled[i] = t.disabled;
                out.push(serde_json::json!({"cycle": cycle, "kind": "enable", "task": i, "on": !t.disabled}));
            }
        }
        let running = rt.status() == Status::Running;
        if self.running && !running && rt.stop_reason() == Some(Fault::Requested) {
            out.push(serde_json::json!({"cycle": cycle, "kind": "stop"}));
        }
        self.running = running;
    }
}

impl Hook for RecordingHook {
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        let rt = cycle.runtime;
        let mut changes = Vec::new();
        self.changes(rt, &mut changes);
        for c in changes {
            if let Some(tx) = &self.tx {
                let _ = tx.try_send(ToWriter::Change(cycle.time, c));
            }
        }
        let rec = CycleRecord::capture(
            cycle.time,
            cycle.q,
            cycle.samples,
            rt.command(),
            rt.status(),
            &mut self.last_sequences,
        );
        if let Some(tx) = &self.tx
            && tx.try_send(ToWriter::Cycle(Box::new(rec))).is_err()
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn finish(&mut self, _summary: &LoopSummary) {
        self.tx = None;
    }
}

impl Recording {
    /// A tap for the monitoring server: every state it publishes is recorded
    /// too (dropped when the queue is full).
    pub fn monitor_tap(&self) -> Option<MonitorTap> {
        let tx = self.tx.clone()?;
        Some(Box::new(move |v: &Value| {
            let t = v["time"].as_f64().unwrap_or(0.0);
            let _ = tx.try_send(ToWriter::Monitor(t, v.clone()));
        }))
    }

    /// Close the file once the loop has ended and every tap is gone.
    pub fn finish(mut self) -> Result<RecordingReport, RecordError> {
        self.tx = None;
        let cycles = self.thread.join().map_err(|_| RecordError::Write {
            path: self.path.clone(),
            message: "the recording thread panicked".into(),
        })??;
        Ok(RecordingReport {
            cycles,
            dropped: self.dropped.load(Ordering::Relaxed),
        })
    }
}
