//! Perception cost and its scaling: skin → contacts at 1190 (the shipped Panda
//! skin), ~12k and ~120k taxels (the same skin replicated 10× and 100×, with
//! the same contact pattern on every copy, so density and contacts per taxel
//! stay the same); ToF → obstacles (points, d̄ and self filter, DBSCAN,
//! centroids and nearest sensors) at 512 (the shipped ring of 8 sensors),
//! ~5k and ~50k zones (rings repeated along the upper arm, same view per
//! sensor); DBSCAN alone on those clouds, and the grid DBSCAN against a
//! brute-force O(n²) DBSCAN at 512 points (same labels, checked).
//!
//! Run with `cargo bench -p priostack-engine --bench perception`.

use priostack_perception::CalibrationFile;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use priostack_perception::{
    ContactExtractor, Dbscan, ObstacleExtractor, SkinCalibration, SkinParams, TactileFrameRef,
    TofCalibration, TofFrameRef, TofParams,
};
use priostack_robot::{Kinematics, RobotModel};

const Q: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn model() -> RobotModel {
    RobotModel::from_urdf_file(
        &repo("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .expect("panda urdf")
}

/// The shipped skin file with its patches repeated `copies` times (ids and
/// neighbour ids shifted per copy).
fn replicated_skin(copies: usize) -> String {
    let text = std::fs::read_to_string(repo("configs/skins/panda.toml")).expect("skin file");
    if copies == 1 {
        return text;
    }
    let mut doc: toml::Table = toml::from_str(&text).expect("skin toml");
    let patches = doc["patch"].as_array().expect("patches").clone();
    let per_copy: i64 = patches
        .iter()
        .map(|p| p["taxels"].as_array().unwrap().len() as i64)
        .sum();
    let mut out = Vec::new();
    for k in 0..copies as i64 {
        for p in &patches {
            let mut p = p.as_table().unwrap().clone();
            let name = format!("{}_{k}", p["name"].as_str().unwrap());
            p.insert("name".into(), name.into());
            let shift =
                |v: &toml::Value| toml::Value::Integer(v.as_integer().unwrap() + k * per_copy);
            let taxels: Vec<toml::Value> = p["taxels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| {
                    let mut t = t.as_table().unwrap().clone();
                    t.insert("id".into(), shift(&t["id"]));
                    let nb: Vec<toml::Value> = t["neighbours"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(shift)
                        .collect();
                    t.insert("neighbours".into(), nb.into());
                    toml::Value::Table(t)
                })
                .collect();
            p.insert("taxels".into(), taxels.into());
            out.push(toml::Value::Table(p));
        }
    }
    doc.insert("patch".into(), out.into());
    toml::to_string(&doc).expect("serialise skin")
}

/// A frame with four contacts per 1190 taxels: seeds and their neighbours up
/// to two hops, raw counts falling with the hop.
fn skin_frame(calib: &SkinCalibration, copies: usize) -> Vec<u16> {
    let base = calib.baseline();
    let per_copy = calib.len() / copies;
    let mut raw = vec![base; calib.len()];
    for k in 0..copies {
        for seed in [100, 400, 700, 1000] {
            let seed = k * per_copy + seed % per_copy;
            let mut frontier = vec![seed];
            for hop in 0..3u16 {
                let mut next = Vec::new();
                for &t in &frontier {
                    if raw[t] == base {
                        raw[t] = base + 900 - 250 * hop;
                        next.extend(calib.neighbours(t).iter().map(|&x| x as usize));
                    }
                }
                frontier = next;
            }
        }
    }
    raw
}

/// The shipped ring repeated in `rings` rings 0.4 m apart along the upper arm.
fn ring_calibration(rings: usize) -> String {
    let text = std::fs::read_to_string(repo("configs/sensors/tof_ring.toml")).expect("tof file");
    let mut doc: toml::Table = toml::from_str(&text).expect("tof toml");
    let sensors = doc["tof"].as_array().expect("sensors").clone();
    let mut out = Vec::new();
    for r in 0..rings {
        for s in &sensors {
            let mut s = s.as_table().unwrap().clone();
            let name = format!("{}_{r}", s["name"].as_str().unwrap());
            s.insert("name".into(), name.into());
            let mut pos: Vec<f64> = s["position"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().unwrap())
                .collect();
            pos[2] -= 0.4 * r as f64;
            s.insert("position".into(), pos.into());
            out.push(toml::Value::Table(s));
        }
    }
    doc.insert("tof".into(), out.into());
    toml::to_string(&doc).expect("serialise tof")
}

/// Every other sensor sees a wall 0.15 m away in all but a few zones; the
/// rest see nothing within d̄ (2 m).
fn tof_frame(calib: &TofCalibration) -> (Vec<u16>, Vec<u8>) {
    let total = calib.total_zones();
    let mut d = vec![2000u16; total];
    let mut st = vec![5u8; total];
    for (s, _) in calib.sensors().iter().enumerate() {
        for z in calib.zone_offset(s)..calib.zone_offset(s + 1) {
            if s % 2 == 0 {
                d[z] = 150 + (z % 7) as u16;
            }
            if z % 11 == 0 {
                st[z] = 255;
            }
        }
    }
    (d, st)
}

/// Textbook O(n²) DBSCAN with the same semantics as the grid version.
fn brute_dbscan(points: &[Point3<f64>], eps: f64, min_points: usize, labels: &mut [i32]) -> usize {
    let n = points.len();
    let eps2 = eps * eps;
    labels.fill(-2);
    let neighbours = |i: usize, out: &mut Vec<usize>| {
        out.clear();
        for j in 0..n {
            if (points[i] - points[j]).norm_squared() <= eps2 {
                out.push(j);
            }
        }
    };
    let (mut nb, mut nb2) = (Vec::new(), Vec::new());
    let mut clusters = 0;
    for i in 0..n {
        if labels[i] != -2 {
            continue;
        }
        neighbours(i, &mut nb);
        if nb.len() < min_points {
            labels[i] = -1;
            continue;
        }
        let c = clusters as i32;
        clusters += 1;
        labels[i] = c;
        let mut queue: Vec<usize> = nb.clone();
        let mut head = 0;
        while head < queue.len() {
            let j = queue[head];
            head += 1;
            if labels[j] == -1 {
                labels[j] = c;
            }
            if labels[j] != -2 {
                continue;
            }
            labels[j] = c;
            neighbours(j, &mut nb2);
            if nb2.len() >= min_points {
                queue.extend_from_slice(&nb2);
            }
        }
    }
    clusters
}

fn skin(c: &mut Criterion) {
    let model = model();
    let mut kin = Kinematics::new(&model);
    kin.update(&model, &Q);
    let link = |name: &str| model.link_index(name);
    let mut g = c.benchmark_group("skin_contacts");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300))
        .sample_size(20);
    for copies in [1usize, 10, 100] {
        let calib = SkinCalibration::from_str(&replicated_skin(copies), Path::new("skin"), &link)
            .expect("skin calibration");
        let raw = skin_frame(&calib, copies);
        let mut ex = ContactExtractor::new(&calib, SkinParams::default());
        let mut out = ex.new_output();
        let found = ex
            .process(TactileFrameRef { raw: &raw }, kin.frames(), &mut out)
            .expect("skin frame");
        assert_eq!(found, 4 * copies, "four contacts per copy");
        g.bench_with_input(
            BenchmarkId::from_parameter(calib.len()),
            &calib.len(),
            |b, _| {
                b.iter(|| {
                    ex.process(
                        TactileFrameRef {
                            raw: black_box(&raw),
                        },
                        kin.frames(),
                        &mut out,
                    )
                    .expect("skin frame")
                })
            },
        );
    }
    g.finish();
}

fn tof(c: &mut Criterion) {
    let model = model();
    // The Panda's collision meshes (convex hulls), as the runtime uses them.
    let body = model
        .body(&priostack_robot::MeshSearch::default())
        .expect("panda collision meshes");
    let mut kin = Kinematics::new(&model);
    kin.update(&model, &Q);
    let link = |name: &str| model.link_index(name);
    let params = TofParams::default();
    let mut clouds = Vec::new();
    let mut g = c.benchmark_group("tof_obstacles");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300))
        .sample_size(20);
    for rings in [1usize, 10, 98] {
        let calib = TofCalibration::from_str(&ring_calibration(rings), Path::new("tof"), &link)
            .expect("tof calibration");
        let (d, st) = tof_frame(&calib);
        let mut ex = ObstacleExtractor::new(&calib, params);
        let mut out = ex.new_output();
        let frame = TofFrameRef {
            distance_mm: &d,
            status: &st,
        };
        let found = ex
            .process(frame, kin.frames(), &body, &mut out)
            .expect("tof frame");
        assert!(found >= rings, "{found} obstacles from {rings} rings");
        clouds.push(ex.points().to_vec());
        println!(
            "tof cloud: {} zones, {} points after filters, {found} obstacles",
            calib.total_zones(),
            ex.points().len()
        );
        g.bench_with_input(
            BenchmarkId::from_parameter(calib.total_zones()),
            &rings,
            |b, _| {
                b.iter(|| {
                    ex.process(black_box(frame), kin.frames(), &body, &mut out)
                        .expect("tof frame")
                })
            },
        );
    }
    g.finish();

    let mut g = c.benchmark_group("dbscan");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300))
        .sample_size(20);
    let zones = [512usize, 5120, 50176];
    for (cloud, zones) in clouds.iter().zip(zones) {
        let mut db = Dbscan::new(cloud.len());
        let mut labels = vec![0; cloud.len()];
        g.bench_with_input(BenchmarkId::new("grid", zones), &zones, |b, _| {
            b.iter(|| db.run(black_box(cloud), 0.05, 3, &mut labels))
        });
        if zones == 512 {
            let mut brute = vec![0; cloud.len()];
            let k = brute_dbscan(cloud, 0.05, 3, &mut brute);
            assert_eq!(db.run(cloud, 0.05, 3, &mut labels), k);
            assert_eq!(labels, brute, "grid and brute-force DBSCAN agree");
            g.bench_with_input(BenchmarkId::new("brute_force", zones), &zones, |b, _| {
                b.iter(|| brute_dbscan(black_box(cloud), 0.05, 3, &mut brute))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, skin, tof);
criterion_main!(benches);
