//! The tasks' side of a cycle: each plugin, in priority order, gets this
//! cycle's context and writes its rows into its own guarded buffers; what it
//! wrote is checked before the composer sees it, and a failing task gets its
//! `on_error` policy.
//!
//! What a task is lent (joint positions, velocities, link frames) is a copy
//! made for that task alone: a plugin that writes through the `const`
//! pointers of its context changes neither the runtime's state nor what the
//! next task sees, and the write is detected and treated as a fault of that
//! task.

use super::fault::keep_message;
use super::inputs::{Perception, input_kind_code, sample_bytes};
use super::{Fault, Runtime, TaskReport};
use crate::compose::Level;
use crate::config::{OnError, OnStale};
use crate::host::Form;
use crate::host::TaskInstance;
use crate::host::call::{CallContext, JacobianService, OutputBuffers};
use crate::io::InputSample;
use priostack_abi::{PsBytes, PsContact, PsFrame, PsInput, PsObstacle, PsStr};
use std::time::Instant;

pub(super) struct TaskSlot {
    pub(super) name: String,
    pub(super) instance: TaskInstance,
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
    pub(super) contacts: Vec<PsContact>,
    pub(super) obstacles: Vec<PsObstacle>,
    pub(super) ps_inputs: Vec<PsInput>,
    pub(super) dropped: bool,
    pub(super) report: TaskReport,
    /// Wall-clock time of the last `update`, ns.
    pub(super) ns: u64,
    /// The plugin's message of its last failed call (capacity fixed at
    /// build: copying it never allocates).
    pub(super) message: String,
}

impl TaskSlot {
    pub(super) fn new(
        name: String,
        instance: TaskInstance,
        uses: Vec<usize>,
        on_error: OnError,
        dof: usize,
        contacts: usize,
        obstacles: usize,
    ) -> TaskSlot {
        let m = instance.max_rows();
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
            instance,
            ps_inputs: Vec::with_capacity(uses.len()),
            uses,
            on_error,
            contacts: Vec::with_capacity(contacts),
            obstacles: Vec::with_capacity(obstacles),
            dropped: false,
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
        let mut stop = None;
        let step = self.dt / super::TASK_RAMP_S;
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            slot.report.ran = false;
            slot.report.rows = 0;
            slot.ns = 0;
            slot.ramp(step);
            slot.report.weight = slot.weight;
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
            self.lent.fill(q, qd, &self.frames);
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
            let form = slot.instance.form();
            let next = 1 - slot.live;
            let mut out = slot.buffers[next].output();
            let t0 = Instant::now();
            let result = slot.instance.update(&ctx, &mut out);
            slot.ns = t0.elapsed().as_nanos() as u64;
            let fault = match result {
                Err(e) => {
                    keep_message(&mut slot.message, e.message);
                    self.faults.task_errors += 1;
                    Some(Fault::TaskError {
                        task: ti,
                        status: e.status,
                    })
                }
                Ok(()) if !self.lent.untouched(q, qd, &self.frames) => {
                    self.faults.bad_outputs += 1;
                    Some(Fault::InputsWritten { task: ti })
                }
                Ok(()) => match slot.buffers[next].check(&out, form) {
                    Err(what) => {
                        self.faults.bad_outputs += 1;
                        Some(Fault::TaskOutput { task: ti, what })
                    }
                    Ok(_) => None,
                },
            };
            if let Some(f) = fault {
                self.last_fault = Some(f);
                match slot.on_error {
                    OnError::Stop => {
                        stop.get_or_insert(f);
                    }
                    OnError::DropTask => {
                        slot.dropped = true;
                        slot.report.dropped = true;
                        slot.weight_target = 0.0;
                    }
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
