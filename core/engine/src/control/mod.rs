//! The control loop: a [`Runtime`] wired to its inputs and its command
//! output, run at the pace of a [`Trigger`], with [`Hook`]s for monitoring,
//! recording and remote commands. Everything that runs a controller
//! (`priostack run`, `run --in-process`, `priostack bench`, the examples and
//! the tests) runs this loop; a lab embedding priostack wires its own robot
//! driver as a [`Subscriber`] and a [`Publisher`] (see `examples/embed_rust`).
//!
//! One cycle:
//!
//! ```text
//! trigger.wait ─ hooks.before_cycle ─ poll every input port ─ time = trigger.now
//!   ─ Runtime::step(time, q of the joint-state input, samples) ─ publish the command
//!   ─ sample ages, cycle time ─ hooks.after_cycle ─ end? (done, stopped, limits)
//! ```
//!
//! Nothing in a cycle allocates or blocks (the trigger's wait aside); hooks
//! must keep it so (monitoring hands snapshots to another thread through a
//! bounded lock-free queue, recording likewise).

pub mod remote;
mod stall;
mod stats;
mod trigger;

pub use stall::{Brake, OnStall, Stall, StallWatchdog};
pub use stats::{AgeSummary, LoopStats, SampleAges};
pub use trigger::{OnState, RealTime, Trigger};

use crate::config::InputKind;
use crate::cycle::{CycleError, InputSample, Runtime, Status, Tick};
use crate::io::{InputPort, Publisher, SendError, Subscriber};
use crate::wire::{self, AlignedBuf, COMMAND_FLAG_STOPPING, Message, MsgType, Stamper};
use priostack_abi::PS_FLAG_DONE;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Most inputs one loop reads (sample slots live on the stack).
pub const MAX_INPUTS: usize = 16;

/// Why a loop could not be built or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// One subscriber per stack input, in the runtime's input order.
    #[error("the stack declares {expected} inputs but {found} subscribers were given")]
    Inputs {
        /// Inputs of the stack.
        expected: usize,
        /// Subscribers given.
        found: usize,
    },
    /// More inputs than a loop reads.
    #[error("the stack declares {0} inputs; a control loop reads at most {MAX_INPUTS}")]
    TooManyInputs(usize),
    /// The robot's measured state must come from exactly one input.
    #[error(
        "the stack needs exactly one input of kind \"joint_state\" (the robot's measured state), found {0}"
    )]
    JointState(usize),
    /// No joint state arrived before the loop started.
    #[error("no joint state on `{topic}` within {timeout:?}{last}")]
    NoState {
        /// The joint-state topic.
        topic: String,
        /// How long the loop waited.
        timeout: Duration,
        /// Why the last message was refused, if one was.
        last: String,
    },
    /// The plant of a sim-time loop stopped publishing joint states.
    #[error("the plant published no new joint state on `{topic}` for {timeout:?}")]
    PlantSilent {
        /// The joint-state topic.
        topic: String,
        /// The wall-clock timeout.
        timeout: Duration,
    },
    /// The runtime refused the cycle (a wiring bug).
    #[error(transparent)]
    Cycle(#[from] CycleError),
    /// The command could not be published.
    #[error("publishing the command: {0}")]
    Send(#[from] SendError),
    /// The command could not be encoded (a buffer sizing bug).
    #[error("encoding the command: {0}")]
    Encode(#[from] wire::EncodeError),
}

/// Why a loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopEnd {
    /// A task raised `PS_FLAG_DONE` (and [`LoopConfig::until_done`] is set).
    Done,
    /// The runtime stopped on a fault and holds zero velocity.
    Stopped,
    /// A stop was requested ([`StopHandle`]); the safe stop has completed.
    Requested,
    /// [`LoopConfig::max_time`] of controller time passed.
    TimeLimit,
    /// [`LoopConfig::max_cycles`] cycles ran.
    CycleLimit,
    /// A sim-time plant stopped publishing joint states (the trigger's
    /// [`LoopError::PlantSilent`]): the loop ends with its summary, so that
    /// what was measured until then is reported.
    PlantSilent,
}

impl LoopEnd {
    /// Lower-case name for reports and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            LoopEnd::Done => "done",
            LoopEnd::Stopped => "stopped",
            LoopEnd::Requested => "requested",
            LoopEnd::TimeLimit => "time_limit",
            LoopEnd::CycleLimit => "cycle_limit",
            LoopEnd::PlantSilent => "plant_silent",
        }
    }
}

/// When a loop ends, besides a latched safe stop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// End when a task raises `PS_FLAG_DONE` (default true).
    pub until_done: bool,
    /// End after this much controller time from the first cycle, s.
    pub max_time: Option<f64>,
    /// End after this many cycles.
    pub max_cycles: Option<u64>,
    /// Cycle times above this land in the histogram's last bucket.
    pub stats_bound: Duration,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            until_done: true,
            max_time: None,
            max_cycles: None,
            stats_bound: Duration::from_millis(10),
        }
    }
}

/// Asks a running loop to stop: a safe stop, then the loop returns
/// [`LoopEnd::Requested`]. Cheap to clone, safe to call from a signal
/// handler thread.
#[derive(Clone, Debug, Default)]
pub struct StopHandle(Arc<AtomicBool>);

impl StopHandle {
    /// Request the stop.
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was requested.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// What one cycle used and produced, for hooks.
pub struct CycleView<'a> {
    /// The runtime after its step.
    pub runtime: &'a Runtime,
    /// The cycle's controller time, s.
    pub time: f64,
    /// The measured joint positions the cycle used (empty if refused).
    pub q: &'a [f64],
    /// Every input's sample as the cycle saw it.
    pub samples: &'a [Option<InputSample<'a>>],
    /// What the loop measured so far, this cycle included.
    pub stats: &'a LoopStats,
    /// Every input's port (its counters), in the runtime's input order.
    pub ports: &'a [InputPort],
}

/// Something attached to a loop: called around every cycle on the control
/// thread, so it must neither block nor allocate there.
pub trait Hook: Send {
    /// Before the inputs are read: may change the runtime (swap a stack,
    /// retune, request a stop).
    fn before_cycle(&mut self, _runtime: &mut Runtime) {}
    /// After the command was published.
    fn after_cycle(&mut self, _cycle: &CycleView<'_>) {}
    /// Once, when the loop has ended.
    fn finish(&mut self, _summary: &LoopSummary) {}
}

/// What a loop measured, when it ended.
#[derive(Clone, Debug)]
pub struct LoopSummary {
    /// Why it ended.
    pub end: LoopEnd,
    /// Cycles run.
    pub cycles: u64,
    /// Wall time from the first cycle to the end, s.
    pub wall_s: f64,
    /// Controller time of the last cycle, s.
    pub time_s: f64,
    /// Cycle times, overruns, sample ages.
    pub stats: LoopStats,
    /// Input names, in the order of `stats.ages`.
    pub inputs: Vec<String>,
    /// Measured joint positions at the last cycle.
    pub q_final: Vec<f64>,
    /// The last command published.
    pub command_final: Vec<f64>,
}

impl LoopSummary {
    /// The ages of each input as `(name, summary)`.
    pub fn ages(&self) -> impl Iterator<Item = (&str, AgeSummary)> {
        self.inputs
            .iter()
            .zip(&self.stats.ages)
            .map(|(n, a)| (n.as_str(), a.summary()))
    }
}

/// A runtime with its inputs, command output, trigger and hooks.
pub struct ControlLoop {
    runtime: Runtime,
    ports: Vec<InputPort>,
    state: usize,
    command: Box<dyn Publisher>,
    trigger: Box<dyn Trigger>,
    hooks: Vec<Box<dyn Hook>>,
    config: LoopConfig,
    stop: StopHandle,
    stamper: Stamper,
    out: AlignedBuf,
    stats: LoopStats,
    q: Vec<f64>,
    /// Whether `q` holds an accepted joint state yet.
    have_q: bool,
    first: Option<(Instant, f64)>,
    time: f64,
}

impl ControlLoop {
    /// Wire `runtime` to one subscriber per stack input (in
    /// [`Runtime::input_names`] order), a command publisher and a trigger.
    pub fn new(
        runtime: Runtime,
        inputs: Vec<Box<dyn Subscriber>>,
        command: Box<dyn Publisher>,
        trigger: Box<dyn Trigger>,
    ) -> Result<ControlLoop, LoopError> {
        let kinds: Vec<InputKind> = runtime.input_kinds().collect();
        if inputs.len() != kinds.len() {
            return Err(LoopError::Inputs {
                expected: kinds.len(),
                found: inputs.len(),
            });
        }
        if kinds.len() > MAX_INPUTS {
            return Err(LoopError::TooManyInputs(kinds.len()));
        }
        let states: Vec<usize> = (0..kinds.len())
            .filter(|&i| kinds[i] == InputKind::JointState)
            .collect();
        let &[state] = states.as_slice() else {
            return Err(LoopError::JointState(states.len()));
        };
        let epoch = trigger.epoch_ns();
        let ports = inputs
            .into_iter()
            .zip(&kinds)
            .map(|(sub, &k)| InputPort::new(sub, msg_type(k), epoch))
            .collect();
        let dof = runtime.model().dof();
        let config = LoopConfig::default();
        Ok(ControlLoop {
            stats: LoopStats::new(kinds.len(), config.stats_bound),
            ports,
            state,
            command,
            trigger,
            hooks: Vec::new(),
            config,
            stop: StopHandle::default(),
            stamper: Stamper::new(Stamper::fresh_id()),
            out: AlignedBuf::with_capacity(wire::joint_command_len(dof)),
            q: vec![0.0; dof],
            have_q: false,
            first: None,
            time: 0.0,
            runtime,
        })
    }

    /// Set when the loop ends.
    pub fn with_config(mut self, config: LoopConfig) -> Self {
        if config.stats_bound != self.config.stats_bound {
            self.stats = LoopStats::new(self.ports.len(), config.stats_bound);
        }
        self.config = config;
        self
    }

    /// Attach a hook (called in the order attached).
    pub fn with_hook(mut self, hook: impl Hook + 'static) -> Self {
        self.add_hook(Box::new(hook));
        self
    }

    /// Attach a boxed hook.
    pub fn add_hook(&mut self, hook: Box<dyn Hook>) {
        self.hooks.push(hook);
    }

    /// A handle that asks the loop to stop (safely).
    pub fn stop_handle(&self) -> StopHandle {
        self.stop.clone()
    }

    /// The runtime.
    pub fn runtime(&self) -> &Runtime {
        &self.runtime
    }

    /// The runtime, mutably (between cycles).
    pub fn runtime_mut(&mut self) -> &mut Runtime {
        &mut self.runtime
    }

    /// The index of the joint-state input among [`ControlLoop::ports`].
    pub fn state_input(&self) -> usize {
        self.state
    }

    /// The input ports, in the runtime's input order.
    pub fn ports(&self) -> &[InputPort] {
        &self.ports
    }

    /// What was measured so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Give the runtime back.
    pub fn into_runtime(self) -> Runtime {
        self.runtime
    }

    /// Wait (polling every millisecond) until the joint-state input has a
    /// valid sample: nothing may run before the arm's position is known.
    pub fn wait_for_state(&mut self, timeout: Duration) -> Result<(), LoopError> {
        let waited = Instant::now();
        let port = &mut self.ports[self.state];
        loop {
            port.poll();
            if port.sample().is_some() {
                return Ok(());
            }
            if waited.elapsed() > timeout {
                return Err(LoopError::NoState {
                    topic: port.topic().to_owned(),
                    timeout,
                    last: port
                        .last_error()
                        .map(|e| e.to_string())
                        .or_else(|| port.last_refusal())
                        .map(|e| format!(" (last message refused: {e})"))
                        .unwrap_or_default(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Block until the trigger starts the next cycle.
    pub fn wait(&mut self) -> Result<Tick, LoopError> {
        self.trigger.wait(&mut self.ports[self.state])
    }

    /// Run until an end condition; then every hook's `finish`.
    pub fn run(&mut self) -> Result<LoopSummary, LoopError> {
        let end = loop {
            let tick = match self.wait() {
                Ok(tick) => tick,
                Err(LoopError::PlantSilent { .. }) => break LoopEnd::PlantSilent,
                Err(e) => return Err(e),
            };
            if let Some(end) = self.cycle(tick)? {
                break end;
            }
        };
        let summary = self.summary(end);
        for h in &mut self.hooks {
            h.finish(&summary);
        }
        Ok(summary)
    }

    /// One cycle after the trigger's `tick`; `Some` when the loop should end.
    /// Allocation-free.
    pub fn cycle(&mut self, tick: Tick) -> Result<Option<LoopEnd>, LoopError> {
        let woke = Instant::now();
        for h in &mut self.hooks {
            h.before_cycle(&mut self.runtime);
        }
        if self.stop.requested() && self.runtime.status() == Status::Running {
            self.runtime.request_stop();
        }
        self.runtime.note_tick(tick);
        for p in &mut self.ports {
            p.poll();
        }
        let time = self.trigger.now(&self.ports[self.state]);
        let n = self.ports.len();
        let mut samples: [Option<InputSample<'_>>; MAX_INPUTS] = [None; MAX_INPUTS];
        for (slot, p) in samples.iter_mut().zip(&self.ports) {
            *slot = p.sample();
        }
        let decoded = match self.ports[self.state]
            .peek()
            .map(|b| wire::decode(b, MsgType::JointState))
        {
            Some(Ok((_, Message::JointState { q, .. }))) => q,
            // An undecodable state: the runtime gets an empty q and stops safely.
            _ => &[][..],
        };
        // A state the runtime refuses (out of order, its stamp going back,
        // in the future, too old) is discarded like any refused sample: its
        // q reaches neither kinematics nor a task. The cycle runs on the
        // last accepted state (none yet: an empty q, a safe stop) until the
        // input goes stale.
        let refused = samples[self.state]
            .as_ref()
            .is_some_and(|s| self.runtime.refuses_sample(self.state, s, time));
        let q: &[f64] = if refused {
            if self.have_q { &self.q } else { &[] }
        } else {
            if decoded.len() == self.q.len() {
                self.q.copy_from_slice(decoded);
                self.have_q = true;
            }
            decoded
        };
        self.runtime.step(time, q, &samples[..n])?;

        let flags = if self.runtime.status() == Status::Running {
            0
        } else {
            COMMAND_FLAG_STOPPING
        };
        let published = self.trigger.now(&self.ports[self.state]);
        let stamp_ns = self
            .trigger
            .epoch_ns()
            .wrapping_add((published.max(0.0) * 1e9).round() as u64);
        let len = self.stamper.joint_command(
            self.out.spare(),
            stamp_ns,
            self.runtime.command(),
            flags,
        )?;
        self.command.publish(&self.out.spare()[..len])?;

        for (i, ages) in self.stats.ages.iter_mut().enumerate() {
            if let Some(stamp) = self.runtime.input_stamp(i) {
                ages.record(published - stamp);
            }
        }
        let ns = woke.elapsed().as_nanos() as u64;
        self.stats.cycle.record(ns);
        self.stats.last_cycle_ns = ns;
        self.stats.overruns = self.trigger.overruns();
        let view = CycleView {
            runtime: &self.runtime,
            time,
            q,
            samples: &samples[..n],
            stats: &self.stats,
            ports: &self.ports,
        };
        for h in &mut self.hooks {
            h.after_cycle(&view);
        }

        self.time = time;
        let (_, t0) = *self.first.get_or_insert((woke, time));
        let done = self
            .runtime
            .task_reports()
            .any(|r| r.flags & PS_FLAG_DONE != 0);
        Ok(if self.runtime.status() == Status::Stopped {
            Some(if self.stop.requested() {
                LoopEnd::Requested
            } else {
                LoopEnd::Stopped
            })
        } else if done && self.config.until_done {
            Some(LoopEnd::Done)
        } else if self.config.max_time.is_some_and(|m| time - t0 >= m) {
            Some(LoopEnd::TimeLimit)
        } else if self
            .config
            .max_cycles
            .is_some_and(|m| self.stats.cycle.count() >= m)
        {
            Some(LoopEnd::CycleLimit)
        } else {
            None
        })
    }

    /// The summary as of now, ended by `end`.
    pub fn summary(&self, end: LoopEnd) -> LoopSummary {
        LoopSummary {
            end,
            cycles: self.stats.cycle.count(),
            wall_s: self.first.map_or(0.0, |(t, _)| t.elapsed().as_secs_f64()),
            time_s: self.time,
            stats: self.stats.clone(),
            inputs: self.runtime.input_names().map(str::to_owned).collect(),
            q_final: self.q.clone(),
            command_final: self.runtime.command().to_vec(),
        }
    }
}

/// The wire type an input of `kind` carries.
pub fn msg_type(kind: InputKind) -> MsgType {
    match kind {
        InputKind::Tactile => MsgType::Tactile,
        InputKind::Tof => MsgType::Tof,
        InputKind::JointState => MsgType::JointState,
        InputKind::Bytes => MsgType::Bytes,
    }
}
