//! `priostack run`: a stack at its real rate on the transports it declares.
//! Joint state comes from the stack's `joint_state` input, sensors from their
//! topics (iceoryx2 samples are read in place in shared memory), the command
//! goes to `[output]`, and monitoring to zenoh when `[monitor]` is enabled.
//! `--in-process` instead serves every input from the built-in simulator in
//! the same process (a demo without a second process).

use crate::monitor_server::{MonitorServer, StateTap};
use crate::sim::Target;
use crate::wiring::{Endpoints, ZenohArgs};
use anyhow::{Context, Result, bail};
use priostack_abi::PS_FLAG_DONE;
use priostack_engine::config::{InputKind, Stack};
use priostack_engine::cycle::{CycleStats, InputSample, Pacer, Runtime, Status};
use priostack_engine::io::InputPort;
use priostack_engine::monitor::{self, CycleTimes, MonitorTx};
use priostack_engine::wire::{self, AlignedBuf, COMMAND_FLAG_STOPPING, Message, MsgType, Stamper};
use priostack_record::{CycleRecord, Recorder};
use priostack_sim::lockstep::{Lockstep, MAX_INPUTS};
use priostack_sim::{Scene, SimConfig};
use std::path::PathBuf;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::time::{Duration, Instant};

/// Largest opaque (`bytes`) input message accepted.
const BYTES_MAX: usize = 64 * 1024;

/// Arguments of `priostack run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub target: Target,
    /// Stop after this many seconds (default: when a task reports done).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Serve every input from the built-in simulator in this process (uses
    /// --scene, --start, --seed, --joint-damping).
    #[arg(long)]
    pub in_process: bool,
    /// Give up when no joint state arrives within this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub startup_timeout: f64,
    /// Write a JSON summary (cycle times, deadline misses, faults) here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Record inputs, commands and monitoring to this MCAP file (replay with
    /// `priostack replay`). Recording copies each new sample on the control
    /// thread (an allocation per new frame); the file is written by another
    /// thread through a bounded queue, and what does not fit is counted.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Run the control thread under SCHED_FIFO at this priority (1-99;
    /// Linux, needs CAP_SYS_NICE or an rtprio limit). Monitoring, recording
    /// and transport threads keep the normal policy.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// What the recording thread receives.
enum ToRecorder {
    Cycle(Box<CycleRecord>),
    Monitor(f64, serde_json::Value),
}

/// A recorder running on its own thread.
struct RecordingThread {
    tx: Option<SyncSender<ToRecorder>>,
    thread: Option<std::thread::JoinHandle<Result<u64>>>,
    last_sequences: Vec<Option<u64>>,
    dropped: u64,
}

impl RecordingThread {
    fn start(path: &std::path::Path, runtime: &Runtime) -> Result<RecordingThread> {
        let mut recorder = Recorder::create(path, runtime)
            .with_context(|| format!("creating recording {}", path.display()))?;
        let (tx, rx) = sync_channel::<ToRecorder>(4096);
        let thread = std::thread::Builder::new()
            .name("priostack-record".into())
            .spawn(move || -> Result<u64> {
                while let Ok(m) = rx.recv() {
                    match m {
                        ToRecorder::Cycle(c) => recorder.write(&c)?,
                        ToRecorder::Monitor(t, v) => recorder.record_monitor(t, &v)?,
                    }
                }
                let n = recorder.cycles();
                recorder.finish()?;
                Ok(n)
            })?;
        Ok(RecordingThread {
            tx: Some(tx),
            thread: Some(thread),
            last_sequences: vec![None; runtime.input_names().count()],
            dropped: 0,
        })
    }

    fn cycle(&mut self, rt: &Runtime, time: f64, q: &[f64], samples: &[Option<InputSample<'_>>]) {
        let rec = CycleRecord::capture(
            time,
            q,
            samples,
            rt.command(),
            rt.status(),
            &mut self.last_sequences,
        );
        if let Some(tx) = &self.tx
            && tx.try_send(ToRecorder::Cycle(Box::new(rec))).is_err()
        {
            self.dropped += 1;
        }
    }

    fn finish(mut self) -> Result<(u64, u64)> {
        drop(self.tx.take());
        let n = self
            .thread
            .take()
            .expect("started")
            .join()
            .map_err(|_| anyhow::anyhow!("recording thread panicked"))??;
        Ok((n, self.dropped))
    }
}

/// What a run measured.
struct Summary {
    cycles: u64,
    wall: f64,
    stats: CycleStats,
    overruns: u64,
    monitor_sent: u64,
    monitor_dropped: u64,
    /// Measured joint positions after the last cycle.
    q_final: Vec<f64>,
}

/// Run `priostack run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let stack = Stack::load(&args.target.stack)?;
    let runtime = Runtime::new(stack)?;
    if args.in_process {
        run_in_process(args, runtime)
    } else {
        run_transports(args, runtime)
    }
}

fn msg_type(kind: InputKind) -> MsgType {
    match kind {
        InputKind::Tactile => MsgType::Tactile,
        InputKind::Tof => MsgType::Tof,
        InputKind::JointState => MsgType::JointState,
        InputKind::Bytes => MsgType::Bytes,
    }
}

fn run_transports(args: &RunArgs, mut runtime: Runtime) -> Result<()> {
    let path = args.target.stack.display().to_string();
    let epoch = wire::now_ns();
    let stack = runtime.stack().clone();
    let mut io = Endpoints::new("priostack-run", &args.zenoh, stack.zenoh.config.as_deref())?;
    let kinds: Vec<InputKind> = runtime.input_kinds().collect();
    let names: Vec<String> = runtime.input_names().map(str::to_owned).collect();
    if names.len() > MAX_INPUTS {
        bail!(
            "{path}: {} inputs, at most {MAX_INPUTS} supported",
            names.len()
        );
    }
    let joints: Vec<usize> = (0..kinds.len())
        .filter(|&i| kinds[i] == InputKind::JointState)
        .collect();
    let &[joints] = joints.as_slice() else {
        bail!(
            "{path}: `run` needs exactly one input of kind \"joint_state\" (the robot's measured state), found {}",
            joints.len()
        );
    };
    let mut ports = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let section = &stack.inputs[name];
        let sub = io
            .subscriber(
                section.transport,
                &section.topic,
                runtime.input_message_len(i, BYTES_MAX),
            )
            .with_context(|| format!("{path}: input `{name}`"))?;
        ports.push(InputPort::new(sub, msg_type(kinds[i]), epoch));
    }
    let dof = runtime.model().dof();
    let mut command_pub = io
        .publisher(
            stack.output.transport,
            &stack.output.topic,
            wire::joint_command_len(dof),
        )
        .with_context(|| format!("{path}: [output]"))?;
    let mut recording = match &args.record {
        Some(p) => Some(RecordingThread::start(p, &runtime)?),
        None => None,
    };
    // Monitoring states go to the recording too (from the monitor thread).
    let tap = recording.as_ref().and_then(|r| r.tx.clone()).map(|tx| {
        Box::new(move |v: &serde_json::Value| {
            let t = v["time"].as_f64().unwrap_or(0.0);
            let _ = tx.try_send(ToRecorder::Monitor(t, v.clone()));
        }) as StateTap
    });
    let (mut monitor_tx, server) = start_monitoring(&runtime, &mut io, tap)?;

    println!(
        "running {path} at {} Hz: joint state on `{}`, command on `{}`{}",
        stack.robot.rate_hz,
        stack.inputs[&names[joints]].topic,
        stack.output.topic,
        if stack.monitor.enabled {
            format!(", monitoring under `{}`", stack.monitor.key_prefix)
        } else {
            String::new()
        }
    );
    // The first joint state decides where the arm is; nothing runs before it.
    let waited = Instant::now();
    loop {
        ports[joints].poll();
        if ports[joints].sample().is_some() {
            break;
        }
        if waited.elapsed().as_secs_f64() > args.startup_timeout {
            bail!(
                "no joint state on `{}` within {} s{}",
                ports[joints].topic(),
                args.startup_timeout,
                ports[joints]
                    .last_error()
                    .map(|e| format!(" (last message refused: {e})"))
                    .unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    if let Some(p) = args.rt_priority {
        crate::realtime::enter(p)?;
    }
    let mut stamper = Stamper::new(Stamper::fresh_id());
    let mut out = AlignedBuf::with_capacity(wire::joint_command_len(dof));
    let mut pacer = Pacer::new(stack.robot.rate_hz, Duration::from_micros(200));
    let mut stats = CycleStats::new(Duration::from_millis(10));
    let limit = args.seconds.unwrap_or(f64::INFINITY);
    let started = Instant::now();
    let n = names.len();
    let mut last_q = vec![0.0; dof];
    loop {
        let tick = pacer.wait();
        if tick.consecutive >= stack.limits.max_overruns && runtime.status() == Status::Running {
            eprintln!("{} consecutive overruns: safe stop", tick.consecutive);
        }
        // The engine counts the overrun and owns the stop policy.
        runtime.note_tick(tick);
        let t0 = Instant::now();
        for p in &mut ports {
            p.poll();
        }
        let time = (wire::now_ns() as i128 - epoch as i128) as f64 * 1e-9;
        let mut samples: [Option<InputSample<'_>>; MAX_INPUTS] = [None; MAX_INPUTS];
        for (slot, p) in samples.iter_mut().zip(&ports) {
            *slot = p.sample();
        }
        let q = match ports[joints]
            .peek()
            .map(|b| wire::decode(b, MsgType::JointState))
        {
            Some(Ok((_, Message::JointState { q, .. }))) => q,
            // Refused state: the runtime gets an empty q and stops safely.
            _ => &[][..],
        };
        runtime.step(time, q, &samples[..n])?;
        if q.len() == last_q.len() {
            last_q.copy_from_slice(q);
        }
        let command = runtime.command();
        let flags = if runtime.status() == Status::Running {
            0
        } else {
            COMMAND_FLAG_STOPPING
        };
        let len = stamper.joint_command(out.spare(), wire::now_ns(), command, flags)?;
        command_pub.publish(&out.spare()[..len])?;
        stats.record(t0.elapsed().as_nanos() as u64);
        if let Some(r) = recording.as_mut() {
            r.cycle(&runtime, time, q, &samples[..n]);
        }
        if let Some(tx) = monitor_tx.as_mut() {
            let last = runtime.last_cycle_ns();
            let overruns = pacer.overruns();
            tx.offer(&runtime, q, || {
                CycleTimes::from_stats(&stats, last, overruns)
            });
        }
        let done = runtime.task_reports().any(|r| r.flags & PS_FLAG_DONE != 0);
        if done || runtime.status() == Status::Stopped || started.elapsed().as_secs_f64() >= limit {
            break;
        }
    }
    let summary = Summary {
        cycles: stats.count(),
        wall: started.elapsed().as_secs_f64(),
        overruns: pacer.overruns(),
        monitor_sent: monitor_tx.as_ref().map_or(0, |t| t.sent()),
        monitor_dropped: monitor_tx.as_ref().map_or(0, |t| t.dropped()),
        stats,
        q_final: last_q,
    };
    // Let the monitoring server publish the final state, then stop it (which
    // also closes its tap into the recording).
    std::thread::sleep(Duration::from_millis(100));
    drop(server);
    if let Some(r) = recording {
        let (n, dropped) = r.finish()?;
        println!(
            "recorded {n} cycles to {}{}",
            args.record.as_ref().expect("recording").display(),
            if dropped > 0 {
                format!(" ({dropped} cycles dropped: the writer was behind; replay will differ)")
            } else {
                String::new()
            }
        );
    }
    for p in &ports {
        let s = p.stats();
        if s.undecodable > 0 || s.errors > 0 {
            println!(
                "input on `{}`: {} refused messages ({}), {} transport errors",
                p.topic(),
                s.undecodable,
                p.last_error().map(|e| e.to_string()).unwrap_or_default(),
                s.errors
            );
        }
    }
    report(args, &runtime, &summary)
}

/// The cycle's side of monitoring and the server publishing it over zenoh,
/// when the stack's `[monitor]` is enabled.
fn start_monitoring(
    runtime: &Runtime,
    io: &mut Endpoints,
    tap: Option<StateTap>,
) -> Result<(Option<MonitorTx>, Option<MonitorServer>)> {
    let stack = runtime.stack();
    if !stack.monitor.enabled {
        return Ok((None, None));
    }
    let (tx, rx) = monitor::channel(runtime, stack.monitor.rate_hz, 8);
    let session = io.session()?.clone();
    let server = MonitorServer::start(
        session,
        &stack.monitor.key_prefix,
        rx,
        monitor::stack_json(runtime),
        tap,
    )?;
    Ok((Some(tx), Some(server)))
}

fn run_in_process(args: &RunArgs, runtime: Runtime) -> Result<()> {
    let t = &args.target;
    let rate = runtime.stack().robot.rate_hz;
    let max_overruns = runtime.stack().limits.max_overruns;
    let scene = Scene::load(&t.scene)?;
    let config = SimConfig {
        seed: t.seed,
        dt: runtime.dt(),
        joint_damping: t.joint_damping,
        ..SimConfig::default()
    };
    let mut io = Endpoints::new(
        "priostack-run",
        &args.zenoh,
        runtime.stack().zenoh.config.as_deref(),
    )?;
    let (mut monitor_tx, server) = start_monitoring(&runtime, &mut io, None)?;
    let mut ls = Lockstep::new(runtime, scene, t.start as usize - 1, config)?;
    if let Some(p) = args.rt_priority {
        crate::realtime::enter(p)?;
    }
    let mut pacer = Pacer::new(rate, Duration::from_micros(200));
    let mut stats = CycleStats::new(Duration::from_millis(10));
    let limit = args.seconds.unwrap_or(f64::INFINITY);
    let started = Instant::now();
    println!(
        "running {} at {rate} Hz (in-process simulator)",
        t.stack.display()
    );
    loop {
        let tick = pacer.wait();
        if tick.consecutive >= max_overruns && ls.runtime.status() == Status::Running {
            eprintln!("{} consecutive overruns: safe stop", tick.consecutive);
        }
        ls.runtime.note_tick(tick);
        let t0 = Instant::now();
        let info = ls.control()?;
        stats.record(t0.elapsed().as_nanos() as u64);
        if let Some(tx) = monitor_tx.as_mut() {
            let last = ls.runtime.last_cycle_ns();
            let overruns = pacer.overruns();
            tx.offer(&ls.runtime, ls.sim.q(), || {
                CycleTimes::from_stats(&stats, last, overruns)
            });
        }
        ls.actuate();
        if info.done || ls.runtime.status() == Status::Stopped || info.time >= limit {
            break;
        }
    }
    let summary = Summary {
        cycles: stats.count(),
        wall: started.elapsed().as_secs_f64(),
        overruns: pacer.overruns(),
        monitor_sent: monitor_tx.as_ref().map_or(0, |t| t.sent()),
        monitor_dropped: monitor_tx.as_ref().map_or(0, |t| t.dropped()),
        stats,
        q_final: ls.sim.q().to_vec(),
    };
    if server.is_some() {
        // Let the monitoring server publish the final state.
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(server);
    report(args, &ls.runtime, &summary)
}

fn report(args: &RunArgs, rt: &Runtime, s: &Summary) -> Result<()> {
    let done = rt.task_reports().any(|r| r.flags & PS_FLAG_DONE != 0);
    println!(
        "ran {} cycles in {:.2} s wall ({:.2} s controller time)",
        s.cycles,
        s.wall,
        rt.time()
    );
    println!(
        "cycle time: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; deadline misses (started > 1 period late): {}",
        s.stats.quantile_us(0.5),
        s.stats.quantile_us(0.99),
        s.stats.max_ns() as f64 / 1000.0,
        s.overruns
    );
    println!(
        "status: {:?}{}",
        rt.status(),
        if done { " (done)" } else { "" }
    );
    if let Some(f) = rt.stop_reason() {
        println!("stop reason: {}", rt.describe_fault(&f));
    }
    let f = rt.faults();
    println!(
        "faults: task errors {}, bad outputs {}, stale cycles {}, refused samples {}, saturated cycles {}",
        f.task_errors, f.bad_outputs, f.stale_cycles, f.rejected_samples, f.saturated_cycles
    );
    if s.monitor_sent + s.monitor_dropped > 0 {
        println!(
            "monitoring: {} snapshots sent, {} dropped",
            s.monitor_sent, s.monitor_dropped
        );
    }
    if let Some(path) = &args.json {
        let v = serde_json::json!({
            "cycles": s.cycles,
            "wall_s": s.wall,
            "time_s": rt.time(),
            "cycle_us": {
                "p50": s.stats.quantile_us(0.5),
                "p99": s.stats.quantile_us(0.99),
                "max": s.stats.max_ns() as f64 / 1000.0,
            },
            "deadline_misses": s.overruns,
            "status": format!("{:?}", rt.status()),
            "done": done,
            "stop_reason": rt.stop_reason().map(|f| rt.describe_fault(&f)),
            "faults": {
                "task_errors": f.task_errors,
                "bad_outputs": f.bad_outputs,
                "stale_cycles": f.stale_cycles,
                "rejected_samples": f.rejected_samples,
            },
            "monitor": {"sent": s.monitor_sent, "dropped": s.monitor_dropped},
            "scheduling": crate::realtime::policy(),
            "q_final": s.q_final,
            "command_final": rt.command(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
