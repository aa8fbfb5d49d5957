//! `priostack run`: a stack at its real rate on the transports it declares.
//! Joint state comes from the stack's `joint_state` input, sensors from their
//! topics (iceoryx2 samples are read in place in shared memory), the command
//! goes to `[output]`, and monitoring to zenoh when `[monitor]` is enabled.
//! `--in-process` instead serves every input from the built-in simulator in
//! the same process (a demo without a second process).
//!
//! This file only wires and prints: the loop itself is the engine's
//! [`ControlLoop`].

use crate::monitor_server::MonitorServer;
use crate::sim::Target;
use crate::wiring::{Endpoints, ZenohArgs};
use anyhow::{Context, Result};
use priostack_engine::config::Stack;
use priostack_engine::control::{
    Brake, ControlLoop, LoopConfig, LoopEnd, LoopSummary, OnState, RealTime, StallWatchdog,
};
use priostack_engine::cycle::Runtime;
use priostack_engine::io::{Publisher, Subscriber};
use priostack_engine::metrics::{PaperMeter, PaperMetrics};
use priostack_engine::monitor::{self, MonitorCounters};
use priostack_engine::wire;
use std::path::PathBuf;
use std::time::Duration;

/// One subscriber per input and the command publisher.
type Ports = (Vec<Box<dyn Subscriber>>, Box<dyn Publisher>);

/// Arguments of `priostack run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub target: Target,
    /// Stop after this many seconds of controller time (default: when a
    /// task reports done).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Serve every input from the built-in simulator in this process (uses
    /// --scene, --start, --seed, --joint-damping).
    #[arg(long)]
    pub in_process: bool,
    /// Give up when no joint state arrives within this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub startup_timeout: f64,
    /// Simulated time (an external simulator: MuJoCo, Gazebo, Isaac): one
    /// cycle per new joint state, the controller's clock being that state's
    /// stamp (ns of simulated time from 0), as fast as the plant answers
    /// (docs/PAYLOADS.md, "Sim time"). Freshness is judged in simulated time.
    #[arg(long, conflicts_with = "in_process")]
    pub sim_time: bool,
    /// With --sim-time: end the run when the plant publishes no new joint
    /// state for this many wall-clock seconds.
    #[arg(long, default_value_t = 5.0, requires = "sim_time")]
    pub plant_timeout: f64,
    /// Write a JSON summary (cycle times, deadline misses, sample ages,
    /// faults) here.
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
    #[command(flatten)]
    pub foxglove: crate::foxglove_view::FoxgloveArgs,
}

/// Run `priostack run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let path = args.target.stack.display().to_string();
    let stack = Stack::load(&args.target.stack)?;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let mut io = Endpoints::for_stack("priostack-run", &args.zenoh, runtime.stack())?;
    let rate = runtime.stack().robot.rate_hz;
    let (lp, plant) = if args.in_process {
        let plant = args.target.world.plant(&runtime)?;
        let subs = plant.subscribers(&runtime);
        let cmd = plant.command_publisher();
        let trigger = OnState::paced(rate, Duration::from_secs(1));
        println!("running {path} at {rate} Hz (in-process simulator)");
        (
            ControlLoop::new(runtime, subs, cmd, Box::new(trigger))?,
            Some(plant),
        )
    } else {
        let (subs, cmd) = transport_ports(&runtime, &mut io, &path)?;
        let trigger: Box<dyn priostack_engine::control::Trigger> = if args.sim_time {
            Box::new(OnState::new(Duration::from_secs_f64(args.plant_timeout)))
        } else {
            Box::new(RealTime::new(rate))
        };
        (ControlLoop::new(runtime, subs, cmd, trigger)?, None)
    };
    let mut lp = lp.with_config(LoopConfig {
        max_time: args.seconds,
        ..LoopConfig::default()
    });

    // Table I as the controller sees it (`paper` in --json).
    let (meter, paper) = PaperMeter::hook(lp.runtime());
    lp.add_hook(Box::new(meter));

    let recording = match &args.record {
        Some(p) => {
            let (hook, rec) = priostack_record::hook::start(p, lp.runtime())
                .with_context(|| format!("creating recording {}", p.display()))?;
            lp.add_hook(Box::new(hook));
            Some(rec)
        }
        None => None,
    };
    // The Foxglove view (live, and its channels in the recording).
    let view = crate::foxglove_view::for_loop(&args.foxglove, &mut lp, recording.as_ref())?;
    // Monitoring states go to the recording too (from the monitor thread).
    let tap = recording.as_ref().and_then(|r| r.monitor_tap());
    let (monitor, server) = start_monitoring(&mut lp, &mut io, tap)?;
    // Remote changes (`priostack ctl`) next to monitoring, under its prefix.
    let ctl = match &server {
        Some(_) => {
            let (tx, hook) = priostack_engine::control::remote::channel();
            lp.add_hook(Box::new(hook));
            let session = io.session()?.clone();
            let prefix = lp.runtime().stack().monitor.key_prefix.clone();
            Some(crate::ctl_server::CtlServer::start(
                &session,
                &prefix,
                lp.runtime(),
                tx,
            )?)
        }
        None => None,
    };
    if plant.is_none() {
        describe_wiring(lp.runtime(), args.sim_time);
        lp.wait_for_state(Duration::from_secs_f64(args.startup_timeout))?;
    }
    crate::signals::stop_on_signals(lp.stop_handle())?;
    // The stall watchdog brakes through a publisher of its own (the loop's
    // is held by the stalled thread); in-process, the plant stalls with the
    // loop and only the exit is left, and a plant in sim time does not step
    // without the command answering its last state (so it holds still), nor
    // would it take wall-clock stamps.
    let brake = match plant {
        Some(_) => None,
        None if args.sim_time => None,
        None => {
            let rt = lp.runtime();
            let out = &rt.stack().output;
            Some(Brake {
                publisher: io
                    .publisher(
                        out.transport,
                        &out.topic,
                        wire::joint_command_len(rt.model().dof()),
                    )
                    .with_context(|| format!("{path}: [output] (stall watchdog)"))?,
                qdd_max: rt.limits().qdd_max.clone(),
                dt: rt.dt(),
            })
        }
    };
    let stall = lp.runtime().stack().limits.stall(rate);
    let _watchdog =
        StallWatchdog::start(lp.runtime(), stall, brake, Box::new(crate::exit::on_stall))
            .context("starting the stall watchdog")?;
    if let Some(p) = args.rt_priority {
        crate::realtime::enter(p)?;
    }
    if args.sim_time {
        crate::realtime::fine_timer_slack();
    }
    let summary = lp.run()?;
    if let Some(c) = ctl.as_ref().filter(|c| c.busy() > 0) {
        println!(
            "ctl: {} requests answered busy (more than 8 waiting)",
            c.busy()
        );
    }
    if server.is_some() {
        // Let the monitoring server publish the final state, then stop it
        // (which also closes its tap into the recording).
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(server);
    // The view's last messages, then its server and its tap into the
    // recording close.
    drop(view.and_then(priostack_foxglove::ViewThread::finish));
    if let Some(r) = recording {
        let rep = r.finish()?;
        println!(
            "recorded {} cycles to {}{}",
            rep.cycles,
            args.record.as_ref().expect("recording").display(),
            if rep.dropped > 0 {
                format!(
                    " ({} cycles dropped: the writer was behind; replay will differ)",
                    rep.dropped
                )
            } else {
                String::new()
            }
        );
        if rep.foreign_dropped > 0 {
            println!(
                "recording: {} Foxglove view messages dropped (the writer was behind; replay is unaffected)",
                rep.foreign_dropped
            );
        }
    }
    let mut ports = serde_json::Map::new();
    for (p, name) in lp.ports().iter().zip(lp.runtime().input_names()) {
        let s = p.stats();
        let refusal = p.last_refusal();
        if s.undecodable > 0 || s.errors > 0 {
            println!(
                "input on `{}`: {} undecodable messages ({}), {} transport errors",
                p.topic(),
                s.undecodable,
                p.last_error().map(|e| e.to_string()).unwrap_or_default(),
                s.errors
            );
        }
        if s.transport.refused > 0 || s.duplicates > 0 {
            println!(
                "input on `{}`: {} messages refused by the transport{}, {} duplicates discarded",
                p.topic(),
                s.transport.refused,
                refusal
                    .as_ref()
                    .map(|r| format!(" (last: {r})"))
                    .unwrap_or_default(),
                s.duplicates
            );
        }
        ports.insert(
            name.to_owned(),
            serde_json::json!({
                "topic": p.topic(),
                "received": s.transport.received,
                "overwritten": s.transport.overwritten,
                "refused": s.transport.refused,
                "last_refusal": refusal,
                "undecodable": s.undecodable,
                "last_undecodable": p.last_error().map(|e| e.to_string()),
                "duplicates": s.duplicates,
                "errors": s.errors,
            }),
        );
    }
    let paper = paper.lock().ok().and_then(|m| *m);
    report(args, lp.runtime(), &summary, monitor.as_ref(), ports, paper)?;
    if summary.end == LoopEnd::PlantSilent {
        let topic = lp.ports()[lp.state_input()].topic().to_owned();
        anyhow::bail!(
            "the plant published no new joint state on `{topic}` for {} s (wall clock); \
             the report above is what ran until then",
            args.plant_timeout
        );
    }
    crate::exit::of_runtime(lp.runtime(), summary.end == LoopEnd::Requested)
}

/// One subscriber per input on the transport it declares, and the command
/// publisher of `[output]`.
pub(crate) fn transport_ports(runtime: &Runtime, io: &mut Endpoints, path: &str) -> Result<Ports> {
    let stack = runtime.stack();
    let mut subs = Vec::new();
    for (i, name) in runtime.input_names().enumerate() {
        let section = &stack.inputs[name];
        subs.push(
            io.input(
                section,
                runtime.input_message_len(i, priostack_engine::cycle::MAX_OPAQUE_BYTES),
                runtime.model().joint_names(),
            )
            .with_context(|| format!("{path}: input `{name}`"))?,
        );
    }
    let cmd = io
        .publisher(
            stack.output.transport,
            &stack.output.topic,
            wire::joint_command_len(runtime.model().dof()),
        )
        .with_context(|| format!("{path}: [output]"))?;
    Ok((subs, cmd))
}

fn describe_wiring(rt: &Runtime, sim_time: bool) {
    let stack = rt.stack();
    let state = stack
        .inputs
        .values()
        .find(|i| i.kind == priostack_engine::config::InputKind::JointState)
        .map_or("?", |i| i.topic.as_str());
    println!(
        "running {} {}: joint state on `{state}`, command on `{}`{}",
        stack.path.display(),
        if sim_time {
            "in simulated time (one cycle per joint state, the clock its stamp)".to_owned()
        } else {
            format!("at {} Hz", stack.robot.rate_hz)
        },
        stack.output.topic,
        if stack.monitor.enabled {
            format!(", monitoring under `{}`", stack.monitor.key_prefix)
        } else {
            String::new()
        }
    );
}

/// The loop's monitoring hook and the server publishing it over zenoh, when
/// the stack's `[monitor]` is enabled.
fn start_monitoring(
    lp: &mut ControlLoop,
    io: &mut Endpoints,
    tap: Option<crate::monitor_server::StateTap>,
) -> Result<(Option<MonitorCounters>, Option<MonitorServer>)> {
    let runtime = lp.runtime();
    let stack = runtime.stack();
    if !stack.monitor.enabled {
        return Ok((None, None));
    }
    let (tx, rx) = monitor::channel(runtime, stack.monitor.rate_hz, 8);
    let session = io.session()?.clone();
    // On a ROS 2 graph the states also go to `[ros2] monitor_topic` as
    // std_msgs/msg/String, for `ros2 topic echo` (from the monitor thread).
    let tap = match io.ros2_monitor()? {
        None => tap,
        Some(mut ros) => {
            let mut rest = tap;
            Some(Box::new(move |v: &serde_json::Value| {
                let _ = ros.publish(&v.to_string());
                if let Some(t) = rest.as_mut() {
                    t(v);
                }
            }) as crate::monitor_server::StateTap)
        }
    };
    let server = MonitorServer::start(
        session,
        &stack.monitor.key_prefix,
        rx,
        monitor::stack_json(runtime),
        tap,
    )?;
    let counters = tx.counters();
    lp.add_hook(Box::new(tx));
    Ok((Some(counters), Some(server)))
}

fn report(
    args: &RunArgs,
    rt: &Runtime,
    s: &LoopSummary,
    monitor: Option<&MonitorCounters>,
    ports: serde_json::Map<String, serde_json::Value>,
    paper: Option<PaperMetrics>,
) -> Result<()> {
    let done = s.end == priostack_engine::control::LoopEnd::Done;
    let stats = &s.stats.cycle;
    println!(
        "ran {} cycles in {:.2} s wall ({:.2} s controller time)",
        s.cycles, s.wall_s, s.time_s
    );
    println!(
        "cycle time: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; deadline misses (started > 1 period late): {}",
        stats.quantile_us(0.5),
        stats.quantile_us(0.99),
        stats.max_ns() as f64 / 1000.0,
        s.stats.overruns
    );
    for (name, a) in s.ages() {
        println!(
            "sample age at command ({name}): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            a.p50_ms, a.p99_ms, a.max_ms
        );
    }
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
    let (sent, dropped) = monitor.map_or((0, 0), |m| (m.sent(), m.dropped()));
    if sent + dropped > 0 {
        println!("monitoring: {sent} snapshots sent, {dropped} dropped");
    }
    if let Some(path) = &args.json {
        let ages: serde_json::Map<String, serde_json::Value> = s
            .ages()
            .map(|(n, a)| {
                (
                    n.to_owned(),
                    serde_json::json!({"p50": a.p50_ms, "p99": a.p99_ms, "max": a.max_ms, "count": a.count}),
                )
            })
            .collect();
        let v = serde_json::json!({
            "cycles": s.cycles,
            "wall_s": s.wall_s,
            "time_s": s.time_s,
            "cycle_us": {
                "p50": stats.quantile_us(0.5),
                "p99": stats.quantile_us(0.99),
                "max": stats.max_ns() as f64 / 1000.0,
            },
            "deadline_misses": s.stats.overruns,
            "sample_age_ms": ages,
            "inputs": ports,
            "end": s.end.as_str(),
            "status": format!("{:?}", rt.status()),
            "done": done,
            "stop_reason": rt.stop_reason().map(|f| rt.describe_fault(&f)),
            "faults": {
                "task_errors": f.task_errors,
                "bad_outputs": f.bad_outputs,
                "stale_cycles": f.stale_cycles,
                "rejected_samples": f.rejected_samples,
                "swaps": f.swaps,
                "last_fault": rt.last_fault().map(|f| rt.describe_fault(&f)),
            },
            "monitor": {"sent": sent, "dropped": dropped},
            "scheduling": crate::realtime::policy(),
            "clock": if args.sim_time || args.in_process { "sim" } else { "wall" },
            "paper": paper,
            "q_final": s.q_final,
            "command_final": s.command_final,
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
