use priostack_engine::perception::CalibrationFile;
use std::path::PathBuf;

use super::*;
use crate::scene::{SceneBox, StartPose};

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn model() -> Arc<RobotModel> {
    Arc::new(
        RobotModel::from_urdf_file(
            &repo("configs/robots/panda.urdf"),
            "panda_link0",
            "panda_tcp",
        )
        .unwrap(),
    )
}

/// The Panda with the capsules it had before its meshes (same links and
/// joints): where a test's arithmetic is a capsule's.
fn capsule_model() -> Arc<RobotModel> {
    Arc::new(
        RobotModel::from_urdf_file(
            &repo("tests/urdf/panda_capsules.urdf"),
            "panda_link0",
            "panda_tcp",
        )
        .unwrap(),
    )
}

fn capsule_body() -> Body {
    Body::from_capsules(capsule_model().capsules().to_vec())
}

fn skin_cal(m: &RobotModel) -> SkinCalibration {
    SkinCalibration::load(&repo("configs/skins/panda.toml"), &|n| m.link_index(n)).unwrap()
}

fn tof_cal(m: &RobotModel) -> TofCalibration {
    TofCalibration::load(&repo("configs/sensors/tof_ring.toml"), &|n| m.link_index(n)).unwrap()
}

const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785];

fn scene(boxes: Vec<SceneBox>) -> Scene {
    Scene {
        boxes,
        waypoints: vec![],
        starts: vec![StartPose {
            name: "s".into(),
            q: Q0.to_vec(),
        }],
        path: PathBuf::from("test-scene.toml"),
    }
}

fn box_facing(name: &str, p: Point3<f64>, n: Vector3<f64>, gap: f64, half: [f64; 3]) -> SceneBox {
    SceneBox::facing(name, p, n, gap, half)
}

fn quiet() -> SimConfig {
    SimConfig {
        tof_noise_sigma: 0.0,
        tof_dropout: 0.0,
        tactile_noise_sigma: 0.0,
        ..SimConfig::default()
    }
}

fn sim(boxes: Vec<SceneBox>, config: SimConfig) -> Simulator {
    let m = model();
    let (s, t) = (skin_cal(&m), tof_cal(&m));
    Simulator::new(m, scene(boxes), Some(s), Some(t), 0, config).unwrap()
}

/// [`sim`] on the capsule arm ([`capsule_body`]).
fn capsule_sim(boxes: Vec<SceneBox>, config: SimConfig) -> Simulator {
    let m = model();
    let (s, t) = (skin_cal(&m), tof_cal(&m));
    Simulator::with_body(m, capsule_body(), scene(boxes), Some(s), Some(t), 0, config).unwrap()
}

/// World pose of ToF sensor `s` at the start pose, computed independently of the simulator.
fn sensor_pose(s: usize) -> Isometry3<f64> {
    let m = model();
    let t = tof_cal(&m);
    let mut k = Kinematics::new(&m);
    k.update(&m, &Q0);
    k.frames()[t.sensors()[s].link] * t.sensors()[s].pose
}

fn zone(zones: usize, i: usize, j: usize) -> usize {
    i * zones + j
}

fn run(sim: &mut Simulator, steps: usize) -> (Vec<Vec<u16>>, Vec<Vec<u16>>) {
    let cmd = [0.05, -0.05, 0.1, 0.05, -0.1, 0.05, 0.2];
    let (mut skin, mut tof) = (vec![], vec![]);
    let (mut last_skin, mut last_tof) = (u64::MAX, u64::MAX);
    for _ in 0..steps {
        sim.step(&cmd);
        let s = sim.tactile().unwrap();
        if s.sequence != last_skin {
            last_skin = s.sequence;
            skin.push(s.data.to_vec());
        }
        let t = sim.tof().unwrap();
        if t.sequence != last_tof {
            last_tof = t.sequence;
            tof.push(t.distance_mm.to_vec());
        }
    }
    (skin, tof)
}

#[test]
fn same_seed_same_frames_other_seed_other_noise() {
    // A wall in view so ToF zones carry noisy distances.
    let p = Point3::from(sensor_pose(0).translation.vector);
    let n = sensor_pose(0).rotation * Vector3::z();
    let wall = || vec![box_facing("wall", p, n, 0.4, [1.0, 1.0, 0.05])];
    let cfg = |seed| SimConfig {
        seed,
        ..SimConfig::default()
    };
    let (s1, t1) = run(&mut sim(wall(), cfg(7)), 300);
    let (s2, t2) = run(&mut sim(wall(), cfg(7)), 300);
    let (s3, t3) = run(&mut sim(wall(), cfg(8)), 300);
    // 0.3 s: frames at 0, 50, …, 300 ms (7) and 0, 66.7, …, 266.7 ms (5).
    assert_eq!(s1.len(), 7);
    assert_eq!(t1.len(), 5);
    assert_eq!(s1, s2);
    assert_eq!(t1, t2);
    assert_ne!(s1, s3);
    assert_ne!(t1, t3);
}

#[test]
fn frame_rates_and_stamps() {
    let mut s = sim(vec![], quiet());
    assert_eq!(s.tactile().unwrap().sequence, 0);
    assert_eq!(s.tof().unwrap().sequence, 0);
    let mut skin_stamps = vec![];
    let mut tof_stamps = vec![];
    for _ in 0..1000 {
        s.step(&[0.0; 7]);
        let (a, b) = (s.tactile().unwrap(), s.tof().unwrap());
        if skin_stamps.last() != Some(&a.stamp) && a.sequence > 0 {
            skin_stamps.push(a.stamp);
        }
        if tof_stamps.last() != Some(&b.stamp) && b.sequence > 0 {
            tof_stamps.push(b.stamp);
        }
    }
    assert_eq!(s.tactile().unwrap().sequence, 20);
    assert_eq!(
        s.tof().unwrap().sequence,
        15,
        "15 Hz over 1 s: frames at k/15 s, k = 1..=15"
    );
    assert!((skin_stamps[0] - 0.05).abs() < 1e-9);
    assert!(
        (tof_stamps[0] - 0.067).abs() < 1e-9,
        "first ToF frame at the step ≥ 1/15 s"
    );
    assert!((s.time() - 1.0).abs() < 1e-12);
}

#[test]
fn wall_in_front_of_a_sensor_reads_its_perpendicular_distance() {
    let pose = sensor_pose(2);
    let p = Point3::from(pose.translation.vector);
    let n = pose.rotation * Vector3::z();
    let cal = tof_cal(&model());
    let zones = cal.sensors()[2].zones;
    let off = cal.zone_offset(2);
    // Hand-computed: the wall face is 0.5 m along the view axis, so every zone
    // (distances are perpendicular to the sensor face) reads 500 mm.
    let s = sim(
        vec![box_facing("wall", p, n, 0.5, [2.0, 2.0, 0.05])],
        quiet(),
    );
    let t = s.tof().unwrap();
    for (i, j) in [(3, 3), (3, 4), (4, 3), (4, 4), (0, 0), (7, 7), (0, 7)] {
        let z = off + zone(zones, i, j);
        assert_eq!(t.status[z], TOF_STATUS_VALID, "zone ({i},{j})");
        assert!(
            t.distance_mm[z].abs_diff(500) <= 1,
            "zone ({i},{j}): {}",
            t.distance_mm[z]
        );
    }
    // Without the wall the same centre zones see nothing.
    let s = sim(vec![], quiet());
    let t = s.tof().unwrap();
    assert_eq!(t.status[off + zone(zones, 3, 3)], TOF_STATUS_NO_TARGET);
    assert_eq!(t.distance_mm[off + zone(zones, 3, 3)], 0);
}

#[test]
fn small_box_is_seen_only_in_the_zones_it_covers() {
    // A 6 cm cube centred on the view axis 0.8 m away: its inscribed radius (3 cm)
    // covers the inner sub-rays of the four centre zones (at ±1.41°: 1.97 cm off
    // axis each way, 2.8 cm radially) and its circumradius (4.2 cm) stays clear of
    // every sub-ray of the other zones (≥ 4.22° = 5.9 cm off axis).
    let pose = sensor_pose(2);
    let p = Point3::from(pose.translation.vector);
    let n = pose.rotation * Vector3::z();
    let cal = tof_cal(&model());
    let off = cal.zone_offset(2);
    let s = sim(
        vec![box_facing("b", p, n, 0.8, [0.03, 0.03, 0.03])],
        quiet(),
    );
    let t = s.tof().unwrap();
    for i in 0..8 {
        for j in 0..8 {
            let z = off + zone(8, i, j);
            let centre = (3..=4).contains(&i) && (3..=4).contains(&j);
            if centre {
                assert_eq!(t.status[z], TOF_STATUS_VALID, "({i},{j})");
                assert!(
                    t.distance_mm[z].abs_diff(800) <= 1,
                    "({i},{j}) {}",
                    t.distance_mm[z]
                );
            } else {
                assert_eq!(t.status[z], TOF_STATUS_NO_TARGET, "({i},{j})");
            }
        }
    }
}

#[test]
fn noise_has_the_configured_spread() {
    let pose = sensor_pose(2);
    let p = Point3::from(pose.translation.vector);
    let n = pose.rotation * Vector3::z();
    let cfg = SimConfig {
        tof_dropout: 0.0,
        ..SimConfig::default()
    };
    let s = sim(vec![box_facing("wall", p, n, 0.5, [2.0, 2.0, 0.05])], cfg);
    let t = s.tof().unwrap();
    let off = tof_cal(&model()).zone_offset(2);
    let d: Vec<f64> = t.distance_mm[off..off + 64]
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let mean = d.iter().sum::<f64>() / 64.0;
    let sd = (d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 63.0).sqrt();
    assert!((mean - 500.0).abs() < 3.0, "mean {mean}");
    assert!((4.0..10.0).contains(&sd), "sd {sd} mm, configured 7 mm");
}

#[test]
fn zones_looking_at_the_robot_report_its_body() {
    // No boxes: everything a zone reports is the robot itself (self-occlusion).
    let s = sim(vec![], quiet());
    let t = s.tof().unwrap();
    let cal = tof_cal(&model());
    let mut seen = 0;
    for (k, sensor) in cal.sensors().iter().enumerate() {
        let pose = s.tof_pose(k);
        let pitch = sensor.fov_deg.to_radians() / sensor.zones as f64;
        for i in 0..sensor.zones {
            for j in 0..sensor.zones {
                let z = cal.zone_offset(k) + zone(sensor.zones, i, j);
                if t.status[z] != TOF_STATUS_VALID {
                    continue;
                }
                seen += 1;
                // Back-project the zone centre: (d tanθi, d tanθj, d) in the sensor frame.
                let d = f64::from(t.distance_mm[z]) / 1000.0;
                let th = |k: usize| (k as f64 - 3.5) * pitch;
                let local = Point3::new(d * th(i).tan(), d * th(j).tan(), d);
                let w = pose * local;
                let gap = s.body.distance(s.kinematics().frames(), &w);
                // The zone centre ray may miss where a sub-ray hit: allow a zone's width.
                assert!(
                    gap < 0.02 + d * pitch,
                    "sensor {k} zone ({i},{j}) at {d} m: {gap} m off the body"
                );
            }
        }
    }
    assert!(
        seen > 0,
        "at Q0 the folded forearm/hand must be in view of some ring sensor"
    );
}

/// Forearm taxel `id`'s world position and normal at Q0.
fn taxel_world(id: usize) -> (Point3<f64>, Vector3<f64>) {
    let m = model();
    let cal = skin_cal(&m);
    let mut k = Kinematics::new(&m);
    k.update(&m, &Q0);
    let t = &cal.taxels()[id];
    let f = k.frames()[t.link];
    (f * Point3::from(t.position), f.rotation * t.normal)
}

fn resultant(raw: &[u16], baseline: u16) -> f64 {
    raw.iter()
        .map(|&r| f64::from(r) - f64::from(baseline))
        .sum()
}

#[test]
fn pressing_the_forearm_into_a_box_raises_nearby_taxels() {
    let id = 300; // a forearm taxel in the middle of the patch
    let (p, n) = taxel_world(id);
    let cal = skin_cal(&model());
    assert_eq!(cal.patches()[0].name, "forearm");
    assert!(cal.patches()[0].taxels.contains(&id));
    let mut last = 0.0;
    for depth in [0.001, 0.003, 0.006] {
        // The box face is `depth` inside the skin along the taxel normal.
        let b = box_facing("b", p, -n, -depth, [0.02, 0.02, 0.05]);
        let b = SceneBox {
            center: {
                // box_facing put it beyond p along -n (into the arm); mirror to the outside.
                let c = p + n * (0.05 - depth);
                [c.x, c.y, c.z]
            },
            ..b
        };
        // The capsule arm: its skin lies SKIN_OFFSET outside its capsules.
        let s = capsule_sim(vec![b], quiet());
        let raw = s.tactile().unwrap().data;
        let r = resultant(raw, cal.baseline());
        // The pressed taxel keeps (1 − spread) of its force 1000 N/m·δ·(1 + δ/5 mm) at
        // 250 counts/N, plus shares from its neighbours.
        let expected = 0.7 * 250.0 * 1000.0 * depth * (1.0 + depth / 0.005);
        let own = f64::from(raw[id]) - 10000.0;
        assert!(
            own >= expected - 1.0,
            "depth {depth}: taxel {id} at {own}, expected ≥ {expected}"
        );
        for &nb in cal.neighbours(id) {
            assert!(
                raw[nb as usize] > 10000,
                "neighbour {nb} of the pressed taxel stays at baseline"
            );
        }
        // Hand taxels are far away: exactly baseline without noise.
        for h in cal.patches()[1].taxels.clone() {
            assert_eq!(raw[h], 10000);
        }
        assert!(r > last, "depth {depth}: resultant {r} not above {last}");
        last = r;
        let gt = s.ground_truth();
        assert!(gt.in_contact);
        assert!((gt.max_taxel_penetration - depth).abs() < 1e-9);
        assert!(gt.link_in_contact(s.model().link_index("panda_link5").unwrap()));
        // The skin is 4 mm thick: the capsule itself is touched only beyond that.
        let capsule = (depth - crate::layout::SKIN_OFFSET).max(0.0);
        assert!((gt.max_body_penetration - capsule).abs() < 1e-6, "{gt:?}");
        // Total force conservation: the spread moves force, the resultant keeps it.
        assert!((r - 250.0 * gt.contact_force).abs() < raw.len() as f64 * 0.5 + 1.0);
    }
    assert!(last > 10_000.0, "6 mm push resultant {last}");
}

#[test]
fn untouched_taxels_stay_at_baseline_within_noise() {
    let s = sim(vec![], SimConfig::default());
    let raw = s.tactile().unwrap().data;
    let sigma = SimConfig::default().tactile_noise_sigma;
    let d: Vec<f64> = raw.iter().map(|&r| f64::from(r) - 10000.0).collect();
    assert!(d.iter().all(|v| v.abs() < 6.0 * sigma));
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let sd = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    assert!(
        mean.abs() < 3.0 && (0.8 * sigma..1.2 * sigma).contains(&sd),
        "{mean} {sd}"
    );
    let gt = s.ground_truth();
    assert!(!gt.in_contact);
    assert_eq!(gt.contact_force, 0.0);
    assert!(gt.min_ring_distance.is_infinite());
}

#[test]
fn capsule_penetration_without_skin_is_unsensed() {
    // A box swallowing the upper arm (link3 carries no taxels).
    let m = model();
    let mut k = Kinematics::new(&m);
    k.update(&m, &Q0);
    let l3 = m.link_index("panda_link3").unwrap();
    let c = k.frames()[l3] * Point3::new(0.0, 0.0, -0.145);
    let b = SceneBox {
        name: "b".into(),
        center: [c.x, c.y, c.z],
        half_extents: [0.03, 0.03, 0.03],
        rpy: [0.0; 3],
        stiffness: 1000.0,
    };
    let s = sim(vec![b], quiet());
    let gt = s.ground_truth();
    assert!(gt.in_contact);
    assert!(
        gt.max_body_penetration > 0.05,
        "{}",
        gt.max_body_penetration
    );
    assert!(gt.unsensed_links & (1 << l3) != 0);
    assert!(gt.min_ring_distance < 0.1);
}

#[test]
fn step_integrates_and_clamps() {
    let mut s = sim(vec![], quiet());
    let lim = s.model().limits().clone();
    s.step(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN]);
    assert!((s.q()[0] - 0.0001).abs() < 1e-15);
    assert_eq!(s.qdot()[6], 0.0);
    assert_eq!(s.q()[6], Q0[6]);
    // Velocity limit, then position limit.
    s.step(&[100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!((s.qdot()[0] - lim.qd_max[0]).abs() < 1e-9);
    for _ in 0..3000 {
        s.step(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]);
    }
    assert_eq!(s.q()[3], lim.q_max[3]);
    assert_eq!(s.qdot()[3], 0.0);
    let mut k = Kinematics::new(s.model());
    k.update(s.model(), s.q());
    assert_eq!(k.frames()[8], s.kinematics().frames()[8]);
}

#[test]
fn bad_inputs_are_refused() {
    let m = model();
    let e = Simulator::new(
        m.clone(),
        scene(vec![]),
        None,
        None,
        3,
        SimConfig::default(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("start index 3"), "{e}");
    let mut sc = scene(vec![]);
    sc.starts[0].q = vec![0.0; 6];
    let e = Simulator::new(m.clone(), sc, None, None, 0, SimConfig::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("6 joints"), "{e}");
    let mut sc = scene(vec![]);
    sc.starts[0].q[3] = 0.5;
    let e = Simulator::new(m.clone(), sc, None, None, 0, SimConfig::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("q[3]"), "{e}");
    let e = Simulator::new(
        m,
        scene(vec![]),
        None,
        None,
        0,
        SimConfig {
            dt: 0.0,
            ..SimConfig::default()
        },
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("dt"), "{e}");
}

#[test]
fn committed_scene_loads_and_fits_the_robot() {
    let sc = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    assert_eq!(sc.starts.len(), 3);
    for name in ["A", "B", "C"] {
        assert!(sc.waypoint(name).is_some(), "waypoint {name}");
    }
    let m = model();
    for k in 0..sc.starts.len() {
        let s = Simulator::new(m.clone(), sc.clone(), None, Some(tof_cal(&m)), k, quiet()).unwrap();
        let gt = s.ground_truth();
        assert!(
            !gt.in_contact,
            "start {} begins in contact",
            sc.starts[k].name
        );
    }
}

#[test]
fn analytic_capsule_ray_cast_matches_parry() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut hits = 0;
    for _ in 0..6000 {
        let mut p = || {
            Point3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            )
        };
        let (a, b, o, target) = (p(), p(), p(), p());
        let r = 0.02 + 0.1 * (a.x + 0.3);
        // Some degenerate capsules (balls) and rays parallel to the axis.
        let b = if a.y > 0.25 { a } else { b };
        let dir = if a.z > 0.25 { b - a } else { target - o };
        if dir.norm() < 1e-6 {
            continue;
        }
        let ray = Ray::new(o, dir.normalize());
        let t_max = 0.5;
        let reference = Capsule::new(a, b, r).cast_ray(&Isometry3::identity(), &ray, t_max, true);
        let ours = cast_capsule(&a, &b, r, &ray, t_max);
        match (reference, ours) {
            (Some(x), Some(y)) => {
                hits += 1;
                // parry's GJK stops at its tolerance; ours lies on the surface exactly.
                assert!(
                    (x - y).abs() < 1e-5,
                    "{a} {b} {r} {ray:?}: parry {x}, ours {y}"
                );
                let on = Capsule::new(a, b, r).project_point(
                    &Isometry3::identity(),
                    &ray.point_at(y),
                    false,
                );
                if y > 0.0 {
                    assert!((on.point - ray.point_at(y)).norm() < 1e-9);
                }
            }
            (None, None) => {}
            // Grazing rays may differ by the GJK tolerance: accept only near-tangent cases.
            (x, y) => {
                let t = x.or(y).unwrap();
                let hit = ray.point_at(t);
                let gap =
                    Capsule::new(a, b, r).distance_to_point(&Isometry3::identity(), &hit, false);
                assert!(
                    gap < 1e-6 || t > t_max - 1e-6,
                    "{a} {b} {r} {ray:?}: parry {x:?}, ours {y:?}"
                );
            }
        }
    }
    assert!(hits > 300, "{hits}");
}

#[test]
fn pressing_the_hand_raises_hand_taxels_only() {
    let cal = skin_cal(&model());
    let hand = cal.patches()[1].taxels.clone();
    assert_eq!(cal.patches()[1].link_name, "panda_hand");
    let id = hand.start + 100;
    let (p, n) = taxel_world(id);
    let c = p + n * (0.03 - 0.002);
    let b = SceneBox {
        name: "b".into(),
        center: [c.x, c.y, c.z],
        half_extents: [0.03; 3],
        rpy: [0.0; 3],
        stiffness: 1000.0,
    };
    let s = sim(vec![b], quiet());
    let raw = s.tactile().unwrap().data;
    assert!(raw[id] > 10000 + 1000, "{}", raw[id]);
    for f in cal.patches()[0].taxels.clone() {
        assert_eq!(raw[f], 10000, "forearm taxel {f}");
    }
    let gt = s.ground_truth();
    assert!(gt.link_in_contact(s.model().link_index("panda_hand").unwrap()));
}

#[test]
fn scene_start_poses_are_near_right_left_and_between_the_columns() {
    let sc = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let m = model();
    let column = |name: &str| {
        let b = sc.boxes.iter().find(|b| b.name == name).unwrap();
        (
            box_iso(b.center, b.rpy),
            Cuboid::new(Vector3::from(b.half_extents)),
        )
    };
    let (right, left) = (column("right_column"), column("left_column"));
    // From the ring's circle (its centre on the upper-arm axis less the ring
    // radius): the scene's starts are placed around the arm, not around how
    // each sensor sits on the shell (`layout::ring_mount`).
    let l3 = m.link_index("panda_link3").unwrap();
    let ring_distance = |s: &Simulator, c: &(Isometry3<f64>, Cuboid)| {
        let centre = s.kinematics().frames()[l3] * Point3::new(0.0, 0.0, crate::layout::RING_Z);
        c.1.distance_to_point(&c.0, &centre, true) - crate::layout::RING_RADIUS
    };
    let mut d = vec![];
    for name in ["right", "left", "middle"] {
        let k = sc.start_index(name).unwrap();
        let s = Simulator::new(m.clone(), sc.clone(), None, Some(tof_cal(&m)), k, quiet()).unwrap();
        d.push((ring_distance(&s, &right), ring_distance(&s, &left)));
    }
    assert!(d[0].0 < d[0].1 - 0.02, "right start: {:?}", d[0]);
    assert!(d[1].1 < d[1].0 - 0.02, "left start: {:?}", d[1]);
    assert!((d[2].0 - d[2].1).abs() < 0.01, "middle start: {:?}", d[2]);
    // The paper's start sees an obstacle ≈ 0.2 m from the elbow: inside d̄ = 0.3 m.
    for (r, l) in &d {
        assert!(r.min(*l) < 0.3 && r.min(*l) > 0.05, "{d:?}");
    }
}

#[test]
fn one_subray_per_zone_is_the_perception_zone_direction() {
    let m = model();
    let cal = tof_cal(&m);
    let t = Simulator::build_tof(&cal, m.link_names().len(), 1).unwrap();
    let s = &cal.sensors()[0];
    for i in 0..s.zones {
        for j in 0..s.zones {
            let d = t.dirs[t.mounts[0].dirs.start + zone(s.zones, i, j)];
            let z = priostack_engine::perception::tof::zone_direction(s.zones, s.fov_deg, i, j);
            assert!((d - z).norm() < 1e-12, "({i},{j})");
        }
    }
}

/// A box pressed `depth` deep into the skin at forearm taxel 300 (as in
/// `pressing_the_forearm_into_a_box_raises_nearby_taxels`), compliance `b`,
/// on the capsule arm (the skin lies `SKIN_OFFSET` outside its capsules).
fn forearm_press(depth: f64, b: f64) -> Simulator {
    let (p, n) = taxel_world(300);
    let c = p + n * (0.05 - depth);
    let bx = SceneBox {
        name: "b".into(),
        center: [c.x, c.y, c.z],
        half_extents: [0.02, 0.02, 0.05],
        rpy: box_facing("b", p, -n, -depth, [0.02, 0.02, 0.05]).rpy,
        stiffness: 1000.0,
    };
    capsule_sim(
        vec![bx],
        SimConfig {
            joint_damping: b,
            ..quiet()
        },
    )
}

/// Capsule penetration after `steps` steps at rest (zero command).
fn settle(s: &mut Simulator, steps: usize) -> f64 {
    let zero = [0.0; 7];
    for _ in 0..steps {
        s.step(&zero);
    }
    s.ground_truth().max_body_penetration
}

#[test]
fn a_box_pressed_into_the_forearm_pushes_the_arm_out() {
    // 12 mm into the skin: 8 mm into the forearm capsule.
    let depth = 0.012;
    let initial = forearm_press(depth, f64::INFINITY)
        .ground_truth()
        .max_body_penetration;
    assert!((initial - (depth - crate::layout::SKIN_OFFSET)).abs() < 1e-6);

    // Kinematic arm: nothing moves, the penetration stays.
    let mut rigid = forearm_press(depth, f64::INFINITY);
    assert!(!rigid.compliant());
    assert_eq!(settle(&mut rigid, 200), initial);
    assert_eq!(rigid.q(), &Q0[..]);
    assert!(rigid.contact_torque().iter().all(|&t| t == 0.0));

    // Compliant arm: pushed out, faster the softer the joints.
    let mut after = vec![];
    for b in [200.0, 50.0, 20.0] {
        let mut s = forearm_press(depth, b);
        assert!(s.compliant());
        let d50 = settle(&mut s, 50);
        // The first step applied the contact torque of the start pose.
        let tau = s.contact_torque();
        assert!(tau.iter().any(|t| t.abs() > 0.1), "b {b}: {tau:?}");
        let d = settle(&mut s, 150);
        assert!(d50 < initial, "b {b}: {d50} not below {initial}");
        assert!(d <= d50, "b {b}: penetration grew back {d50} → {d}");
        after.push(d);
    }
    assert!(after[0] > after[1] && after[1] > after[2], "{after:?}");
    // b = 20 N·m·s/rad: the 8 mm capsule penetration is gone within 0.2 s.
    assert!(after[2] < 0.2 * initial, "{after:?}");
}

#[test]
fn contact_torque_is_the_jacobian_transpose_of_the_box_force() {
    // Virtual work: a small joint motion δq along the contact torque τ changes the
    // elastic energy Σ k·d²/2 by −τ·δq (f = k·d pushes along the outward normal).
    // Only the capsule is compared here (no skin), where the energy is exact.
    let m = capsule_model();
    let mut k = Kinematics::new(&m);
    k.update(&m, &Q0);
    let l3 = m.link_index("panda_link3").unwrap();
    let c = k.frames()[l3] * Point3::new(0.05, 0.0, -0.145);
    let b = SceneBox {
        name: "b".into(),
        center: [c.x, c.y, c.z],
        half_extents: [0.03, 0.03, 0.03],
        rpy: [0.0; 3],
        stiffness: 1000.0,
    };
    let make = |q: &[f64]| {
        let mut sc = scene(vec![b.clone()]);
        sc.starts[0].q = q.to_vec();
        let cfg = SimConfig {
            joint_damping: 1e12,
            ..quiet()
        };
        Simulator::new(m.clone(), sc, None, None, 0, cfg).unwrap()
    };
    let mut s = make(&Q0);
    let d0 = s.ground_truth().max_body_penetration;
    assert!(d0 > 0.005, "{d0}");
    // Stepping with b = 1e12 moves q by ~1e-15: τ is that of Q0.
    s.step(&[0.0; 7]);
    let tau = s.contact_torque().to_vec();
    let norm = tau.iter().map(|t| t * t).sum::<f64>().sqrt();
    assert!(norm > 1.0, "{tau:?}");
    let h = 1e-5;
    let q1: Vec<f64> = Q0.iter().zip(&tau).map(|(q, t)| q + h * t / norm).collect();
    let d1 = make(&q1).ground_truth().max_body_penetration;
    let de = 500.0 * (d1 * d1 - d0 * d0);
    let predicted = -norm * h;
    assert!(
        (de - predicted).abs() < 0.02 * predicted.abs(),
        "energy change {de}, −τ·δq {predicted}"
    );
}

#[test]
fn joint_damping_must_be_positive() {
    for b in [0.0, -1.0, f64::NAN] {
        let cfg = SimConfig {
            joint_damping: b,
            ..quiet()
        };
        assert!(Simulator::new(model(), scene(vec![]), None, None, 0, cfg).is_err());
    }
}
