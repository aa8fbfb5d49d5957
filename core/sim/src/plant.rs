//! The built-in simulator as an in-memory robot behind the transport traits:
//! what a lab's own driver looks like to a
//! [`ControlLoop`](priostack_engine::control::ControlLoop). Each stack input
//! gets a [`Subscriber`] that hands out the simulator's frames in the wire
//! format (joint state every step, skin and ToF frames when new), and the
//! command output is a [`Publisher`] whose commands drive the arm.
//!
//! The plant steps when the joint-state subscriber is polled after a command
//! arrived: with the [`OnState`](priostack_engine::control::OnState)
//! trigger that is one plant period per control cycle, in lockstep, outside
//! the cycle the loop measures. Stamps are simulated time in nanoseconds
//! from 0 (the sim-time convention of `docs/PAYLOADS.md`), so a run is
//! deterministic for a given seed.

use crate::lockstep::{LockstepError, simulator_for};
use crate::{Scene, SimConfig, Simulator};
use priostack_engine::config::InputKind;
use priostack_engine::cycle::Runtime;
use priostack_engine::io::{
    Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats,
};
use priostack_engine::wire::{self, AlignedBuf, Message, MsgType, Stamper};
use std::sync::{Arc, Mutex, MutexGuard};

/// The simulator shared by its subscribers and command publisher.
#[derive(Clone)]
pub struct SimPlant {
    shared: Arc<Mutex<Plant>>,
}

/// One encoded message and how many times it was replaced.
struct Encoded {
    buf: AlignedBuf,
    version: u64,
}

impl Encoded {
    fn new(len: usize) -> Encoded {
        Encoded {
            buf: AlignedBuf::with_capacity(len),
            version: 0,
        }
    }
}

struct Plant {
    sim: Simulator,
    stamper: Stamper,
    state: Encoded,
    skin: Encoded,
    skin_frame: Option<u64>,
    tof: Encoded,
    tof_frame: Option<u64>,
    command: Vec<f64>,
    pending: bool,
    commands: u64,
}

impl Plant {
    /// Encode what is new since the last call.
    fn encode(&mut self) {
        let ns = |t: f64| (t * 1e9).round() as u64;
        let n = self
            .stamper
            .joint_state(
                self.state.buf.spare(),
                ns(self.sim.time()),
                self.sim.q(),
                self.sim.qdot(),
            )
            .expect("sized for this robot");
        self.state.buf.set_len(n);
        self.state.version += 1;
        if let Some(s) = self.sim.tactile()
            && self.skin_frame != Some(s.sequence)
        {
            self.skin_frame = Some(s.sequence);
            let n = self
                .stamper
                .tactile(self.skin.buf.spare(), ns(s.stamp), s.data)
                .expect("sized for this skin");
            self.skin.buf.set_len(n);
            self.skin.version += 1;
        }
        let sensors = self.sim.tof_sensor_count();
        if let Some(t) = self.sim.tof()
            && self.tof_frame != Some(t.sequence)
        {
            self.tof_frame = Some(t.sequence);
            let zones = t.distance_mm.len() / sensors.max(1);
            let n = self
                .stamper
                .tof(
                    self.tof.buf.spare(),
                    ns(t.stamp),
                    sensors as u16,
                    zones as u16,
                    t.distance_mm,
                    t.status,
                )
                .expect("sized for this ring");
            self.tof.buf.set_len(n);
            self.tof.version += 1;
        }
    }

    fn message(&self, kind: InputKind) -> Option<&Encoded> {
        match kind {
            InputKind::JointState => Some(&self.state),
            InputKind::Tactile => Some(&self.skin),
            InputKind::Tof => Some(&self.tof),
            InputKind::Bytes => None,
        }
    }
}

impl SimPlant {
    /// A simulator of `runtime`'s robot and sensors in `scene`, at start
    /// pose `start` (0-based), its first frames encoded.
    pub fn new(
        runtime: &Runtime,
        scene: Scene,
        start: usize,
        config: SimConfig,
    ) -> Result<SimPlant, LockstepError> {
        let model = runtime.model().clone();
        let dof = model.dof();
        let sim = simulator_for(runtime.stack(), model, scene, start, config)?;
        let taxels = sim.tactile().map_or(0, |s| s.data.len());
        let zones = sim.tof().map_or(0, |t| t.distance_mm.len());
        let mut plant = Plant {
            sim,
            stamper: Stamper::new(Stamper::fresh_id()),
            state: Encoded::new(wire::joint_state_len(dof)),
            skin: Encoded::new(wire::tactile_len(taxels)),
            skin_frame: None,
            tof: Encoded::new(wire::tof_len(zones)),
            tof_frame: None,
            command: vec![0.0; dof],
            pending: false,
            commands: 0,
        };
        plant.encode();
        Ok(SimPlant {
            shared: Arc::new(Mutex::new(plant)),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Plant> {
        // A panicking test thread cannot leave the plant half-written in a
        // way that matters more than the panic itself.
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// One subscriber per input of `runtime`, in its input order (a
    /// `bytes` input never receives anything from the simulator).
    pub fn subscribers(&self, runtime: &Runtime) -> Vec<Box<dyn Subscriber>> {
        runtime
            .input_names()
            .zip(runtime.input_kinds())
            .enumerate()
            .map(|(i, (name, kind))| {
                Box::new(PlantSubscriber {
                    shared: self.shared.clone(),
                    kind,
                    topic: format!("sim/{name}"),
                    buf: AlignedBuf::with_capacity(runtime.input_message_len(i, 0)),
                    seen: 0,
                    stats: SubscriberStats::default(),
                }) as Box<dyn Subscriber>
            })
            .collect()
    }

    /// The command output: each command drives the next plant period.
    pub fn command_publisher(&self) -> Box<dyn Publisher> {
        let dof = self.lock().command.len();
        let max_len = wire::joint_command_len(dof);
        Box::new(PlantCommand {
            shared: self.shared.clone(),
            buf: AlignedBuf::with_capacity(max_len),
            info: PortInfo::new("sim", "sim/command", max_len),
        })
    }

    /// Look at the simulator (its time, q, ground truth, frames).
    pub fn with_sim<R>(&self, f: impl FnOnce(&Simulator) -> R) -> R {
        f(&self.lock().sim)
    }

    /// Commands received so far.
    pub fn commands(&self) -> u64 {
        self.lock().commands
    }
}

struct PlantSubscriber {
    shared: Arc<Mutex<Plant>>,
    kind: InputKind,
    topic: String,
    buf: AlignedBuf,
    seen: u64,
    stats: SubscriberStats,
}

impl Subscriber for PlantSubscriber {
    fn poll(&mut self) -> Result<bool, RecvError> {
        let mut plant = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        if self.kind == InputKind::JointState && plant.pending {
            let Plant { sim, command, .. } = &mut *plant;
            sim.step(command);
            plant.pending = false;
            plant.encode();
        }
        let Some(m) = plant.message(self.kind) else {
            return Ok(false);
        };
        if m.version == self.seen || m.buf.as_bytes().is_empty() {
            return Ok(false);
        }
        self.seen = m.version;
        self.stats.received += 1;
        if !self.buf.set(m.buf.as_bytes()) {
            self.stats.refused += 1;
            return Ok(false);
        }
        Ok(true)
    }

    fn current(&self) -> Option<&[u8]> {
        (self.seen > 0 && !self.buf.as_bytes().is_empty()).then(|| self.buf.as_bytes())
    }

    fn stats(&self) -> SubscriberStats {
        self.stats
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}

struct PlantCommand {
    shared: Arc<Mutex<Plant>>,
    buf: AlignedBuf,
    info: PortInfo,
}

impl Publisher for PlantCommand {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        let msg = self.buf.fill_with(len, fill);
        let mut plant = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        match wire::decode(msg, MsgType::JointCommand) {
            Ok((_, Message::JointCommand { qdot, .. })) if qdot.len() == plant.command.len() => {
                plant.command.copy_from_slice(qdot);
                plant.pending = true;
                plant.commands += 1;
                Ok(())
            }
            _ => Err(self.info.error("not a joint command for this robot")),
        }
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}
