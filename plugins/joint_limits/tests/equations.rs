//! The joint-limit task against hand-computed values, and the conformance testkit.
use joint_limits::JointLimits;
use priostack_sdk::testing::{Harness, World, setup};
use std::f64::consts::PI;

const PARAMS: &str = "gain = 2.0\nmargin = 0.3\nbuffer = 0.1";

#[test]
fn rows_fade_in_near_each_limit() {
    let mut h = Harness::<JointLimits>::new(PARAMS, &setup(4, 5)).unwrap();
    let mut w = World::new(4, 5);
    // Mid band (upper), fully in (lower), free, exactly at the band edge.
    w.q = vec![PI - 0.2, -PI + 0.05, 0.0, PI - 0.3];
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 4);
    let expect_a = [0.5, 1.0, 0.0, 0.0];
    // ẋ = γ((q_max − margin) − q) above, γ((q_min + margin) − q) below.
    let expect_r = [2.0 * -0.1, 2.0 * 0.25, 0.0, 0.0];
    for j in 0..4 {
        assert!(
            (out.activation[j] - expect_a[j]).abs() < 1e-12,
            "a[{j}] = {}",
            out.activation[j]
        );
        assert!(
            (out.reference[j] - expect_r[j]).abs() < 1e-12,
            "r[{j}] = {}",
            out.reference[j]
        );
        for c in 0..4 {
            assert_eq!(out.jacobian[j * 4 + c], f64::from(u8::from(j == c)));
        }
    }
    assert!((out.residual - 0.05).abs() < 1e-12);
}

#[test]
fn activation_is_continuous_and_monotone_into_the_band() {
    let h = Harness::<JointLimits>::new(PARAMS, &setup(1, 2)).unwrap();
    let mut prev = 0.0;
    for k in 0..=400 {
        let q = PI - 0.4 + 0.001 * k as f64;
        let (a, _) = h.task.row(0, q);
        assert!(a >= prev - 1e-15, "monotone at q = {q}");
        assert!(
            (a - prev).abs() < 0.02,
            "continuous at q = {q}: {prev} → {a}"
        );
        prev = a;
    }
    assert_eq!(prev, 1.0);
}

#[test]
fn bad_params_are_refused() {
    for (p, needle) in [
        ("gain = 1.0\nmargin = 0.1\nbuffer = 0.2", "buffer < margin"),
        ("gain = -1.0\nmargin = 0.3", "gain"),
        ("gain = 1.0\nmargin = 4.0", "half of the range"),
    ] {
        let err = Harness::<JointLimits>::new(p, &setup(2, 3)).err().expect(p);
        assert!(err.to_string().contains(needle), "{p}: {err}");
    }
}

priostack_testkit::conformance!(conforms_on_panda, "joint_limits", PARAMS);
priostack_testkit::conformance!(
    conforms_on_ur5,
    "joint_limits",
    PARAMS,
    robot(priostack_testkit::Robot::Ur5)
);
