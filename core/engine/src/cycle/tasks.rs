//! The tasks' side of a cycle: each plugin, in priority order, gets this
//! cycle's context and writes its rows into its own guarded buffers; what it
//! wrote is checked before the composer sees it, and a failing task gets its
//! `on_error` policy.
//!
//! Two passes: the first decides who runs and hands every isolated task
//! (`isolation = "process"`) its call, the second runs the in-process tasks
//! and collects the isolated ones, in priority order, so that the isolated
//! tasks work in parallel with everything else.
//!
//! What an in-process task is lent (joint positions, velocities, link
//! frames, its inputs' bytes) is a copy made for that task alone: a plugin
//! that writes through the `const` pointers of its context changes neither
//! the runtime's state nor what the next task sees (nor what is recorded),
//! and the write is detected and treated as a fault of that task. An
//! isolated task reads the same values from its request in shared memory,
//! mapped read-only in its process: a write there is a SIGSEGV of its own.

use super::fault::keep_message;
use super::inputs::{Perception, input_kind_code, sample_bytes};
use super::{Fault, Runtime, TaskReport};
use crate::compose::Level;
use crate::config::{OnError, OnStale};
use crate::host::Form;
use crate::host::TaskInstance;
use crate::host::call::{CallContext, JacobianService, OutputBuffers};
use crate::host::isolated::{IsolatedFault, IsolatedTask, RestartState};
use crate::io::InputSample;
use priostack_abi::{PsBytes, PsContact, PsFrame, PsInput, PsObstacle, PsStr};
use std::time::Instant;

/// Where a task's plugin runs.
pub(super) enum Instance {
    /// In this process.
    Local(TaskInstance),
    /// In a process of its own.
    Isolated(Box<dyn IsolatedTask>),
}

impl Instance {
    pub(super) fn form(&self) -> Form {
        match self {
            Instance::Local(i) => i.form(),
            Instance::Isolated(i) => i.form(),
        }
    }
    pub(super) fn max_rows(&self) -> usize {
        match self {
            Instance::Local(i) => i.max_rows(),
            Instance::Isolated(i) => i.max_rows(),
        }
    }
    /// Plugin name and version.
    pub(super) fn plugin(&self) -> (&str, &str) {
        match self {
            Instance::Local(i) => (i.plugin().name(), i.plugin().version()),
            Instance::Isolated(i) => (&i.identity().name, &i.identity().version),
        }
    }
    /// Reset the plugin's state; false when it could not be.
    pub(super) fn reset(&mut self) -> bool {
        match self {
            Instance::Local(i) => i.reset().is_ok(),
            Instance::Isolated(i) => i.reset().is_ok(),
        }
    }
}

pub(super) struct TaskSlot {
    pub(super) name: String,
    pub(super) instance: Instance,
    pub(super) uses: Vec<usize>,
    pub(super) on_error: OnError,
    /// Two output buffers: the plugin writes into `1 - live`; a checked
    /// output becomes `live`, so the last valid output survives a faulty one
    /// (a dropped task fades out from it).
    pub(super) buffers: [OutputBuffers; 2],
    pub(super) live: usize,
    /// Rows of the output in `buffers[live]`, once there is a valid one.
    pub(super) held_rows: Option<usize>,
    /// Share of the task's output that reaches the composer, ramping toward
    /// `weight_target` (0 for a dropped or disabled task) over
    /// [`TASK_RAMP_S`](super::TASK_RAMP_S).
    pub(super) weight: f64,
    pub(super) weight_target: f64,
    /// The live output's activations and gradient times `weight`.
    pub(super) scaled_activation: Vec<f64>,
    pub(super) scaled_gradient: Vec<f64>,
    /// Whether the composer takes this task this cycle.
    pub(super) composes: bool,
    /// Whether the task is called this cycle (set by the first pass).
    runs: bool,
    pub(super) contacts: Vec<PsContact>,
    pub(super) obstacles: Vec<PsObstacle>,
    pub(super) ps_inputs: Vec<PsInput>,
    /// An in-process task's own copy of each used input's bytes (8-aligned
    /// words, sized at build for the input's largest payload).
    lent_bytes: Vec<Vec<u64>>,
    pub(super) dropped: bool,
    /// Switched off by an operator: runs, composed with a weight ramping
    /// to 0 (and back to 1 when switched on again).
    pub(super) disabled: bool,
    pub(super) report: TaskReport,
    /// Wall-clock time of the last `update` (for an isolated task: from the
    /// call to its answer), ns.
    pub(super) ns: u64,
    /// The plugin's message of its last failed call (capacity fixed at
    /// build: copying it never allocates).
    pub(super) message: String,
}

/// What [`TaskSlot::new`] sizes a slot for.
pub(super) struct SlotSize {
    pub(super) dof: usize,
    pub(super) contacts: usize,
    pub(super) obstacles: usize,
    /// Largest payload of each used input, bytes.
    pub(super) input_bytes: Vec<usize>,
}

impl TaskSlot {
    pub(super) fn new(
        name: String,
        instance: Instance,
        uses: Vec<usize>,
        on_error: OnError,
        size: SlotSize,
    ) -> TaskSlot {
        let m = instance.max_rows();
        let dof = size.dof;
        let lent_bytes = match instance {
            Instance::Local(_) => size
                .input_bytes
                .iter()
                .map(|&b| vec![0u64; b.div_ceil(8)])
                .collect(),
            // Its bytes cross into the child's read-only request instead.
            Instance::Isolated(_) => Vec::new(),
        };
        TaskSlot {
            name,
            buffers: [OutputBuffers::new(m, dof), OutputBuffers::new(m, dof)],
            live: 0,
            held_rows: None,
            weight: 1.0,
            weight_target: 1.0,
            scaled_activation: vec![0.0; m],
            scaled_gradient: vec![0.0; dof],
            composes: false,
            runs: false,
            instance,
            ps_inputs: Vec::with_capacity(uses.len()),
            uses,
            on_error,
            contacts: Vec::with_capacity(size.contacts),
            obstacles: Vec::with_capacity(size.obstacles),
            lent_bytes,
            dropped: false,
            disabled: false,
            report: TaskReport::default(),
            ns: 0,
            message: String::with_capacity(MESSAGE_CAPACITY),
        }
    }

    /// The composer level of the live output, scaled by the weight (the
    /// output as the plugin wrote it at full weight).
    pub(super) fn level(&mut self) -> Level<'_> {
        let rows = self.held_rows.unwrap_or(0);
        let form = self.instance.form();
        let out = &self.buffers[self.live];
        if self.weight >= 1.0 {
            return out.level(form, rows);
        }
        let w = self.weight;
        for (s, a) in self.scaled_activation.iter_mut().zip(out.activation(rows)) {
            *s = w * a;
        }
        for (s, g) in self.scaled_gradient.iter_mut().zip(out.gradient()) {
            *s = w * g;
        }
        let values = match form {
            Form::Reference => out.reference(rows),
            Form::Gradient => &self.scaled_gradient[..],
        };
        Level::new(
            form,
            rows,
            out.jacobian(rows),
            values,
            &self.scaled_activation[..rows],
        )
    }

    /// Move the weight one cycle of `step` toward its target.
    fn ramp(&mut self, step: f64) {
        self.weight = if self.weight < self.weight_target {
            (self.weight + step).min(self.weight_target)
        } else {
            (self.weight - step).max(self.weight_target)
        };
    }
}

/// Point each of an in-process task's `inputs` at its own copy of the bytes
/// (the original stays the runtime's, for perception, recording and the
/// other tasks).
fn lend_bytes(inputs: &mut [PsInput], copies: &mut [Vec<u64>]) {
    for (input, copy) in inputs.iter_mut().zip(copies) {
        let len = input.bytes.len.min(copy.len() * 8);
        // SAFETY: `input.bytes` points at `len` initialised bytes of this
        // cycle's sample (set just before from a live borrow); `copy`
        // holds at least `len` bytes and does not overlap it.
        unsafe {
            std::ptr::copy_nonoverlapping(input.bytes.ptr, copy.as_mut_ptr().cast(), len);
        }
        input.bytes = PsBytes {
            ptr: copy.as_ptr().cast(),
            len,
        };
    }
}

/// True when the task left every lent copy of input bytes as it was.
fn bytes_untouched(lent: &[PsInput], originals: &[PsInput]) -> bool {
    lent.iter().zip(originals).all(|(lent, orig)| {
        // SAFETY: both point at `len` initialised bytes alive for the
        // cycle (the sample and this slot's copy).
        unsafe {
            std::slice::from_raw_parts(lent.bytes.ptr, lent.bytes.len)
                == std::slice::from_raw_parts(orig.bytes.ptr, orig.bytes.len)
        }
    })
}

impl TaskSlot {
    /// The task's fault: its reaction, and the fault to stop for, if any.
    fn fail(&mut self, f: Fault) -> Option<Fault> {
        if let Instance::Isolated(t) = &mut self.instance {
            t.fail();
        }
        match self.on_error {
            OnError::Stop => Some(f),
            OnError::DropTask => {
                self.dropped = true;
                self.report.dropped = true;
                self.weight_target = 0.0;
                None
            }
        }
    }

    /// An isolated task that was dropped and restarts: back in once ready.
    fn poll_restart(&mut self) {
        let Instance::Isolated(t) = &mut self.instance else {
            return;
        };
        if t.poll_restart() == RestartState::Ready {
            self.dropped = false;
            self.report.dropped = false;
            self.report.restarts += 1;
            self.weight_target = self.target();
        }
    }

    /// The weight this task ramps toward.
    pub(super) fn target(&self) -> f64 {
        if self.dropped || self.disabled {
            0.0
        } else {
            1.0
        }
    }
}

/// Bytes of a plugin's error message kept for the fault's description (the
/// host's error buffer holds as many).
const MESSAGE_CAPACITY: usize = 1024;

/// The copies of the cycle's state lent to one task (sized at build).
pub(super) struct Lent {
    pub(super) q: Vec<f64>,
    pub(super) qd: Vec<f64>,
    pub(super) frames: Vec<PsFrame>,
}

impl Lent {
    pub(super) fn new(dof: usize, links: usize) -> Lent {
        Lent {
            q: vec![0.0; dof],
            qd: vec![0.0; dof],
            frames: vec![PsFrame::default(); links],
        }
    }

    fn fill(&mut self, q: &[f64], qd: &[f64], frames: &[PsFrame]) {
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.frames.copy_from_slice(frames);
    }

    /// True when the task left its copies as they were lent (bit for bit).
    fn untouched(&self, q: &[f64], qd: &[f64], frames: &[PsFrame]) -> bool {
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        same(&self.q, q)
            && same(&self.qd, qd)
            && self
                .frames
                .iter()
                .zip(frames)
                .all(|(a, b)| same(&a.position, &b.position) && same(&a.rotation, &b.rotation))
    }
}

impl Runtime {
    pub(super) fn run_tasks(&mut self, time: f64, q: &[f64], samples: &[Option<InputSample<'_>>]) {
        let jacobian = JacobianService::new(&self.model, &self.kin);
        let qd = self.saturator.last();
        let step = self.dt / super::TASK_RAMP_S;
        let mut stop = None;
        // First pass: who runs this cycle and on what; every isolated task
        // gets its call now, so that they all work while the in-process
        // tasks run.
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            slot.runs = false;
            slot.report.ran = false;
            slot.report.rows = 0;
            slot.ns = 0;
            slot.ramp(step);
            slot.report.weight = slot.weight;
            if slot.dropped {
                slot.poll_restart();
            }
            // A dropped task no longer runs; its last valid output fades out.
            slot.composes = slot.held_rows.is_some() && slot.weight > 0.0;
            if slot.dropped {
                continue;
            }
            // A task whose input is stale with drop_task sits out while stale.
            let blocked = slot
                .uses
                .iter()
                .any(|&u| self.inputs[u].stale && self.inputs[u].on_stale == OnStale::DropTask);
            if blocked {
                slot.composes = false;
                continue;
            }
            slot.contacts.clear();
            slot.obstacles.clear();
            slot.ps_inputs.clear();
            for &u in &slot.uses {
                let input = &self.inputs[u];
                match &input.perception {
                    Perception::Skin { contacts, .. } => slot.contacts.extend_from_slice(contacts),
                    Perception::Tof { obstacles, .. } => {
                        slot.obstacles.extend_from_slice(obstacles)
                    }
                    Perception::None => {}
                }
                // Only an accepted sample's bytes reach a plugin: a refused one
                // (replay, bad stamp, stale history) is withheld.
                let (bytes, sequence) = match samples[u] {
                    Some(s) if input.last_sequence == Some(s.sequence) => {
                        (sample_bytes(&s.data), s.sequence)
                    }
                    _ => (&[][..], input.last_sequence.unwrap_or(0)),
                };
                slot.ps_inputs.push(PsInput {
                    name: PsStr::new(&input.name),
                    kind: input_kind_code(input.kind),
                    fresh: u32::from(!input.stale),
                    sequence,
                    stamp_ns: (input.last_stamp.max(0.0) * 1e9) as u64,
                    bytes: PsBytes {
                        ptr: bytes.as_ptr(),
                        len: bytes.len(),
                    },
                });
            }
            slot.runs = true;
            if let Instance::Isolated(task) = &mut slot.instance {
                // Serialised into the child's read-only request: no copies
                // needed here.
                let ctx = CallContext {
                    time,
                    dt: self.dt,
                    cycle: self.cycle,
                    q,
                    qd,
                    frames: &self.frames,
                    jacobian: &jacobian,
                    contacts: &slot.contacts,
                    obstacles: &slot.obstacles,
                    inputs: &slot.ps_inputs,
                };
                slot.ns = self.probe.now_ns();
                if let Err(what) = task.dispatch(&ctx) {
                    slot.runs = false;
                    let fault = isolated_fault(ti, what);
                    self.last_fault = Some(fault);
                    self.faults.task_errors += 1;
                    if let Some(f) = slot.fail(fault) {
                        stop.get_or_insert(f);
                    }
                }
            }
        }

        // Second pass, in priority order: run each in-process task, collect
        // each isolated one, and check what they wrote.
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            if !slot.runs {
                continue;
            }
            self.probe.enter_task(ti);
            let form = slot.instance.form();
            let next = 1 - slot.live;
            let mut out = slot.buffers[next].output();
            let result = match &mut slot.instance {
                Instance::Local(instance) => {
                    self.lent.fill(q, qd, &self.frames);
                    self.originals.clear();
                    self.originals.extend_from_slice(&slot.ps_inputs);
                    lend_bytes(&mut slot.ps_inputs, &mut slot.lent_bytes);
                    let ctx = CallContext {
                        time,
                        dt: self.dt,
                        cycle: self.cycle,
                        q: &self.lent.q,
                        qd: &self.lent.qd,
                        frames: &self.lent.frames,
                        jacobian: &jacobian,
                        contacts: &slot.contacts,
                        obstacles: &slot.obstacles,
                        inputs: &slot.ps_inputs,
                    }
                    .to_abi();
                    let t0 = Instant::now();
                    let result = instance.update(&ctx, &mut out);
                    slot.ns = t0.elapsed().as_nanos() as u64;
                    match result {
                        Err(e) => {
                            keep_message(&mut slot.message, e.message);
                            Err(Fault::TaskError {
                                task: ti,
                                status: e.status,
                            })
                        }
                        Ok(()) if !self.lent.untouched(q, qd, &self.frames) => {
                            Err(Fault::InputsWritten { task: ti })
                        }
                        Ok(()) if !bytes_untouched(&slot.ps_inputs, &self.originals) => {
                            Err(Fault::InputsWritten { task: ti })
                        }
                        Ok(()) => Ok(()),
                    }
                }
                Instance::Isolated(task) => {
                    let result = task.collect(&mut out, &mut slot.message);
                    slot.ns = self.probe.now_ns().saturating_sub(slot.ns);
                    result.map_err(|what| isolated_fault(ti, what))
                }
            };
            self.probe.leave_task();
            let fault = match result {
                Err(f) => Some(f),
                Ok(()) => slot.buffers[next]
                    .check(&out, form)
                    .err()
                    .map(|what| Fault::TaskOutput { task: ti, what }),
            };
            if let Some(f) = fault {
                match f {
                    Fault::TaskError { .. } | Fault::Process { .. } => self.faults.task_errors += 1,
                    _ => self.faults.bad_outputs += 1,
                }
                self.last_fault = Some(f);
                if let Some(f) = slot.fail(f) {
                    stop.get_or_insert(f);
                }
                continue;
            }
            slot.live = next;
            slot.held_rows = Some(out.rows as usize);
            slot.composes = slot.weight > 0.0;
            let rows = out.rows as usize;
            slot.report.rows = rows;
            slot.report.ran = true;
            slot.report.residual = out.residual;
            slot.report.phase = out.phase;
            slot.report.flags = out.flags;
            slot.report.activation = slot.buffers[slot.live]
                .activation(rows)
                .iter()
                .copied()
                .fold(0.0, f64::max);
        }
        if let Some(f) = stop {
            self.begin_stop(f);
        }
    }
}

/// The runtime's fault for an isolated task's.
fn isolated_fault(task: usize, what: IsolatedFault) -> Fault {
    match what {
        IsolatedFault::Process(what) => Fault::Process { task, what },
        IsolatedFault::Plugin { status } => Fault::TaskError { task, status },
        IsolatedFault::Output(what) => Fault::TaskOutput { task, what },
    }
}
