use super::*;
use crate::cycle::{OutputFault, SampleFault};

#[test]
fn faults_are_described_by_name() {
    let names = Names {
        tasks: vec![("avoid".into(), "obstacle".into(), "0.1.0".into())],
        inputs: vec![("tof".into(), "tof".into())],
        links: vec![],
        max_age_ms: vec![250.0],
        isolation: vec![],
        counts_per_newton: vec![],
    };
    assert_eq!(
        names.describe(&Fault::TaskOutput {
            task: 0,
            what: OutputFault::NonFiniteJacobian
        }),
        "task `avoid` (plugin obstacle 0.1.0): output rejected: NonFiniteJacobian"
    );
    assert_eq!(
        names.describe(&Fault::StaleInput { input: 0, age: 0.3 }),
        "input `tof`: stale (300 ms old, max_age_ms = 250)"
    );
    assert_eq!(
        names.describe(&Fault::RejectedSample {
            input: 3,
            why: SampleFault::OutOfOrder
        }),
        "input #3: sample refused: OutOfOrder"
    );
}

#[test]
fn non_finite_values_become_null() {
    assert_eq!(finite(f64::NAN), Value::Null);
    assert_eq!(finite(1.5), json!(1.5));
}
