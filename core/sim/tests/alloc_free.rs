//! `Simulator::step` allocates nothing: counted by a global allocator, with and
//! without contacts, across skin and ToF frames.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use priostack_sim::{SimConfig, Simulator};

struct Counting;

thread_local! {
    static COUNT: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the bookkeeping touches only
// const-initialised thread-locals, which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNT.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNT.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

mod common;

fn run(with_contact: bool) {
    let (model, skin, tof, mut scene) = common::shipped();
    // A box around the forearm and hand so taxels and capsules penetrate during the run.
    if with_contact {
        scene.boxes.push(priostack_sim::SceneBox {
            name: "swallow".into(),
            center: [0.40, 0.0, 0.55],
            half_extents: [0.08, 0.3, 0.1],
            rpy: [0.0; 3],
            stiffness: 1000.0,
        });
    }
    let start = scene.start_index("middle").unwrap();
    let mut sim = Simulator::new(
        model,
        scene,
        Some(skin),
        Some(tof),
        start,
        SimConfig::default(),
    )
    .unwrap();
    let cmd = [0.1, 0.05, -0.1, 0.05, 0.1, -0.05, 0.1];
    sim.step(&cmd);
    COUNT.with(|c| c.set(true));
    let mut contact_steps = 0;
    for _ in 0..400 {
        sim.step(&cmd);
        let gt = sim.ground_truth();
        contact_steps += usize::from(gt.max_body_penetration > 0.0);
    }
    COUNT.with(|c| c.set(false));
    let allocs = ALLOCS.with(Cell::get);
    assert_eq!(contact_steps > 0, with_contact, "contacts in the run");
    assert_eq!(allocs, 0, "{allocs} allocations in 400 steps");
    assert!(sim.tactile().unwrap().sequence >= 8);
    assert!(sim.tof().unwrap().sequence >= 6);
}

#[test]
fn step_does_not_allocate_in_free_space() {
    run(false);
}

#[test]
fn step_does_not_allocate_in_contact() {
    run(true);
}
