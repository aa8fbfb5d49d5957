//! `priostack sim-robot`: the built-in simulator as its own process, standing
//! in for a real arm and its sensors. In real time it publishes joint state
//! (every period, 1 kHz by default), skin frames (20 Hz) and ToF frames
//! (15 Hz) on the topics a stack declares, and applies the joint-velocity
//! commands it receives. Without a fresh command (none yet, or none for
//! `--command-timeout-ms`) its [`CommandWatchdog`] brakes the arm to a stop
//! within the acceleration limits, as a robot's own watchdog would.

use crate::sim::World;
use crate::wiring::{self, ZenohArgs};
use anyhow::{Context, Result, bail};
use priostack_engine::config::{InputKind, Stack, Transport};
use priostack_engine::control::StopHandle;
use priostack_engine::cycle::{CommandWatchdog, Pacer, acceleration_limits};
use priostack_engine::io::{Publisher, Subscriber};
use priostack_engine::robot::RobotModel;
use priostack_engine::wire::{self, AlignedBuf, Message, MsgType, Stamper};
use priostack_sim::Scene;
use priostack_sim::lockstep::simulator_for;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Arguments of `priostack sim-robot`.
#[derive(clap::Args, Debug)]
pub struct SimRobotArgs {
    #[command(flatten)]
    pub world: World,
    /// Transport of every topic (default: what the stack declares per topic).
    #[arg(long, value_enum)]
    pub transport: Option<TransportArg>,
    /// The stack whose robot, calibrations and topics are simulated.
    #[arg(long, default_value = "configs/stacks/proxy_tact.toml")]
    pub stack: PathBuf,
    /// Commands older than this are not applied (the arm holds still).
    #[arg(long, default_value_t = 20.0)]
    pub command_timeout_ms: f64,
    /// Exit after this many seconds.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Exit when commands stop for this long after having arrived.
    #[arg(long)]
    pub exit_after_idle: Option<f64>,
    /// Run the simulation thread under SCHED_FIFO at this priority (1-99;
    /// Linux, needs CAP_SYS_NICE or an rtprio limit).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// When done, write every command received to this CSV file
    /// (`publisher,sequence,stamp_ns,flags,qdot0,…`): how a controller
    /// really drove the arm, for tests and post-mortems.
    #[arg(long, value_name = "FILE.csv")]
    pub command_log: Option<PathBuf>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub foxglove: crate::foxglove_view::FoxgloveArgs,
}

/// One received command, for `--command-log`.
struct Logged {
    publisher: u32,
    sequence: u64,
    stamp_ns: u64,
    flags: u32,
    qdot: [f64; 16],
}

/// `--transport` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransportArg {
    /// Shared memory on this host.
    Iceoryx2,
    /// zenoh (network).
    Zenoh,
}

impl From<TransportArg> for Transport {
    fn from(t: TransportArg) -> Transport {
        match t {
            TransportArg::Iceoryx2 => Transport::Iceoryx2,
            TransportArg::Zenoh => Transport::Zenoh,
        }
    }
}

/// Run `priostack sim-robot`.
pub fn run(args: &SimRobotArgs) -> Result<()> {
    let stack = Stack::load(&args.stack)?;
    let pick = |t: Transport| -> Result<Transport> {
        let t = args.transport.map_or(t, Transport::from);
        if t == Transport::Sim {
            bail!(
                "{}: a topic has transport \"sim\"; give --transport iceoryx2|zenoh",
                args.stack.display()
            );
        }
        Ok(t)
    };
    let model = RobotModel::from_urdf_file(&stack.robot.urdf, &stack.robot.base, &stack.robot.tip)
        .with_context(|| format!("robot of {}", args.stack.display()))?;
    let dof = model.dof();
    let qdd_max = acceleration_limits(&stack, &model)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.stack.display()))?;
    let dt = 1.0 / stack.robot.rate_hz;
    let scene = Scene::load(&args.world.scene_path())?;
    let config = args.world.sim_config(dt);
    let mut view = crate::foxglove_view::PlantView::start(&args.foxglove, &stack, &model, &scene)?;
    let mut sim = simulator_for(&stack, model, scene, args.world.start as usize - 1, config)?;

    let mut io = wiring::Endpoints::new("sim-robot", &args.zenoh, stack.zenoh.config.as_deref())?;
    let find = |kind: InputKind| stack.inputs.values().find(|i| i.kind == kind);
    let state_in = find(InputKind::JointState)
        .with_context(|| format!("{} declares no joint_state input", args.stack.display()))?;
    let mut state_pub = io.publisher(
        pick(state_in.transport)?,
        &state_in.topic,
        wire::joint_state_len(dof),
    )?;
    let mut skin_pub: Option<Box<dyn Publisher>> = match (find(InputKind::Tactile), sim.tactile()) {
        (Some(i), Some(s)) => Some(io.publisher(
            pick(i.transport)?,
            &i.topic,
            wire::tactile_len(s.data.len()),
        )?),
        _ => None,
    };
    let tof_shape = sim.tof().map(|t| t.distance_mm.len());
    let tof_sensors = (sim.tof_sensor_count() > 0).then(|| sim.tof_sensor_count());
    let mut tof_pub: Option<Box<dyn Publisher>> = match (find(InputKind::Tof), tof_shape) {
        (Some(i), Some(n)) => Some(io.publisher(pick(i.transport)?, &i.topic, wire::tof_len(n))?),
        _ => None,
    };
    let mut cmd_sub: Box<dyn Subscriber> = io.subscriber(
        pick(stack.output.transport)?,
        &stack.output.topic,
        wire::joint_command_len(dof),
    )?;

    let publisher_id = Stamper::fresh_id();
    let (mut st_state, mut st_skin, mut st_tof) = (
        Stamper::new(publisher_id),
        Stamper::new(publisher_id),
        Stamper::new(publisher_id),
    );
    let mut buf = AlignedBuf::with_capacity(
        wire::tactile_len(sim.tactile().map_or(0, |s| s.data.len()))
            .max(wire::tof_len(tof_shape.unwrap_or(0)))
            .max(wire::joint_state_len(dof)),
    );
    let mut watchdog = CommandWatchdog::new(args.command_timeout_ms * 1e-3, qdd_max);
    let (mut last_skin, mut last_tof) = (None, None);
    let mut last_cmd: Option<(u32, u64)> = None;
    let mut last_cmd_at: Option<Instant> = None;
    let mut commands = 0u64;
    if let Some(p) = args.rt_priority {
        crate::realtime::enter(p)?;
    }
    let mut pacer = Pacer::new(stack.robot.rate_hz, Duration::from_micros(100));
    let started = Instant::now();
    println!(
        "sim-robot: {} ({} DoF) at {} Hz, scene {} start {}; state on `{}`",
        stack.robot.urdf.display(),
        dof,
        stack.robot.rate_hz,
        args.world.scene_path().display(),
        args.world.start,
        state_in.topic
    );
    let mut longest = Duration::ZERO;
    // Sized once (10 minutes of commands at the stack's rate): the loop
    // never allocates for the log.
    let mut log: Vec<Logged> = Vec::with_capacity(if args.command_log.is_some() {
        (stack.robot.rate_hz * 600.0) as usize
    } else {
        0
    });
    let stop = StopHandle::default();
    crate::signals::stop_on_signals(stop.clone())?;
    let mut stopping = false;
    loop {
        pacer.wait();
        let step_started = Instant::now();
        if stop.requested() && !stopping {
            // A signal: brake the arm within its limits, take no more commands.
            stopping = true;
            watchdog.stop();
        }
        if !stopping
            && cmd_sub.poll()?
            && let Some(bytes) = cmd_sub.current()
        {
            match wire::decode(bytes, MsgType::JointCommand) {
                Ok((h, Message::JointCommand { qdot: c, flags })) => {
                    if last_cmd != Some((h.publisher, h.sequence)) {
                        last_cmd = Some((h.publisher, h.sequence));
                        if args.command_log.is_some() && log.len() < log.capacity() {
                            let mut qdot = [0.0; 16];
                            let n = c.len().min(16);
                            qdot[..n].copy_from_slice(&c[..n]);
                            log.push(Logged {
                                publisher: h.publisher,
                                sequence: h.sequence,
                                stamp_ns: h.stamp_ns,
                                flags,
                                qdot,
                            });
                        }
                        if watchdog.receive(started.elapsed().as_secs_f64(), c) {
                            last_cmd_at = Some(Instant::now());
                            commands += 1;
                        } else {
                            eprintln!("sim-robot: command refused (wrong length or not finite)");
                        }
                    }
                }
                Ok(_) => unreachable!("decode returns the requested type"),
                Err(e) => eprintln!("sim-robot: command refused: {e}"),
            }
        }
        let applied = watchdog.output(started.elapsed().as_secs_f64(), dt);
        let at_rest = applied.iter().all(|v| *v == 0.0);
        sim.step(applied);
        let now = wire::now_ns();
        let n = st_state.joint_state(buf.spare(), now, sim.q(), sim.qdot())?;
        state_pub.publish(&buf.spare()[..n])?;
        if let (Some(p), Some(s)) = (skin_pub.as_mut(), sim.tactile())
            && last_skin != Some(s.sequence)
        {
            last_skin = Some(s.sequence);
            let n = st_skin.tactile(buf.spare(), now, s.data)?;
            p.publish(&buf.spare()[..n])?;
        }
        if let (Some(p), Some(t), Some(sensors)) = (tof_pub.as_mut(), sim.tof(), tof_sensors)
            && last_tof != Some(t.sequence)
        {
            last_tof = Some(t.sequence);
            let zones = t.distance_mm.len() / sensors.max(1);
            let n = st_tof.tof(
                buf.spare(),
                now,
                sensors as u16,
                zones as u16,
                t.distance_mm,
                t.status,
            )?;
            p.publish(&buf.spare()[..n])?;
        }
        if let Some(v) = view.as_mut() {
            v.step(
                sim.time(),
                sim.q(),
                sim.tof().map(|t| (t.distance_mm, t.status)),
            );
        }
        longest = longest.max(step_started.elapsed());
        if stopping && at_rest {
            break;
        }
        let elapsed = started.elapsed().as_secs_f64();
        if args.seconds.is_some_and(|s| elapsed >= s) {
            break;
        }
        if let (Some(idle), Some(at)) = (args.exit_after_idle, last_cmd_at)
            && at.elapsed().as_secs_f64() >= idle
        {
            break;
        }
    }
    println!(
        "sim-robot: {:.1} s simulated, {commands} commands applied, {} command timeouts, {} overruns, longest step {:.2} ms",
        sim.time(),
        watchdog.timeouts(),
        pacer.overruns(),
        longest.as_secs_f64() * 1e3
    );
    if let Some(v) = view {
        v.finish();
    }
    if let Some(path) = &args.command_log {
        write_log(path, &log, dof).with_context(|| format!("writing {}", path.display()))?;
    }
    match stopping.then(crate::signals::ended).flatten() {
        Some(e) => {
            println!("sim-robot: stopped by a signal, the arm braked to rest");
            Err(e)
        }
        None => Ok(()),
    }
}

fn write_log(path: &std::path::Path, log: &[Logged], dof: usize) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    let joints: Vec<String> = (0..dof).map(|j| format!("qdot{j}")).collect();
    writeln!(f, "publisher,sequence,stamp_ns,flags,{}", joints.join(","))?;
    for l in log {
        write!(
            f,
            "{},{},{},{}",
            l.publisher, l.sequence, l.stamp_ns, l.flags
        )?;
        for v in &l.qdot[..dof.min(16)] {
            write!(f, ",{v:e}")?;
        }
        writeln!(f)?;
    }
    f.flush()
}
