//! The runtime end to end without the simulator: real plugins (Rust and C)
//! loaded from a stack file, driven by a test-side integrator, with faults
//! injected through the `faulty` plugin and through the inputs.

#![allow(clippy::needless_range_loop)] // joint-indexed checks read clearer with indices

mod common;

use common::{READY, build_c_posture, repo, stack, temp_dir};
use priostack_engine::config::Stack;
use priostack_engine::cycle::{Fault, InputSample, OutputFault, Runtime, SampleData, Status};

/// Franka joint acceleration limits (docs/ARCHITECTURE.md, appendix) for checking commands.
const QDD: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
const QD: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];

/// Run `cycles` cycles integrating q with the command; check every command is
/// finite and within velocity and acceleration limits. Returns q.
fn drive(
    rt: &mut Runtime,
    q: &mut [f64; 7],
    cycles: usize,
    samples: &[Option<InputSample<'_>>],
) -> Vec<Status> {
    let dt = rt.dt();
    let mut prev = [0.0; 7];
    let mut statuses = Vec::new();
    for k in 0..cycles {
        let t = k as f64 * dt;
        let cmd = rt.step(t, q, samples).unwrap().to_vec();
        for i in 0..7 {
            assert!(cmd[i].is_finite(), "cycle {k}: non-finite command");
            assert!(
                cmd[i].abs() <= QD[i] + 1e-9,
                "cycle {k}: joint {i} velocity {}",
                cmd[i]
            );
            assert!(
                (cmd[i] - prev[i]).abs() <= QDD[i] * dt + 1e-9,
                "cycle {k}: joint {i} jumps {} -> {}",
                prev[i],
                cmd[i]
            );
            q[i] += cmd[i] * dt;
        }
        prev.copy_from_slice(&cmd);
        statuses.push(rt.status());
    }
    statuses
}

#[test]
fn c_plugin_runs_in_a_stack_and_centres_the_joints() {
    let dir = temp_dir("rt-c");
    build_c_posture(&dir, "posture_c", &[]);
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = { gain = 1.0 }\n",
    );
    assert_eq!(rt.task_plugins().next(), Some(("posture_c", "0.1.0")));
    let mut q = READY;
    let mid: Vec<f64> = (0..7)
        .map(|i| 0.5 * (rt.model().limits().q_min[i] + rt.model().limits().q_max[i]))
        .collect();
    let dist = |q: &[f64; 7]| {
        q.iter()
            .zip(&mid)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let before = dist(&q);
    drive(&mut rt, &mut q, 3000, &[]);
    let after = dist(&q);
    assert!(
        after < 0.1 * before,
        "posture task centres the joints: {before} -> {after}"
    );
    let r = rt.task_report(0).unwrap();
    assert!(
        r.ran && r.rows == 7 && (r.residual - after).abs() < 0.05,
        "{r:?}"
    );
    assert_eq!(rt.status(), Status::Running);
}

#[test]
fn a_panicking_task_triggers_a_latched_safe_stop() {
    let dir = temp_dir("rt-panic");
    build_c_posture(&dir, "posture_c", &[]);
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"bad\"\nplugin = \"faulty\"\nparams = { fault = \"panic\", after = 500 }\n\n[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = { gain = 2.0 }\n",
    );
    let mut q = READY;
    let statuses = drive(&mut rt, &mut q, 1500, &[]);
    assert!(statuses[..500].iter().all(|s| *s == Status::Running));
    assert_eq!(
        statuses[500],
        Status::Stopping,
        "stop begins on the faulty cycle"
    );
    assert_eq!(*statuses.last().unwrap(), Status::Stopped);
    assert!(
        rt.command().iter().all(|c| *c == 0.0),
        "stopped means zero velocity"
    );
    let fault = rt.stop_reason().unwrap();
    assert!(
        matches!(
            fault,
            Fault::TaskError {
                task: 0,
                status: priostack_abi::PS_ERR_PANIC
            }
        ),
        "{fault:?}"
    );
    let text = rt.describe_fault(&fault);
    assert!(
        text.contains("task `bad`") && text.contains("plugin faulty") && text.contains("panicked"),
        "{text}"
    );
    assert_eq!(
        rt.faults().task_errors,
        1,
        "a poisoned instance is not called again while stopped"
    );
    // Latched: still stopped after more cycles; reset clears it.
    drive(&mut rt, &mut q, 10, &[]);
    assert_eq!(rt.status(), Status::Stopped);
    rt.reset();
    assert_eq!(rt.status(), Status::Running);
}

#[test]
fn a_nan_output_drops_the_task_and_the_rest_keeps_running() {
    let dir = temp_dir("rt-nan");
    build_c_posture(&dir, "posture_c", &[]);
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"bad\"\nplugin = \"faulty\"\non_error = \"drop_task\"\nparams = { fault = \"nan\", after = 100 }\n\n[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = { gain = 1.0 }\n",
    );
    let mut q = READY;
    let statuses = drive(&mut rt, &mut q, 400, &[]);
    assert!(statuses.iter().all(|s| *s == Status::Running));
    assert!(rt.task_report(0).unwrap().dropped);
    assert!(rt.task_report(1).unwrap().ran);
    assert_eq!(
        rt.last_fault(),
        Some(Fault::TaskOutput {
            task: 0,
            what: OutputFault::NonFiniteReference
        })
    );
    assert_eq!(rt.faults().bad_outputs, 1);
}

#[test]
fn wrong_row_counts_and_infinite_jacobians_are_rejected() {
    for (name, params, what) in [
        (
            "inf",
            "fault = \"inf_jacobian\"",
            OutputFault::NonFiniteJacobian,
        ),
        (
            "nan-gradient",
            "fault = \"nan\", gradient = true",
            OutputFault::NonFiniteReference,
        ),
    ] {
        let dir = temp_dir(&format!("rt-{name}"));
        let mut rt = stack(
            &dir,
            &format!("[[task]]\nname = \"bad\"\nplugin = \"faulty\"\nparams = {{ {params} }}\n"),
        );
        let mut q = READY;
        drive(&mut rt, &mut q, 50, &[]);
        assert_eq!(
            rt.stop_reason(),
            Some(Fault::TaskOutput { task: 0, what }),
            "{name}"
        );
    }
    let dir = temp_dir("rt-rows");
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"bad\"\nplugin = \"faulty\"\nparams = { fault = \"too_many_rows\" }\n",
    );
    let mut q = READY;
    drive(&mut rt, &mut q, 50, &[]);
    assert!(
        matches!(rt.stop_reason(), Some(Fault::TaskError { task: 0, .. })),
        "{:?}",
        rt.stop_reason()
    );
}

#[test]
fn a_stale_input_stops_and_refused_samples_are_counted() {
    let dir = temp_dir("rt-stale");
    let mut rt = stack(
        &dir,
        "[inputs.aux]\ntransport = \"sim\"\ntopic = \"aux\"\nkind = \"bytes\"\nmax_age_ms = 50.0\non_stale = \"stop\"\n\n[[task]]\nname = \"ok\"\nplugin = \"faulty\"\nuses = [\"aux\"]\nparams = { fault = \"none\" }\n",
    );
    let payload = [1u8, 2, 3];
    let dt = rt.dt();
    let mut q = READY;
    // Fresh samples every 10 cycles keep it running.
    for k in 0..200u64 {
        let t = k as f64 * dt;
        let s = InputSample {
            sequence: k / 10,
            stamp: (k / 10 * 10) as f64 * dt,
            data: SampleData::Bytes(&payload),
        };
        rt.step(t, &q, &[Some(s)]).unwrap();
    }
    assert_eq!(rt.status(), Status::Running);
    // A replayed old sample is refused and counted.
    let old = InputSample {
        sequence: 3,
        stamp: 0.03,
        data: SampleData::Bytes(&payload),
    };
    rt.step(0.2, &q, &[Some(old)]).unwrap();
    assert_eq!(rt.faults().rejected_samples, 1);
    // Then the publisher dies: after max_age the stack's policy (stop) applies.
    let last = InputSample {
        sequence: 19,
        stamp: 0.19,
        data: SampleData::Bytes(&payload),
    };
    let mut stopped_at = None;
    for k in 201..400u64 {
        let t = k as f64 * dt;
        rt.step(t, &q, &[Some(last)]).unwrap();
        if rt.status() != Status::Running && stopped_at.is_none() {
            stopped_at = Some(t);
        }
        q.iter_mut()
            .zip(rt.command())
            .for_each(|(a, v)| *a += v * dt);
    }
    let t = stopped_at.expect("stale input stops the robot");
    assert!(
        (t - (0.19 + 0.05)).abs() < 2.0 * dt,
        "stopped at {t}, expected at 0.24"
    );
    assert!(matches!(
        rt.stop_reason(),
        Some(Fault::StaleInput { input: 0, .. })
    ));
    assert!(
        rt.describe_fault(&rt.stop_reason().unwrap())
            .contains("input `aux`: stale")
    );
}

#[test]
fn non_finite_joint_state_stops_without_forwarding_nan() {
    let dir = temp_dir("rt-badq");
    build_c_posture(&dir, "posture_c", &[]);
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = { gain = 1.0 }\n",
    );
    let mut q = READY;
    drive(&mut rt, &mut q, 100, &[]);
    let mut bad = q;
    bad[3] = f64::NAN;
    let cmd = rt.step(0.1, &bad, &[]).unwrap();
    assert!(cmd.iter().all(|c| c.is_finite()));
    assert_eq!(rt.stop_reason(), Some(Fault::BadState));
}

#[test]
fn unknown_tip_link_names_the_place_in_the_stack() {
    let dir = temp_dir("rt-tip");
    let text = format!(
        "[robot]\nurdf = {:?}\nbase = \"panda_link0\"\ntip = \"panda_gripper\"\n\n[output]\ntransport = \"sim\"\ntopic = \"c\"\n\n[[task]]\nname = \"x\"\nplugin = \"faulty\"\n",
        repo()
            .join("configs/robots/panda.urdf")
            .display()
            .to_string()
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    let err = Runtime::new(Stack::load(&path).unwrap())
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("stack.toml:4:7") && err.contains("panda_gripper"),
        "{err}"
    );
}
