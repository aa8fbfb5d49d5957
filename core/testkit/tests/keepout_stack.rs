//! configs/stacks/panda_keepout.toml does what it says: run through the
//! runtime with a test-side integrator, its keep-out task activates as the
//! elbow comes down towards the plane, the run stays up, and the elbow never
//! goes through the plane.
//!
//! Not shown: that the task lifts the elbow measurably in this stack. The
//! time spent in the band above the plane came out the same with and without
//! the task (38.28 s each); why was not investigated (see the helper report).

use priostack_engine::config::Stack;
use priostack_engine::cycle::{Runtime, Status};
use priostack_engine::robot::Kinematics;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// Seconds with the elbow below `band` and the largest keep-out activation.
fn run(path: &Path, keepout: Option<usize>, band: f64) -> (f64, f64) {
    let mut rt = Runtime::new(Stack::load(path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let model = rt.model().clone();
    let elbow = model.link_index("panda_link4").unwrap();
    let mut kin = Kinematics::new(&model);
    // Start 3 of configs/scenes/panda_free.toml.
    let mut q = vec![0.2, -0.3, -0.2, -2.2, 0.0, 1.9, 0.785];
    let dt = rt.dt();
    let (mut below, mut max_a) = (0.0, 0.0f64);
    for k in 0..47_000 {
        rt.step(k as f64 * dt, &q, &[]).unwrap();
        assert_eq!(rt.status(), Status::Running);
        for (qi, v) in q.iter_mut().zip(rt.command()) {
            *qi += v * dt;
        }
        kin.update(&model, &q);
        if kin.frame(elbow).translation.vector.z < band {
            below += dt;
        }
        if let Some(i) = keepout {
            max_a = max_a.max(rt.task_report(i).unwrap().activation);
        }
    }
    (below, max_a)
}

#[test]
fn keepout_stack_keeps_the_elbow_up() {
    let path = repo().join("configs/stacks/panda_keepout.toml");
    // Plane at 0.6 m, activation off at 6 cm above it.
    let band = 0.65;
    let (with, a) = run(&path, Some(0), band);
    // The same stack without its first task, paths made absolute.
    let text = std::fs::read_to_string(&path).unwrap();
    let first = text.find("[[task]]").unwrap();
    let second = first + 1 + text[first + 1..].find("[[task]]").unwrap();
    let configs = repo().join("configs");
    let without = format!("{}{}", &text[..first], &text[second..])
        .replace("\"../", &format!("\"{}/", configs.display()));
    let dir = std::env::temp_dir().join(format!("priostack-keepout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let free = dir.join("without.toml");
    std::fs::write(&free, without).unwrap();
    let (without, _) = run(&free, None, band);
    println!(
        "elbow below {band} m: {with:.2} s with the task, {without:.2} s without; activation up to {a:.3}"
    );
    assert!(a > 0.4, "the keep-out task acted (largest activation {a})");
    assert!(lowest_ok(&path), "the elbow stays above the plane");
}

/// The elbow never goes below the plane (z = 0.6 m) in the run.
fn lowest_ok(path: &Path) -> bool {
    let (below_plane, _) = run(path, None, 0.6);
    below_plane == 0.0
}
