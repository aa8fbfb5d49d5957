//! The keep-out task against hand-computed values and finite differences on
//! the real Panda kinematics, and the conformance testkit.
#![allow(clippy::needless_range_loop)]
use keepout::Keepout;
use priostack_sdk::abi::PsFrame;
use priostack_sdk::testing::{Harness, World, setup};
use priostack_testkit::Robot;

fn jac(link: usize, _p: [f64; 3], out: &mut [f64]) -> bool {
    for r in 0..3 {
        for c in 0..3 {
            out[r * 3 + c] = (link as f64 + 1.0) * (r as f64 + 1.0) + 0.1 * c as f64;
        }
    }
    true
}

const PLANE: &str = "gain = 4.0\nplane = { point = [0.0, 0.0, 0.3], normal = [0.0, 0.0, 2.0] }\nactivation = { full = 0.0, off = 0.1 }";

#[test]
fn row_is_normal_times_jacobian_and_fades_out() {
    let params = format!(
        "{PLANE}\npoints = [{{ link = \"l2\" }}, {{ link = \"l3\", offset = [0.0, 0.1, 0.0] }}]"
    );
    let mut h = Harness::<Keepout>::new(&params, &setup(3, 4)).unwrap();
    let mut w = World::new(3, 4);
    w.jacobian = Box::new(jac);
    w.frames[2].position = [0.4, 0.0, 0.35];
    // l3 rotated +90° about x: its y axis is the base z axis.
    w.frames[3] = PsFrame {
        position: [0.0, 0.0, 0.1],
        rotation: [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0],
    };
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 2);
    // l2: d = 0.05 → a = ½, ẋ = 4 (0.1 − 0.05); row = z row of J(l2).
    assert!((out.activation[0] - 0.5).abs() < 1e-12);
    assert!((out.reference[0] - 0.2).abs() < 1e-12);
    let mut j = [0.0; 9];
    jac(2, [0.0; 3], &mut j);
    assert_eq!(&out.jacobian[..3], &j[6..9]);
    // l3 point: z = 0.1 + 0.1 = 0.2 → d = −0.1 ≤ full: a = 1, ẋ = 4 · 0.2.
    assert!((out.activation[1] - 1.0).abs() < 1e-12);
    assert!((out.reference[1] - 0.8).abs() < 1e-12);
    assert!((out.residual + 0.1).abs() < 1e-12);
    // Beyond `off` the row is off and asks for nothing.
    w.frames[2].position[2] = 0.45;
    let out = h.update(&w).unwrap();
    assert_eq!((out.activation[0], out.reference[0]), (0.0, 0.0));
}

#[test]
fn row_is_the_derivative_of_the_distance_on_a_real_arm() {
    let robot = Robot::Panda;
    let s = priostack_testkit::setup(&robot).unwrap();
    let params =
        format!("{PLANE}\npoints = [{{ link = \"panda_link4\", offset = [0.0, 0.05, 0.02] }}]");
    let q = [0.3, -0.4, 0.2, -2.0, 0.1, 1.6, 0.5];
    let qd = [0.2, -0.1, 0.3, 0.1, -0.2, 0.15, 0.05];
    let d_at = |q: &[f64]| {
        let mut h = Harness::<Keepout>::new(&params, &s).unwrap();
        let w = priostack_testkit::world(&robot, q).unwrap();
        h.update(&w).unwrap()
    };
    let out = d_at(&q);
    let h = 1e-6;
    let plus: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + h * b).collect();
    let minus: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - h * b).collect();
    let fd = (d_at(&plus).residual - d_at(&minus).residual) / (2.0 * h);
    let jq: f64 = (0..7).map(|c| out.jacobian[c] * qd[c]).sum();
    assert!((fd - jq).abs() < 1e-7, "finite difference {fd} vs J q̇ {jq}");
    assert!(jq.abs() > 1e-3, "the test moves the point");
}

#[test]
fn bad_params_are_refused() {
    for (p, needle) in [
        (format!("{PLANE}\npoints = [{{ link = \"nope\" }}]"), "unknown link `nope`"),
        (format!("{PLANE}\npoints = []"), "points"),
        (
            "gain = 1.0\nplane = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 0.0] }\nactivation = { full = 0.0, off = 0.1 }\npoints = [{ link = \"l1\" }]".to_string(),
            "non-zero normal",
        ),
        (
            "gain = 1.0\nplane = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }\nactivation = { full = 0.2, off = 0.1 }\npoints = [{ link = \"l1\" }]".to_string(),
            "full < off",
        ),
    ] {
        let err = Harness::<Keepout>::new(&p, &setup(3, 4)).err().expect(&p);
        assert!(err.to_string().contains(needle), "{p}: {err}");
    }
}

priostack_testkit::conformance!(
    conforms_on_panda,
    "keepout",
    "gain = 1.0\nplane = { point = [0.0, 0.0, 0.3], normal = [0.0, 0.0, 1.0] }\nactivation = { full = 0.0, off = 0.1 }\npoints = [{ link = \"panda_link4\" }, { link = \"panda_link5\", offset = [0.0, 0.0, -0.1] }]"
);
priostack_testkit::conformance!(
    conforms_on_ur5,
    "keepout",
    "gain = 1.0\nplane = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }\nactivation = { full = 0.0, off = 0.1 }\npoints = [{ link = \"forearm_link\" }]",
    robot(Robot::Ur5)
);
