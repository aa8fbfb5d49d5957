//! The orientation task: rotation error by hand, `J_ω` against finite
//! differences of the real Panda's tip rotation, and the conformance testkit.
#![allow(clippy::needless_range_loop)]
use orientation::{Orientation, rotation_error, rpy_matrix};
use priostack_sdk::testing::Harness;
use priostack_testkit::Robot;
use std::f64::consts::PI;

const I: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

#[test]
fn rpy_and_rotation_error_by_hand() {
    let rz = rpy_matrix([0.0, 0.0, PI / 2.0]);
    let expect = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    for k in 0..9 {
        assert!((rz[k] - expect[k]).abs() < 1e-15);
    }
    let e = rotation_error(&rpy_matrix([0.0, 0.0, 0.1]), &I);
    assert!(
        (e[0]).abs() < 1e-15 && (e[1]).abs() < 1e-15 && (e[2] - 0.1).abs() < 1e-12,
        "{e:?}"
    );
    let e = rotation_error(&rpy_matrix([0.0, -0.3, 0.0]), &I);
    assert!((e[1] + 0.3).abs() < 1e-12, "{e:?}");
    // Half a turn about x: the magnitude is π, the axis ±x.
    let e = rotation_error(&rpy_matrix([PI, 0.0, 0.0]), &I);
    assert!(
        (e[0].abs() - PI).abs() < 1e-9 && e[1].abs() < 1e-9 && e[2].abs() < 1e-9,
        "{e:?}"
    );
    // Error of the target against itself.
    let r = rpy_matrix([0.3, -0.2, 1.0]);
    assert!(rotation_error(&r, &r).iter().all(|v| v.abs() < 1e-12));
}

fn tip_rotation(q: &[f64]) -> [f64; 9] {
    let w = priostack_testkit::world(&Robot::Panda, q).unwrap();
    let s = priostack_testkit::setup(&Robot::Panda).unwrap();
    w.frames[s.tip_link].rotation
}

#[test]
fn jacobian_is_the_angular_velocity_jacobian() {
    let robot = Robot::Panda;
    let s = priostack_testkit::setup(&robot).unwrap();
    let mut h = Harness::<Orientation>::new("gain = 1.5", &s).unwrap();
    let q = [0.1, -0.5, 0.3, -2.1, 0.2, 1.7, 0.6];
    let qd = [0.3, -0.2, 0.1, 0.25, -0.3, 0.2, -0.15];
    let out = h
        .update(&priostack_testkit::world(&robot, &q).unwrap())
        .unwrap();
    assert_eq!(out.rows, 3);
    // Holding the first orientation: no error on the first cycle.
    assert!(out.residual < 1e-12 && out.reference.iter().all(|v| v.abs() < 1e-12));
    let hh = 1e-6;
    let at = |s: f64| -> Vec<f64> { q.iter().zip(&qd).map(|(a, b)| a + s * hh * b).collect() };
    // ω ≈ rotation vector of R(q + h q̇) R(q − h q̇)ᵀ / 2h.
    let w = rotation_error(&tip_rotation(&at(1.0)), &tip_rotation(&at(-1.0)));
    for k in 0..3 {
        let jq: f64 = (0..7).map(|c| out.jacobian[k * 7 + c] * qd[c]).sum();
        let fd = w[k] / (2.0 * hh);
        assert!(
            (jq - fd).abs() < 1e-6,
            "row {k}: J q̇ = {jq}, finite difference {fd}"
        );
    }
    // After moving, the reference turns the link back: ω* = γ e, e ≈ −Δθ.
    let moved = at(1e4); // 0.01 × q̇
    let out2 = h
        .update(&priostack_testkit::world(&robot, &moved).unwrap())
        .unwrap();
    let back = rotation_error(&tip_rotation(&q), &tip_rotation(&moved));
    for k in 0..3 {
        assert!((out2.reference[k] - 1.5 * back[k]).abs() < 1e-12);
    }
    assert!(out2.residual > 1e-3);
    // Reset forgets the held orientation.
    priostack_sdk::Task::reset(&mut h.task).unwrap();
    let out3 = h
        .update(&priostack_testkit::world(&robot, &moved).unwrap())
        .unwrap();
    assert!(out3.residual < 1e-12);
}

#[test]
fn fixed_target_and_bad_params() {
    let s = priostack_testkit::setup(&Robot::Panda).unwrap();
    let mut h = Harness::<Orientation>::new(
        "gain = 1.0\nrpy = [3.14159, 0.0, 0.0]\nlink = \"panda_link8\"",
        &s,
    )
    .unwrap();
    let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let out = h
        .update(&priostack_testkit::world(&Robot::Panda, &q).unwrap())
        .unwrap();
    assert!(out.residual.is_finite());
    for (p, needle) in [
        ("gain = 1.0\nlink = \"nope\"", "unknown link"),
        ("gain = 0.0", "gain"),
    ] {
        let err = Harness::<Orientation>::new(p, &s).err().expect(p);
        assert!(err.to_string().contains(needle), "{p}: {err}");
    }
}

priostack_testkit::conformance!(conforms_holding, "orientation", "gain = 1.0");
priostack_testkit::conformance!(
    conforms_with_target_on_ur5,
    "orientation",
    "gain = 1.0\nrpy = [3.14159, 0.0, 0.0]",
    robot(Robot::Ur5)
);
