//! Hot stack swap at a cycle boundary (issue 6, item 16): proxy_tact hands
//! over to tact mid-run in lockstep without a velocity jump, and a stack that
//! does not load or does not fit is refused while the old one keeps running.

mod common;

use common::{repo, runtime, temp_dir};
use priostack_engine::compose::franka_panda_limits;
use priostack_engine::config::Stack;
use priostack_engine::cycle::{Runtime, Status, SwapError};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};

fn lockstep() -> Lockstep {
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    Lockstep::new(
        runtime("configs/stacks/proxy_tact.toml"),
        scene,
        0,
        SimConfig::default(),
    )
    .unwrap()
}

/// Step `cycles` periods, appending each command.
fn run(ls: &mut Lockstep, cycles: usize, cmds: &mut Vec<Vec<f64>>) {
    for _ in 0..cycles {
        let info = ls.step().unwrap();
        assert_eq!(info.status, Status::Running, "at {}", info.time);
        cmds.push(ls.runtime.command().to_vec());
    }
}

#[test]
fn proxy_tact_swaps_to_tact_with_continuous_velocity() {
    let mut ls = lockstep();
    let dt = ls.runtime.dt();
    let qdd = franka_panda_limits().qdd_max;
    let mut cmds = vec![vec![0.0; 7]];
    run(&mut ls, 1500, &mut cmds);
    let before = cmds.last().unwrap().clone();
    let speed = before.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(speed > 1e-3, "moving when the swap happens: {speed} rad/s");
    assert!(ls.runtime.task_index("avoid").is_some());

    let old = ls
        .swap_runtime(runtime("configs/stacks/tact.toml"))
        .unwrap();
    assert!(
        old.task_index("avoid").is_some(),
        "the old runtime is handed back"
    );
    drop(old);
    assert!(ls.runtime.task_index("avoid").is_none(), "tact runs now");
    assert_eq!(ls.runtime.faults().swaps, 1);
    let swap_at = cmds.len();
    run(&mut ls, 1500, &mut cmds);

    // Per joint ≤ qdd_i·dt every cycle, hence ‖Δq̇‖ ≤ ‖qdd‖·dt, across the swap.
    let bound = qdd.iter().map(|a| (a * dt).powi(2)).sum::<f64>().sqrt();
    let mut worst: f64 = 0.0;
    for k in 1..cmds.len() {
        let mut norm = 0.0;
        for i in 0..7 {
            let d = cmds[k][i] - cmds[k - 1][i];
            assert!(
                d.abs() <= qdd[i] * dt * (1.0 + 1e-9),
                "cycle {k} joint {i}: Δq̇ = {d}"
            );
            norm += d * d;
        }
        worst = worst.max(norm.sqrt());
    }
    assert!(worst <= bound, "max ‖Δq̇‖ {worst} > {bound}");
    // The new stack actually controls: its commands differ from a frozen copy.
    assert_ne!(cmds[swap_at + 200], before);
}

#[test]
fn an_invalid_or_unfit_stack_is_refused_and_the_old_one_keeps_running() {
    let mut ls = lockstep();
    let mut cmds = Vec::new();
    run(&mut ls, 300, &mut cmds);

    // A stack file with an unknown key: the load error names file:line:column.
    let dir = temp_dir("swap-bad");
    let text = std::fs::read_to_string(repo("configs/stacks/tact.toml"))
        .unwrap()
        .replace("rate_hz = 1000.0", "rate_hz = 1000.0\nrate_hz_typo = 5");
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    let err = Stack::load(&path)
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        err.contains("stack.toml:9:1") && err.contains("rate_hz_typo"),
        "{err}"
    );

    // A stack for another robot loads but does not fit the running one.
    let ur5_stack = format!(
        "plugin_path = [{:?}]\n[robot]\nurdf = {:?}\nbase = \"base_link\"\ntip = \"tool0\"\nqdd_max = [8.0, 8.0, 8.0, 12.0, 12.0, 12.0]\n\n[output]\ntransport = \"sim\"\ntopic = \"cmd\"\n\n[[task]]\nname = \"x\"\nplugin = \"faulty\"\nparams = {{ fault = \"none\" }}\n",
        common::plugin_dir().display().to_string(),
        repo("configs/robots/ur5.urdf").display().to_string()
    );
    let ur5_path = dir.join("ur5.toml");
    std::fs::write(&ur5_path, ur5_stack).unwrap();
    let ur5 = Runtime::new(Stack::load(&ur5_path).unwrap()).unwrap();
    let e = ls.swap_runtime(ur5).err().expect("refused");
    assert!(matches!(e, SwapError::Robot { .. }), "{e}");
    assert!(e.to_string().contains("panda_joint1"), "{e}");

    // The old stack is still the one stepping.
    let cycles = ls.runtime.cycles();
    run(&mut ls, 300, &mut cmds);
    assert_eq!(ls.runtime.cycles(), cycles + 300);
    assert!(ls.runtime.task_index("avoid").is_some());
    assert_eq!(ls.runtime.faults().swaps, 0);

    // A latched stop is not cleared by swapping.
    ls.runtime.request_stop();
    let e = ls
        .swap_runtime(runtime("configs/stacks/tact.toml"))
        .err()
        .expect("refused while stopped");
    assert_eq!(e, SwapError::Stopped);
}
