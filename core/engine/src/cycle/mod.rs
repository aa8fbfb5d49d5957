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
mod command;
mod fault;
mod inputs;
mod probe;
mod stages;
mod tasks;
mod timing;
mod watchdog;

pub use build::{BuildError, acceleration_limits};
pub use fault::keep_message;
pub use fault::{
    CycleError, Fault, Faults, Names, OutputFault, ProcessFault, SampleFault, SwapError, TaskReport,
};
pub use probe::{CycleProbe, ProbeReading};
pub use stages::{Stage, StageTimes};
pub use timing::{CycleStats, Pacer, Tick};
pub use watchdog::CommandWatchdog;

pub use crate::io::{InputSample, SampleData};

use crate::compose::{Composer, LevelStats, Saturator};
use crate::config::{InputKind, Stack};
use crate::host::call::copy_frames;
use crate::host::isolated::Spawner;
use crate::perception::ZoneFate;
use crate::robot::{Body, Kinematics, RobotModel};
use inputs::{InputState, Perception};
use priostack_abi::{PsContact, PsFrame, PsInput, PsObstacle};
use std::sync::Arc;
use std::time::Instant;
use tasks::{Lent, TaskSlot};

/// Seconds over which a dropped task's last output fades out of the
/// composition (its activations and gradient scaled down linearly), so that
/// dropping it does not jump the command.
pub const TASK_RAMP_S: f64 = 0.2;

/// Largest payload of an opaque (`bytes`, `joint_state`) input a task is
/// lent, bytes; transports open such inputs for messages of this size.
pub const MAX_OPAQUE_BYTES: usize = 64 * 1024;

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

/// A loaded stack, ready to run cycles.
pub struct Runtime {
    stack: Stack,
    model: RobotModel,
    /// The robot's collision geometry for the ToF self filter (meshes read
    /// only when a ToF input needs them).
    body: Body,
    kin: Kinematics,
    frames: Vec<PsFrame>,
    /// What each task is lent: copies of q, q̇ and the frames.
    lent: Lent,
    /// The inputs of the task being run as the runtime gave them (before
    /// they were pointed at the task's copies).
    originals: Vec<PsInput>,
    /// Progress of the running cycle, for stall watchdogs.
    probe: Arc<CycleProbe>,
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

// SAFETY: a runtime's only raw pointers are the ABI views in its input
// views (`originals`, each task's `ps_inputs`: PsStr names, PsBytes
// payloads), rebuilt before every plugin call into heap buffers the runtime
// owns (which stay put when it moves) and read only during that call, on
// the thread making it; between cycles they are never dereferenced. Its task
// instances may move between threads (the ABI's threading contract,
// docs/PLUGIN_GUIDE.md "Threading"; `TaskInstance` and `IsolatedTask` are
// Send). So a runtime built on one thread (a stack `priostack ctl` swaps in)
// may run on another.
unsafe impl Send for Runtime {}

impl Runtime {
    /// Load robot, calibrations and plugins for `stack` and size every buffer.
    /// A stack with `isolation = "process"` tasks needs
    /// [`Runtime::with_spawner`].
    pub fn new(stack: Stack) -> Result<Runtime, BuildError> {
        build::build(stack, None)
    }

    /// As [`Runtime::new`], starting the plugins of `isolation = "process"`
    /// tasks through `spawner` (see `core/plugin_host`).
    pub fn with_spawner(stack: Stack, spawner: &dyn Spawner) -> Result<Runtime, BuildError> {
        build::build(stack, Some(spawner))
    }

    /// The cycle's progress in atomics, for a stall watchdog on another
    /// thread. The same probe stays with the runtime across [`Runtime::swap`].
    pub fn probe(&self) -> Arc<CycleProbe> {
        Arc::clone(&self.probe)
    }

    /// The stack this runtime runs.
    pub fn stack(&self) -> &Stack {
        &self.stack
    }
    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The collision geometry the ToF self filter uses: the capsules, boxes
    /// and mesh hulls of the URDF when a ToF input exists, the capsules and
    /// boxes only otherwise (meshes are not read where nothing needs them).
    pub fn body(&self) -> &Body {
        &self.body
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
    /// Each input's skin scale (raw counts per newton), where its skin
    /// calibration declares one.
    pub fn input_counts_per_newton(&self) -> impl Iterator<Item = Option<f64>> + '_ {
        self.inputs.iter().map(|i| match &i.perception {
            inputs::Perception::Skin { extractor, .. } => extractor.counts_per_newton(),
            _ => None,
        })
    }
    /// Task names in priority order.
    pub fn task_names(&self) -> impl Iterator<Item = &str> {
        self.tasks.iter().map(|t| t.name.as_str())
    }
    /// Plugin name and version of each task.
    pub fn task_plugins(&self) -> impl Iterator<Item = (&str, &str)> {
        self.tasks.iter().map(|t| t.instance.plugin())
    }

    /// (task name, plugin name, plugin version) in priority order.
    pub fn task_plugins_versions(&self) -> impl Iterator<Item = (&str, &str, &str)> {
        self.tasks.iter().map(|t| {
            let (p, v) = t.instance.plugin();
            (t.name.as_str(), p, v)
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
    /// Every zone's point (base frame) and fate in the last ToF frame of
    /// input `index` (empty for other kinds), for viewers.
    pub fn tof_zones(&self, input: usize) -> (&[nalgebra::Point3<f64>], &[ZoneFate]) {
        match self.inputs.get(input).map(|i| &i.perception) {
            Some(Perception::Tof { extractor, .. }) => {
                (extractor.zone_points(), extractor.zone_fates())
            }
            _ => (&[], &[]),
        }
    }

    /// The ToF sensors of input `index`: (link, link ← sensor), calibration
    /// order (none for other kinds).
    pub fn tof_mounts(&self, input: usize) -> Vec<(usize, nalgebra::Isometry3<f64>)> {
        match self.inputs.get(input).map(|i| &i.perception) {
            Some(Perception::Tof { extractor, .. }) => extractor.sensor_mounts().collect(),
            _ => Vec::new(),
        }
    }

    /// Acquisition stamp (s, runtime clock) of input `index`'s last accepted
    /// sample; `None` before the first.
    pub fn input_stamp(&self, input: usize) -> Option<f64> {
        self.inputs
            .get(input)
            .and_then(|i| i.last_sequence.map(|_| i.last_stamp))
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

    /// A human-readable description of a fault, naming the task or input,
    /// with the plugin's own message when it gave one.
    pub fn describe_fault(&self, fault: &Fault) -> String {
        let text = Names::of(self).describe(fault);
        match self.fault_detail(fault) {
            "" => text,
            detail => format!("{text}: {detail}"),
        }
    }

    /// What the plugin said about `fault` (its error message), or "".
    pub fn fault_detail(&self, fault: &Fault) -> &str {
        match *fault {
            Fault::TaskError { task, .. } | Fault::Process { task, .. } => {
                self.tasks.get(task).map_or("", |t| &t.message)
            }
            _ => "",
        }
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
        let slowest = (0..self.tasks.len())
            .map(|t| (t, self.task_ns(t)))
            .filter(|&(_, ns)| ns > 0)
            .max_by_key(|&(_, ns)| ns);
        let fault = Fault::Overruns {
            consecutive: tick.consecutive,
            slowest,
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
        next.probe = Arc::clone(&self.probe);
        std::mem::swap(self, &mut next);
        Ok(next)
    }

    /// Switch task `index` off (its weight ramps to 0 over
    /// [`TASK_RAMP_S`], as a dropped task's does, while it keeps running so
    /// its output stays current) or back on (ramping back to 1). Returns
    /// false for an unknown index. Allocation-free.
    pub fn set_task_enabled(&mut self, index: usize, enabled: bool) -> bool {
        let Some(t) = self.tasks.get_mut(index) else {
            return false;
        };
        t.disabled = !enabled;
        t.report.disabled = !enabled;
        t.weight_target = t.target();
        true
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
            // A task that cannot be reset (an isolated one whose process is
            // gone) fails again on its next call, with its policy.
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
        if samples.len() != self.inputs.len() {
            return Err(CycleError::SampleCount {
                expected: self.inputs.len(),
                got: samples.len(),
            });
        }
        self.probe.begin_step();
        self.step_inner(time, q, samples);
        self.probe.end_step(&self.command);
        Ok(&self.command)
    }

    fn step_inner(&mut self, time: f64, q: &[f64], samples: &[Option<InputSample<'_>>]) {
        let started = Instant::now();
        self.cycle += 1;
        self.time = time;
        self.stage_ns = StageTimes::default();
        let start = *self.start_time.get_or_insert(time);
        if q.len() != self.model.dof() || !q.iter().all(|v| v.is_finite()) || !time.is_finite() {
            self.begin_stop(Fault::BadState);
            self.decelerate();
            return;
        }
        self.kin.update(&self.model, q);
        copy_frames(&self.kin, &mut self.frames);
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
    }
}

fn ns_between(from: Instant, to: Instant) -> u64 {
    to.saturating_duration_since(from).as_nanos() as u64
}
