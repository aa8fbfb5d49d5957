//! The obstacle task against eq. 15–17 computed by hand.
#![allow(clippy::needless_range_loop)] // the equations are written index by index
use obstacle::Obstacle;
use priostack_sdk::abi::PsObstacle;
use priostack_sdk::testing::{Harness, World, setup};

fn jac(link: usize, p: [f64; 3], out: &mut [f64]) -> bool {
    for r in 0..3 {
        for c in 0..7 {
            out[r * 7 + c] = (link as f64) * 0.05 + p[r] * (c as f64 + 1.0) * 0.1 + r as f64 * 0.01;
        }
    }
    true
}

const PARAMS: &str = "gain = 0.16\nactivation = { full = 0.2, off = 0.3 }";

#[test]
fn rows_are_nd_transpose_jp_and_reference_is_minus_gamma_d() {
    let mut h = Harness::<Obstacle>::new(PARAMS, &setup(7, 9)).unwrap();
    let mut w = World::new(7, 9);
    w.jacobian = Box::new(jac);
    let near = PsObstacle {
        sensor_link: 3,
        sensor: 1,
        centroid: [0.5, 0.1, 0.4],
        sensor_position: [0.3, 0.1, 0.4],
        distance: [0.12, 0.0, 0.16],
        points: 9,
        reserved: 0,
    };
    let mid = PsObstacle {
        sensor_link: 3,
        sensor: 2,
        centroid: [0.0; 3],
        sensor_position: [0.2, -0.1, 0.5],
        distance: [0.0, -0.25, 0.0],
        points: 5,
        reserved: 0,
    };
    let far = PsObstacle {
        distance: [0.0, 0.0, 0.35],
        ..near
    };
    w.obstacles = vec![near, mid, far];
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 3);
    let mut j = [0.0; 21];
    // d = 0.2 (3-4-5 triangle), 0.25 (mid-ramp), 0.35 (beyond d̄).
    for (row, (o, d, a)) in [(near, 0.2, 1.0), (mid, 0.25, 0.5), (far, 0.35, 0.0)]
        .into_iter()
        .enumerate()
    {
        jac(o.sensor_link as usize, o.sensor_position, &mut j);
        let nd = [o.distance[0] / d, o.distance[1] / d, o.distance[2] / d];
        for col in 0..7 {
            let hd = nd[0] * j[col] + nd[1] * j[7 + col] + nd[2] * j[14 + col];
            assert!((out.jacobian[row * 7 + col] - hd).abs() < 1e-12);
        }
        assert!((out.reference[row] + 0.16 * d).abs() < 1e-12, "row {row}");
        assert!(
            (out.activation[row] - a).abs() < 1e-12,
            "row {row}: {}",
            out.activation[row]
        );
    }
    assert!((out.residual - 0.2).abs() < 1e-12);
}

#[test]
fn degenerate_cluster_is_skipped() {
    let mut h = Harness::<Obstacle>::new(PARAMS, &setup(7, 9)).unwrap();
    let mut w = World::new(7, 9);
    w.obstacles = vec![PsObstacle::default()];
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 0);
    assert!(out.residual.is_infinite());
}

#[test]
fn bad_thresholds_are_refused() {
    let err = Harness::<Obstacle>::new(
        "gain = 0.16\nactivation = { full = 0.3, off = 0.2 }",
        &setup(7, 9),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("full < off"), "{err}");
}
