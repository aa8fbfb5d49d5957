//! The trajectory task against eq. 8 and its path timing, by hand.
#![allow(clippy::needless_range_loop)] // the equations are written index by index
use priostack_sdk::abi::{PS_FLAG_DONE, PS_FLAG_MILESTONE};
use priostack_sdk::testing::{Harness, World, setup};
use std::f64::consts::PI;
use trajectory::Trajectory;

const PARAMS: &str = "gain = 2.0\npeak_velocity = 0.02\nreach_tolerance = 0.02\ndwell = 0.5\nwaypoints = [[0.1, 0.0, 0.0]]";

fn world_at(t: f64, tip: [f64; 3]) -> World {
    let mut w = World::new(7, 3);
    w.time = t;
    w.frames[2].position = tip;
    w.jacobian = Box::new(|_, _, out| {
        out.fill(0.0);
        for r in 0..3 {
            out[r * 7 + r] = 1.0;
        }
        true
    });
    w
}

#[test]
fn follows_the_cosine_profile_with_feedback() {
    let mut h = Harness::<Trajectory>::new(PARAMS, &setup(7, 3)).unwrap();
    // First cycle fixes S at the tip position.
    let out = h.update(&world_at(0.0, [0.0; 3])).unwrap();
    assert_eq!(out.rows, 3);
    assert!(out.reference.iter().all(|r| r.abs() < 1e-12));
    // Segment of 0.1 m at 0.02 m/s peak: T = π·0.1/(2·0.02).
    let t_seg = PI * 0.1 / 0.04;
    // Mid-segment the reference is at 0.05 m moving at the peak speed; with the
    // tip lagging 1 cm behind, ẋ = −γ_e e + ẋ* = 2·0.01 + 0.02.
    let out = h.update(&world_at(t_seg / 2.0, [0.04, 0.0, 0.0])).unwrap();
    assert!(
        (out.reference[0] - (2.0 * 0.01 + 0.02)).abs() < 1e-9,
        "{:?}",
        out.reference
    );
    assert!((out.residual - 0.01).abs() < 1e-9);
    assert_eq!(&out.jacobian[..7], &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // After the segment's time the reference holds the waypoint.
    let out = h.update(&world_at(t_seg + 0.1, [0.05, 0.0, 0.0])).unwrap();
    assert!((out.reference[0] - 2.0 * 0.05).abs() < 1e-9);
    assert_eq!(
        out.flags & PS_FLAG_MILESTONE,
        0,
        "not yet reached: ‖e‖ = 0.05"
    );
    // Within tolerance: milestone, then dwell, then back towards S.
    let out = h.update(&world_at(t_seg + 0.2, [0.09, 0.0, 0.0])).unwrap();
    assert_ne!(out.flags & PS_FLAG_MILESTONE, 0);
    assert_eq!(out.flags & PS_FLAG_DONE, 0);
    let t1 = t_seg + 0.2 + 0.5;
    h.update(&world_at(t1, [0.1, 0.0, 0.0])).unwrap(); // starts the return segment
    let out = h
        .update(&world_at(t1 + t_seg / 2.0, [0.05, 0.0, 0.0]))
        .unwrap();
    assert!(
        (out.reference[0] + 0.02).abs() < 1e-9,
        "moving back at peak speed: {:?}",
        out.reference
    );
    h.update(&world_at(t1 + t_seg + 0.01, [0.001, 0.0, 0.0]))
        .unwrap();
    let out = h
        .update(&world_at(t1 + t_seg + 0.02, [0.001, 0.0, 0.0]))
        .unwrap();
    assert_ne!(out.flags & PS_FLAG_DONE, 0, "back at S: done");
}

#[test]
fn waypoints_from_a_file() {
    let dir = std::env::temp_dir().join(format!("priostack-traj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("scene.toml"),
        "[[waypoints]]\nname = \"A\"\nposition = [0.5, 0.0, 0.3]\n",
    )
    .unwrap();
    let mut s = setup(7, 3);
    s.stack_path = dir.join("stack.toml");
    let params = "gain = 2.0\npeak_velocity = 0.02\nreach_tolerance = 0.02\nwaypoints = \"scene.toml#waypoints\"";
    let mut h = Harness::<Trajectory>::new(params, &s).unwrap();
    h.update(&world_at(0.0, [0.5, 0.0, 0.0])).unwrap();
    // Reference heads along +z towards A.
    let out = h.update(&world_at(1.0, [0.5, 0.0, 0.0])).unwrap();
    assert!(
        out.reference[2] > 0.0 && out.reference[0].abs() < 1e-12,
        "{:?}",
        out.reference
    );
    let bad = "gain = 2.0\npeak_velocity = 0.02\nreach_tolerance = 0.02\nwaypoints = \"scene.toml#nothing\"";
    let err = Harness::<Trajectory>::new(bad, &s).err().unwrap();
    assert!(err.to_string().contains("nothing"), "{err}");
}
