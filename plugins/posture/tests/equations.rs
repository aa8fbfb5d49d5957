//! The posture task against hand-computed values, and the conformance testkit.
use posture::{Posture, mid_range};
use priostack_sdk::testing::{Harness, World, setup};

#[test]
fn reference_pulls_towards_the_target() {
    let s = setup(3, 4);
    let mut h = Harness::<Posture>::new(
        "gain = 2.0\ntarget = [0.5, 0.0, -1.0]\nweights = [1.0, 0.0, 0.25]",
        &s,
    )
    .unwrap();
    let mut w = World::new(3, 4);
    w.q = vec![0.0, 1.0, -0.5];
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 3);
    // ẋ = −2 (q − q*) = −2 (−0.5, 1, 0.5)
    assert_eq!(out.reference, vec![1.0, -2.0, -1.0]);
    assert_eq!(out.activation, vec![1.0, 0.0, 0.25]);
    assert_eq!(
        out.jacobian,
        vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    );
    assert!((out.residual - (0.25f64 + 1.0 + 0.25).sqrt()).abs() < 1e-15);
}

#[test]
fn default_target_is_mid_range_or_zero_for_multi_turn_joints() {
    assert_eq!(mid_range(-1.0, 3.0), 1.0);
    assert_eq!(mid_range(-7.0, 7.0), 0.0);
    assert_eq!(mid_range(f64::NEG_INFINITY, 1.0), 0.0);
    let mut s = setup(2, 3);
    s.q_min = vec![-1.0, -7.0];
    s.q_max = vec![3.0, 6.0];
    let mut h = Harness::<Posture>::new("gain = 1.0", &s).unwrap();
    let mut w = World::new(2, 3);
    w.q = vec![1.0, 0.5];
    let out = h.update(&w).unwrap();
    assert_eq!(out.reference, vec![0.0, -0.5]);
}

#[test]
fn bad_params_are_refused() {
    for (p, needle) in [
        ("gain = 0.0", "gain"),
        ("gain = 1.0\ntarget = [0.0]", "target has 1"),
        ("gain = 1.0\ntarget = [0.0, 9.0, 0.0]", "target[1]"),
        ("gain = 1.0\nweights = [0.0, 2.0, 0.0]", "weights[1]"),
        ("gain = 1.0\ngian = 1.0", "gian"),
    ] {
        let err = Harness::<Posture>::new(p, &setup(3, 4)).err().expect(p);
        assert!(err.to_string().contains(needle), "{p}: {err}");
    }
}

priostack_testkit::conformance!(conforms_on_panda, "posture", "gain = 1.0");
priostack_testkit::conformance!(
    conforms_on_ur5,
    "posture",
    "gain = 1.0",
    robot(priostack_testkit::Robot::Ur5)
);
