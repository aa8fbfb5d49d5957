//! The paper's Table I metrics, measured from the controller's side of any
//! run: the built-in experiment's lockstep (`core/sim/src/experiment.rs`)
//! and `priostack run` against any plant (`core/cli/src/run.rs`, reported
//! in `--json` as `paper`), so the built-in and an external simulator's
//! tables come from one definition.
//!
//! - `t`: controller time at the end of the cycle in which the trajectory
//!   task first reports done;
//! - `t_c`: controller time during which the skin input reports at least one
//!   contact (taxels above the perception threshold);
//! - `mean_e`: the trajectory task's residual ‖e‖ averaged over every cycle;
//! - `waypoints`: points the trajectory task reached (its milestone flag).
//!
//! Nothing here allocates after [`PaperMeter::new`]: it runs on the control
//! thread.

use crate::config::InputKind;
use crate::control::{CycleView, Hook, LoopSummary};
use crate::cycle::Runtime;
use priostack_abi::{PS_FLAG_DONE, PS_FLAG_MILESTONE};
use std::sync::{Arc, Mutex};

/// Table I for one run, as far as the controller can see it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PaperMetrics {
    /// Controller time at the end of the first cycle in which the
    /// trajectory task was done (`None`: never), s.
    pub t: Option<f64>,
    /// Time with at least one skin contact, s.
    pub t_c: f64,
    /// Mean trajectory residual ‖e‖ over all cycles, m.
    pub mean_e: f64,
    /// Waypoints reached.
    pub waypoints: usize,
    /// Cycles measured.
    pub cycles: u64,
}

/// Accumulates [`PaperMetrics`] cycle by cycle.
#[derive(Clone, Debug)]
pub struct PaperMeter {
    trajectory: Option<usize>,
    skin: Option<usize>,
    dt: f64,
    e_sum: f64,
    metrics: PaperMetrics,
}

impl PaperMeter {
    /// For `runtime`'s stack: its `trajectory` task (by plugin) and its
    /// first tactile input, either of which may be missing (then `t` stays
    /// `None`, respectively `t_c` 0).
    pub fn new(runtime: &Runtime) -> PaperMeter {
        PaperMeter {
            trajectory: runtime.task_plugins().position(|(p, _)| p == "trajectory"),
            skin: runtime.input_kinds().position(|k| k == InputKind::Tactile),
            dt: runtime.dt(),
            e_sum: 0.0,
            metrics: PaperMetrics::default(),
        }
    }

    /// Whether the stack has a trajectory task to time.
    pub fn has_trajectory(&self) -> bool {
        self.trajectory.is_some()
    }

    /// One cycle computed at controller time `time`. Returns the
    /// trajectory residual and whether a waypoint was reached this cycle.
    pub fn observe(&mut self, runtime: &Runtime, time: f64) -> (f64, bool) {
        let m = &mut self.metrics;
        m.cycles += 1;
        let mut e = 0.0;
        let mut milestone = false;
        if let Some(r) = self.trajectory.and_then(|i| runtime.task_report(i)) {
            e = r.residual;
            milestone = r.flags & PS_FLAG_MILESTONE != 0;
            if r.flags & PS_FLAG_DONE != 0 && m.t.is_none() {
                m.t = Some(time + self.dt);
            }
        }
        self.e_sum += e;
        m.mean_e = self.e_sum / m.cycles as f64;
        if milestone {
            m.waypoints += 1;
        }
        if self.skin.is_some_and(|s| !runtime.contacts(s).is_empty()) {
            m.t_c += self.dt;
        }
        (e, milestone)
    }

    /// What was measured so far.
    pub fn metrics(&self) -> PaperMetrics {
        self.metrics
    }

    /// A loop hook measuring every cycle, and where its result appears when
    /// the loop ends.
    pub fn hook(runtime: &Runtime) -> (PaperHook, Arc<Mutex<Option<PaperMetrics>>>) {
        let out = Arc::new(Mutex::new(None));
        (
            PaperHook {
                meter: PaperMeter::new(runtime),
                out: out.clone(),
            },
            out,
        )
    }
}

/// [`PaperMeter`] as a [`Hook`] of a control loop.
pub struct PaperHook {
    meter: PaperMeter,
    out: Arc<Mutex<Option<PaperMetrics>>>,
}

impl Hook for PaperHook {
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        self.meter.observe(cycle.runtime, cycle.time);
    }

    fn finish(&mut self, _summary: &LoopSummary) {
        // Once, off the cycle path.
        if let Ok(mut o) = self.out.lock() {
            *o = Some(self.meter.metrics());
        }
    }
}
