//! Runs `configs/stacks/proxy_tact.toml` with priostack's `ControlLoop`
//! against this program's own in-memory "robot", the way a lab wires its own
//! driver: the arm implements the transport traits (`Subscriber` for joint
//! state, skin and ToF frames, `Publisher` for commands), and every cycle is
//! started by a new joint state (simulated time, as fast as possible).
//!
//! `cargo run -- [STACK] [SECONDS]`; plugins are found on PRIOSTACK_PLUGIN_PATH.

use priostack_engine::config::{InputKind, Stack};
use priostack_engine::control::{ControlLoop, LoopConfig, OnState};
use priostack_engine::cycle::Runtime;
use priostack_engine::io::{
    Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats,
};
use priostack_engine::perception::{CalibrationFile, SkinCalibration, TofCalibration};
use priostack_engine::wire::{self, AlignedBuf, Message, MsgType, Stamper};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The robot: integrates the last command every 1 ms of simulated time.
struct Arm {
    q: Vec<f64>,
    qdot: Vec<f64>,
    ns: u64,
    commanded: bool,
}
type Shared = Arc<Mutex<Arm>>;

/// One input of the robot: joint state every step, a quiet skin (every taxel
/// at its 10000-count baseline) at 20 Hz, a ToF ring seeing nothing at 15 Hz,
/// as many taxels and zones as the input's calibration file declares.
struct Feed {
    arm: Shared,
    kind: InputKind,
    buf: AlignedBuf,
    stamper: Stamper,
    last: Option<u64>,
    /// Skin readings or ToF distances, one per taxel or zone.
    readings: Vec<u16>,
    /// ToF: statuses, and zones per sensor.
    status: Vec<u8>,
    zones_per_sensor: usize,
}

impl Subscriber for Feed {
    fn poll(&mut self) -> Result<bool, RecvError> {
        let mut arm = self.arm.lock().unwrap();
        if self.kind == InputKind::JointState && arm.commanded {
            let Arm { q, qdot, .. } = &mut *arm;
            q.iter_mut()
                .zip(qdot.iter())
                .for_each(|(q, v)| *q += v * 1e-3);
            (arm.ns, arm.commanded) = (arm.ns + 1_000_000, false);
        }
        let period = match self.kind {
            InputKind::Tactile => 50_000_000,
            InputKind::Tof => 66_666_667,
            _ => 1_000_000,
        };
        let tick = arm.ns / period;
        if self.last == Some(tick) {
            return Ok(false);
        }
        self.last = Some(tick);
        let (s, ns) = (self.buf.spare(), tick * period);
        let n = match self.kind {
            InputKind::JointState => self.stamper.joint_state(s, ns, &arm.q, &arm.qdot),
            InputKind::Tactile => self.stamper.tactile(s, ns, &self.readings),
            InputKind::Tof => self.stamper.tof(
                s,
                ns,
                (self.readings.len() / self.zones_per_sensor.max(1)) as u16,
                self.zones_per_sensor as u16,
                &self.readings,
                &self.status,
            ),
            InputKind::Bytes => return Ok(false),
        };
        self.buf.set_len(n.expect("buffer sized for the message"));
        Ok(true)
    }
    fn current(&self) -> Option<&[u8]> {
        self.last.map(|_| self.buf.as_bytes())
    }
    fn stats(&self) -> SubscriberStats {
        SubscriberStats::default()
    }
    fn topic(&self) -> &str {
        "embed"
    }
}

/// The robot's command input (its buffer sized once).
struct Motor {
    arm: Shared,
    buf: AlignedBuf,
    info: PortInfo,
}

impl Publisher for Motor {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        let msg = self.buf.fill_with(len, fill);
        if let Ok((_, Message::JointCommand { qdot, .. })) =
            wire::decode(msg, MsgType::JointCommand)
        {
            let mut arm = self.arm.lock().unwrap();
            arm.qdot.copy_from_slice(qdot);
            arm.commanded = true;
        }
        Ok(())
    }
    fn info(&self) -> &PortInfo {
        &self.info
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let stack = args
        .next()
        .unwrap_or_else(|| "configs/stacks/proxy_tact.toml".into());
    let seconds: f64 = args.next().map_or(Ok(5.0), |s| s.parse())?;
    let runtime = Runtime::new(Stack::load(stack.as_ref())?)?;
    let start = [1.3, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]; // start 1 of configs/scenes/pick_place.toml
    let arm = Arc::new(Mutex::new(Arm {
        q: start.to_vec(),
        qdot: vec![0.0; 7],
        ns: 0,
        commanded: false,
    }));
    let link = |name: &str| runtime.model().link_index(name);
    let mut feeds: Vec<Box<dyn Subscriber>> = Vec::new();
    for (i, (name, kind)) in runtime.input_names().zip(runtime.input_kinds()).enumerate() {
        let calibration = runtime.stack().inputs[name].calibration.as_deref();
        let (readings, status, zones_per_sensor) = match (kind, calibration) {
            (InputKind::Tactile, Some(path)) => {
                let skin = SkinCalibration::load(path, &link)?;
                (vec![skin.baseline(); skin.len()], Vec::new(), 0)
            }
            (InputKind::Tof, Some(path)) => {
                let tof = TofCalibration::load(path, &link)?;
                let per = tof.sensors().first().map_or(0, |s| s.zones * s.zones);
                (
                    vec![0; tof.total_zones()],
                    vec![255; tof.total_zones()],
                    per,
                )
            }
            _ => (Vec::new(), Vec::new(), 0),
        };
        feeds.push(Box::new(Feed {
            arm: arm.clone(),
            kind,
            buf: AlignedBuf::with_capacity(runtime.input_message_len(i, 0)),
            stamper: Stamper::new(1),
            last: None,
            readings,
            status,
            zones_per_sensor,
        }));
    }
    let trigger = Box::new(OnState::new(Duration::from_secs(1)));
    let mut lp = ControlLoop::new(
        runtime,
        feeds,
        Box::new(Motor {
            arm: arm.clone(),
            buf: AlignedBuf::with_capacity(wire::joint_command_len(7)),
            info: PortInfo::new("embed", "embed/command", wire::joint_command_len(7)),
        }),
        trigger,
    )?
    .with_config(LoopConfig {
        max_time: Some(seconds),
        ..LoopConfig::default()
    });
    let summary = lp.run()?;
    let rt = lp.runtime();
    println!(
        "{} cycles, {:.3} s simulated, end: {}, status: {:?}",
        summary.cycles,
        summary.time_s,
        summary.end.as_str(),
        rt.status()
    );
    println!("q = {:?}", arm.lock().unwrap().q);
    for (name, age) in summary.ages() {
        println!(
            "sample age at command ({name}): p50 {:.2} ms, max {:.2} ms",
            age.p50_ms, age.max_ms
        );
    }
    match rt.stop_reason() {
        Some(f) => Err(rt.describe_fault(&f).into()),
        None => Ok(()),
    }
}
