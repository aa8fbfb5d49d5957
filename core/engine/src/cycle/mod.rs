//! The control cycle: one [`Runtime`] owns a loaded stack (robot model, plugin
//! instances, perception, composer, limits) and turns the latest samples and
//! joint positions into a safe joint-velocity command, every cycle, without
//! allocating.
//!
//! ```text
//! samples ─ freshness/order check ─ perception (new frames only) ─┐
//! q ─ kinematics (all frames once) ───────────────────────────────┤
//!   joint-limit task, then each plugin in priority order ─ composer ─ saturator ─ command
//! ```
//!
//! Faults never reach the robot: a plugin error, panic, non-finite or mis-sized
//! output, a stale input with `on_stale = "stop"` or a non-finite state start a
//! latched [safe stop](Status::Stopping) that decelerates within the joint
//! acceleration limits; `on_error = "drop_task"` removes only the failing task.
//! Every fault is counted in [`Faults`] and the last one kept in [`Fault`] form
//! (no allocation); [`Runtime::describe_fault`] renders it for people.
//!
//! The loop reports each [`Tick`] of its pacer through [`Runtime::note_tick`]:
//! overruns are counted and `limits.max_overruns` consecutive ones stop the
//! robot. [`Runtime::swap`] replaces the stack at a cycle boundary without a
//! velocity jump. docs/SAFETY.md lists every fault with its reaction and test.

mod build;
mod stages;
mod timing;
mod watchdog;

pub use build::{BuildError, acceleration_limits};
pub use stages::{Stage, StageTimes};
pub use timing::{CycleStats, Pacer, Tick};
pub use watchdog::CommandWatchdog;

use crate::compose::{Composer, Level, LevelStats, Saturator, joint_limit_level};
use crate::config::{InputKind, OnError, OnStale, Stack};
use crate::host::{TaskForm, TaskInstance};
use crate::perception::{ContactExtractor, ObstacleExtractor, TactileFrameRef, TofFrameRef};
use crate::robot::{Kinematics, RobotModel};
use priostack_abi::{
    PS_ERR, PS_OK, PsBytes, PsContact, PsContext, PsFrame, PsInput, PsMatrixMut, PsObstacle,
    PsSlice, PsSliceMut, PsStatus, PsStr, PsTaskOutput,
};
use std::ffi::c_void;
use std::time::Instant;

/// The payload of one sample, borrowed from wherever it arrived (the
/// simulator's buffers, or a transport's receive buffer / shared memory).
#[derive(Clone, Copy, Debug)]
pub enum SampleData<'a> {
    /// Raw taxel values, one per taxel in calibration order.
    Tactile(&'a [u16]),
    /// ToF zones, sensor-major, as in the calibration.
    Tof {
        /// Distances, mm.
        distance_mm: &'a [u16],
        /// Per-zone status.
        status: &'a [u8],
    },
    /// Anything else.
    Bytes(&'a [u8]),
}

/// The latest sample of one input.
#[derive(Clone, Copy, Debug)]
pub struct InputSample<'a> {
    /// Publisher's sequence number (strictly increasing for new samples).
    pub sequence: u64,
    /// Acquisition time, seconds, on the runtime's clock.
    pub stamp: f64,
    /// The payload.
    pub data: SampleData<'a>,
}

/// Run state of the runtime.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Composing commands.
    Running,
    /// Safe stop in progress: decelerating within the acceleration limits.
    Stopping,
    /// Stopped and holding zero velocity, latched until [`Runtime::reset`].
    Stopped,
}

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
    },
}

/// Kinds of bad task output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFault {
    /// `rows > max_rows`.
    TooManyRows,
    /// NaN or infinity in the Jacobian.
    NonFiniteJacobian,
    /// NaN or infinity in the reference or gradient.
    NonFiniteReference,
    /// Activation outside [0, 1] or not finite.
    BadActivation,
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
    /// True when the task was dropped (permanently).
    pub dropped: bool,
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

// One per input, built once and never moved on the hot path: boxing the
// extractors would only add an indirection.
#[allow(clippy::large_enum_variant)]
enum Perception {
    None,
    Skin {
        extractor: ContactExtractor,
        contacts: Vec<PsContact>,
    },
    Tof {
        extractor: ObstacleExtractor,
        obstacles: Vec<PsObstacle>,
    },
}

struct InputState {
    name: String,
    kind: InputKind,
    max_age: f64,
    on_stale: OnStale,
    last_sequence: Option<u64>,
    /// Last refused sequence, so a refused sample offered every cycle is counted once.
    last_refused: Option<u64>,
    last_stamp: f64,
    stale: bool,
    perception: Perception,
}

struct TaskSlot {
    name: String,
    instance: TaskInstance,
    form: TaskForm,
    max_rows: usize,
    uses: Vec<usize>,
    on_error: OnError,
    jacobian: Vec<f64>,
    reference: Vec<f64>,
    gradient: Vec<f64>,
    activation: Vec<f64>,
    contacts: Vec<PsContact>,
    obstacles: Vec<PsObstacle>,
    ps_inputs: Vec<PsInput>,
    dropped: bool,
    report: TaskReport,
    /// Wall-clock time of the last `update`, ns.
    ns: u64,
}

/// Host side of the Jacobian callback: the model and this cycle's frames.
struct JacobianHost<'a> {
    model: &'a RobotModel,
    kin: &'a Kinematics,
}

unsafe extern "C" fn jacobian_service(
    host: *const c_void,
    link: u32,
    point: *const f64,
    out: PsMatrixMut,
) -> PsStatus {
    if host.is_null() || point.is_null() || out.ptr.is_null() {
        return PS_ERR;
    }
    // SAFETY: `host` is the JacobianHost the runtime put in this cycle's
    // context; `point` has 3 values (ABI contract).
    let (h, p) = unsafe {
        (
            &*host.cast::<JacobianHost<'_>>(),
            [*point, *point.add(1), *point.add(2)],
        )
    };
    let n = h.model.dof();
    let link = link as usize;
    if link >= h.model.link_names().len()
        || out.rows < 3
        || out.cols != n
        || !p.iter().all(|v| v.is_finite())
    {
        return PS_ERR;
    }
    let len = 2 * out.row_stride + n.saturating_sub(1) * out.col_stride + 1;
    // SAFETY: the plugin promises `out` covers 3 × n elements with its strides.
    let buf = unsafe { std::slice::from_raw_parts_mut(out.ptr, len) };
    h.kin.point_jacobian(
        h.model,
        link,
        &nalgebra::Vector3::new(p[0], p[1], p[2]),
        buf,
        out.row_stride,
        out.col_stride,
    );
    PS_OK
}

/// A loaded stack, ready to run cycles.
pub struct Runtime {
    stack: Stack,
    model: RobotModel,
    kin: Kinematics,
    frames: Vec<PsFrame>,
    inputs: Vec<InputState>,
    tasks: Vec<TaskSlot>,
    composer: Composer,
    saturator: Saturator,
    jl_jacobian: Vec<f64>,
    jl_reference: Vec<f64>,
    jl_activation: Vec<f64>,
    jl_stats: LevelStats,
    command: Vec<f64>,
    status: Status,
    last_fault: Option<Fault>,
    stop_reason: Option<Fault>,
    faults: Faults,
    dt: f64,
    start_time: Option<f64>,
    time: f64,
    cycle: u64,
    last_cycle_ns: u64,
    stage_ns: StageTimes,
}

impl Runtime {
    /// Load robot, calibrations and plugins for `stack` and size every buffer.
    pub fn new(stack: Stack) -> Result<Runtime, BuildError> {
        build::build(stack)
    }

    /// The stack this runtime runs.
    pub fn stack(&self) -> &Stack {
        &self.stack
    }
    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }
    /// This cycle's kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }
    /// Input names, in the order `step` expects samples.
    pub fn input_names(&self) -> impl Iterator<Item = &str> {
        self.inputs.iter().map(|i| i.name.as_str())
    }
    /// Input kinds, in the same order.
    pub fn input_kinds(&self) -> impl Iterator<Item = InputKind> + '_ {
        self.inputs.iter().map(|i| i.kind)
    }
    /// Task names in priority order.
    pub fn task_names(&self) -> impl Iterator<Item = &str> {
        self.tasks.iter().map(|t| t.name.as_str())
    }
    /// Plugin name and version of each task.
    pub fn task_plugins(&self) -> impl Iterator<Item = (&str, &str)> {
        self.tasks
            .iter()
            .map(|t| (t.instance.plugin().name(), t.instance.plugin().version()))
    }

    /// (task name, plugin name, plugin version) in priority order.
    pub fn task_plugins_versions(&self) -> impl Iterator<Item = (&str, &str, &str)> {
        self.tasks.iter().map(|t| {
            (
                t.name.as_str(),
                t.instance.plugin().name(),
                t.instance.plugin().version(),
            )
        })
    }

    /// Largest wire message (see [`crate::wire`]) input `i` can carry: sized
    /// from its calibration for tactile and ToF inputs, from the robot for
    /// joint state, `bytes_max` for opaque inputs.
    pub fn input_message_len(&self, i: usize, bytes_max: usize) -> usize {
        use crate::wire;
        match (&self.inputs[i].perception, self.inputs[i].kind) {
            (Perception::Skin { extractor, .. }, _) => wire::tactile_len(extractor.taxels()),
            (Perception::Tof { extractor, .. }, _) => wire::tof_len(extractor.total_zones()),
            (_, InputKind::JointState) => wire::joint_state_len(self.model.dof()),
            _ => wire::bytes_len(bytes_max),
        }
    }

    /// Index of the input called `name` (in [`Runtime::input_names`] order).
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|i| i.name == name)
    }

    /// Per-task reports of the last cycle, in priority order.
    pub fn task_reports(&self) -> impl Iterator<Item = &TaskReport> {
        self.tasks.iter().map(|t| &t.report)
    }
    /// Report of task `index`.
    pub fn task_report(&self, index: usize) -> Option<&TaskReport> {
        self.tasks.get(index).map(|t| &t.report)
    }
    /// Index of the task called `name`.
    pub fn task_index(&self, name: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t.name == name)
    }
    /// Composer statistics of the built-in joint-limit level.
    pub fn joint_limit_stats(&self) -> LevelStats {
        self.jl_stats
    }
    /// Contacts of the last skin frame of input `index` (empty for other kinds).
    pub fn contacts(&self, input: usize) -> &[PsContact] {
        match self.inputs.get(input).map(|i| &i.perception) {
            Some(Perception::Skin { contacts, .. }) => contacts,
            _ => &[],
        }
    }
    /// Obstacles of the last ToF frame of input `index` (empty for other kinds).
    pub fn obstacles(&self, input: usize) -> &[PsObstacle] {
        match self.inputs.get(input).map(|i| &i.perception) {
            Some(Perception::Tof { obstacles, .. }) => obstacles,
            _ => &[],
        }
    }
    /// Filtered points (base frame) and their DBSCAN labels (−1 = noise) of
    /// the last ToF frame of input `index` (empty for other kinds).
    pub fn tof_clusters(&self, input: usize) -> (&[nalgebra::Point3<f64>], &[i32]) {
        match self.inputs.get(input).map(|i| &i.perception) {
            Some(Perception::Tof { extractor, .. }) => (extractor.points(), extractor.labels()),
            _ => (&[], &[]),
        }
    }
    /// True when input `index` was stale on the last cycle.
    pub fn input_stale(&self, input: usize) -> bool {
        self.inputs.get(input).is_some_and(|i| i.stale)
    }
    /// Run state.
    pub fn status(&self) -> Status {
        self.status
    }
    /// The fault that caused the current safe stop.
    pub fn stop_reason(&self) -> Option<Fault> {
        self.stop_reason
    }
    /// The most recent fault.
    pub fn last_fault(&self) -> Option<Fault> {
        self.last_fault
    }
    /// Fault counters.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }
    /// The last command.
    pub fn command(&self) -> &[f64] {
        &self.command
    }
    /// Cycle period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Time of the last cycle, s.
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Cycles run.
    pub fn cycles(&self) -> u64 {
        self.cycle
    }
    /// Wall-clock duration of the last `step`, ns.
    pub fn last_cycle_ns(&self) -> u64 {
        self.last_cycle_ns
    }
    /// The joint limits the saturator and the joint-limit level enforce.
    pub fn limits(&self) -> &crate::compose::JointLimitsConfig {
        self.saturator.config()
    }
    /// The composer's regularisation and projector settings.
    pub fn composer_config(&self) -> &crate::compose::ComposerConfig {
        self.composer.config()
    }
    /// Wall-clock time of each [`Stage`] of the last `step`, ns.
    pub fn stage_ns(&self) -> &StageTimes {
        &self.stage_ns
    }
    /// Wall-clock time of task `index`'s plugin `update` in the last `step`,
    /// ns (0 when it did not run).
    pub fn task_ns(&self, index: usize) -> u64 {
        self.tasks.get(index).map_or(0, |t| t.ns)
    }

    /// A human-readable description of a fault, naming the task or input.
    pub fn describe_fault(&self, fault: &Fault) -> String {
        crate::monitor::Names::of(self).describe(fault)
    }

    /// Begin a safe stop (latched).
    pub fn request_stop(&mut self) {
        self.begin_stop(Fault::Requested);
    }

    /// Report what the pacer found before this cycle (call once per cycle,
    /// before [`Runtime::step`]). An overrun is counted; `limits.max_overruns`
    /// consecutive ones begin a safe stop. The cycle that follows still
    /// computes a fresh command from the measured state: a late cycle never
    /// re-sends an old one.
    pub fn note_tick(&mut self, tick: Tick) {
        if !tick.overrun {
            return;
        }
        self.faults.overruns += 1;
        let fault = Fault::Overruns {
            consecutive: tick.consecutive,
        };
        if tick.consecutive >= self.stack.limits.max_overruns {
            self.begin_stop(fault);
        } else {
            self.last_fault = Some(fault);
        }
    }

    /// [`Runtime::note_tick`] then [`Runtime::step`].
    pub fn step_paced(
        &mut self,
        tick: Tick,
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
    ) -> Result<&[f64], CycleError> {
        self.note_tick(tick);
        self.step(time, q, samples)
    }

    /// Take over from `self` with `next` (a stack loaded off the cycle thread)
    /// at this cycle boundary; returns the old runtime (drop it off the cycle
    /// thread: that unloads its plugins).
    ///
    /// `next` starts from this runtime's last command and acceleration, so its
    /// first commands blend from the old one within the acceleration limits
    /// (the saturator bounds every per-cycle change); its inputs get
    /// `max_age_ms` from now. Fault counters carry over and
    /// [`Faults::swaps`] counts the swap. Refused (and `self` untouched) when
    /// the robots differ or `self` is in a safe stop (only
    /// [`Runtime::reset`] clears one).
    pub fn swap(&mut self, mut next: Runtime) -> Result<Runtime, SwapError> {
        if self.status != Status::Running {
            return Err(SwapError::Stopped);
        }
        if next.model.joint_names() != self.model.joint_names() {
            return Err(SwapError::Robot {
                expected: self.model.joint_names().join(", "),
                found: next.model.joint_names().join(", "),
            });
        }
        if (next.dt - self.dt).abs() > 1e-12 * self.dt {
            return Err(SwapError::Rate {
                expected: 1.0 / self.dt,
                found: 1.0 / next.dt,
            });
        }
        next.saturator.take_over(&self.saturator);
        next.command.copy_from_slice(&self.command);
        next.start_time = Some(self.time);
        next.time = self.time;
        next.cycle = self.cycle;
        next.faults = self.faults;
        next.faults.swaps += 1;
        next.last_fault = self.last_fault;
        std::mem::swap(self, &mut next);
        Ok(next)
    }

    /// Clear a latched stop and restart every task from its initial state.
    pub fn reset(&mut self) {
        self.status = Status::Running;
        self.stop_reason = None;
        self.command.fill(0.0);
        self.saturator.reset(&self.command);
        self.start_time = None;
        for i in &mut self.inputs {
            i.last_refused = None;
        }
        for t in &mut self.tasks {
            let _ = t.instance.reset();
        }
    }

    fn begin_stop(&mut self, fault: Fault) {
        self.last_fault = Some(fault);
        if self.status == Status::Running {
            self.status = Status::Stopping;
            self.stop_reason = Some(fault);
            self.faults.safe_stops += 1;
        }
    }

    /// One control cycle at `time` (seconds) with measured joint positions `q`
    /// and the latest sample of every input (in [`Runtime::input_names`]
    /// order; `None` = nothing received yet). Returns the command to send.
    pub fn step(
        &mut self,
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
    ) -> Result<&[f64], CycleError> {
        let started = Instant::now();
        if samples.len() != self.inputs.len() {
            return Err(CycleError::SampleCount {
                expected: self.inputs.len(),
                got: samples.len(),
            });
        }
        self.cycle += 1;
        self.time = time;
        self.stage_ns = StageTimes::default();
        let start = *self.start_time.get_or_insert(time);
        if q.len() != self.model.dof() || !q.iter().all(|v| v.is_finite()) || !time.is_finite() {
            self.begin_stop(Fault::BadState);
            self.decelerate();
            return Ok(&self.command);
        }
        self.kin.update(&self.model, q);
        for (dst, iso) in self.frames.iter_mut().zip(self.kin.frames()) {
            let t = iso.translation.vector;
            let r = iso.rotation.to_rotation_matrix();
            let m = r.matrix();
            dst.position = [t.x, t.y, t.z];
            for i in 0..3 {
                for j in 0..3 {
                    dst.rotation[3 * i + j] = m[(i, j)];
                }
            }
        }
        let t_kin = Instant::now();
        self.stage_ns.0[Stage::Kinematics as usize] = ns_between(started, t_kin);
        self.update_inputs(time, start, samples);
        let t_perc = Instant::now();
        self.stage_ns.0[Stage::Perception as usize] = ns_between(t_kin, t_perc);
        if self.status == Status::Running {
            self.run_tasks(time, q, samples);
        }
        let t_tasks = Instant::now();
        self.stage_ns.0[Stage::Tasks as usize] = ns_between(t_perc, t_tasks);
        let limits_start = if self.status == Status::Running {
            self.compose(q)
        } else {
            let now = Instant::now();
            self.decelerate();
            now
        };
        let end = Instant::now();
        self.stage_ns.0[Stage::Composition as usize] = ns_between(t_tasks, limits_start);
        self.stage_ns.0[Stage::Limits as usize] = ns_between(limits_start, end);
        self.last_cycle_ns = ns_between(started, end);
        Ok(&self.command)
    }

    fn update_inputs(&mut self, time: f64, start: f64, samples: &[Option<InputSample<'_>>]) {
        let mut any_stale = false;
        let mut stop = None;
        for (i, (input, sample)) in self.inputs.iter_mut().zip(samples).enumerate() {
            // A transport offers its latest sample every cycle until a newer
            // one arrives: act on each sequence once, count each refusal once.
            if let Some(s) = sample
                && input.last_sequence != Some(s.sequence)
                && input.last_refused != Some(s.sequence)
            {
                let refused = if input.last_sequence.is_some_and(|last| s.sequence < last) {
                    Some(SampleFault::OutOfOrder)
                } else if !s.stamp.is_finite()
                    || s.stamp < input.last_stamp
                    || s.stamp > time + 1e-9
                    || time - s.stamp > input.max_age
                {
                    Some(SampleFault::BadStamp)
                } else {
                    None
                };
                let refused = refused.or_else(|| {
                    process_sample(&mut input.perception, input.kind, s, &self.kin, &self.model)
                        .err()
                });
                match refused {
                    None => {
                        input.last_sequence = Some(s.sequence);
                        input.last_stamp = s.stamp;
                    }
                    Some(why) => {
                        // The input's age stays that of the last accepted sample.
                        input.last_refused = Some(s.sequence);
                        self.faults.rejected_samples += 1;
                        self.last_fault = Some(Fault::RejectedSample { input: i, why });
                    }
                }
            }
            let age = if input.last_sequence.is_some() {
                time - input.last_stamp
            } else {
                f64::INFINITY
            };
            // Before the first sample, give the input max_age from the start.
            let stale = if input.last_sequence.is_some() {
                age > input.max_age
            } else {
                time - start > input.max_age
            };
            input.stale = stale;
            if stale {
                any_stale = true;
                self.last_fault = Some(Fault::StaleInput { input: i, age });
                if input.on_stale == OnStale::Stop {
                    stop.get_or_insert(Fault::StaleInput { input: i, age });
                }
            }
        }
        if any_stale {
            self.faults.stale_cycles += 1;
        }
        if let Some(f) = stop {
            self.begin_stop(f);
        }
    }

    fn run_tasks(&mut self, time: f64, q: &[f64], samples: &[Option<InputSample<'_>>]) {
        let n = self.model.dof();
        let jac_host = JacobianHost {
            model: &self.model,
            kin: &self.kin,
        };
        let qd = self.saturator.last();
        let mut stop = None;
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            slot.report.ran = false;
            slot.report.rows = 0;
            slot.ns = 0;
            if slot.dropped {
                continue;
            }
            // A task whose input is stale with drop_task sits out while stale.
            let blocked = slot
                .uses
                .iter()
                .any(|&u| self.inputs[u].stale && self.inputs[u].on_stale == OnStale::DropTask);
            if blocked {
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
            let ctx = PsContext {
                struct_size: std::mem::size_of::<PsContext>(),
                time,
                dt: self.dt,
                cycle: self.cycle,
                q: PsSlice {
                    ptr: q.as_ptr(),
                    len: n,
                },
                qd: PsSlice {
                    ptr: qd.as_ptr(),
                    len: n,
                },
                frames: self.frames.as_ptr(),
                links: self.frames.len(),
                jacobian: Some(jacobian_service),
                host: (&jac_host as *const JacobianHost<'_>).cast(),
                contacts: slot.contacts.as_ptr(),
                n_contacts: slot.contacts.len(),
                obstacles: slot.obstacles.as_ptr(),
                n_obstacles: slot.obstacles.len(),
                inputs: slot.ps_inputs.as_ptr(),
                n_inputs: slot.ps_inputs.len(),
            };
            let m = slot.max_rows;
            let mut out = PsTaskOutput {
                rows: 0,
                reserved: 0,
                jacobian: PsMatrixMut {
                    ptr: slot.jacobian.as_mut_ptr(),
                    rows: m,
                    cols: n,
                    row_stride: n,
                    col_stride: 1,
                },
                reference: PsSliceMut {
                    ptr: slot.reference.as_mut_ptr(),
                    len: m,
                },
                gradient: PsSliceMut {
                    ptr: slot.gradient.as_mut_ptr(),
                    len: n,
                },
                activation: PsSliceMut {
                    ptr: slot.activation.as_mut_ptr(),
                    len: m,
                },
                residual: 0.0,
                phase: 0,
                flags: 0,
            };
            let t0 = Instant::now();
            let result = slot.instance.update(&ctx, &mut out);
            slot.ns = t0.elapsed().as_nanos() as u64;
            let fault = match result {
                Err(e) => {
                    self.faults.task_errors += 1;
                    Some(Fault::TaskError {
                        task: ti,
                        status: e.status,
                    })
                }
                Ok(()) => match check_output(&out, slot, n) {
                    Err(what) => {
                        self.faults.bad_outputs += 1;
                        Some(Fault::TaskOutput { task: ti, what })
                    }
                    Ok(()) => None,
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
                    }
                }
                continue;
            }
            let rows = out.rows as usize;
            slot.report.rows = rows;
            slot.report.ran = true;
            slot.report.residual = out.residual;
            slot.report.phase = out.phase;
            slot.report.flags = out.flags;
            slot.report.activation = slot.activation[..rows].iter().copied().fold(0.0, f64::max);
        }
        if let Some(f) = stop {
            self.begin_stop(f);
        }
    }

    /// Composes and saturates; returns when the limits stage began.
    fn compose(&mut self, q: &[f64]) -> Instant {
        let n = self.model.dof();
        self.composer.begin();
        let rows = joint_limit_level(
            self.saturator.config(),
            q,
            &mut self.jl_jacobian,
            &mut self.jl_reference,
            &mut self.jl_activation,
        );
        match self.composer.add(&Level::reference(
            rows,
            &self.jl_jacobian,
            &self.jl_reference,
            &self.jl_activation,
        )) {
            Ok(s) => self.jl_stats = s,
            Err(_) => {
                let now = Instant::now();
                self.begin_stop(Fault::BadState);
                self.decelerate();
                return now;
            }
        }
        let mut refused = None;
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            if !slot.report.ran {
                continue;
            }
            let r = slot.report.rows;
            let level = match slot.form {
                TaskForm::Reference => Level::reference(
                    r,
                    &slot.jacobian[..r * n],
                    &slot.reference[..r],
                    &slot.activation[..r],
                ),
                TaskForm::Gradient => Level::gradient(
                    r,
                    &slot.jacobian[..r * n],
                    &slot.gradient,
                    &slot.activation[..r],
                ),
            };
            match self.composer.add(&level) {
                Ok(stats) => slot.report.stats = stats,
                Err(_) => {
                    // check_output already refused what the composer would; keep
                    // the robot safe if the two ever disagree.
                    self.faults.bad_outputs += 1;
                    refused = Some(Fault::TaskOutput {
                        task: ti,
                        what: OutputFault::NonFiniteReference,
                    });
                    break;
                }
            }
        }
        if let Some(f) = refused {
            self.begin_stop(f);
        }
        let limits = Instant::now();
        if self.status != Status::Running {
            self.decelerate();
            return limits;
        }
        self.command.copy_from_slice(self.composer.qdot());
        match self.saturator.apply(q, &mut self.command) {
            Ok(report) => {
                if report.saturated() {
                    self.faults.saturated_cycles += 1;
                }
            }
            Err(_) => {
                self.command.copy_from_slice(self.saturator.last());
                self.begin_stop(Fault::BadCommand);
                self.decelerate();
            }
        }
        limits
    }

    /// Safe-stop command: [`Saturator::brake`], within the acceleration and
    /// (when known: `[robot] jerk_max`, the Franka table for a Panda) jerk
    /// limits, then zero.
    fn decelerate(&mut self) {
        if self.saturator.brake(&mut self.command) && self.status == Status::Stopping {
            self.status = Status::Stopped;
        }
    }
}

fn ns_between(from: Instant, to: Instant) -> u64 {
    to.saturating_duration_since(from).as_nanos() as u64
}

fn input_kind_code(kind: InputKind) -> u32 {
    match kind {
        InputKind::Tactile => priostack_abi::PS_INPUT_TACTILE,
        InputKind::Tof => priostack_abi::PS_INPUT_TOF,
        InputKind::JointState | InputKind::Bytes => priostack_abi::PS_INPUT_BYTES,
    }
}

fn sample_bytes<'a>(data: &SampleData<'a>) -> &'a [u8] {
    match *data {
        // SAFETY: any initialised u16 slice is a valid byte slice of twice the
        // length with alignment 1.
        SampleData::Tactile(raw) => unsafe {
            std::slice::from_raw_parts(raw.as_ptr().cast::<u8>(), std::mem::size_of_val(raw))
        },
        // The distances are the payload a task would want; status goes via perception.
        SampleData::Tof { distance_mm, .. } => {
            // SAFETY: as above.
            unsafe {
                std::slice::from_raw_parts(
                    distance_mm.as_ptr().cast::<u8>(),
                    std::mem::size_of_val(distance_mm),
                )
            }
        }
        SampleData::Bytes(b) => b,
    }
}

fn process_sample(
    perception: &mut Perception,
    kind: InputKind,
    sample: &InputSample<'_>,
    kin: &Kinematics,
    model: &RobotModel,
) -> Result<(), SampleFault> {
    match (perception, sample.data) {
        (
            Perception::Skin {
                extractor,
                contacts,
            },
            SampleData::Tactile(raw),
        ) => extractor
            .process(TactileFrameRef { raw }, kin.frames(), contacts)
            .map(|_| ())
            .map_err(|_| SampleFault::Malformed),
        (
            Perception::Tof {
                extractor,
                obstacles,
            },
            SampleData::Tof {
                distance_mm,
                status,
            },
        ) => extractor
            .process(
                TofFrameRef {
                    distance_mm,
                    status,
                },
                kin.frames(),
                model.capsules(),
                obstacles,
            )
            .map(|_| ())
            .map_err(|_| SampleFault::Malformed),
        (Perception::None, SampleData::Bytes(_))
            if matches!(kind, InputKind::Bytes | InputKind::JointState) =>
        {
            Ok(())
        }
        _ => Err(SampleFault::Malformed),
    }
}

fn check_output(out: &PsTaskOutput, slot: &TaskSlot, n: usize) -> Result<(), OutputFault> {
    let rows = out.rows as usize;
    if rows > slot.max_rows {
        return Err(OutputFault::TooManyRows);
    }
    if !slot.jacobian[..rows * n].iter().all(|v| v.is_finite()) {
        return Err(OutputFault::NonFiniteJacobian);
    }
    let finite = match slot.form {
        TaskForm::Reference => slot.reference[..rows].iter().all(|v| v.is_finite()),
        TaskForm::Gradient => slot.gradient.iter().all(|v| v.is_finite()),
    };
    if !finite {
        return Err(OutputFault::NonFiniteReference);
    }
    if !slot.activation[..rows]
        .iter()
        .all(|a| (0.0..=1.0).contains(a))
    {
        return Err(OutputFault::BadActivation);
    }
    Ok(())
}
