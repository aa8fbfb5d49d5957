//! configs/stacks/panda_keepout.toml does what it says: run through the
//! runtime with a test-side integrator, its keep-out task activates and
//! keeps the elbow higher than the same stack without it lets it go.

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

/// Lowest elbow height over the run and the largest keep-out activation.
fn run(path: &Path, keepout: Option<usize>) -> (f64, f64) {
    let mut rt = Runtime::new(Stack::load(path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let model = rt.model().clone();
    let elbow = model.link_index("panda_link4").unwrap();
    let mut kin = Kinematics::new(&model);
    // Start 3 of configs/scenes/panda_free.toml.
    let mut q = vec![0.2, -0.3, -0.2, -2.2, 0.0, 1.9, 0.785];
    let dt = rt.dt();
    let (mut lowest, mut max_a) = (f64::INFINITY, 0.0f64);
    for k in 0..47_000 {
        rt.step(k as f64 * dt, &q, &[]).unwrap();
        assert_eq!(rt.status(), Status::Running);
        for (qi, v) in q.iter_mut().zip(rt.command()) {
            *qi += v * dt;
        }
        kin.update(&model, &q);
        lowest = lowest.min(kin.frame(elbow).translation.vector.z);
        if let Some(i) = keepout {
            max_a = max_a.max(rt.task_report(i).unwrap().activation);
        }
    }
    (lowest, max_a)
}

#[test]
fn keepout_stack_keeps_the_elbow_up() {
    let path = repo().join("configs/stacks/panda_keepout.toml");
    let (with, a) = run(&path, Some(0));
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
    let (without, _) = run(&free, None);
    println!("lowest elbow {with:.4} m with, {without:.4} m without, activation {a:.3}");
    assert!(
        a > 0.5,
        "the keep-out task acted (largest activation {a}; lowest elbow {with:.3} m with, {without:.3} m without)"
    );
    assert!(
        with > without + 0.01 && with > 0.62,
        "lowest elbow height: {with:.3} m with the task, {without:.3} m without (plane at 0.62 m)"
    );
}
