//! Lockstep runs: the simulator stands in for every input of a stack and the
//! runtime's command drives the simulated arm, one control period at a time,
//! as fast as the machine allows. Deterministic for a given seed.
//!
//! The stack file is used unchanged: whatever transport an input declares,
//! in lockstep a `tactile` input reads the simulated skin and a `tof` input the
//! simulated ToF ring, both generated from the same calibration files the
//! perception reads, and a `joint_state` input gets the simulated arm's state
//! encoded exactly as `priostack sim-robot` publishes it.

use crate::{Scene, SimConfig, SimError, Simulator};
use priostack_abi::{PS_FLAG_DONE, PS_FLAG_MILESTONE};
use priostack_engine::config::{InputKind, Stack};
use priostack_engine::cycle::{InputSample, Runtime, SampleData, Status};
use priostack_engine::perception::CalibrationFile;
use priostack_engine::perception::{SkinCalibration, TofCalibration};
use priostack_engine::robot::{Body, MeshSearch, RobotModel};
use priostack_engine::wire::{self, AlignedBuf, Stamper};

/// Most inputs a lockstep run can feed (sample slots live on the stack).
pub const MAX_INPUTS: usize = 16;

/// Setting up a lockstep run failed.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// The simulator refused the scene, start or calibration.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A calibration file could not be read for the simulator.
    #[error("input `{input}`: {message}")]
    Calibration {
        /// Input name.
        input: String,
        /// What is wrong.
        message: String,
    },
    /// The stack has more inputs than a lockstep run supports.
    #[error("stack declares {0} inputs; lockstep runs support at most {MAX_INPUTS}")]
    TooManyInputs(usize),
    /// The stack declares two inputs of a kind the simulator has only one of.
    #[error("inputs `{0}` and `{1}` are both {2}; the simulator has one sensor of each kind")]
    Duplicate(String, String, &'static str),
    /// The runtime refused a cycle (a bug: sample count mismatch).
    #[error("runtime: {0}")]
    Cycle(#[from] priostack_engine::cycle::CycleError),
}

/// One simulator plus one runtime, stepped together.
pub struct Lockstep {
    /// The simulated arm and sensors.
    pub sim: Simulator,
    /// The controller.
    pub runtime: Runtime,
    sources: Vec<InputKind>,
    state: AlignedBuf,
    stamper: Stamper,
}

/// What one lockstep step observed (after the command was applied).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// Simulated time at the start of the step, s.
    pub time: f64,
    /// Runtime status after the step.
    pub status: Status,
    /// Some task raised `PS_FLAG_DONE`.
    pub done: bool,
    /// Some task raised `PS_FLAG_MILESTONE`.
    pub milestone: bool,
}

impl Lockstep {
    /// Put `runtime` in front of a simulator of `scene` at start pose `start`.
    pub fn new(
        runtime: Runtime,
        scene: Scene,
        start: usize,
        config: SimConfig,
    ) -> Result<Lockstep, LockstepError> {
        Lockstep::with_plant_body(runtime, None, scene, start, config)
    }

    /// [`Lockstep::new`] with the simulated arm's collision geometry given
    /// (`None`: the stack's URDF's, as `new`): a controller whose model of
    /// the arm is not the plant's, as on a real arm.
    pub fn with_plant_body(
        runtime: Runtime,
        body: Option<Body>,
        scene: Scene,
        start: usize,
        config: SimConfig,
    ) -> Result<Lockstep, LockstepError> {
        let kinds: Vec<(String, InputKind)> = runtime
            .input_names()
            .map(str::to_owned)
            .zip(runtime.input_kinds())
            .collect();
        if kinds.len() > MAX_INPUTS {
            return Err(LockstepError::TooManyInputs(kinds.len()));
        }
        let model = runtime.model().clone();
        let dof = model.dof();
        let sim = simulator_with_body(runtime.stack(), model, body, scene, start, config)?;
        Ok(Lockstep {
            sim,
            runtime,
            sources: kinds.into_iter().map(|(_, k)| k).collect(),
            state: AlignedBuf::with_capacity(wire::joint_state_len(dof)),
            stamper: Stamper::new(1),
        })
    }

    /// Hot stack swap at this cycle boundary ([`Runtime::swap`]): the next
    /// period runs `next`, fed with whatever inputs it declares. Returns the
    /// old runtime; on refusal the old one keeps running.
    pub fn swap_runtime(
        &mut self,
        next: Runtime,
    ) -> Result<Runtime, priostack_engine::cycle::SwapError> {
        if next.input_names().count() > MAX_INPUTS {
            return Err(priostack_engine::cycle::SwapError::Inputs(MAX_INPUTS));
        }
        let kinds: Vec<InputKind> = next.input_kinds().collect();
        let old = self.runtime.swap(next)?;
        self.sources = kinds;
        Ok(old)
    }

    /// One control period: [`Lockstep::control`] then [`Lockstep::actuate`].
    /// Allocation-free.
    pub fn step(&mut self) -> Result<StepInfo, LockstepError> {
        let info = self.control()?;
        self.actuate();
        Ok(info)
    }

    /// The controller's half of a period: sample the simulator's sensors and
    /// run one runtime cycle at the simulator's time.
    pub fn control(&mut self) -> Result<StepInfo, LockstepError> {
        self.control_with(|_, _, _, _| {})
    }

    /// [`Lockstep::control`], calling `observe(runtime, time, q, samples)`
    /// right after the runtime's cycle with exactly what the cycle was given
    /// (for recording).
    pub fn control_with(
        &mut self,
        mut observe: impl FnMut(&Runtime, f64, &[f64], &[Option<InputSample<'_>>]),
    ) -> Result<StepInfo, LockstepError> {
        let time = self.sim.time();
        let state_seq = self.stamper.next_sequence();
        if self.sources.contains(&InputKind::JointState) {
            let stamp_ns = (time * 1e9).round() as u64;
            let n = self
                .stamper
                .joint_state(self.state.spare(), stamp_ns, self.sim.q(), self.sim.qdot())
                .expect("buffer sized for this robot");
            self.state.set_len(n);
        }
        let mut samples: [Option<InputSample<'_>>; MAX_INPUTS] = [None; MAX_INPUTS];
        for (slot, kind) in samples.iter_mut().zip(&self.sources) {
            *slot = match kind {
                InputKind::Tactile => self.sim.tactile().map(|s| InputSample {
                    sequence: s.sequence,
                    stamp: s.stamp,
                    data: SampleData::Tactile(s.data),
                }),
                InputKind::Tof => self.sim.tof().map(|s| InputSample {
                    sequence: s.sequence,
                    stamp: s.stamp,
                    data: SampleData::Tof {
                        distance_mm: s.distance_mm,
                        status: s.status,
                    },
                }),
                InputKind::JointState => Some(InputSample {
                    sequence: state_seq,
                    stamp: time,
                    data: SampleData::Bytes(self.state.as_bytes()),
                }),
                InputKind::Bytes => None,
            };
        }
        let n = self.sources.len();
        self.runtime.step(time, self.sim.q(), &samples[..n])?;
        observe(&self.runtime, time, self.sim.q(), &samples[..n]);
        let (mut done, mut milestone) = (false, false);
        for r in self.runtime.task_reports() {
            done |= r.flags & PS_FLAG_DONE != 0;
            milestone |= r.flags & PS_FLAG_MILESTONE != 0;
        }
        Ok(StepInfo {
            time,
            status: self.runtime.status(),
            done,
            milestone,
        })
    }

    /// The plant's half: move the simulated arm with the last command for one
    /// period and render new sensor frames when due.
    pub fn actuate(&mut self) {
        self.sim.step(self.runtime.command());
    }
}

/// A simulator of `stack`'s robot with the skin and ToF ring its `tactile` /
/// `tof` inputs are calibrated for (what `Lockstep` and `priostack sim-robot`
/// both run). The arm's collision geometry is the URDF's, meshes found
/// through the stack's `[robot] package_path`.
pub fn simulator_for(
    stack: &Stack,
    model: RobotModel,
    scene: Scene,
    start: usize,
    config: SimConfig,
) -> Result<Simulator, LockstepError> {
    simulator_with_body(stack, model, None, scene, start, config)
}

/// [`simulator_for`] with the arm's collision geometry given (`None`: the URDF's).
pub fn simulator_with_body(
    stack: &Stack,
    model: RobotModel,
    body: Option<Body>,
    scene: Scene,
    start: usize,
    config: SimConfig,
) -> Result<Simulator, LockstepError> {
    let link_index = |name: &str| model.link_index(name);
    let mut skin = None;
    let mut tof = None;
    let mut seen: Vec<(&'static str, String)> = Vec::new();
    for (name, section) in &stack.inputs {
        let kind = &section.kind;
        let label = match kind {
            InputKind::Tactile => "tactile",
            InputKind::Tof => "tof",
            _ => continue,
        };
        if let Some((_, other)) = seen.iter().find(|(l, _)| *l == label) {
            return Err(LockstepError::Duplicate(other.clone(), name.clone(), label));
        }
        seen.push((label, name.clone()));
        let path = section
            .calibration
            .as_ref()
            .expect("config guarantees calibration for tactile/tof");
        let err = |e: &dyn std::fmt::Display| LockstepError::Calibration {
            input: name.clone(),
            message: e.to_string(),
        };
        match kind {
            InputKind::Tactile => {
                skin = Some(SkinCalibration::load(path, &link_index).map_err(|e| err(&e))?)
            }
            InputKind::Tof => {
                tof = Some(TofCalibration::load(path, &link_index).map_err(|e| err(&e))?)
            }
            _ => {}
        }
    }
    let body = match body {
        Some(body) => body,
        None => model
            .body(&MeshSearch::new(stack.robot.package_path.clone()))
            .map_err(|e| SimError::Body(Box::new(e)))?,
    };
    Ok(Simulator::with_body(
        model, body, scene, skin, tof, start, config,
    )?)
}
