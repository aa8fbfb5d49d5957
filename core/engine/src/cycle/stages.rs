//! Per-stage wall-clock time of the last cycle, for `priostack bench` and
//! monitoring: one `Instant` per stage boundary written into a fixed array,
//! so measuring costs a few clock reads and allocates nothing.

/// The fixed stages of one cycle, in execution order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// All link frames and their ABI copies.
    Kinematics = 0,
    /// Freshness checks and perception of new frames (skin → contacts, ToF → obstacles).
    Perception = 1,
    /// Every plugin's `update` together (each task is in [`super::Runtime::task_ns`]).
    Tasks = 2,
    /// The joint-limit level and every task level through the composer.
    Composition = 3,
    /// The final saturator (or the safe-stop deceleration).
    Limits = 4,
}

impl Stage {
    /// Number of stages.
    pub const COUNT: usize = 5;
    /// All stages, in execution order.
    pub const ALL: [Stage; Stage::COUNT] = [
        Stage::Kinematics,
        Stage::Perception,
        Stage::Tasks,
        Stage::Composition,
        Stage::Limits,
    ];

    /// Lower-case name used in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Kinematics => "kinematics",
            Stage::Perception => "perception",
            Stage::Tasks => "tasks",
            Stage::Composition => "composition",
            Stage::Limits => "limits",
        }
    }
}

/// Nanoseconds spent in each [`Stage`] by the last cycle (0 for a stage that did not run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes(pub [u64; Stage::COUNT]);

impl StageTimes {
    /// Time of `stage`, ns.
    pub fn get(&self, stage: Stage) -> u64 {
        self.0[stage as usize]
    }
}
