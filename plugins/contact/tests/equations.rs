//! The contact task against eq. 6–7 computed by hand.
#![allow(clippy::needless_range_loop)] // the equations are written index by index
use contact::Contact;
use priostack_sdk::abi::PsContact;
use priostack_sdk::testing::{Harness, World, setup};

/// A Jacobian whose entries depend on link, row and column, so a wrong index shows.
fn jac(link: usize, _p: [f64; 3], out: &mut [f64]) -> bool {
    for r in 0..3 {
        for c in 0..7 {
            out[r * 7 + c] = (link as f64 + 1.0) * 0.1 * (r as f64 + 1.0) + 0.01 * c as f64;
        }
    }
    true
}

fn world(contacts: Vec<PsContact>) -> World {
    let mut w = World::new(7, 9);
    w.contacts = contacts;
    w.jacobian = Box::new(jac);
    w
}

const PARAMS: &str = "gain = 5e-6\nactivation = { on = 400.0, full = 800.0 }";

#[test]
fn gradient_is_gamma_h_transpose_f() {
    let mut h = Harness::<Contact>::new(PARAMS, &setup(7, 9)).unwrap();
    let n = [0.0, 0.6, 0.8];
    let c1 = PsContact {
        link: 5,
        taxels: 4,
        point: [0.1, 0.2, 0.3],
        normal: n,
        force: 1000.0,
    };
    let c2 = PsContact {
        link: 8,
        taxels: 2,
        point: [0.0, 0.0, 0.5],
        normal: [1.0, 0.0, 0.0],
        force: 600.0,
    };
    let out = h.update(&world(vec![c1, c2])).unwrap();
    assert_eq!(out.rows, 2);
    let mut j = [0.0; 21];
    // Expected, by hand: H_j = n_jᵀ J(link_j); a(1000) = 1, a(600) = ½ (mid-ramp);
    // v = γ Σ a_j f_j H_jᵀ.
    let mut v = [0.0; 7];
    for (row, (c, a)) in [(c1, 1.0), (c2, 0.5)].into_iter().enumerate() {
        jac(c.link as usize, c.point, &mut j);
        for col in 0..7 {
            let hc = c.normal[0] * j[col] + c.normal[1] * j[7 + col] + c.normal[2] * j[14 + col];
            assert!((out.jacobian[row * 7 + col] - hc).abs() < 1e-12);
            v[col] += 5e-6 * a * c.force * hc;
        }
        assert!(
            (out.activation[row] - a).abs() < 1e-12,
            "activation {row}: {}",
            out.activation[row]
        );
    }
    for col in 0..7 {
        assert!(
            (out.gradient[col] - v[col]).abs() < 1e-15,
            "col {col}: {} vs {}",
            out.gradient[col],
            v[col]
        );
    }
    assert!((out.residual - (1000.0f64.powi(2) + 600.0f64.powi(2))).abs() < 1e-9);
}

#[test]
fn below_threshold_contributes_nothing() {
    let mut h = Harness::<Contact>::new(PARAMS, &setup(7, 9)).unwrap();
    let c = PsContact {
        link: 5,
        taxels: 1,
        point: [0.0; 3],
        normal: [0.0, 0.0, 1.0],
        force: 300.0,
    };
    let out = h.update(&world(vec![c])).unwrap();
    assert_eq!(out.rows, 1);
    assert_eq!(out.activation[0], 0.0);
    assert!(out.gradient.iter().all(|g| *g == 0.0));
}

#[test]
fn no_contacts_no_rows() {
    let mut h = Harness::<Contact>::new(PARAMS, &setup(7, 9)).unwrap();
    let out = h.update(&world(vec![])).unwrap();
    assert_eq!(out.rows, 0);
    assert!(out.gradient.iter().all(|g| *g == 0.0));
}

#[test]
fn bad_params_are_refused() {
    for (params, needle) in [
        (
            "gain = -1.0\nactivation = { on = 400.0, full = 800.0 }",
            "gain",
        ),
        (
            "gain = 1e-6\nactivation = { on = 800.0, full = 400.0 }",
            "on < full",
        ),
        (
            "gain = 1e-6\nactivation = { on = 400.0, full = 800.0 }\ngian = 3",
            "gian",
        ),
    ] {
        let err = Harness::<Contact>::new(params, &setup(7, 9))
            .err()
            .expect(params);
        assert!(err.to_string().contains(needle), "{err}");
    }
}
