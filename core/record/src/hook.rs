//! Recording a running [`ControlLoop`](priostack_engine::control::ControlLoop):
//! a [`RecordingHook`] copies each cycle (new samples only) into a bounded
//! queue that a writer thread drains into a [`Recorder`]. A full queue drops
//! the cycle and counts it (the replay will then report the gap); the control
//! thread never waits for the disk.

use crate::{CycleRecord, ForeignChannel, RecordError, Recorder};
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
    ForeignChannel(ForeignChannel),
    Foreign(String, u64, Vec<u8>),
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
    foreign_dropped: Arc<AtomicU64>,
}

/// What a finished recording holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordingReport {
    /// Cycles written.
    pub cycles: u64,
    /// Cycles dropped because the writer was behind.
    pub dropped: u64,
    /// Messages of other writers' channels ([`ForeignTap`]) dropped
    /// because the writer was behind.
    pub foreign_dropped: u64,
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
                    ToWriter::ForeignChannel(c) => recorder.add_foreign_channel(&c)?,
                    ToWriter::Foreign(topic, t, data) => {
                        recorder.record_foreign(&topic, t, &data)?
                    }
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
            foreign_dropped: Arc::new(AtomicU64::new(0)),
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

    /// A tap for another writer's channels (the Foxglove view): see
    /// [`ForeignTap`].
    pub fn foreign_tap(&self) -> Option<ForeignTap> {
        Some(ForeignTap {
            tx: self.tx.clone()?,
            dropped: self.foreign_dropped.clone(),
        })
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
            foreign_dropped: self.foreign_dropped.load(Ordering::Relaxed),
        })
    }
}

/// Writes another writer's channels into a recording, from any thread
/// ([`Recorder::add_foreign_channel`]). Messages are dropped, not waited
/// for, when the writer is behind; the view's messages are for looking at,
/// the replay does not read them.
#[derive(Clone)]
pub struct ForeignTap {
    tx: SyncSender<ToWriter>,
    dropped: Arc<AtomicU64>,
}

impl ForeignTap {
    /// Declare a channel (before its first message).
    pub fn channel(&self, channel: ForeignChannel) {
        // A declaration must not be lost to a full queue: wait for room
        // (once per channel, off the control thread).
        let _ = self.tx.send(ToWriter::ForeignChannel(channel));
    }

    /// One message (log time in ns); false when it was dropped (and
    /// counted in [`RecordingReport::foreign_dropped`]).
    pub fn message(&self, topic: &str, log_time: u64, data: &[u8]) -> bool {
        let sent = self
            .tx
            .try_send(ToWriter::Foreign(topic.to_owned(), log_time, data.to_vec()))
            .is_ok();
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        sent
    }
}
