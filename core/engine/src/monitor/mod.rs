//! Monitoring: what a running controller tells the outside world, without the
//! control cycle ever waiting for it.
//!
//! The cycle thread holds a [`MonitorTx`]; at the configured rate it takes a
//! free [`Snapshot`] from a bounded lock-free pool, fills it in place (its
//! buffers were sized at start-up, so nothing is allocated) and hands it to
//! the [`MonitorRx`] side. A monitoring thread turns snapshots into JSON
//! ([`Snapshot::to_json`], schema [`SCHEMA`], documented in
//! `docs/MONITORING.md`) and publishes them, then returns them to the pool.
//! When the pool is empty (a slow consumer), the cycle drops the snapshot and
//! counts it ([`MonitorTx::dropped`]); it never blocks.

use crate::control::{AgeSummary, CycleView, Hook, SampleAges};
pub use crate::cycle::Names;
use crate::cycle::{CycleStats, Fault, Faults, Runtime, Status, TaskReport};
use crate::io::{InputPort, PortStats};
use crate::perception::ZoneFate;
use priostack_abi::{PsContact, PsObstacle};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Schema identifier carried by every monitoring message.
pub const SCHEMA: &str = "priostack.monitor/1";
/// Most contacts / obstacles one snapshot carries per input (the rest are
/// counted, not listed).
pub const MAX_LISTED: usize = 32;

/// Cycle-time figures carried by a snapshot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleTimes {
    /// Median cycle time, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Longest, µs.
    pub max_us: f64,
    /// The last cycle, µs.
    pub last_us: f64,
    /// Periods missed by the pacer.
    pub overruns: u64,
    /// Cycles measured.
    pub cycles: u64,
}

impl CycleTimes {
    /// From a cycle-time histogram and the pacer's overrun count.
    pub fn from_stats(stats: &CycleStats, last_ns: u64, overruns: u64) -> CycleTimes {
        CycleTimes {
            p50_us: stats.quantile_us(0.5),
            p99_us: stats.quantile_us(0.99),
            max_us: stats.max_ns() as f64 / 1e3,
            last_us: last_ns as f64 / 1e3,
            overruns,
            cycles: stats.count(),
        }
    }
}

/// One zone of a ToF input's last frame, for viewers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TofPoint {
    /// Input index.
    pub input: usize,
    /// The zone's point, base frame (at its reported distance whatever its
    /// fate).
    pub point: [f64; 3],
    /// What perception made of it.
    pub fate: ZoneFate,
}

/// The controller's state at one cycle, in buffers sized at start-up.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Runtime time, s.
    pub time: f64,
    /// Cycle count.
    pub cycle: u64,
    /// Run state.
    pub status: Status,
    /// What started the current safe stop.
    pub stop_reason: Option<Fault>,
    /// The plugin's own message about the stop, if it gave one.
    pub stop_detail: String,
    /// The most recent fault.
    pub last_fault: Option<Fault>,
    /// Fault counters.
    pub faults: Faults,
    /// Cycle-time statistics.
    pub timing: CycleTimes,
    /// One report per task, priority order.
    pub tasks: Vec<TaskReport>,
    /// Stale flag per input.
    pub stale: Vec<bool>,
    /// Sample ages per input at command publication (empty when the
    /// snapshot did not come from a control loop).
    pub ages: Vec<AgeSummary>,
    /// Port counters per input (transport received / overwritten /
    /// refused, undecodable, duplicates; empty outside a control loop).
    pub ports: Vec<PortStats>,
    /// Contacts (input index, contact), at most [`MAX_LISTED`] per input.
    pub contacts: Vec<(usize, PsContact)>,
    /// Obstacles (input index, obstacle), at most [`MAX_LISTED`] per input.
    pub obstacles: Vec<(usize, PsObstacle)>,
    /// Every zone of every ToF input's last frame (not in the JSON: for
    /// viewers, `docs/FOXGLOVE.md`).
    pub tof_points: Vec<TofPoint>,
    /// DBSCAN label (obstacle index, −1 = noise) of every kept ToF point,
    /// in `tof_points` order of the points of fate `Obstacle` or `Noise`.
    pub tof_labels: Vec<i32>,
    /// Measured joint positions.
    pub q: Vec<f64>,
    /// Commanded joint velocities.
    pub command: Vec<f64>,
    /// Snapshots dropped so far because the consumer was behind.
    pub dropped: u64,
}

impl Snapshot {
    /// An empty snapshot with room for everything `rt` can report.
    pub fn for_runtime(rt: &Runtime) -> Snapshot {
        let inputs = rt.input_names().count();
        let n = rt.model().dof();
        let zones: usize = (0..inputs).map(|i| rt.tof_zones(i).0.len()).sum();
        Snapshot {
            time: 0.0,
            cycle: 0,
            status: Status::Running,
            stop_reason: None,
            stop_detail: String::with_capacity(1024),
            last_fault: None,
            faults: Faults::default(),
            timing: CycleTimes::default(),
            tasks: Vec::with_capacity(rt.task_names().count()),
            stale: Vec::with_capacity(inputs),
            ages: Vec::with_capacity(inputs),
            ports: Vec::with_capacity(inputs),
            contacts: Vec::with_capacity(MAX_LISTED * inputs),
            obstacles: Vec::with_capacity(MAX_LISTED * inputs),
            tof_points: Vec::with_capacity(zones),
            tof_labels: Vec::with_capacity(zones),
            q: Vec::with_capacity(n),
            command: Vec::with_capacity(n),
            dropped: 0,
        }
    }

    /// Copy the runtime's state after its last cycle (joint positions `q`).
    /// Allocation-free when `self` came from [`Snapshot::for_runtime`] of the
    /// same runtime.
    pub fn fill(&mut self, rt: &Runtime, q: &[f64], timing: CycleTimes) {
        self.time = rt.time();
        self.cycle = rt.cycles();
        self.status = rt.status();
        self.stop_reason = rt.stop_reason();
        let detail = self.stop_reason.as_ref().map_or("", |f| rt.fault_detail(f));
        crate::cycle::keep_message(&mut self.stop_detail, detail);
        self.last_fault = rt.last_fault();
        self.faults = *rt.faults();
        self.timing = timing;
        self.tasks.clear();
        self.tasks.extend(rt.task_reports().copied());
        self.stale.clear();
        self.contacts.clear();
        self.obstacles.clear();
        self.tof_points.clear();
        self.tof_labels.clear();
        for i in 0..rt.input_names().count() {
            let (points, fates) = rt.tof_zones(i);
            let room = self.tof_points.capacity() - self.tof_points.len();
            self.tof_points
                .extend(points.iter().zip(fates).take(room).map(|(p, f)| TofPoint {
                    input: i,
                    point: [p.x, p.y, p.z],
                    fate: *f,
                }));
            let room = self.tof_labels.capacity() - self.tof_labels.len();
            self.tof_labels
                .extend(rt.tof_clusters(i).1.iter().take(room).copied());
            self.stale.push(rt.input_stale(i));
            let room = self.contacts.capacity() - self.contacts.len();
            self.contacts.extend(
                rt.contacts(i)
                    .iter()
                    .take(MAX_LISTED.min(room))
                    .map(|c| (i, *c)),
            );
            let room = self.obstacles.capacity() - self.obstacles.len();
            self.obstacles.extend(
                rt.obstacles(i)
                    .iter()
                    .take(MAX_LISTED.min(room))
                    .map(|o| (i, *o)),
            );
        }
        self.q.clear();
        self.q.extend(q.iter().take(self.q.capacity()));
        self.command.clear();
        self.command
            .extend(rt.command().iter().take(self.command.capacity()));
    }

    /// The JSON state message of schema [`SCHEMA`] (allocates: call it off the
    /// cycle thread).
    pub fn to_json(&self, names: &Names) -> Value {
        let status = match self.status {
            Status::Running => "running",
            Status::Stopping => "stopping",
            Status::Stopped => "stopped",
        };
        let tasks: Vec<Value> = self
            .tasks
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let (name, plugin, version) = names.tasks.get(i).map_or(("?", "?", "?"), |t| {
                    (t.0.as_str(), t.1.as_str(), t.2.as_str())
                });
                json!({
                    "name": name,
                    "plugin": plugin,
                    "version": version,
                    "priority": i + 1,
                    "ran": t.ran,
                    "dropped": t.dropped,
                    "disabled": t.disabled,
                    "restarts": t.restarts,
                    "weight": finite(t.weight),
                    "rows": t.rows,
                    "rank": t.stats.rank,
                    "activation": finite(t.activation),
                    "residual": finite(t.residual),
                    "task_residual": finite(t.stats.residual),
                    "min_singular": finite(t.stats.min_singular),
                    "phase": t.phase,
                    "flags": t.flags,
                })
            })
            .collect();
        let inputs: Vec<Value> = self
            .stale
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let mut v = json!({
                    "name": names.inputs.get(i).map_or("?", |n| n.0.as_str()),
                    "kind": names.inputs.get(i).map_or("?", |n| n.1.as_str()),
                    "stale": s,
                });
                if let Some(p) = self.ports.get(i) {
                    v["port"] = json!({
                        "received": p.transport.received,
                        "overwritten": p.transport.overwritten,
                        "refused": p.transport.refused,
                        "undecodable": p.undecodable,
                        "duplicates": p.duplicates,
                        "errors": p.errors,
                    });
                }
                if let Some(a) = self.ages.get(i) {
                    v["age_ms"] = json!({
                        "p50": finite(a.p50_ms),
                        "p99": finite(a.p99_ms),
                        "max": finite(a.max_ms),
                        "count": a.count,
                    });
                }
                v
            })
            .collect();
        let input_name = |i: usize| names.inputs.get(i).map_or("?", |n| n.0.as_str());
        let link_name = |l: u32| names.links.get(l as usize).map_or("?", String::as_str);
        let contacts: Vec<Value> = self
            .contacts
            .iter()
            .map(|(i, c)| {
                json!({
                    "input": input_name(*i),
                    "link": link_name(c.link),
                    "taxels": c.taxels,
                    "point": c.point.map(finite),
                    "normal": c.normal.map(finite),
                    "force": finite(c.force),
                    "force_n": names
                        .counts_per_newton
                        .get(*i)
                        .copied()
                        .flatten()
                        .map(|k| finite(c.force / k)),
                })
            })
            .collect();
        let obstacles: Vec<Value> = self
            .obstacles
            .iter()
            .map(|(i, o)| {
                let d = o.distance;
                json!({
                    "input": input_name(*i),
                    "sensor": o.sensor,
                    "sensor_link": link_name(o.sensor_link),
                    "centroid": o.centroid.map(finite),
                    "sensor_position": o.sensor_position.map(finite),
                    "distance": finite((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()),
                    "points": o.points,
                })
            })
            .collect();
        let f = &self.faults;
        json!({
            "schema": SCHEMA,
            "time": finite(self.time),
            "cycle": self.cycle,
            "status": status,
            "stop_reason": self.stop_reason.map(|x| match self.stop_detail.as_str() {
                "" => names.describe(&x),
                detail => format!("{}: {detail}", names.describe(&x)),
            }),
            "last_fault": self.last_fault.map(|x| names.describe(&x)),
            "cycle_us": {
                "p50": self.timing.p50_us,
                "p99": self.timing.p99_us,
                "max": self.timing.max_us,
                "last": self.timing.last_us,
                "count": self.timing.cycles,
            },
            "overruns": self.timing.overruns,
            "tasks": tasks,
            "inputs": inputs,
            "contacts": contacts,
            "obstacles": obstacles,
            "q": self.q.iter().copied().map(finite).collect::<Vec<_>>(),
            "qdot_cmd": self.command.iter().copied().map(finite).collect::<Vec<_>>(),
            "faults": {
                "task_errors": f.task_errors,
                "bad_outputs": f.bad_outputs,
                "stale_cycles": f.stale_cycles,
                "rejected_samples": f.rejected_samples,
                "saturated_cycles": f.saturated_cycles,
                "safe_stops": f.safe_stops,
                "overruns": f.overruns,
                "swaps": f.swaps,
            },
            "monitor": { "dropped": self.dropped },
        })
    }
}

/// JSON has no NaN: non-finite values become `null`.
fn finite(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// The cycle thread's end of the monitoring channel.
pub struct MonitorTx {
    free: rtrb::Consumer<Box<Snapshot>>,
    full: rtrb::Producer<Box<Snapshot>>,
    every: u64,
    countdown: u64,
    counters: MonitorCounters,
}

/// Snapshots sent and dropped, readable from any thread while the cycle
/// thread owns the [`MonitorTx`].
#[derive(Clone, Debug, Default)]
pub struct MonitorCounters {
    sent: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

impl MonitorCounters {
    /// Snapshots sent.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }
    /// Snapshots dropped because the consumer was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The monitoring thread's end.
pub struct MonitorRx {
    free: rtrb::Producer<Box<Snapshot>>,
    full: rtrb::Consumer<Box<Snapshot>>,
    names: Names,
}

/// A channel for `rt`'s snapshots, offering one every `cycle_rate / rate_hz`
/// cycles, with `depth` snapshots in flight at most.
pub fn channel(rt: &Runtime, rate_hz: f64, depth: usize) -> (MonitorTx, MonitorRx) {
    let depth = depth.max(1);
    let (mut free_tx, free_rx) = rtrb::RingBuffer::new(depth);
    let (full_tx, full_rx) = rtrb::RingBuffer::new(depth);
    for _ in 0..depth {
        free_tx
            .push(Box::new(Snapshot::for_runtime(rt)))
            .expect("ring sized for depth");
    }
    let cycle_rate = 1.0 / rt.dt();
    let every = (cycle_rate / rate_hz.max(1e-9)).round().max(1.0) as u64;
    (
        MonitorTx {
            free: free_rx,
            full: full_tx,
            every,
            countdown: 0,
            counters: MonitorCounters::default(),
        },
        MonitorRx {
            free: free_tx,
            full: full_rx,
            names: Names::of(rt),
        },
    )
}

impl MonitorTx {
    /// Call once per cycle after [`Runtime::step`]: every `every`-th call
    /// fills and sends a snapshot. Never blocks, never allocates. Returns
    /// whether a snapshot was sent.
    pub fn offer(&mut self, rt: &Runtime, q: &[f64], timing: impl FnOnce() -> CycleTimes) -> bool {
        self.offer_with(rt, q, timing, &[], &[])
    }

    /// [`MonitorTx::offer`] with the control loop's per-input sample ages.
    pub fn offer_with(
        &mut self,
        rt: &Runtime,
        q: &[f64],
        timing: impl FnOnce() -> CycleTimes,
        ages: &[SampleAges],
        ports: &[InputPort],
    ) -> bool {
        if self.countdown > 0 {
            self.countdown -= 1;
            return false;
        }
        self.countdown = self.every - 1;
        match self.free.pop() {
            Ok(mut snap) => {
                snap.fill(rt, q, timing());
                snap.ages.clear();
                snap.ages.extend(
                    ages.iter()
                        .take(snap.ages.capacity())
                        .map(SampleAges::summary),
                );
                snap.ports.clear();
                snap.ports.extend(
                    ports
                        .iter()
                        .take(snap.ports.capacity())
                        .map(InputPort::stats),
                );
                snap.dropped = self.counters.dropped();
                // Cannot fail: at most `depth` boxes exist and this one came
                // out of `free`, so `full` has room for it.
                if self.full.push(snap).is_err() {
                    self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                    return false;
                }
                self.counters.sent.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(_) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Snapshots dropped because the consumer was behind.
    pub fn dropped(&self) -> u64 {
        self.counters.dropped()
    }

    /// Snapshots sent.
    pub fn sent(&self) -> u64 {
        self.counters.sent()
    }

    /// The counters, to read them after a control loop took this end.
    pub fn counters(&self) -> MonitorCounters {
        self.counters.clone()
    }

    /// Cycles between snapshots.
    pub fn every(&self) -> u64 {
        self.every
    }
}

/// A control loop's monitoring: a snapshot every `every` cycles, with the
/// loop's cycle times and sample ages.
impl Hook for MonitorTx {
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        let s = cycle.stats;
        self.offer_with(
            cycle.runtime,
            cycle.q,
            || CycleTimes::from_stats(&s.cycle, s.last_cycle_ns, s.overruns),
            &s.ages,
            cycle.ports,
        );
    }
}

impl MonitorRx {
    /// The next snapshot rendered as JSON, if one is waiting; the snapshot
    /// goes back to the pool.
    pub fn next_json(&mut self) -> Option<Value> {
        let snap = self.full.pop().ok()?;
        let v = snap.to_json(&self.names);
        // The pool has room: this box came out of it.
        let _ = self.free.push(snap);
        Some(v)
    }

    /// Call `f` on the next waiting snapshot, then return it to the pool.
    pub fn with_next<R>(&mut self, f: impl FnOnce(&Snapshot, &Names) -> R) -> Option<R> {
        let snap = self.full.pop().ok()?;
        let r = f(&snap, &self.names);
        let _ = self.free.push(snap);
        Some(r)
    }

    /// The names used to render snapshots.
    pub fn names(&self) -> &Names {
        &self.names
    }
}

/// The JSON answer to the stack query: the stack file and every plugin.
pub fn stack_json(rt: &Runtime) -> Value {
    let stack = rt.stack();
    let tasks: Vec<Value> = rt
        .task_plugins_versions()
        .enumerate()
        .map(|(i, (t, p, v))| {
            let task = &stack.tasks[i];
            json!({"priority": i + 1, "name": t, "plugin": p, "version": v,
                   "uses": task.uses, "isolation": task.isolation.isolation.as_str(),
                   "on_error": task.on_error.as_str()})
        })
        .collect();
    let inputs: Vec<Value> = stack
        .inputs
        .values()
        .map(|i| {
            json!({"name": i.name, "kind": i.kind.as_str(), "topic": i.topic,
                   "transport": i.transport.as_str(), "max_age_ms": i.max_age_ms})
        })
        .collect();
    json!({
        "schema": SCHEMA,
        "path": stack.path.display().to_string(),
        "text": stack.text,
        "rate_hz": stack.robot.rate_hz,
        "robot": {"urdf": stack.robot.urdf.display().to_string(), "base": stack.robot.base,
                  "tip": stack.robot.tip, "dof": rt.model().dof(),
                  "joints": rt.model().joint_names()},
        "tasks": tasks,
        "inputs": inputs,
        "output": {"transport": stack.output.transport.as_str(), "topic": stack.output.topic},
        "engine_version": env!("CARGO_PKG_VERSION"),
        "abi": format!("{}.{}", priostack_abi::ABI_MAJOR, priostack_abi::ABI_MINOR),
    })
}

#[cfg(test)]
mod tests;
