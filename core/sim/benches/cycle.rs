//! The whole control cycle at the paper's sizes: Proxy-Tact (3 tasks, 7 DoF,
//! 1196 taxels, 8 × 64 ToF zones) in lockstep with the simulator, perception
//! running on new frames as they arrive (skin 20 Hz, ToF 15 Hz). Only the
//! controller's half of each period is timed; the simulated plant is not.
//! The run restarts from the start pose every 20 simulated seconds, so the
//! window always includes free motion, contacts and obstacles.
//!
//! Run with `cargo bench -p priostack-sim --bench cycle`.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use priostack_engine::config::Stack;
use priostack_engine::cycle::Runtime;
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};

// The integration tests' helpers (repository paths, this build's plugins).
#[path = "../tests/common/mod.rs"]
mod common;
use common::{plugin_dir, repo};

fn lockstep(stack: &str) -> Lockstep {
    let mut stack = Stack::load(&repo(stack)).unwrap_or_else(|e| panic!("{e}"));
    stack.plugin_path.insert(0, plugin_dir());
    let rt = Runtime::new(stack).unwrap_or_else(|e| panic!("{e}"));
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).expect("scene");
    let config = SimConfig {
        seed: 1,
        dt: rt.dt(),
        ..SimConfig::default()
    };
    let mut ls = Lockstep::new(rt, scene, 0, config).expect("lockstep");
    for _ in 0..200 {
        ls.step().expect("warm-up");
    }
    ls
}

fn cycle(c: &mut Criterion) {
    let mut g = c.benchmark_group("cycle");
    g.measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500))
        .sample_size(20);
    for (name, stack) in [
        ("proxy_tact", "configs/stacks/proxy_tact.toml"),
        ("tact", "configs/stacks/tact.toml"),
    ] {
        let mut ls = lockstep(stack);
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    if ls.sim.time() > 20.0 {
                        ls = lockstep(stack);
                    }
                    let t0 = Instant::now();
                    ls.control().expect("cycle");
                    total += t0.elapsed();
                    ls.actuate();
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(benches, cycle);
criterion_main!(benches);
