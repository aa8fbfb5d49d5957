//! Lockstep runs of real stacks and plugins against the simulator: the
//! contact task reduces a contact force, runs are deterministic per seed.

mod common;

use common::{repo, runtime, runtime_from, temp_dir};
use nalgebra::Point3;
use priostack_engine::perception::CalibrationFile;
use priostack_engine::perception::SkinCalibration;
use priostack_engine::robot::Kinematics;
use priostack_sim::experiment::{self, RunSpec};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SceneBox, SimConfig, StartPose};

const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785];

/// A scene whose only box presses 4 mm into forearm taxel 300 at Q0.
fn pressing_scene() -> Scene {
    let model = priostack_engine::robot::RobotModel::from_urdf_file(
        &repo("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap();
    let cal =
        SkinCalibration::load(&repo("configs/skins/panda.toml"), &|n| model.link_index(n)).unwrap();
    let mut kin = Kinematics::new(&model);
    kin.update(&model, &Q0);
    let t = &cal.taxels()[300];
    let f = kin.frames()[t.link];
    let (p, n) = (f * Point3::from(t.position), f.rotation * t.normal);
    Scene {
        boxes: vec![SceneBox::facing("press", p, n, -0.004, [0.03, 0.03, 0.05])],
        waypoints: vec![],
        starts: vec![StartPose {
            name: "pressed".into(),
            q: Q0.to_vec(),
        }],
        path: "pressing-scene.toml".into(),
    }
}

/// Ground-truth contact force after `seconds` of lockstep with `body`'s tasks.
fn force_after(name: &str, body: &str, seconds: f64) -> (f64, f64) {
    let dir = temp_dir(name);
    std::fs::copy(repo("configs/skins/panda.toml"), dir.join("skin.toml")).unwrap();
    let rt = runtime_from(&dir, body);
    let mut ls = Lockstep::new(
        rt,
        pressing_scene(),
        0,
        // A kinematic arm, so only the controller can relieve the press.
        SimConfig {
            seed: 3,
            joint_damping: f64::INFINITY,
            ..SimConfig::default()
        },
    )
    .unwrap();
    ls.step().unwrap();
    let initial = ls.sim.ground_truth().contact_force;
    while ls.sim.time() < seconds {
        ls.step().unwrap();
    }
    (initial, ls.sim.ground_truth().contact_force)
}

const SKIN: &str = "[inputs.skin]\ntransport = \"sim\"\ntopic = \"skin\"\nkind = \"tactile\"\ncalibration = \"skin.toml\"\nmax_age_ms = 200.0\non_stale = \"stop\"\n\n";

#[test]
fn the_contact_task_reduces_a_contact_force() {
    let with = format!(
        "{SKIN}[[task]]\nname = \"contact\"\nplugin = \"contact\"\nuses = [\"skin\"]\nparams = {{ gain = 5e-6, activation = {{ on = 400.0, full = 800.0 }} }}\n"
    );
    // Control: a task that only holds joint 1, reading the same skin.
    let without = format!(
        "{SKIN}[[task]]\nname = \"hold\"\nplugin = \"faulty\"\nuses = [\"skin\"]\nparams = {{ fault = \"none\" }}\n"
    );
    let (f0, f_with) = force_after("with", &with, 2.0);
    let (g0, f_without) = force_after("without", &without, 2.0);
    assert!(
        f0 > 1.0 && (f0 - g0).abs() < 1e-9,
        "the box presses the forearm: {f0} N"
    );
    assert!(
        (f_without - g0).abs() < 0.05 * g0,
        "without the contact task the force stays: {g0} -> {f_without}"
    );
    assert!(
        f_with < 0.2 * f0,
        "the contact task reduces the force: {f0} -> {f_with}"
    );
}

fn short_run(seed: u64) -> experiment::RunResult {
    let spec = RunSpec {
        stack: repo("configs/stacks/proxy_tact.toml"),
        scene: repo("configs/scenes/pick_place.toml"),
        start: 0,
        seed,
        timeout: 3.0,
        record_every: 20,
        joint_damping: f64::INFINITY,
        plant_body: None,
    };
    // Plugins come from this build, not from wherever the stack says.
    common::set_plugin_path_once();
    experiment::run(&spec, |_| {}).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let a = short_run(7);
    let b = short_run(7);
    let c = short_run(8);
    // Debug text compares NaN (no obstacle in view) equal to itself.
    let series = |r: &experiment::RunResult| format!("{:?}", r.records);
    assert_eq!(series(&a), series(&b), "same seed, same time series");
    assert_eq!((a.t, a.t_c, a.mean_e), (b.t, b.t_c, b.mean_e));
    assert_ne!(
        a.records, c.records,
        "another seed changes the sensor noise and so the run"
    );
}

#[test]
fn shipped_stacks_load_and_step() {
    for stack in ["configs/stacks/proxy_tact.toml", "configs/stacks/tact.toml"] {
        let rt = runtime(stack);
        let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
        let mut ls = Lockstep::new(rt, scene, 2, SimConfig::default()).unwrap();
        for _ in 0..200 {
            let info = ls.step().unwrap();
            assert_eq!(
                info.status,
                priostack_engine::cycle::Status::Running,
                "{stack}"
            );
        }
    }
}
