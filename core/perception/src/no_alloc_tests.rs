//! The perception hot path (`ContactExtractor::process`,
//! `ObstacleExtractor::process`) allocates nothing after construction,
//! counted by `priostack-alloc-count` (this thread's `malloc`s).

use crate::test_support;
use crate::{
    ContactExtractor, ObstacleExtractor, SkinParams, TOF_STATUS_VALID, TactileFrameRef,
    TofFrameRef, TofParams,
};
use nalgebra::{Isometry3, Vector3};
use priostack_alloc_count::counted;
use priostack_geometry::{Body, Capsule, ConvexHull};

#[test]
fn process_does_not_allocate() {
    let frames = vec![Isometry3::translation(0.1, 0.2, 0.3); 9];

    let skin = test_support::skin();
    let mut contacts = ContactExtractor::new(
        &skin,
        SkinParams {
            threshold: 500.0,
            ..SkinParams::default()
        },
    );
    let mut c_out = contacts.new_output();
    let raw: Vec<u16> = (0..skin.len())
        .map(|k| if k % 2 == 0 { 12000 } else { 10000 })
        .collect();

    let tof = test_support::tof();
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
    // A capsule and a convex piece, so both self-filter paths run.
    let body = Body {
        capsules: vec![Capsule {
            link: 3,
            a: Vector3::new(0.0, 0.0, 0.0),
            b: Vector3::new(0.0, 0.0, 0.3),
            radius: 0.06,
        }],
        hulls: vec![
            ConvexHull::from_box(
                2,
                Vector3::new(0.1, 0.1, 0.3),
                &Isometry3::translation(0.0, 0.0, 0.4),
            )
            .unwrap(),
        ],
    };

    // The counter sees this thread's allocations.
    let ((), probe) = counted(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!(probe, 1);

    let (found, allocs) = counted(|| {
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
                    &body,
                    &mut o_out,
                )
                .unwrap();
        }
        found
    });
    assert!(found > 0, "the frames must produce output to be meaningful");
    assert_eq!(allocs, 0, "perception allocated on the hot path");
}
