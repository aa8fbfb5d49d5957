//! Rough per-frame / per-step costs of the simulator (release build):
//! `cargo run --release -p priostack-sim --example sim_timing`.
//! Not a benchmark harness: it prints wall-clock averages for the report.

use priostack_engine::perception::CalibrationFile;
use std::path::PathBuf;
use std::time::Instant;

use priostack_engine::perception::{SkinCalibration, TofCalibration};
use priostack_engine::robot::RobotModel;
use priostack_sim::{Scene, SceneBox, SimConfig, Simulator};

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn build(rates: (f64, f64), extra: Option<SceneBox>) -> Simulator {
    let model = RobotModel::from_urdf_file(
        &repo("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap();
    let skin =
        SkinCalibration::load(&repo("configs/skins/panda.toml"), &|n| model.link_index(n)).unwrap();
    let tof = TofCalibration::load(&repo("configs/sensors/tof_ring.toml"), &|n| {
        model.link_index(n)
    })
    .unwrap();
    let mut scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    scene.boxes.extend(extra);
    let config = SimConfig {
        skin_rate_hz: rates.0,
        tof_rate_hz: rates.1,
        ..SimConfig::default()
    };
    Simulator::new(model, scene, Some(skin), Some(tof), 2, config).unwrap()
}

fn time_steps(label: &str, sim: &mut Simulator, n: usize) {
    let t0 = Instant::now();
    for k in 0..n {
        // Small oscillation about the start pose, so the contact state does not change.
        let c = 0.05 * (k as f64 * 0.002).sin();
        sim.step(&[c, -c, c, c, -c, c, c]);
        std::hint::black_box(sim.ground_truth());
    }
    let per = t0.elapsed().as_secs_f64() / n as f64;
    println!("{label:58} {:8.2} µs", per * 1e6);
}

fn main() {
    let contact = SceneBox {
        name: "forearm_contact".into(),
        center: [0.12, 0.0, 0.76],
        half_extents: [0.1, 0.2, 0.05],
        rpy: [0.0; 3],
        stiffness: 1000.0,
    };
    // Rates so high every step renders that sensor (and only that one, the other at ~0).
    time_steps(
        "step, no sensor frames (rates 1e-9 Hz)",
        &mut build((1e-9, 1e-9), None),
        20000,
    );
    time_steps(
        "step + skin frame every step, no contact",
        &mut build((1e9, 1e-9), None),
        20000,
    );
    time_steps(
        "step + skin frame every step, forearm in contact",
        &mut build((1e9, 1e-9), Some(contact.clone())),
        20000,
    );
    time_steps(
        "step + ToF frame every step (8 sensors × 64 zones × 4 rays)",
        &mut build((1e-9, 1e9), None),
        2000,
    );
    time_steps(
        "step at the default rates (20 Hz skin, 15 Hz ToF)",
        &mut build((20.0, 15.0), None),
        100000,
    );
    let mut sim = build((20.0, 15.0), Some(contact));
    println!("contact check: {:?}", sim.ground_truth());
    time_steps(
        "step at the default rates, forearm in contact",
        &mut sim,
        100000,
    );
}
