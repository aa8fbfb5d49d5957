//! `priostack bench`: the stack's control cycle timed on simulated inputs.
//!
//! The stack runs in the engine's control loop against the built-in simulator
//! as an in-memory plant (same scene/start flags as `sim`), one cycle per
//! simulated joint state, as fast as the machine allows, for a fixed amount of
//! simulated time so that two runs do the same work. Only the controller's
//! half of each period (the loop's cycle: ports, freshness, kinematics,
//! perception of new frames, plugins, composition, limits, publishing) is
//! timed and its allocations counted; the plant steps in the trigger's wait.
//!
//! Reported: cycle time p50/p99/p99.9/max, the p50 of each stage (and of each
//! task's plugin `update`), allocations per cycle (whole process on glibc,
//! plugin libraries included, see `priostack-alloc-count`), and the headroom against
//! the stack's rate.

use crate::sim::Target;
use anyhow::{Context, Result, bail};
use priostack_alloc_count as alloc_count;
use priostack_engine::config::Stack;
use priostack_engine::control::{ControlLoop, LoopConfig, OnState};
use priostack_engine::cycle::{Stage, Status};
use serde_json::{Map, json};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `priostack bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub target: Target,
    /// Simulated seconds to run (cycles = seconds × rate_hz).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Warm-up cycles before measuring (buffers, caches, first frames).
    #[arg(long, default_value_t = 500)]
    pub warmup: u64,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Nearest-rank quantile of sorted nanoseconds, in µs.
fn quantile_us(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1] as f64 / 1e3
}

fn p50_us(mut v: Vec<u64>) -> f64 {
    v.sort_unstable();
    quantile_us(&v, 0.5)
}

/// Run `priostack bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    let t = &args.target;
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be a positive number, got {}", args.seconds);
    }
    let stack = Stack::load(&t.stack)?;
    let rate = stack.robot.rate_hz;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let plant = t.world.plant(&runtime)?;
    let subs = plant.subscribers(&runtime);
    let cmd = plant.command_publisher();
    let mut lp = ControlLoop::new(
        runtime,
        subs,
        cmd,
        Box::new(OnState::new(Duration::from_secs(5))),
    )?
    .with_config(LoopConfig {
        until_done: false,
        ..LoopConfig::default()
    });
    for _ in 0..args.warmup {
        let tick = lp.wait()?;
        lp.cycle(tick)?;
    }
    let cycles = (args.seconds * rate).round().max(1.0) as usize;
    let tasks: Vec<String> = lp.runtime().task_names().map(str::to_owned).collect();
    // Everything the loop records is allocated here, so counting sees only the cycle.
    let mut cycle_ns = Vec::with_capacity(cycles);
    let mut stage_ns: Vec<[u64; Stage::COUNT]> = Vec::with_capacity(cycles);
    let mut task_ns = vec![Vec::with_capacity(cycles); tasks.len()];
    let mut frame_perception_ns = Vec::with_capacity(cycles);
    let mut allocations = 0u64;
    let mut last_seq = (None, None);
    for _ in 0..cycles {
        // The plant steps in the trigger's wait: only the cycle is counted.
        let tick = lp.wait()?;
        let (r, allocs) = alloc_count::counted_process(|| lp.cycle(tick));
        r?;
        allocations += allocs;
        let rt = lp.runtime();
        cycle_ns.push(lp.stats().last_cycle_ns);
        let s = rt.stage_ns().0;
        stage_ns.push(s);
        for (i, v) in task_ns.iter_mut().enumerate() {
            v.push(rt.task_ns(i));
        }
        let seq = plant.with_sim(|sim| {
            (
                sim.tactile().map(|s| s.sequence),
                sim.tof().map(|s| s.sequence),
            )
        });
        if seq != last_seq {
            frame_perception_ns.push(s[Stage::Perception as usize]);
            last_seq = seq;
        }
        if rt.status() != Status::Running {
            break;
        }
    }
    let ages: Map<String, serde_json::Value> = lp
        .runtime()
        .input_names()
        .zip(&lp.stats().ages)
        .map(|(n, a)| {
            let a = a.summary();
            (
                n.to_owned(),
                json!({"p50": a.p50_ms, "p99": a.p99_ms, "max": a.max_ms}),
            )
        })
        .collect();
    let rt = lp.runtime();
    if rt.status() != Status::Running {
        let why = rt
            .stop_reason()
            .map(|f| rt.describe_fault(&f))
            .unwrap_or_default();
        bail!(
            "the stack stopped after {} measured cycles: {why}",
            cycle_ns.len()
        );
    }
    let measured = cycle_ns.len();
    cycle_ns.sort_unstable();
    let (p50, p99, p999) = (
        quantile_us(&cycle_ns, 0.5),
        quantile_us(&cycle_ns, 0.99),
        quantile_us(&cycle_ns, 0.999),
    );
    let max = cycle_ns.last().copied().unwrap_or(0) as f64 / 1e3;
    let mean = cycle_ns.iter().sum::<u64>() as f64 / measured as f64 / 1e3;

    // In execution order for printing; the JSON object is keyed by name.
    let mut ordered: Vec<(String, f64)> = Vec::new();
    for stage in Stage::ALL {
        let v = stage_ns.iter().map(|s| s[stage as usize]).collect();
        ordered.push((stage.name().into(), p50_us(v)));
        if stage == Stage::Tasks {
            for (name, v) in tasks.iter().zip(&task_ns) {
                ordered.push((format!("task.{name}"), p50_us(v.clone())));
            }
        }
    }
    let stages: Map<String, serde_json::Value> =
        ordered.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
    let frames = frame_perception_ns.len();
    let perception_frames = p50_us(frame_perception_ns);
    let period_us = 1e6 / rate;
    let per_cycle = allocations as f64 / measured as f64;
    let report = json!({
        "cycle_us": {"p50": p50, "p99": p99, "p999": p999, "max": max, "mean": mean},
        "stages_us": stages,
        "allocations_per_cycle": per_cycle,
        "rate_hz": rate,
        "period_us": period_us,
        "headroom": period_us / p999.max(1e-3),
        "cycles": measured,
        "allocations": allocations,
        "allocations_counted": if alloc_count::SUPPORTED { "process (libc malloc interposed, plugins included)" } else { "none (not glibc)" },
        "perception_on_new_frame_us": {"p50": perception_frames, "frames": frames},
        "sample_age_ms": ages,
        "stack": t.stack.display().to_string(),
    });

    println!(
        "bench {} on the simulator: {measured} cycles ({} s simulated at {rate} Hz)",
        t.stack.display(),
        args.seconds
    );
    println!(
        "cycle time: p50 {p50:.2} µs, p99 {p99:.2} µs, p99.9 {p999:.2} µs, max {max:.1} µs (mean {mean:.2} µs)"
    );
    println!("stages (p50 per cycle, µs):");
    for (k, v) in &ordered {
        println!("  {k:<24} {v:>8.2}");
    }
    println!("  perception on a new frame {perception_frames:>7.2} (p50 over {frames} frames)");
    println!(
        "allocations per cycle: {per_cycle} ({allocations} in {measured} cycles{})",
        if alloc_count::SUPPORTED {
            ", whole process"
        } else {
            "; not counted on this platform"
        }
    );
    println!(
        "headroom: period {period_us:.0} µs is {:.0}× the p99.9 cycle time",
        period_us / p999.max(1e-3)
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("json: {}", path.display());
    }
    Ok(())
}
