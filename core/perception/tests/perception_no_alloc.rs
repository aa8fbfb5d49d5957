//! The perception hot path (`ContactExtractor::process`,
//! `ObstacleExtractor::process`) allocates nothing after construction.

use priostack_perception::CalibrationFile;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use priostack_geometry::Capsule;
use priostack_perception::{
    ContactExtractor, ObstacleExtractor, SkinCalibration, SkinParams, TOF_STATUS_VALID,
    TactileFrameRef, TofCalibration, TofFrameRef, TofParams,
};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts calls on this thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/calibration")
        .join(name)
}

fn links(name: &str) -> Option<usize> {
    match name {
        "panda_link3" => Some(3),
        "panda_link5" => Some(5),
        "panda_hand" => Some(8),
        _ => None,
    }
}

#[test]
fn process_does_not_allocate() {
    let frames = vec![Isometry3::translation(0.1, 0.2, 0.3); 9];

    let skin = SkinCalibration::load(&fixture("valid-skin.toml"), &links).unwrap();
    let mut contacts = ContactExtractor::new(
        &skin,
        SkinParams {
            threshold: 500.0,
            min_taxels: 1,
        },
    );
    let mut c_out = contacts.new_output();
    let raw: Vec<u16> = (0..skin.len())
        .map(|k| if k % 2 == 0 { 12000 } else { 10000 })
        .collect();

    let tof = TofCalibration::load(&fixture("valid-tof.toml"), &links).unwrap();
    let mut obstacles = ObstacleExtractor::new(
        &tof,
        TofParams {
            max_distance: 3.0,
            eps: 0.05,
            min_points: 2,
            self_filter_margin: 0.01,
        },
    );
    let mut o_out = obstacles.new_output();
    let distance: Vec<u16> = (0..tof.total_zones())
        .map(|k| 300 + (k as u16 % 7) * 100)
        .collect();
    let status = vec![TOF_STATUS_VALID; tof.total_zones()];
    let capsules = vec![Capsule {
        link: 3,
        a: Vector3::new(0.0, 0.0, 0.0),
        b: Vector3::new(0.0, 0.0, 0.3),
        radius: 0.06,
    }];

    // The counter sees this thread's allocations.
    let probe = allocs();
    drop(std::hint::black_box(vec![1u8; 16]));
    assert!(allocs() > probe);

    let before = allocs();
    let mut found = 0;
    for _ in 0..10 {
        found += contacts
            .process(TactileFrameRef { raw: &raw }, &frames, &mut c_out)
            .unwrap();
        found += obstacles
            .process(
                TofFrameRef {
                    distance_mm: &distance,
                    status: &status,
                },
                &frames,
                &capsules,
                &mut o_out,
            )
            .unwrap();
    }
    let after = allocs();
    assert!(found > 0, "the frames must produce output to be meaningful");
    assert_eq!(after - before, 0, "perception allocated on the hot path");
}
