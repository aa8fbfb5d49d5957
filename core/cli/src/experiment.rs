//! `priostack experiment`: the paper's comparison (Section IV, Table I): every
//! stack × start × seeded repetition in lockstep, in parallel on the cores.

use crate::experiment_external::ExternalPlant;
use crate::plot;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use priostack_engine::control::StopHandle;
use priostack_sim::experiment::{self, Ending, RunResult, RunSpec, Supervision};
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Arguments of `priostack experiment`.
#[derive(clap::Args, Debug)]
pub struct ExperimentArgs {
    /// Stacks to compare, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "configs/stacks/proxy_tact.toml,configs/stacks/tact.toml"
    )]
    pub stacks: Vec<PathBuf>,
    /// Scene file [default: configs/scenes/pick_place.toml]; its waypoints
    /// must be the ones every stack's tasks visit.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Start poses, 1-based, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub starts: Vec<usize>,
    /// Repetitions per stack and start (seeds 1..=reps).
    #[arg(long, default_value_t = 5)]
    pub reps: u64,
    /// Also write every run as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output folder: table.md, table.csv, runs.csv and one figure per stack
    /// and start (first repetition) [default: out/experiment, with
    /// `--plant mujoco` out/experiment-mujoco].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The plant: the built-in simulator in lockstep, or MuJoCo
    /// (`examples/mujoco_plant/plant.py`) in simulated time over iceoryx2,
    /// one plant process per run.
    #[arg(long, value_enum, default_value_t = PlantArg::Builtin)]
    pub plant: PlantArg,
    /// With `--plant mujoco`: the Python with the plant's packages.
    #[arg(long, default_value = "target/py-venv/bin/python")]
    pub python: PathBuf,
    /// With `--plant mujoco`: the plant script.
    #[arg(long, default_value = "examples/mujoco_plant/plant.py")]
    pub plant_script: PathBuf,
    /// With `--plant mujoco`: wall-clock seconds without a new joint state
    /// that end a run.
    #[arg(long, default_value_t = 10.0)]
    pub plant_timeout: f64,
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Give up a run after this much simulated time, s.
    #[arg(long, default_value_t = 400.0)]
    pub timeout: f64,
    /// Damping of the simulated arm's contact admittance, N·m·s/rad: obstacles
    /// push the arm back by contact torque / damping (`inf`: kinematic arm).
    /// Built-in plant only.
    #[arg(long, default_value_t = 20.0)]
    pub joint_damping: f64,
}

/// `--plant` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantArg {
    /// The built-in simulator, in lockstep in this process.
    Builtin,
    /// MuJoCo, a process per run, in simulated time over iceoryx2.
    Mujoco,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// Run `priostack experiment`.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    if args.starts.contains(&0) {
        bail!("--starts are 1-based");
    }
    if args.reps == 0 {
        bail!("--reps must be at least 1");
    }
    for stack in &args.stacks {
        crate::sim::check_scene(stack, args.scene.as_deref())?;
    }
    let scene = args
        .scene
        .clone()
        .unwrap_or_else(|| PathBuf::from(crate::sim::DEFAULT_SCENE));
    let mut specs = Vec::new();
    for stack in &args.stacks {
        for &start in &args.starts {
            for rep in 1..=args.reps {
                specs.push(RunSpec {
                    stack: stack.clone(),
                    scene: scene.clone(),
                    start: start - 1,
                    seed: rep,
                    timeout: args.timeout,
                    record_every: if rep == 1 { 10 } else { 0 },
                    joint_damping: args.joint_damping,
                    plant_body: None,
                });
            }
        }
    }
    let out_dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(match args.plant {
            PlantArg::Builtin => "out/experiment",
            PlantArg::Mujoco => "out/experiment-mujoco",
        })
    });
    let external = (args.plant == PlantArg::Mujoco).then(|| ExternalPlant {
        python: args.python.clone(),
        script: args.plant_script.clone(),
        dir: out_dir.join("plant"),
        plant_timeout: args.plant_timeout,
    });
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let bar = ProgressBar::new(specs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs {msg}")
            .expect("valid template"),
    );
    let started = std::time::Instant::now();
    let stop = StopHandle::default();
    crate::signals::stop_on_signals(stop.clone())?;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<RunResult, String>>>> = Mutex::new(
        vec![None; specs.len()]
            .into_iter()
            .map(|_: Option<()>| None)
            .collect(),
    );
    std::thread::scope(|scope| {
        for lane in 0..jobs.min(specs.len()) {
            let (next, results, bar, specs, external, stop) =
                (&next, &results, &bar, &specs, &external, &stop);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(spec) = specs.get(i) else { break };
                    let r = match &external {
                        None => {
                            let supervision = Supervision {
                                stop: Some(stop.clone()),
                                on_stall: Some(Box::new(crate::exit::on_stall)),
                            };
                            experiment::run_supervised(spec, |_| {}, |_, _, _, _| {}, supervision)
                                .map_err(|e| format!("{e}"))
                        }
                        Some(plant) => crate::experiment_external::run(spec, plant, i, lane)
                            .map_err(|e| format!("{e:#}")),
                    };
                    bar.inc(1);
                    results.lock().expect("no poisoned lock")[i] = Some(r);
                }
            });
        }
    });
    bar.finish_with_message(format!("in {:.1} s", started.elapsed().as_secs_f64()));
    let results: Vec<RunResult> = results
        .into_inner()
        .expect("no poisoned lock")
        .into_iter()
        .map(|r| r.expect("every run finished"))
        .collect::<Result<_, _>>()
        .map_err(anyhow::Error::msg)?;

    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut table = String::new();
    table.push_str(
        "| Start | Controller | t [s] (avg ± std) | t_c [s] (avg ± std) | mean ‖e‖ [m] (avg ± std) | success | contact [s] (ground truth) | unsensed contact [s] (ground truth) |\n",
    );
    table.push_str("|---|---|---|---|---|---|---|---|\n");
    let mut csv = String::from(
        "start,stack,t_mean,t_std,tc_mean,tc_std,e_mean,e_std,success,runs,contact_mean,contact_std,unsensed_mean,unsensed_std\n",
    );
    for &start in &args.starts {
        for stack in &args.stacks {
            let runs: Vec<&RunResult> = results
                .iter()
                .filter(|r| r.spec.start == start - 1 && &r.spec.stack == stack)
                .collect();
            let pick = |f: fn(&RunResult) -> f64| runs.iter().map(|r| f(r)).collect::<Vec<_>>();
            let (t, ts) = mean_std(&pick(|r| r.t));
            let (tc, tcs) = mean_std(&pick(|r| r.t_c));
            let (e, es) = mean_std(&pick(|r| r.mean_e));
            let (un, uns) = mean_std(&pick(|r| r.t_unsensed));
            let (ct, cts) = mean_std(&pick(|r| r.t_contact));
            let ok = runs.iter().filter(|r| r.success).count();
            let name = experiment::stem(stack);
            table.push_str(&format!(
                "| {start} | {name} | {t:.2} ± {ts:.2} | {tc:.2} ± {tcs:.2} | {e:.4} ± {es:.4} | {ok}/{} | {ct:.1} ± {cts:.1} | {un:.1} ± {uns:.1} |\n",
                runs.len()
            ));
            csv.push_str(&format!(
                "{start},{name},{t:.3},{ts:.3},{tc:.3},{tcs:.3},{e:.5},{es:.5},{ok},{},{ct:.3},{cts:.3},{un:.3},{uns:.3}\n",
                runs.len()
            ));
        }
    }
    println!("\n{table}");
    std::fs::write(out_dir.join("table.md"), &table)?;
    std::fs::write(out_dir.join("table.csv"), &csv)?;
    let mut runs_csv = std::io::BufWriter::new(std::fs::File::create(out_dir.join("runs.csv"))?);
    writeln!(
        runs_csv,
        "stack,start,rep,seed,t,t_c,mean_e,success,waypoints,max_dqdot,max_penetration,t_contact,t_unsensed,failure"
    )?;
    for r in &results {
        writeln!(
            runs_csv,
            "{},{},{},{},{:.3},{:.3},{:.5},{},{},{:.6},{:.4},{:.3},{:.3},{}",
            r.stack_name,
            r.spec.start + 1,
            r.spec.seed,
            r.spec.seed,
            r.t,
            r.t_c,
            r.mean_e,
            r.success,
            r.waypoints,
            r.max_dqdot,
            r.max_penetration,
            r.t_contact,
            r.t_unsensed,
            r.failure.as_deref().unwrap_or("")
        )?;
    }
    runs_csv.flush()?;
    for r in results.iter().filter(|r| r.spec.seed == 1) {
        let stem = format!("{}_start{}", r.stack_name, r.spec.start + 1);
        plot::write_run(r, crate::sim::d_bar(&r.spec.stack), &out_dir, &stem)?;
    }
    if let Some(path) = &args.json {
        let runs: Vec<_> = results
            .iter()
            .map(|r| {
                json!({
                    "stack": r.stack_name, "start": r.spec.start + 1, "rep": r.spec.seed, "seed": r.spec.seed,
                    "t": r.t, "t_c": r.t_c, "mean_e": r.mean_e, "success": r.success,
                    "waypoints": r.waypoints, "max_dqdot": r.max_dqdot, "t_unsensed": r.t_unsensed,
                    "t_contact": r.t_contact,
                    "max_penetration": r.max_penetration, "failure": r.failure,
                })
            })
            .collect();
        std::fs::write(
            path,
            serde_json::to_string_pretty(&json!({ "runs": runs }))?,
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    let failed: Vec<_> = results.iter().filter(|r| !r.success).collect();
    for r in &failed {
        eprintln!(
            "run {} start {} seed {} failed: {}",
            r.stack_name,
            r.spec.start + 1,
            r.spec.seed,
            r.failure.as_deref().unwrap_or("?")
        );
    }
    println!(
        "{} runs in {:.1} s; results in {}",
        results.len(),
        started.elapsed().as_secs_f64(),
        out_dir.display()
    );
    // The worst ending decides the exit: a signal, a safe stop, a timeout,
    // a dropped task.
    if let Some(e) = crate::signals::ended() {
        return Err(e);
    }
    let worst = [Ending::SafeStop, Ending::Timeout]
        .into_iter()
        .find_map(|end| results.iter().find(|r| r.ending == end))
        .or_else(|| results.iter().find(|r| !r.dropped.is_empty()));
    match worst {
        Some(r) => crate::exit::of_run(r),
        None => Ok(()),
    }
}
