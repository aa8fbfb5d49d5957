//! The paper's experiment (Section IV): one seeded lockstep run of a stack on
//! a scene from a start pose, with the metrics of Table I (`t`, `t_c`, mean
//! ‖e‖) and the signals of Fig. 6 recorded as a time series.
//!
//! Metrics, as in the paper (measured by `priostack_engine::metrics`, the
//! same meter `priostack run` reports against an external plant):
//! - `t`: time until the trajectory task reports done (back at S after C);
//! - `t_c`: time during which the skin reports at least one contact (taxels
//!   above the perception threshold);
//! - `mean_e`: ‖e‖ of the trajectory task averaged over the whole run.
//!
//! And one the paper could not measure: `t_unsensed`, the simulator's ground
//! truth of time during which a robot link without skin is inside an obstacle
//! (a collision the controller cannot feel), so a lower `t_c` cannot hide
//! collisions moved to unsensed parts of the arm.

use crate::lockstep::{Lockstep, LockstepError};
use crate::{Scene, SceneError, SimConfig};
use priostack_engine::config::{ConfigError, InputKind, Stack};
use priostack_engine::control::{OnStall, StallWatchdog, StopHandle};
use priostack_engine::cycle::{BuildError, InputSample, Runtime, Status};
use priostack_engine::metrics::{PaperMeter, PaperMetrics};
use priostack_engine::robot::Body;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One run to make.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Stack file.
    pub stack: PathBuf,
    /// Scene file.
    pub scene: PathBuf,
    /// Start pose index (0-based) in the scene.
    pub start: usize,
    /// Seed of the simulator's noise.
    pub seed: u64,
    /// Give up after this much simulated time, s.
    pub timeout: f64,
    /// Record one time-series sample every this many cycles (0 = none).
    pub record_every: usize,
    /// Contact compliance of the simulated arm ([`SimConfig::joint_damping`];
    /// infinite = kinematic).
    pub joint_damping: f64,
    /// The simulated arm's collision geometry when it is not the stack's
    /// URDF's (`None`): a controller whose model of the arm differs from
    /// the arm, as a real one's may.
    pub plant_body: Option<Body>,
}

/// One recorded instant (Fig. 6 signals).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record {
    /// Time, s.
    pub t: f64,
    /// ‖e‖ of the trajectory task, m.
    pub e: f64,
    /// Mean resultant force over the perceived contacts (0 without contact), skin units.
    pub contact_intensity: f64,
    /// Number of perceived contacts.
    pub contacts: usize,
    /// Distance of the closest perceived obstacle to its ToF sensor, m (NaN when none).
    pub obstacle_distance: f64,
    /// Ground truth: closest ToF sensor ↔ box distance, m.
    pub ring_distance: f64,
    /// Contact task acting (some activation > 0).
    pub contact_active: bool,
    /// Avoidance task acting.
    pub avoid_active: bool,
    /// A waypoint was reached in this recording interval.
    pub waypoint: bool,
}

/// Outcome of one run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// The spec that made it.
    pub spec: RunSpec,
    /// Stack name (file stem).
    pub stack_name: String,
    /// Task completion time (the timeout when not completed), s.
    pub t: f64,
    /// Time in contact, s.
    pub t_c: f64,
    /// Mean ‖e‖, m.
    pub mean_e: f64,
    /// Completed without a safe stop before the timeout.
    pub success: bool,
    /// Waypoints reached (including the return to S).
    pub waypoints: usize,
    /// Largest ‖Δq̇‖ between consecutive commands, rad/s.
    pub max_dqdot: f64,
    /// Largest ground-truth penetration of the arm's collision geometry into a box, m.
    pub max_penetration: f64,
    /// Ground truth: time with a link without skin inside a box, s.
    pub t_unsensed: f64,
    /// Ground truth: time with any part of the arm in contact with a box
    /// (sensed or not), s.
    pub t_contact: f64,
    /// Why the run failed, if it did.
    pub failure: Option<String>,
    /// How it ended.
    pub ending: Ending,
    /// Tasks dropped after a fault on the way (`on_error = "drop_task"`).
    pub dropped: Vec<String>,
    /// Cycles run.
    pub cycles: u64,
    /// Recorded time series.
    pub records: Vec<Record>,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// The trajectory task finished.
    Done,
    /// A fault began a safe stop.
    SafeStop,
    /// A stop was requested from outside ([`Supervision::stop`]).
    Requested,
    /// `timeout` of simulated time passed.
    Timeout,
}

/// What watches a run besides its own end conditions.
#[derive(Default)]
pub struct Supervision {
    /// Ask for a safe stop from outside (a signal handler).
    pub stop: Option<StopHandle>,
    /// Called on the stall watchdog's thread if a cycle stalls (a plugin
    /// that never returns); without it no watchdog runs.
    pub on_stall: Option<OnStall>,
}

/// The least wall time a lockstep cycle may take before it is a stall:
/// lockstep runs in simulated time, so only a hang (not a slow plugin)
/// should end it, whatever the stack's `stall_ms`.
pub const LOCKSTEP_STALL_MIN: Duration = Duration::from_secs(2);

/// A run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad stack file.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Stack could not be loaded (robot, plugins, calibration).
    #[error(transparent)]
    Build(#[from] BuildError),
    /// Bad scene.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// Simulator set-up.
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    /// The stack has no `trajectory` task to measure.
    #[error(
        "{0}: the stack has no task using the `trajectory` plugin; the experiment measures its ‖e‖"
    )]
    NoTrajectory(String),
}

fn task_by_plugin(runtime: &Runtime, plugin: &str) -> Option<usize> {
    runtime.task_plugins().position(|(p, _)| p == plugin)
}

/// Make one run. `progress` is called about every simulated second with the
/// simulated time.
pub fn run(spec: &RunSpec, progress: impl FnMut(f64)) -> Result<RunResult, RunError> {
    run_observed(spec, progress, |_, _, _, _| {})
}

/// [`run`], calling `observe` after every control cycle as
/// [`Lockstep::control_with`] does (for recording).
pub fn run_observed(
    spec: &RunSpec,
    progress: impl FnMut(f64),
    observe: impl FnMut(&Runtime, f64, &[f64], &[Option<InputSample<'_>>]),
) -> Result<RunResult, RunError> {
    run_supervised(spec, progress, observe, Supervision::default())
}

/// [`run_observed`] under `supervision`.
pub fn run_supervised(
    spec: &RunSpec,
    mut progress: impl FnMut(f64),
    mut observe: impl FnMut(&Runtime, f64, &[f64], &[Option<InputSample<'_>>]),
    supervision: Supervision,
) -> Result<RunResult, RunError> {
    let stack = Stack::load(&spec.stack)?;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let scene = Scene::load(&spec.scene)?;
    let config = SimConfig {
        seed: spec.seed,
        dt: runtime.dt(),
        joint_damping: spec.joint_damping,
        ..SimConfig::default()
    };
    let mut ls =
        Lockstep::with_plant_body(runtime, spec.plant_body.clone(), scene, spec.start, config)?;
    let _watchdog = match supervision.on_stall {
        Some(on_stall) => {
            let rt = &ls.runtime;
            let deadline = rt
                .stack()
                .limits
                .stall(rt.stack().robot.rate_hz)
                .max(LOCKSTEP_STALL_MIN);
            StallWatchdog::start(rt, deadline, None, on_stall).ok()
        }
        None => None,
    };
    let rt = &ls.runtime;
    let mut meter = RunMeter::new(rt, spec.record_every, 0)
        .ok_or_else(|| RunError::NoTrajectory(spec.stack.display().to_string()))?;
    let dt = rt.dt();
    let (mut t_unsensed, mut t_contact) = (0.0, 0.0);
    let mut max_pen: f64 = 0.0;
    let mut next_progress = 1.0;
    let mut outcome: Option<(f64, Ending, Option<String>)> = None;
    let requested = || supervision.stop.as_ref().is_some_and(StopHandle::requested);
    while outcome.is_none() {
        if requested() && ls.runtime.status() == Status::Running {
            ls.runtime.request_stop();
        }
        let info = ls.control_with(&mut observe)?;
        ls.actuate();
        let rt = &ls.runtime;
        let truth = ls.sim.ground_truth();
        max_pen = max_pen.max(truth.max_body_penetration);
        if truth.unsensed_links != 0 {
            t_unsensed += dt;
        }
        if truth.in_contact {
            t_contact += dt;
        }
        meter.observe(rt, info.time, truth.min_ring_distance);
        if info.time >= next_progress {
            progress(info.time);
            next_progress += 1.0;
        }
        if info.status != Status::Running && requested() {
            // Asked from outside: let the stop finish (it decelerates within
            // the limits), then end.
            if info.status == Status::Stopped {
                outcome = Some((info.time, Ending::Requested, Some("stop requested".into())));
            }
        } else if info.status != Status::Running {
            let reason = rt
                .stop_reason()
                .map(|f| rt.describe_fault(&f))
                .unwrap_or_else(|| "stopped".into());
            outcome = Some((
                info.time,
                Ending::SafeStop,
                Some(format!("safe stop: {reason}")),
            ));
        } else if info.done {
            outcome = Some((info.time + dt, Ending::Done, None));
        } else if info.time + dt >= spec.timeout {
            outcome = Some((
                spec.timeout,
                Ending::Timeout,
                Some(format!("timeout after {:.0} s", spec.timeout)),
            ));
        }
    }
    let (t, ending, failure) = outcome.expect("loop ends with an outcome");
    Ok(meter.result(
        spec,
        &ls.runtime,
        Outcome {
            t,
            ending,
            failure,
            max_penetration: max_pen,
            t_unsensed,
            t_contact,
        },
    ))
}

/// How a run ended and what only the plant knows (its ground truth).
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Task completion time (the timeout when not completed), s.
    pub t: f64,
    /// How it ended.
    pub ending: Ending,
    /// Why it failed, if it did.
    pub failure: Option<String>,
    /// Ground truth: largest penetration of the arm into a box, m.
    pub max_penetration: f64,
    /// Ground truth: time with an unsensed part of the arm in contact, s.
    pub t_unsensed: f64,
    /// Ground truth: time with any part of the arm in contact, s.
    pub t_contact: f64,
}

/// The controller's side of a run, cycle by cycle: Table I's meter, the
/// largest command step and the Fig. 6 series. Used by the built-in
/// experiment and by runs against an external plant
/// (`core/cli/src/experiment_external.rs`).
#[derive(Clone, Debug)]
pub struct RunMeter {
    paper: PaperMeter,
    contact: Option<usize>,
    avoid: Option<usize>,
    skin: Option<usize>,
    tof: Option<usize>,
    prev_cmd: Vec<f64>,
    max_dqdot: f64,
    waypoint_pending: bool,
    record_every: usize,
    records: Vec<Record>,
}

impl RunMeter {
    /// For `rt`'s stack, recording every `record_every` cycles (0: never)
    /// into room for `capacity` records reserved now; `None` when the stack
    /// has no trajectory task to time.
    pub fn new(rt: &Runtime, record_every: usize, capacity: usize) -> Option<RunMeter> {
        let paper = PaperMeter::new(rt);
        if !paper.has_trajectory() {
            return None;
        }
        let kinds: Vec<InputKind> = rt.input_kinds().collect();
        Some(RunMeter {
            paper,
            contact: task_by_plugin(rt, "contact"),
            avoid: task_by_plugin(rt, "obstacle"),
            skin: kinds.iter().position(|k| *k == InputKind::Tactile),
            tof: kinds.iter().position(|k| *k == InputKind::Tof),
            prev_cmd: vec![0.0; rt.model().dof()],
            max_dqdot: 0.0,
            waypoint_pending: false,
            record_every,
            records: Vec::with_capacity(capacity),
        })
    }

    /// One cycle computed at controller time `time`; `ring_distance` is
    /// the plant's ground truth for Fig. 6 (NaN when unknown).
    pub fn observe(&mut self, rt: &Runtime, time: f64, ring_distance: f64) {
        let cmd = rt.command();
        let dq = cmd
            .iter()
            .zip(&self.prev_cmd)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        self.max_dqdot = self.max_dqdot.max(dq);
        self.prev_cmd.copy_from_slice(cmd);
        let (e, milestone) = self.paper.observe(rt, time);
        self.waypoint_pending |= milestone;
        let cycles = self.paper.metrics().cycles;
        if self.record_every == 0 || !cycles.is_multiple_of(self.record_every as u64) {
            return;
        }
        let contacts = self.skin.map_or(&[][..], |s| rt.contacts(s));
        let obstacles = self.tof.map_or(&[][..], |s| rt.obstacles(s));
        let obstacle_distance = obstacles
            .iter()
            .map(|o| (o.distance[0].powi(2) + o.distance[1].powi(2) + o.distance[2].powi(2)).sqrt())
            .fold(f64::NAN, f64::min);
        let active = |t: Option<usize>| {
            t.and_then(|i| rt.task_report(i))
                .is_some_and(|r| r.ran && r.activation > 0.0)
        };
        self.records.push(Record {
            t: time,
            e,
            contact_intensity: if contacts.is_empty() {
                0.0
            } else {
                contacts.iter().map(|c| c.force).sum::<f64>() / contacts.len() as f64
            },
            contacts: contacts.len(),
            obstacle_distance,
            ring_distance,
            contact_active: active(self.contact),
            avoid_active: active(self.avoid),
            waypoint: std::mem::take(&mut self.waypoint_pending),
        });
    }

    /// Table I so far.
    pub fn paper(&self) -> PaperMetrics {
        self.paper.metrics()
    }

    /// The run's result, once it has ended as `outcome` says.
    pub fn result(self, spec: &RunSpec, rt: &Runtime, outcome: Outcome) -> RunResult {
        let m = self.paper.metrics();
        RunResult {
            spec: spec.clone(),
            stack_name: stem(&spec.stack),
            t: outcome.t,
            t_c: m.t_c,
            mean_e: m.mean_e,
            success: outcome.ending == Ending::Done,
            ending: outcome.ending,
            dropped: rt
                .task_names()
                .zip(rt.task_reports())
                .filter(|(_, r)| r.dropped)
                .map(|(n, _)| n.to_owned())
                .collect(),
            waypoints: m.waypoints,
            max_dqdot: self.max_dqdot,
            max_penetration: outcome.max_penetration,
            t_unsensed: outcome.t_unsensed,
            t_contact: outcome.t_contact,
            failure: outcome.failure,
            cycles: m.cycles,
            records: self.records,
        }
    }
}

/// File stem of a path, for naming stacks in tables.
pub fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}
