//! The view of a real Proxy-Tact run (lockstep on the built-in simulator),
//! decoded back from what a sink received: the transforms compose to the
//! chain's forward kinematics, the point clouds have the documented layout
//! and the snapshot's fates, and every obstacle and contact of the snapshot
//! is an entity where the snapshot put it.

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, PointCloud, SceneUpdate};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use priostack_engine::config::Stack;
use priostack_engine::cycle::Runtime;
use priostack_engine::monitor::{CycleTimes, Names, Snapshot};
use priostack_engine::perception::ZoneFate;
use priostack_engine::robot::Kinematics;
use priostack_foxglove::{RecordOut, RecordSink, Statics, View, ViewBox};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    let lib = format!(
        "{}contact{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    [deps.clone(), deps.parent().unwrap().to_path_buf()]
        .into_iter()
        .find(|d| d.join(&lib).is_file())
        .expect("plugin cdylibs built next to the test")
}

#[derive(Default)]
struct Collected {
    channels: BTreeMap<String, (String, String)>,
    messages: Vec<(String, u64, Vec<u8>)>,
}

struct Memory(Arc<Mutex<Collected>>);

impl RecordOut for Memory {
    fn channel(&self, topic: &str, encoding: &str, schema: (&str, &str, &[u8])) {
        assert!(!schema.2.is_empty(), "{topic} has a schema");
        self.0
            .lock()
            .unwrap()
            .channels
            .insert(topic.into(), (encoding.into(), schema.0.into()));
    }
    fn message(&self, topic: &str, log_time: u64, data: &[u8]) {
        self.0
            .lock()
            .unwrap()
            .messages
            .push((topic.into(), log_time, data.to_vec()));
    }
}

fn iso(t: &foxglove::messages::FrameTransform) -> Isometry3<f64> {
    let (p, r) = (t.translation.unwrap(), t.rotation.unwrap());
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::new_unchecked(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

#[test]
fn a_proxy_tact_run_seen_through_a_sink() {
    let (obstacles, _) = check_run("configs/stacks/proxy_tact.toml", 40.0);
    assert!(obstacles > 10, "{obstacles} snapshots with obstacles");
}

#[test]
fn a_tact_run_has_an_arrow_per_contact() {
    let (_, contacts) = check_run("configs/stacks/tact.toml", 100.0);
    assert!(contacts > 10, "{contacts} snapshots with contacts");
}

/// Run `stack` from the scene's start 2 for `seconds` with a view into
/// memory, check every message against its snapshot, and return the
/// snapshots with obstacles and with contacts.
fn check_run(stack: &str, seconds: f64) -> (usize, usize) {
    let mut stack = Stack::load(&repo(stack)).unwrap();
    stack.plugin_path.insert(0, plugin_dir());
    let rt = Runtime::new(stack).unwrap();
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let boxes: Vec<ViewBox> = scene
        .boxes
        .iter()
        .map(|b| ViewBox::from_rpy(&b.name, b.center, b.half_extents, b.rpy))
        .collect();
    let n_boxes = boxes.len();
    let has_tof = rt.input_index("tof").is_some();
    let sensors = rt.input_index("tof").map_or(0, |i| rt.tof_mounts(i).len());
    assert!(!has_tof || sensors > 1, "the ring has sensors");
    let statics = Statics::of_runtime(&rt).with_boxes(boxes);
    let collected = Arc::new(Mutex::new(Collected::default()));
    let mut view = View::new(statics);
    view.add_sink(RecordSink::new(Box::new(Memory(collected.clone()))));
    let mut ls = Lockstep::new(rt, scene, 1, SimConfig::default()).unwrap();
    let names = Names::of(&ls.runtime);
    let mut snap = Snapshot::for_runtime(&ls.runtime);
    let model = ls.runtime.model().clone();
    let mut kin = Kinematics::new(&model);
    // Every 33rd cycle (30 Hz at 1 kHz).
    let mut snaps: BTreeMap<u64, Snapshot> = BTreeMap::new();
    let (mut with_obstacles, mut with_contacts) = (0, 0);
    while ls.sim.time() < seconds {
        ls.step().unwrap();
        if !ls.runtime.cycles().is_multiple_of(33) {
            continue;
        }
        snap.fill(&ls.runtime, ls.sim.q(), CycleTimes::default());
        view.publish_snapshot(&snap, &names);
        with_obstacles += usize::from(!snap.obstacles.is_empty());
        with_contacts += usize::from(!snap.contacts.is_empty());
        snaps.insert((snap.time * 1e9).round() as u64, snap.clone());
    }
    let c = collected.lock().unwrap();
    let tof_topic = has_tof.then_some(("/priostack/tof/tof", "foxglove.PointCloud"));
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/priostack/obstacles", "foxglove.SceneUpdate"),
        ("/priostack/contacts", "foxglove.SceneUpdate"),
        ("/priostack/body", "foxglove.SceneUpdate"),
        ("/priostack/scene", "foxglove.SceneUpdate"),
    ]
    .into_iter()
    .chain(tof_topic)
    {
        assert_eq!(
            c.channels.get(topic),
            Some(&("protobuf".into(), schema.into())),
            "{topic}: {:?}",
            c.channels.keys().collect::<Vec<_>>()
        );
    }
    for topic in [
        "/robot_description",
        "/priostack/monitor",
        "/priostack/task/contact",
        "/priostack/age/skin",
    ] {
        assert_eq!(
            c.channels.get(topic).map(|e| e.0.as_str()),
            Some("json"),
            "{topic}"
        );
    }
    let (mut tf_checked, mut clouds, mut obstacle_entities, mut arrows) = (0, 0, 0, 0);
    for (topic, t, data) in &c.messages {
        // Statics too go out at a snapshot's time (the first one's).
        let snap = snaps
            .get(t)
            .unwrap_or_else(|| panic!("{topic} at {t} ns matches no snapshot"));
        match topic.as_str() {
            "/tf" => {
                let msg = FrameTransforms::decode(&data[..]).unwrap();
                kin.update(&model, &snap.q);
                let mut world: BTreeMap<String, Isometry3<f64>> = BTreeMap::new();
                world.insert(model.link_names()[0].clone(), Isometry3::identity());
                for tr in &msg.transforms {
                    let parent = world
                        .get(&tr.parent_frame_id)
                        .unwrap_or_else(|| panic!("{} before its parent", tr.child_frame_id));
                    let w = parent * iso(tr);
                    world.insert(tr.child_frame_id.clone(), w);
                }
                for (l, name) in model.link_names().iter().enumerate() {
                    let (a, b) = (
                        world[name].to_homogeneous(),
                        kin.frames()[l].to_homogeneous(),
                    );
                    let err = (a - b).abs().max();
                    assert!(err < 1e-12, "{name} at {t} ns: {err}");
                }
                for s in 0..sensors {
                    assert!(
                        world.contains_key(&format!("tof/tof/{s}")),
                        "ToF sensor {s}"
                    );
                }
                tf_checked += 1;
            }
            "/priostack/tof/tof" => {
                let msg = PointCloud::decode(&data[..]).unwrap();
                assert_eq!(msg.point_stride, 17);
                let names: Vec<_> = msg
                    .fields
                    .iter()
                    .map(|f| (f.name.as_str(), f.offset))
                    .collect();
                assert_eq!(
                    names,
                    [
                        ("x", 0),
                        ("y", 4),
                        ("z", 8),
                        ("red", 12),
                        ("green", 13),
                        ("blue", 14),
                        ("alpha", 15),
                        ("fate", 16)
                    ]
                );
                let points: Vec<_> = msg
                    .data
                    .chunks(17)
                    .map(|p| {
                        let f = |o: usize| f32::from_le_bytes(p[o..o + 4].try_into().unwrap());
                        (Point3::new(f(0), f(4), f(8)), p[16])
                    })
                    .collect();
                assert_eq!(points.len(), snap.tof_points.len());
                for (got, want) in points.iter().zip(&snap.tof_points) {
                    assert_eq!(got.1, want.fate as u8);
                    let w = Point3::new(
                        want.point[0] as f32,
                        want.point[1] as f32,
                        want.point[2] as f32,
                    );
                    assert_eq!(got.0, w);
                }
                clouds += 1;
            }
            "/priostack/obstacles" => {
                let msg = SceneUpdate::decode(&data[..]).unwrap();
                assert_eq!(msg.deletions.len(), 1, "replaces the last frame's");
                assert_eq!(msg.entities.len(), snap.obstacles.len());
                for (e, (_, o)) in msg.entities.iter().zip(&snap.obstacles) {
                    // The cube spans the cluster, so it holds its centroid.
                    let cube = &e.cubes[0];
                    let (p, s) = (cube.pose.unwrap().position.unwrap(), cube.size.unwrap());
                    for (k, (c, (m, h))) in o
                        .centroid
                        .iter()
                        .zip([(p.x, s.x), (p.y, s.y), (p.z, s.z)])
                        .enumerate()
                    {
                        assert!(
                            (c - m).abs() <= h / 2.0 + 1e-9,
                            "axis {k}: {c} outside {m}±{}",
                            h / 2.0
                        );
                    }
                    let d = Vector3::from(o.distance).norm();
                    assert_eq!(e.texts[0].text, format!("{d:.3} m"));
                }
                obstacle_entities += msg.entities.len();
            }
            "/priostack/contacts" => {
                let msg = SceneUpdate::decode(&data[..]).unwrap();
                assert_eq!(msg.entities.len(), snap.contacts.len());
                for (e, (_, ct)) in msg.entities.iter().zip(&snap.contacts) {
                    let a = &e.arrows[0];
                    let pose = a.pose.unwrap();
                    let (p, q) = (pose.position.unwrap(), pose.orientation.unwrap());
                    let rot = UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z));
                    let head = Point3::new(p.x, p.y, p.z)
                        + rot * Vector3::x() * (a.shaft_length + a.head_length);
                    assert!(
                        (head - Point3::from(ct.point)).norm() < 1e-9,
                        "arrow ends at the contact"
                    );
                    let into = rot * Vector3::x();
                    assert!(
                        (into + Vector3::from(ct.normal).normalize()).norm() < 1e-9,
                        "points along −normal"
                    );
                }
                arrows += msg.entities.len();
            }
            "/priostack/body" => {
                let msg = SceneUpdate::decode(&data[..]).unwrap();
                let body = ls.runtime.body();
                assert_eq!(msg.entities.len(), body.capsules.len() + body.hulls.len());
                for e in &msg.entities {
                    assert!(model.link_index(&e.frame_id).is_some(), "{}", e.frame_id);
                }
            }
            "/priostack/scene" => {
                let msg = SceneUpdate::decode(&data[..]).unwrap();
                assert_eq!(msg.entities.len(), n_boxes);
            }
            "/priostack/task/contact" => {
                let v: serde_json::Value = serde_json::from_slice(data).unwrap();
                assert_eq!(v["priority"], 1);
                assert!((v["time"].as_f64().unwrap() - snap.time).abs() < 1e-12);
            }
            _ => {}
        }
    }
    assert_eq!(tf_checked, snaps.len(), "one /tf per snapshot");
    assert_eq!(clouds, if has_tof { snaps.len() } else { 0 });
    let obstacles: usize = snaps.values().map(|s| s.obstacles.len()).sum();
    assert_eq!(obstacle_entities, obstacles, "one entity per obstacle");
    let contacts: usize = snaps.values().map(|s| s.contacts.len()).sum();
    assert_eq!(arrows, contacts, "one arrow per contact");
    // Every fate the run produced went out: at least kept and beyond.
    let fates: std::collections::BTreeSet<u8> = snaps
        .values()
        .flat_map(|s| s.tof_points.iter().map(|p| p.fate as u8))
        .collect();
    assert!(
        !has_tof
            || fates.contains(&(ZoneFate::Obstacle as u8))
                && fates.contains(&(ZoneFate::Beyond as u8)),
        "{fates:?}"
    );
    println!(
        "{} snapshots: {with_obstacles} with obstacles, {with_contacts} with contacts; {} messages",
        snaps.len(),
        c.messages.len()
    );
    (with_obstacles, with_contacts)
}
