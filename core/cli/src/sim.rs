//! `priostack sim`: one lockstep run of a stack on the built-in simulator,
//! with its metrics printed and its Fig. 6-style figure written.

use crate::plot;
use anyhow::Result;
use priostack_engine::config::{PerceptionSection, Stack};
use priostack_engine::control::StopHandle;
use priostack_engine::cycle::Runtime;
use priostack_sim::experiment::{self, RunSpec, Supervision};
use priostack_sim::{Scene, SimConfig, SimPlant};
use std::path::{Path, PathBuf};

/// The simulated world: scene, start pose, sensor noise and the arm's
/// contact admittance (shared by `sim`, `run --in-process`, `bench`,
/// `experiment` and `sim-robot`).
#[derive(clap::Args, Debug, Clone)]
pub struct World {
    /// Scene file (obstacles and start poses) [default:
    /// configs/scenes/pick_place.toml]. Its waypoints must be the ones the
    /// stack's tasks visit (see `Scene::check_waypoints_of`).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Start pose, 1-based.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub start: u64,
    /// Seed of the simulated sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Damping of the simulated arm's contact admittance, N·m·s/rad: obstacles
    /// push the arm back by contact torque / damping (`inf`: kinematic arm).
    #[arg(long, default_value_t = 20.0)]
    pub joint_damping: f64,
}

/// The scene of a simulated run without `--scene`.
pub const DEFAULT_SCENE: &str = "configs/scenes/pick_place.toml";

impl World {
    /// The scene file: `--scene`, else [`DEFAULT_SCENE`].
    pub fn scene_path(&self) -> PathBuf {
        self.scene
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_SCENE))
    }

    /// Load the scene; one given with `--scene` must agree with `stack`'s
    /// waypoints.
    pub fn load_scene(&self, stack: &Stack) -> Result<Scene> {
        let scene = Scene::load(&self.scene_path())?;
        if self.scene.is_some() {
            scene.check_waypoints_of(stack)?;
        }
        Ok(scene)
    }
}

/// Refuse a `--scene` whose waypoints are not the stack's
/// (`Scene::check_waypoints_of`); nothing to check without one.
pub fn check_scene(stack: &Path, scene: Option<&Path>) -> Result<()> {
    let Some(scene) = scene else {
        return Ok(());
    };
    Scene::load(scene)?.check_waypoints_of(&Stack::load(stack)?)?;
    Ok(())
}

/// The stack and the simulated world it runs in.
#[derive(clap::Args, Debug)]
pub struct Target {
    /// Stack file.
    pub stack: PathBuf,
    #[command(flatten)]
    pub world: World,
}

impl World {
    /// The simulator configuration these flags give, at the stack's period.
    pub fn sim_config(&self, dt: f64) -> SimConfig {
        SimConfig {
            seed: self.seed,
            dt,
            joint_damping: self.joint_damping,
            ..SimConfig::default()
        }
    }

    /// The built-in simulator as an in-memory plant for `runtime`: these
    /// flags' scene, start pose, seed and damping.
    pub fn plant(&self, runtime: &Runtime) -> Result<SimPlant> {
        Ok(SimPlant::new(
            runtime,
            self.load_scene(runtime.stack())?,
            self.start as usize - 1,
            self.sim_config(runtime.dt()),
        )?)
    }
}

/// Arguments of `priostack sim`.
#[derive(clap::Args, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub target: Target,
    /// Output folder for the figure (PNG, SVG) and the CSV series.
    #[arg(long, default_value = "out/sim")]
    pub out: PathBuf,
    /// Give up after this much simulated time, s (bounds short recorded runs).
    #[arg(long, default_value_t = 400.0)]
    pub timeout: f64,
    /// Record every cycle (inputs, commands, monitoring) to this MCAP file,
    /// for `priostack replay` or Foxglove.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub foxglove: crate::foxglove_view::FoxgloveArgs,
}

/// The d̄ of the stack's first ToF input, for the figure's threshold line.
pub fn d_bar(stack_path: &Path) -> Option<f64> {
    let stack = Stack::load(stack_path).ok()?;
    stack.perception.values().find_map(|p| match p {
        PerceptionSection::Tof(t) => Some(t.max_distance),
        PerceptionSection::Tactile(_) => None,
    })
}

/// Run `priostack sim`.
pub fn run(args: &SimArgs) -> Result<()> {
    let t = &args.target;
    check_scene(&t.stack, t.world.scene.as_deref())?;
    let spec = RunSpec {
        stack: t.stack.clone(),
        scene: t.world.scene_path(),
        start: t.world.start as usize - 1,
        seed: t.world.seed,
        timeout: args.timeout,
        record_every: 10,
        joint_damping: t.world.joint_damping,
        plant_body: None,
    };
    let stop = StopHandle::default();
    crate::signals::stop_on_signals(stop.clone())?;
    let supervision = || Supervision {
        stop: Some(stop.clone()),
        on_stall: Some(Box::new(crate::exit::on_stall)),
    };
    let scene = priostack_sim::Scene::load(&spec.scene)?;
    let mut view =
        crate::foxglove_view::SimView::new(&args.foxglove, args.record.is_some(), &scene)?;
    let result = match &args.record {
        None => experiment::run_supervised(
            &spec,
            |_| {},
            |rt, time, q, _| {
                if let Some(v) = view.as_mut() {
                    v.observe(rt, time, q);
                }
            },
            supervision(),
        )?,
        Some(path) => {
            let mut rec = crate::replay::SimRecording::new(path);
            let result = experiment::run_supervised(
                &spec,
                |_| {},
                |rt, time, q, samples| {
                    rec.observe(rt, time, q, samples);
                    if let Some(v) = view.as_mut() {
                        v.observe(rt, time, q);
                        rec.with_recorder(|r| v.drain_into(r));
                    }
                },
                supervision(),
            )?;
            let cycles = rec.finish()?;
            println!("recorded:   {cycles} cycles to {}", path.display());
            result
        }
    };
    if let Some(v) = view {
        v.finish()?;
    }
    println!("stack:      {}", result.stack_name);
    println!("start:      {}  seed: {}", t.world.start, t.world.seed);
    println!("t:          {:.2} s", result.t);
    println!("t_c:        {:.2} s", result.t_c);
    println!("mean ‖e‖:   {:.4} m", result.mean_e);
    println!("waypoints:  {}", result.waypoints);
    println!(
        "contact:    {:.2} s with any part of the arm inside an obstacle (ground truth)",
        result.t_contact
    );
    println!(
        "unsensed:   {:.2} s with a link without skin inside an obstacle (ground truth)",
        result.t_unsensed
    );
    println!("max ‖Δq̇‖:   {:.5} rad/s per cycle", result.max_dqdot);
    println!("success:    {}", result.success);
    if let Some(f) = &result.failure {
        println!("failure:    {f}");
    }
    let stem = format!(
        "{}_start{}_seed{}",
        result.stack_name, t.world.start, t.world.seed
    );
    plot::write_run(&result, d_bar(&t.stack), &args.out, &stem)?;
    println!(
        "figure:     {}",
        args.out.join(format!("{stem}.png")).display()
    );
    crate::exit::of_run(&result)
}
