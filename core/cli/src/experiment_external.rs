//! `priostack experiment --plant mujoco`: the paper's experiment against an
//! external simulator in simulated time. Each run's controller is a control
//! loop in this process, triggered by the plant's joint states
//! ([`OnState`], `docs/PAYLOADS.md` "Sim time") over iceoryx2; its plant is
//! a process of its own (`examples/mujoco_plant/plant.py`), told the run's
//! scene, start and seed. Topics get a prefix per run so that runs go in
//! parallel. Table I's controller-side numbers come from the same meter as
//! the built-in runs (`priostack_sim::experiment::RunMeter`); the plant adds
//! its ground truth (unsensed contact, penetration, ring distance) from its
//! summary and trace files.

use crate::run::transport_ports;
use crate::wiring::{Endpoints, ZenohArgs};
use anyhow::{Context, Result, bail};
use priostack_engine::config::{Stack, Transport};
use priostack_engine::control::{
    ControlLoop, CycleView, Hook, LoopConfig, LoopEnd, LoopSummary, OnState,
};
use priostack_sim::experiment::{Ending, Outcome, RunMeter, RunResult, RunSpec};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How to start the plant of a run.
#[derive(Clone, Debug)]
pub struct ExternalPlant {
    /// Python interpreter with the plant's packages (`scripts/python-env.sh`).
    pub python: PathBuf,
    /// The plant script.
    pub script: PathBuf,
    /// Where each run's plant log, summary and trace go.
    pub dir: PathBuf,
    /// Wall-clock seconds without a new joint state that end a run.
    pub plant_timeout: f64,
}

/// The run's meter as a loop hook; hands the meter over when the loop ends.
struct MeterHook {
    meter: Option<RunMeter>,
    out: Arc<Mutex<Option<RunMeter>>>,
}

impl Hook for MeterHook {
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        if let Some(m) = self.meter.as_mut() {
            m.observe(cycle.runtime, cycle.time, f64::NAN);
        }
    }

    fn finish(&mut self, _summary: &LoopSummary) {
        if let Ok(mut o) = self.out.lock() {
            *o = self.meter.take();
        }
    }
}

/// Kills the plant if the run ends early (an error, a signal).
struct PlantProcess(Child);

impl Drop for PlantProcess {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// Make run number `index` of `spec` against `plant`, on worker `lane`.
pub fn run(spec: &RunSpec, plant: &ExternalPlant, index: usize, lane: usize) -> Result<RunResult> {
    let stem = format!(
        "{}_start{}_seed{}",
        priostack_sim::experiment::stem(&spec.stack),
        spec.start + 1,
        spec.seed
    );
    let prefix = format!("psx{}-{index}", std::process::id());
    let mut stack = Stack::load(&spec.stack)?;
    for input in stack.inputs.values_mut() {
        if input.transport != Transport::Iceoryx2 {
            bail!(
                "{}: input on `{}` is not on iceoryx2; the external plant speaks iceoryx2",
                spec.stack.display(),
                input.topic
            );
        }
        input.topic = format!("{prefix}/{}", input.topic);
    }
    stack.output.topic = format!("{prefix}/{}", stack.output.topic);
    stack.monitor.enabled = false;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let mut io = Endpoints::for_stack(
        "priostack-experiment",
        &ZenohArgs::default(),
        runtime.stack(),
    )?;
    let path = spec.stack.display().to_string();
    let (subs, cmd) = transport_ports(&runtime, &mut io, &path)?;
    let capacity = match spec.record_every {
        0 => 0,
        n => (spec.timeout / runtime.dt()) as usize / n + 1,
    };
    let meter = RunMeter::new(&runtime, spec.record_every, capacity)
        .with_context(|| format!("{path}: no trajectory task to time"))?;
    let trigger = OnState::new(Duration::from_secs_f64(plant.plant_timeout));
    let mut lp = ControlLoop::new(runtime, subs, cmd, Box::new(trigger))?.with_config(LoopConfig {
        max_time: Some(spec.timeout),
        ..LoopConfig::default()
    });
    let out = Arc::new(Mutex::new(None));
    lp.add_hook(Box::new(MeterHook {
        meter: Some(meter),
        out: out.clone(),
    }));

    std::fs::create_dir_all(&plant.dir)
        .with_context(|| format!("creating {}", plant.dir.display()))?;
    let summary = plant.dir.join(format!("{stem}.plant.json"));
    let trace = plant.dir.join(format!("{stem}.trace.csv"));
    let log = plant.dir.join(format!("{stem}.plant.log"));
    let _ = std::fs::remove_file(&summary);
    // This worker thread and its plant share one core (the plant inherits
    // the mask): see `realtime::pin_to_cpu`.
    crate::realtime::pin_to_cpu(lane);
    let log_file =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let child = Command::new(&plant.python)
        .arg(&plant.script)
        .arg("--stack")
        .arg(&spec.stack)
        .arg("--topic-prefix")
        .arg(&prefix)
        .arg("--scene")
        .arg(&spec.scene)
        .args(["--start", &(spec.start + 1).to_string()])
        .args(["--seed", &spec.seed.to_string()])
        .args(["--seconds", &(spec.timeout + 1.0).to_string()])
        .arg("--summary")
        .arg(&summary)
        .arg("--trace")
        .arg(&trace)
        .stdin(Stdio::null())
        .stdout(log_file.try_clone()?)
        .stderr(log_file)
        .spawn()
        .with_context(|| {
            format!(
                "starting {} {} (run `bash scripts/python-env.sh` first)",
                plant.python.display(),
                plant.script.display()
            )
        })?;
    let mut child = PlantProcess(child);
    // The plant loads MuJoCo and its model first: seconds, not milliseconds.
    lp.wait_for_state(Duration::from_secs(60))
        .with_context(|| format!("the plant of {stem} (log: {})", log.display()))?;
    crate::realtime::fine_timer_slack();
    let ended = lp.run();
    let waited = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait()? {
            break Some(s);
        }
        if waited.elapsed() > Duration::from_secs(30) {
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let truth = read_summary(&summary).with_context(|| {
        format!(
            "the plant of {stem} ended with {status:?} (log: {})",
            log.display()
        )
    })?;
    let meter = out
        .lock()
        .ok()
        .and_then(|mut m| m.take())
        .context("the control loop did not hand over its meter")?;
    let rt = lp.runtime();
    let (t, ending, failure) = match &ended {
        Ok(s) => match s.end {
            LoopEnd::Done => (meter.paper().t.unwrap_or(s.time_s), Ending::Done, None),
            LoopEnd::PlantSilent => (
                s.time_s,
                Ending::Timeout,
                Some(format!(
                    "the plant published no new joint state for {} s (log: {})",
                    plant.plant_timeout,
                    log.display()
                )),
            ),
            LoopEnd::TimeLimit | LoopEnd::CycleLimit => (
                spec.timeout,
                Ending::Timeout,
                Some(format!("timeout after {:.0} s", spec.timeout)),
            ),
            LoopEnd::Requested => (s.time_s, Ending::Requested, Some("stop requested".into())),
            LoopEnd::Stopped => (
                s.time_s,
                Ending::SafeStop,
                Some(format!(
                    "safe stop: {}",
                    rt.stop_reason()
                        .map(|f| rt.describe_fault(&f))
                        .unwrap_or_else(|| "stopped".into())
                )),
            ),
        },
        Err(e) => (spec.timeout, Ending::Timeout, Some(format!("{e}"))),
    };
    let mut result = meter.result(
        spec,
        rt,
        Outcome {
            t,
            ending,
            failure,
            max_penetration: truth.max_penetration,
            t_unsensed: truth.t_unsensed,
            t_contact: truth.t_contact,
        },
    );
    if let Ok(ring) = read_ring_distances(&trace) {
        for r in &mut result.records {
            let ms = (r.t * 1e3).round() as u64;
            if let Ok(i) = ring.binary_search_by_key(&ms, |&(t, _)| t) {
                r.ring_distance = ring[i].1;
            }
        }
    }
    Ok(result)
}

/// The plant's ground truth for Table I.
struct Truth {
    t_unsensed: f64,
    t_contact: f64,
    max_penetration: f64,
}

fn read_summary(path: &Path) -> Result<Truth> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let num = |k: &str| {
        v.get(k)
            .and_then(serde_json::Value::as_f64)
            .with_context(|| format!("{}: no number `{k}`", path.display()))
    };
    Ok(Truth {
        t_unsensed: num("t_unsensed_s")?,
        t_contact: num("t_contact_s")?,
        max_penetration: num("max_penetration_m")?,
    })
}

/// `(t in ms, ring distance in m)` from the plant's trace CSV (columns `t`
/// and `min_tof_box_m`: the closest ToF sensor ↔ box distance), sorted by
/// time.
fn read_ring_distances(path: &Path) -> Result<Vec<(u64, f64)>> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(t), Some(d)) = (col("t"), col("min_tof_box_m")) else {
        bail!("{}: no columns t and min_tof_box_m", path.display());
    };
    let mut out = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if let (Some(Ok(t)), Some(Ok(d))) = (
            f.get(t).map(|s| s.parse::<f64>()),
            f.get(d).map(|s| s.parse::<f64>()),
        ) {
            out.push(((t * 1e3).round() as u64, d));
        }
    }
    out.sort_by_key(|&(t, _)| t);
    Ok(out)
}
