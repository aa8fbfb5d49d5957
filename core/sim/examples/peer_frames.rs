//! Records a lockstep run of a stack for the Python peer comparison in
//! `benches/peers/`: the robot model and sensor set-up as the runtime sees it,
//! and per cycle the inputs (q, new skin and ToF frames) with the runtime's
//! outputs (contacts, ToF points and DBSCAN labels, obstacles, the command)
//! and its stage times, as one JSON file.
//!
//! Cycles before `FROM` are run but stored only as (t, q) so the peer can
//! replay the trajectory task's phase machine; the first stored cycle carries
//! the latest frame of each input with the q at which it arrived, and the
//! command of the cycle before (the saturator's state).
//!
//! `cargo run --release -p priostack-sim --example peer_frames -- OUT.json [FROM] [TO] [STACK]`

use priostack_engine::perception::CalibrationFile;
use std::path::{Path, PathBuf};

use priostack_engine::config::{InputKind, PerceptionSection, Stack};
use priostack_engine::cycle::{Runtime, Stage};
use priostack_engine::perception::{SkinCalibration, TofCalibration};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use serde_json::{Value, json};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn plugin_dirs() -> Vec<PathBuf> {
    let exe = std::env::current_exe().expect("exe");
    let dir = exe.parent().expect("examples dir").to_path_buf();
    let profile = dir.parent().expect("profile dir").to_path_buf();
    vec![profile.join("deps"), profile]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .ok_or("usage: peer_frames OUT.json [FROM] [TO] [STACK]")?;
    let from: f64 = args.get(2).map_or(Ok(120.0), |s| s.parse())?;
    let seconds: f64 = args.get(3).map_or(Ok(135.0), |s| s.parse())?;
    let stack_rel = args
        .get(4)
        .cloned()
        .unwrap_or_else(|| "configs/stacks/proxy_tact.toml".into());
    let stack_path = repo(&stack_rel);
    let mut stack = Stack::load(&stack_path)?;
    for d in plugin_dirs().into_iter().rev() {
        stack.plugin_path.insert(0, d);
    }
    let rt = Runtime::new(stack)?;
    let model = rt.model().clone();
    let link = |n: &str| model.link_index(n);

    let mut header = serde_json::Map::new();
    header.insert("stack".into(), json!(stack_rel));
    header.insert(
        "urdf".into(),
        json!(rt.stack().robot.urdf.display().to_string()),
    );
    header.insert("link_names".into(), json!(model.link_names()));
    header.insert("tip".into(), json!(model.tip()));
    header.insert("dt".into(), json!(rt.dt()));
    let cc = rt.composer_config();
    header.insert(
        "composer".into(),
        json!({"damping": cc.damping, "sigma_threshold": cc.sigma_threshold,
               "projector": format!("{:?}", cc.projector)}),
    );
    let l = rt.limits();
    header.insert(
        "limits".into(),
        json!({"q_min": l.q_min, "q_max": l.q_max, "qd_max": l.qd_max, "qdd_max": l.qdd_max,
               "margin": l.margin, "gain": l.gain}),
    );
    // The self filter's geometry, as the runtime uses it (README, "Robots").
    let body = rt.body();
    header.insert(
        "capsules".into(),
        Value::Array(
            body.capsules
                .iter()
                .map(|c| json!({"link": c.link, "a": [c.a.x, c.a.y, c.a.z], "b": [c.b.x, c.b.y, c.b.z], "radius": c.radius}))
                .collect(),
        ),
    );
    header.insert(
        "hulls".into(),
        Value::Array(
            body.hulls
                .iter()
                .map(|h| {
                    let (c, inner) = h.inner_ball();
                    let (_, outer) = h.bounding_sphere();
                    json!({"link": h.link, "center": [c.x, c.y, c.z], "inner": inner, "outer": outer,
                           "planes": h.planes().iter().map(|(n, d)| [n.x, n.y, n.z, *d]).collect::<Vec<_>>()})
                })
                .collect(),
        ),
    );
    let kinds: Vec<InputKind> = rt.input_kinds().collect();
    let names: Vec<String> = rt.input_names().map(str::to_owned).collect();
    let mut inputs = Vec::new();
    for (i, (name, kind)) in names.iter().zip(&kinds).enumerate() {
        let section = &rt.stack().inputs[name];
        let mut v = json!({"index": i, "name": name, "kind": format!("{kind:?}"),
                           "max_age": section.max_age_ms * 1e-3,
                           "on_stale": format!("{:?}", section.on_stale)});
        let calib = section.calibration.as_ref();
        match (kind, rt.stack().perception.get(name), calib) {
            (InputKind::Tactile, Some(PerceptionSection::Tactile(p)), Some(path)) => {
                let c = SkinCalibration::load(path, &link)?;
                v["threshold"] = json!(p.threshold);
                v["min_taxels"] = json!(p.min_taxels);
                v["baseline"] = json!(c.baseline());
                v["min_raw"] = json!(c.min_raw());
                v["max_raw"] = json!(c.max_raw());
                v["taxels"] = Value::Array(
                    c.taxels()
                        .iter()
                        .enumerate()
                        .map(|(k, t)| {
                            json!({"link": t.link,
                                   "position": [t.position.x, t.position.y, t.position.z],
                                   "normal": [t.normal.x, t.normal.y, t.normal.z],
                                   "neighbours": c.neighbours(k)})
                        })
                        .collect(),
                );
            }
            (InputKind::Tof, Some(PerceptionSection::Tof(p)), Some(path)) => {
                let c = TofCalibration::load(path, &link)?;
                v["max_distance"] = json!(p.max_distance);
                v["eps"] = json!(p.eps);
                v["min_points"] = json!(p.min_points);
                v["self_filter_margin"] = json!(p.self_filter_margin);
                v["sensors"] = Value::Array(
                    c.sensors()
                        .iter()
                        .map(|s| {
                            let t = s.pose.translation.vector;
                            let r = s.pose.rotation.to_rotation_matrix();
                            let m = r.matrix();
                            let rot: Vec<f64> =
                                (0..3).flat_map(|i| (0..3).map(move |j| m[(i, j)])).collect();
                            json!({"link": s.link, "position": [t.x, t.y, t.z], "rotation": rot,
                                   "zones": s.zones, "fov_deg": s.fov_deg, "max_range": s.max_range})
                        })
                        .collect(),
                );
            }
            _ => {}
        }
        inputs.push(v);
    }
    header.insert("inputs".into(), Value::Array(inputs));

    let scene = Scene::load(&repo("configs/scenes/pick_place.toml"))?;
    let config = SimConfig {
        seed: 1,
        dt: rt.dt(),
        ..SimConfig::default()
    };
    let mut ls = Lockstep::new(rt, scene, 0, config)?;
    let mut cycles = Vec::new();
    let mut prefix = Vec::new();
    let mut latest: Vec<Option<Value>> = vec![None; kinds.len()];
    let mut qdot_prev = vec![0.0; model.dof()];
    let mut last_seq: Vec<Option<u64>> = vec![None; kinds.len()];
    let (mut contact_cycles, mut obstacle_cycles) = (0, 0);
    while ls.sim.time() < seconds {
        let t = ls.sim.time();
        let q = ls.sim.q().to_vec();
        let mut frames = Vec::new();
        for (i, kind) in kinds.iter().enumerate() {
            let f = match kind {
                InputKind::Tactile => ls.sim.tactile().and_then(|s| {
                    (last_seq[i] != Some(s.sequence)).then(|| {
                        last_seq[i] = Some(s.sequence);
                        json!({"input": i, "seq": s.sequence, "stamp": s.stamp, "raw": s.data})
                    })
                }),
                InputKind::Tof => ls.sim.tof().and_then(|s| {
                    (last_seq[i] != Some(s.sequence)).then(|| {
                        last_seq[i] = Some(s.sequence);
                        json!({"input": i, "seq": s.sequence, "stamp": s.stamp,
                               "d": s.distance_mm, "status": s.status})
                    })
                }),
                _ => None,
            };
            frames.extend(f);
        }
        for f in &frames {
            let i = f["input"].as_u64().unwrap_or(0) as usize;
            let mut f = f.clone();
            f["q_arrival"] = json!(q);
            latest[i] = Some(f);
        }
        ls.control()?;
        let rt = &ls.runtime;
        if t < from {
            prefix.push(json!([t, q]));
            qdot_prev.copy_from_slice(rt.command());
            ls.actuate();
            continue;
        }
        let first = cycles.is_empty();
        // The first stored cycle replays the latest frame of every input.
        let frames: Vec<Value> = if first {
            latest
                .iter()
                .flatten()
                .map(|f| {
                    let mut f = f.clone();
                    let new = frames.iter().any(|g| g["input"] == f["input"]);
                    f["replayed"] = json!(!new);
                    f
                })
                .collect()
        } else {
            frames
        };
        let mut outputs = Vec::new();
        for f in &frames {
            let i = f["input"].as_u64().unwrap_or(0) as usize;
            match kinds[i] {
                InputKind::Tactile => outputs.push(json!({"input": i, "contacts":
                    rt.contacts(i).iter().map(|c| json!({"link": c.link, "taxels": c.taxels,
                        "point": c.point, "normal": c.normal, "force": c.force})).collect::<Vec<_>>()})),
                InputKind::Tof => {
                    let (points, labels) = rt.tof_clusters(i);
                    outputs.push(json!({"input": i,
                        "points": points.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
                        "labels": labels,
                        "obstacles": rt.obstacles(i).iter().map(|o| json!({"sensor": o.sensor,
                            "sensor_link": o.sensor_link, "centroid": o.centroid,
                            "sensor_position": o.sensor_position, "distance": o.distance,
                            "points": o.points})).collect::<Vec<_>>()}))
                }
                _ => {}
            }
        }
        for (i, kind) in kinds.iter().enumerate() {
            match kind {
                InputKind::Tactile => contact_cycles += usize::from(!rt.contacts(i).is_empty()),
                InputKind::Tof => obstacle_cycles += usize::from(!rt.obstacles(i).is_empty()),
                _ => {}
            }
        }
        let stages: serde_json::Map<String, Value> = Stage::ALL
            .iter()
            .map(|s| (s.name().to_owned(), json!(rt.stage_ns().get(*s))))
            .collect();
        let reports: Vec<Value> = rt
            .task_reports()
            .map(|r| json!({"ran": r.ran, "rows": r.rows}))
            .collect();
        cycles.push(json!({"t": t, "q": q, "frames": frames, "outputs": outputs,
            "qdot": rt.command(), "status": format!("{:?}", rt.status()),
            "tasks": reports, "cycle_ns": rt.last_cycle_ns(), "stage_ns": stages,
            "task_ns": (0..rt.task_names().count()).map(|k| rt.task_ns(k)).collect::<Vec<_>>()}));
        ls.actuate();
    }
    header.insert(
        "task_names".into(),
        json!(ls.runtime.task_names().collect::<Vec<_>>()),
    );
    let n = cycles.len();
    header.insert("from".into(), json!(from));
    header.insert("prefix".into(), Value::Array(prefix));
    header.insert("qdot_prev".into(), json!(qdot_prev));
    header.insert("cycles".into(), Value::Array(cycles));
    std::fs::write(out, serde_json::to_string(&Value::Object(header))?)?;
    eprintln!(
        "wrote {out}: {n} cycles, {contact_cycles} with contacts, {obstacle_cycles} with obstacles"
    );
    Ok(())
}
