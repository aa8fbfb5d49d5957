//! The ToF self filter against the arm's real shell (issue "Robots and
//! sensors from the wild"): the simulated arm is the Panda with Franka's
//! collision meshes, so the ring's rays hit the meshes where a real arm's
//! would. A controller that filters with coarse capsules perceives parts of
//! its own arm as obstacles (reproduced here, as an independent plant found
//! it); the shipped URDF's meshes filter them, so in all three starts of the
//! experiment no perceived obstacle lies on the robot.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::Cuboid;
use priostack_engine::config::InputKind;
use priostack_engine::control::StopHandle;
use priostack_engine::robot::{Body, Kinematics, MeshSearch, RobotModel};
use priostack_sim::Scene;
use priostack_sim::experiment::{self, Ending, RunSpec, Supervision};
use std::path::PathBuf;

mod common;
use common::repo;

/// The shipped Panda's collision geometry: the plant's body in every run here.
fn mesh_body(model: &RobotModel) -> Body {
    model.body(&MeshSearch::default()).unwrap()
}

/// proxy_tact.toml with its robot replaced by `urdf` and the self filter's
/// margin by `margin`, written to a temp dir.
fn stack_with_urdf(name: &str, urdf: &str, margin: f64) -> PathBuf {
    let text = std::fs::read_to_string(repo("configs/stacks/proxy_tact.toml")).unwrap();
    let configs = repo("configs").display().to_string();
    let shipped = "self_filter_margin = 0.02";
    assert!(text.contains(shipped), "proxy_tact.toml changed its margin");
    let text = text
        .replace(
            "urdf = \"../robots/panda.urdf\"",
            &format!("urdf = {urdf:?}"),
        )
        .replace(shipped, &format!("self_filter_margin = {margin:?}"))
        .replace("\"../", &format!("\"{configs}/"));
    let dir = common::temp_dir(name);
    let path = dir.join("proxy_tact.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Per run: cycles with an obstacle closer to the arm than to every box,
/// and cycles with any obstacle at all.
#[derive(Debug, Default)]
struct Seen {
    on_robot: usize,
    with_obstacles: usize,
    worst: Option<(f64, [f64; 3], f64, f64)>,
}

fn run(stack: PathBuf, start: usize, stop_at_first: bool) -> (Seen, Ending) {
    run_inner(stack, start, stop_at_first, 400.0)
}

/// [`run`] for `until` simulated seconds.
fn run_until(stack: PathBuf, start: usize, until: f64) -> (Seen, Ending) {
    run_inner(stack, start, false, until)
}

fn run_inner(stack: PathBuf, start: usize, stop_at_first: bool, timeout: f64) -> (Seen, Ending) {
    // Plugins come from this build, not from wherever the stack says.
    common::set_plugin_path_once();
    let shipped = RobotModel::from_urdf_file(
        &repo("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap();
    let body = mesh_body(&shipped);
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let boxes: Vec<(Isometry3<f64>, Cuboid)> = scene
        .boxes
        .iter()
        .map(|b| {
            let iso = Isometry3::from_parts(
                nalgebra::Translation3::from(Vector3::from(b.center)),
                nalgebra::UnitQuaternion::from_euler_angles(b.rpy[0], b.rpy[1], b.rpy[2]),
            );
            (iso, Cuboid::new(Vector3::from(b.half_extents)))
        })
        .collect();
    let spec = RunSpec {
        stack,
        scene: repo("configs/scenes/pick_place.toml"),
        start,
        seed: 1,
        timeout,
        record_every: 0,
        joint_damping: 20.0,
        plant_body: Some(body.clone()),
    };
    let mut kin = Kinematics::new(&shipped);
    let mut seen = Seen::default();
    let stop = StopHandle::default();
    let mut tof = None;
    let observe = |rt: &priostack_engine::cycle::Runtime,
                   t: f64,
                   q: &[f64],
                   _: &[Option<priostack_engine::cycle::InputSample<'_>>]| {
        let tof = *tof.get_or_insert_with(|| {
            rt.input_kinds()
                .position(|k| k == InputKind::Tof)
                .expect("a ToF input")
        });
        let obstacles = rt.obstacles(tof);
        if obstacles.is_empty() {
            return;
        }
        seen.with_obstacles += 1;
        kin.update(&shipped, q);
        let mut on_robot = false;
        for o in obstacles {
            let c = Point3::from(o.centroid);
            let to_arm = body.distance(kin.frames(), &c);
            let to_box = boxes
                .iter()
                .map(|(iso, b)| b.distance_to_point(iso, &c, true))
                .fold(f64::INFINITY, f64::min);
            if to_arm < to_box {
                on_robot = true;
                if seen.worst.is_none_or(|w| to_arm < w.2) {
                    seen.worst = Some((t, o.centroid, to_arm, to_box));
                }
            }
        }
        if on_robot {
            seen.on_robot += 1;
            if stop_at_first {
                stop.stop();
            }
        }
    };
    let supervision = Supervision {
        stop: Some(stop.clone()),
        on_stall: None,
    };
    let result = experiment::run_supervised(&spec, |_| {}, observe, supervision)
        .unwrap_or_else(|e| panic!("{e}"));
    (seen, result.ending)
}

/// The forearm's mesh bulges up to 1.8 cm past its capsules where elbow_0
/// and elbow_1 look at it (every start): the shipped 2 cm margin hides that
/// by luck, a 1 cm one does not. The mesh filter needs no such luck.
#[test]
fn capsules_see_the_arm_itself_in_every_start_meshes_do_not() {
    let capsules = repo("tests/urdf/panda_capsules.urdf");
    let meshes = repo("configs/robots/panda.urdf");
    let capsule_stack = stack_with_urdf("capsules", &capsules.display().to_string(), 0.01);
    let mesh_stack = stack_with_urdf("meshes", &meshes.display().to_string(), 0.01);
    for start in 0..3 {
        let (seen, ending) = run(capsule_stack.clone(), start, true);
        assert!(
            seen.on_robot > 0,
            "start {}: with a capsule self filter on the meshed arm no phantom was seen \
             ({} cycles with obstacles, run ended {ending:?})",
            start + 1,
            seen.with_obstacles
        );
        // The same margin with the meshes, over the same stretch of the run.
        let (t_phantom, ..) = seen.worst.unwrap();
        let (seen, _) = run_until(mesh_stack.clone(), start, t_phantom + 1.0);
        assert_eq!(seen.on_robot, 0, "start {}: {:?}", start + 1, seen.worst);
    }
}

#[test]
fn meshes_leave_no_obstacle_on_the_arm_in_any_start() {
    let stack = repo("configs/stacks/proxy_tact.toml");
    for start in 0..3 {
        let (seen, ending) = run(stack.clone(), start, false);
        assert_eq!(ending, Ending::Done, "start {}", start + 1);
        assert!(
            seen.with_obstacles > 100,
            "start {}: the ring must see the clutter for the test to mean anything ({})",
            start + 1,
            seen.with_obstacles
        );
        assert_eq!(
            seen.on_robot,
            0,
            "start {}: {} cycles had an obstacle nearer the arm than any box; the nearest \
             (t, centroid, to arm, to box): {:?}",
            start + 1,
            seen.on_robot,
            seen.worst
        );
    }
}
