//! Monitoring snapshots from a lockstep run: decimated to the configured rate,
//! dropped and counted (never blocking) when nobody drains them, and rendered
//! as the documented JSON with the stack's task and input names.

mod common;

use common::{repo, runtime};
use priostack_engine::monitor::{self, CycleTimes, SCHEMA};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};

fn lockstep() -> Lockstep {
    lockstep_of("configs/stacks/proxy_tact.toml")
}

fn lockstep_of(stack: &str) -> Lockstep {
    let rt = runtime(stack);
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    Lockstep::new(rt, scene, 0, SimConfig::default()).unwrap()
}

#[test]
fn undrained_snapshots_are_dropped_and_counted() {
    let mut ls = lockstep();
    let (mut tx, mut rx) = monitor::channel(&ls.runtime, 50.0, 2);
    assert_eq!(tx.every(), 20, "1 kHz / 50 Hz");
    for _ in 0..1000 {
        ls.step().unwrap();
        tx.offer(&ls.runtime, ls.sim.q(), CycleTimes::default);
    }
    // 50 offers in one second; the pool holds 2.
    assert_eq!(tx.sent(), 2);
    assert_eq!(tx.dropped(), 48);
    assert!(rx.next_json().is_some() && rx.next_json().is_some());
    assert!(rx.next_json().is_none());
    // Drained: the next offer goes through and reports the drops so far.
    for _ in 0..20 {
        ls.step().unwrap();
        tx.offer(&ls.runtime, ls.sim.q(), CycleTimes::default);
    }
    let v = rx.next_json().expect("a snapshot after draining");
    assert_eq!(v["monitor"]["dropped"], 48);
}

#[test]
fn state_json_names_tasks_inputs_and_contacts() {
    let mut ls = lockstep();
    let (mut tx, mut rx) = monitor::channel(&ls.runtime, 10.0, 4);
    let mut last = None;
    while ls.sim.time() < 2.0 {
        ls.step().unwrap();
        let timing = || CycleTimes {
            p50_us: 5.0,
            p99_us: 9.0,
            max_us: 12.0,
            last_us: 6.0,
            overruns: 0,
            cycles: 1,
        };
        if tx.offer(&ls.runtime, ls.sim.q(), timing) {
            last = Some(rx.next_json().unwrap());
        }
    }
    let v = last.unwrap();
    assert_eq!(v["schema"], SCHEMA);
    assert_eq!(v["status"], "running");
    let names: Vec<&str> = v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["contact", "trajectory", "avoid"]);
    assert_eq!(v["tasks"][1]["plugin"], "trajectory");
    assert_eq!(v["tasks"][1]["rows"], 3);
    assert_eq!(v["cycle_us"]["p99"], 9.0);
    assert_eq!(v["q"].as_array().unwrap().len(), 7);
    assert_eq!(v["qdot_cmd"].as_array().unwrap().len(), 7);
    let inputs: Vec<&str> = v["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["name"].as_str().unwrap())
        .collect();
    assert_eq!(inputs, ["joints", "skin", "tof"]);
}

#[test]
fn contacts_appear_in_monitoring() {
    // Tact (no avoidance) from start 1 touches the right obstacle (Fig. 6).
    let mut ls = lockstep_of("configs/stacks/tact.toml");
    let skin = ls.runtime.input_index("skin").unwrap();
    let (mut tx, mut rx) = monitor::channel(&ls.runtime, 50.0, 4);
    let mut with_contact = None;
    while ls.sim.time() < 200.0 && with_contact.is_none() {
        ls.step().unwrap();
        if tx.offer(&ls.runtime, ls.sim.q(), CycleTimes::default) {
            let had = !ls.runtime.contacts(skin).is_empty();
            let v = rx.next_json().unwrap();
            if had {
                with_contact = Some(v);
            }
        }
    }
    let c = with_contact.expect("a contact in the run");
    let first = &c["contacts"][0];
    assert_eq!(first["input"], "skin");
    assert!(first["link"].as_str().unwrap().starts_with("panda_"));
    let force = first["force"].as_f64().unwrap();
    assert!(force > 0.0);
    // The shipped skin declares its scale: newtons next to the raw counts.
    let force_n = first["force_n"]
        .as_f64()
        .expect("force_n with counts_per_newton");
    assert!(
        (force_n - force / priostack_sim::SKIN_COUNTS_PER_NEWTON).abs() < 1e-9 * force,
        "{first}"
    );
}

#[test]
fn stack_query_lists_every_plugin() {
    let ls = lockstep();
    let v = monitor::stack_json(&ls.runtime);
    assert_eq!(v["tasks"].as_array().unwrap().len(), 3);
    assert_eq!(v["tasks"][2]["plugin"], "obstacle");
    assert!(v["tasks"][2]["version"].as_str().unwrap().contains('.'));
    assert!(v["text"].as_str().unwrap().contains("[[task]]"));
    assert_eq!(v["robot"]["dof"], 7);
}
