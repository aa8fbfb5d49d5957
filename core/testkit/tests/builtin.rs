//! The testkit against known plugins: a conforming one passes, each kind of
//! misbehaviour of the `faulty` plugin is caught and named.

use priostack_testkit::{Conformance, ConformanceError, Robot, library};

#[test]
fn contact_plugin_conforms_on_panda_and_ur5() {
    let params = "gain = 5e-6\nactivation = { on = 400.0, full = 800.0 }";
    for robot in [Robot::Panda, Robot::Ur5] {
        let r = Conformance::new(library("contact"))
            .params(params)
            .robot(robot)
            .assert();
        assert_eq!(r.name, "contact");
        assert!(r.max_rows_used >= 1, "random states had contacts: {r:?}");
        assert!(r.alloc_counted_updates > 0, "allocation check ran: {r:?}");
    }
}

fn faulty(params: &str) -> Result<priostack_testkit::Report, ConformanceError> {
    Conformance::new(library("faulty"))
        .params(params)
        .states(20)
        .run()
}

#[test]
fn a_well_behaved_faulty_passes() {
    faulty("fault = \"none\"").unwrap();
}

#[test]
fn each_fault_is_caught() {
    for (fault, expect) in [
        ("panic", "finite outputs"),
        ("nan", "finite outputs"),
        ("inf_jacobian", "finite outputs"),
        ("error", "finite outputs"),
        ("panic_in_new", "create failed"),
        ("bogus", "create failed"),
        ("alloc", "allocation"),
    ] {
        let err = faulty(&format!("fault = \"{fault}\"\nafter = 3")).expect_err(fault);
        assert!(err.to_string().contains(expect), "{fault}: {err}");
    }
}

#[test]
fn a_missing_library_fails_the_handshake() {
    let err = Conformance::new("/nonexistent/libnothing.so")
        .run()
        .unwrap_err();
    assert!(matches!(err, ConformanceError::Load(_)), "{err}");
}
