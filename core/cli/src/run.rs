//! `priostack run`: the stack at its real rate. Until the iceoryx2/zenoh
//! transports land, every input (whatever its `transport`) is served by the
//! built-in simulator running in the same process, paced in real time.

use crate::sim::Target;
use anyhow::Result;
use priostack_engine::config::Stack;
use priostack_engine::cycle::{CycleStats, Pacer, Runtime, Status};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use std::time::{Duration, Instant};

/// Arguments of `priostack run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub target: Target,
    /// Stop after this many seconds (default: when the task is done).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// Run `priostack run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let t = &args.target;
    let stack = Stack::load(&t.stack)?;
    let rate = stack.robot.rate_hz;
    let max_overruns = stack.limits.max_overruns;
    let runtime = Runtime::new(stack)?;
    let scene = Scene::load(&t.scene)?;
    let config = SimConfig {
        seed: t.seed,
        dt: runtime.dt(),
        joint_damping: t.joint_damping,
        ..SimConfig::default()
    };
    let mut ls = Lockstep::new(runtime, scene, t.start as usize - 1, config)?;
    let mut pacer = Pacer::new(rate, Duration::from_micros(100));
    let mut stats = CycleStats::new(Duration::from_millis(10));
    let limit = args.seconds.unwrap_or(f64::INFINITY);
    let started = Instant::now();
    println!(
        "running {} at {rate} Hz (in-process simulator){}",
        t.stack.display(),
        if limit.is_finite() {
            format!(" for {limit} s")
        } else {
            String::new()
        }
    );
    loop {
        let tick = pacer.wait();
        if tick.consecutive >= max_overruns && ls.runtime.status() == Status::Running {
            eprintln!("{} consecutive overruns: safe stop", tick.consecutive);
            ls.runtime.request_stop();
        }
        let t0 = Instant::now();
        let info = ls.control()?;
        stats.record(t0.elapsed().as_nanos() as u64);
        ls.actuate();
        if info.done || ls.runtime.status() == Status::Stopped || info.time >= limit {
            break;
        }
    }
    let rt = &ls.runtime;
    println!(
        "ran {} cycles in {:.2} s wall, {:.2} s simulated",
        stats.count(),
        started.elapsed().as_secs_f64(),
        ls.sim.time()
    );
    println!(
        "cycle time: p50 {:.0} µs, p99 {:.0} µs, max {:.1} µs; overruns: {}",
        stats.quantile_us(0.5),
        stats.quantile_us(0.99),
        stats.max_ns() as f64 / 1000.0,
        pacer.overruns()
    );
    println!("status: {:?}", rt.status());
    if let Some(f) = rt.stop_reason() {
        println!("stop reason: {}", rt.describe_fault(&f));
    }
    let f = rt.faults();
    println!(
        "faults: task errors {}, bad outputs {}, stale cycles {}, refused samples {}, saturated cycles {}",
        f.task_errors, f.bad_outputs, f.stale_cycles, f.rejected_samples, f.saturated_cycles
    );
    Ok(())
}
