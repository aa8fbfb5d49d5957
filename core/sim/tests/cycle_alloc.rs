//! The whole control cycle allocates nothing in steady state: the Proxy-Tact
//! stack in lockstep with the simulator (perception on new skin and ToF
//! frames, three plugins, composer, limits), counted at the libc level so the
//! plugin libraries' allocations count too.
#![cfg(all(target_os = "linux", target_env = "gnu"))]

mod common;

use common::{repo, runtime};
use priostack_alloc_count::counted_process;
use priostack_engine::monitor::CycleTimes;
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use std::sync::atomic::{AtomicU64, Ordering};

// Every allocation of the process is counted, not only the test binary's
// (plugins are cdylibs with their own allocator shims calling libc's
// `malloc`): `priostack-alloc-count` interposes libc's allocator, and this
// test binary is linked with -rdynamic (build.rs) so the libraries bind to it.
static ALLOCS: AtomicU64 = AtomicU64::new(0);

fn counted<T>(f: impl FnOnce() -> T) -> T {
    let (r, n) = counted_process(f);
    ALLOCS.fetch_add(n, Ordering::SeqCst);
    r
}

#[test]
fn proxy_tact_cycle_allocates_nothing_after_warm_up() {
    let rt = runtime("configs/stacks/proxy_tact.toml");
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let mut ls = Lockstep::new(
        rt,
        scene,
        0,
        SimConfig {
            seed: 1,
            ..SimConfig::default()
        },
    )
    .unwrap();
    for _ in 0..1000 {
        ls.step().unwrap();
    }
    // Sanity: the counter sees the test binary's and a plugin library's
    // allocations (a plugin's `create` allocates its instance).
    counted(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        1,
        "the counting allocator counts"
    );
    let before = ALLOCS.load(Ordering::SeqCst);
    let extra = counted(|| runtime("configs/stacks/tact.toml"));
    assert!(
        ALLOCS.load(Ordering::SeqCst) > before,
        "allocations inside plugin libraries are counted"
    );
    drop(extra);
    ALLOCS.store(0, Ordering::SeqCst);

    let (mut cycles, mut skin_frames, mut tof_frames, mut contact_cycles, mut obstacle_cycles) =
        (0u64, 0, 0, 0, 0);
    let (mut last_skin, mut last_tof) = (None, None);
    let (skin_input, tof_input) = (
        ls.runtime.input_index("skin").unwrap(),
        ls.runtime.input_index("tof").unwrap(),
    );
    // Monitoring is fed from the cycle too, at a high rate so that it is
    // exercised often; it must not allocate either.
    let (mut mon, mut mon_rx) = priostack_engine::monitor::channel(&ls.runtime, 200.0, 4);
    let mut snapshots = 0;
    while ls.sim.time() < 15.0 {
        // Only the controller's half is counted: the simulator is the plant.
        counted(|| {
            ls.control().map(|_| ()).unwrap();
            mon.offer(&ls.runtime, ls.sim.q(), CycleTimes::default);
        });
        // The monitoring thread's work (JSON) is not the cycle's.
        snapshots += usize::from(mon_rx.next_json().is_some());
        ls.actuate();
        cycles += 1;
        let skin = ls.sim.tactile().map(|s| s.sequence);
        let tof = ls.sim.tof().map(|s| s.sequence);
        skin_frames += usize::from(skin != last_skin);
        tof_frames += usize::from(tof != last_tof);
        (last_skin, last_tof) = (skin, tof);
        contact_cycles += usize::from(!ls.runtime.contacts(skin_input).is_empty());
        obstacle_cycles += usize::from(!ls.runtime.obstacles(tof_input).is_empty());
    }
    let allocs = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(allocs, 0, "{allocs} allocations in {cycles} cycles");
    assert!(
        skin_frames > 200 && tof_frames > 150,
        "perception ran: {skin_frames} skin, {tof_frames} ToF frames"
    );
    assert!(obstacle_cycles > 0, "the window includes obstacles");
    assert_eq!(
        snapshots as u64,
        cycles.div_ceil(5),
        "one snapshot every 5 cycles"
    );
    println!(
        "0 allocations in {cycles} cycles ({contact_cycles} with contacts, {obstacle_cycles} with obstacles)"
    );
}

/// `rt`'s loop on the built-in plant behind the port traits (pick-and-place
/// scene, start 1), one cycle per simulated joint state, with `hook`.
fn sim_loop(
    rt: priostack_engine::cycle::Runtime,
    hook: impl priostack_engine::control::Hook + 'static,
) -> (
    priostack_engine::control::ControlLoop,
    priostack_sim::SimPlant,
) {
    use priostack_engine::control::{ControlLoop, LoopConfig, OnState};
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let plant = priostack_sim::SimPlant::new(&rt, scene, 0, SimConfig::default()).unwrap();
    let subs = plant.subscribers(&rt);
    let cmd = plant.command_publisher();
    let lp = ControlLoop::new(
        rt,
        subs,
        cmd,
        Box::new(OnState::new(std::time::Duration::from_secs(5))),
    )
    .unwrap()
    .with_config(LoopConfig {
        until_done: false,
        ..LoopConfig::default()
    })
    .with_hook(hook);
    (lp, plant)
}

/// The same through the engine's `ControlLoop`, the loop `run`, `bench` and
/// embedding programs use: the built-in plant behind the port traits, one
/// cycle per simulated joint state, sample ages and a monitoring hook. Only
/// the loop's cycle is counted; the plant steps in the trigger's wait.
#[test]
fn control_loop_cycle_allocates_nothing_after_warm_up() {
    let rt = runtime("configs/stacks/proxy_tact.toml");
    let (mon, mut mon_rx) = priostack_engine::monitor::channel(&rt, 200.0, 4);
    let (mut lp, plant) = sim_loop(rt, mon);
    for _ in 0..1000 {
        let tick = lp.wait().unwrap();
        lp.cycle(tick).unwrap();
        let _ = mon_rx.next_json();
    }
    let (mut allocs, mut cycles, mut snapshots) = (0, 0u64, 0);
    while plant.with_sim(|s| s.time()) < 15.0 {
        let tick = lp.wait().unwrap();
        let (end, n) = counted_process(|| lp.cycle(tick));
        assert_eq!(end.unwrap(), None, "runs on");
        allocs += n;
        cycles += 1;
        snapshots += usize::from(mon_rx.next_json().is_some());
    }
    assert_eq!(allocs, 0, "{allocs} allocations in {cycles} loop cycles");
    assert!(cycles > 13_000 && snapshots as u64 >= cycles / 5 - 1);
    let ages: Vec<_> = lp.stats().ages.iter().map(|a| a.summary().count).collect();
    assert!(
        ages.iter().all(|&c| c >= cycles),
        "every input's age measured: {ages:?}"
    );
    println!("0 allocations in {cycles} ControlLoop cycles, {snapshots} snapshots");
}

/// Remote changes (`priostack ctl`, `core/engine/src/control/remote.rs`)
/// cost the control thread no allocation: the loop's cycles are counted
/// while a task is switched off and on every 50 cycles and two stacks are
/// swapped in (built, and the replaced ones dropped, outside the count, as
/// the ctl thread does).
#[test]
fn remote_changes_are_applied_without_allocating_on_the_control_thread() {
    use priostack_engine::control::ControlLoop;
    use priostack_engine::control::remote::{self, Change, Outcome};

    let (mut tx, hook) = remote::channel();
    let (mut lp, _plant) = sim_loop(runtime("configs/stacks/proxy_tact.toml"), hook);
    let run = |lp: &mut ControlLoop, n: usize| -> u64 {
        let mut allocs = 0;
        for _ in 0..n {
            let tick = lp.wait().unwrap();
            let (end, a) = counted_process(|| lp.cycle(tick));
            assert_eq!(end.unwrap(), None, "runs on");
            allocs += a;
        }
        allocs
    };
    run(&mut lp, 1000);
    let mut applied = 0;
    let mut allocs = 0;
    for round in 0..40 {
        let change = if round % 20 == 10 {
            Change::Swap(Box::new(runtime("configs/stacks/tact_same_inputs.toml")))
        } else {
            Change::Enable {
                task: 1,
                on: round % 2 == 1,
            }
        };
        assert!(tx.submit(change).is_ok());
        allocs += run(&mut lp, 1);
        let reply = tx.reply().expect("applied at the next cycle boundary");
        assert!(
            matches!(reply.outcome, Outcome::Applied { .. }),
            "{:?}",
            reply.outcome
        );
        drop(reply.old);
        applied += 1;
        allocs += run(&mut lp, 49);
    }
    assert_eq!(applied, 40);
    assert_eq!(lp.runtime().faults().swaps, 2);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations in 2000 cycles with 40 changes"
    );
}
