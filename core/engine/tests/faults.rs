//! Fault injection for the safety behaviours of issue 6 that the other test
//! files do not cover: jerk-limited safe stop, overrun policy, frame order and
//! stamp checks, stale history. docs/SAFETY.md maps every fault to its test.

#![allow(clippy::needless_range_loop)] // joint-indexed checks read clearer with indices

mod common;

use common::{READY, build_c_posture, repo, stack, stack_text, temp_dir};
use priostack_engine::compose::{franka_panda_jerk_max, franka_panda_limits};
use priostack_engine::config::Stack;
use priostack_engine::cycle::{Fault, InputSample, Runtime, SampleData, SampleFault, Status, Tick};
use priostack_engine::perception::CalibrationFile;
use std::path::Path;

/// Velocity, acceleration and jerk of a command sequence, checked against the
/// Franka limits (jerk only from `jerk_from` on: the running controller is
/// acceleration-limited, the safe stop jerk-limited as well).
fn check_profile(cmds: &[Vec<f64>], dt: f64, jerk_from: usize) {
    let lim = franka_panda_limits();
    let jerk = franka_panda_jerk_max();
    let mut prev_a = [0.0; 7];
    for k in 1..cmds.len() {
        for i in 0..7 {
            assert!(cmds[k][i].is_finite());
            assert!(cmds[k][i].abs() <= lim.qd_max[i] + 1e-9);
            let a = (cmds[k][i] - cmds[k - 1][i]) / dt;
            assert!(
                a.abs() <= lim.qdd_max[i] * (1.0 + 1e-9),
                "cycle {k} joint {i}: acceleration {a}"
            );
            if k > jerk_from {
                let j = (a - prev_a[i]) / dt;
                assert!(
                    j.abs() <= jerk[i] * (1.0 + 1e-6),
                    "cycle {k} joint {i}: jerk {j} > {}",
                    jerk[i]
                );
            }
            prev_a[i] = a;
        }
    }
}

#[test]
fn safe_stop_is_jerk_limited_then_holds_latched_with_its_reason() {
    let dir = temp_dir("faults-stop");
    build_c_posture(&dir, "posture_c", &[]);
    // The posture task moves the arm briskly; the faulty task panics at cycle 300.
    let mut rt = stack(
        &dir,
        "[[task]]\nname = \"bad\"\nplugin = \"faulty\"\nparams = { fault = \"panic\", after = 300 }\n\n[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = { gain = 20.0 }\n",
    );
    let dt = rt.dt();
    let mut q = READY;
    let mut cmds = vec![vec![0.0; 7]];
    let mut statuses = Vec::new();
    for k in 0..1500 {
        let cmd = rt.step(k as f64 * dt, &q, &[]).unwrap().to_vec();
        for i in 0..7 {
            q[i] += cmd[i] * dt;
        }
        cmds.push(cmd);
        statuses.push(rt.status());
    }
    let stop = statuses
        .iter()
        .position(|s| *s == Status::Stopping)
        .unwrap();
    assert_eq!(stop, 300, "stop begins on the faulty cycle");
    let peak = cmds[stop].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak > 0.3, "moving fast when the fault hits: {peak} rad/s");
    // cmds[k + 1] is the command of cycle k: the stop's first command is cmds[stop + 1].
    check_profile(&cmds, dt, stop);
    let stopped = statuses.iter().position(|s| *s == Status::Stopped).unwrap();
    assert!(stopped > stop + 5, "a stop takes several cycles");
    assert!(
        cmds[stopped + 1..]
            .iter()
            .all(|c| c.iter().all(|v| *v == 0.0))
    );
    // No joint reverses while braking.
    for k in stop + 1..=stopped + 1 {
        for i in 0..7 {
            assert!(
                cmds[k][i] * cmds[stop][i] >= 0.0,
                "joint {i} reversed at {k}"
            );
        }
    }
    let reason = rt.stop_reason().unwrap();
    let text = rt.describe_fault(&reason);
    assert!(
        text.contains("task `bad`") && text.contains("panicked"),
        "{text}"
    );
    // Latched: more cycles, a stop request, still Stopped with the first reason.
    rt.request_stop();
    for k in 1500..1600 {
        rt.step(k as f64 * dt, &q, &[]).unwrap();
    }
    assert_eq!(rt.status(), Status::Stopped);
    assert_eq!(rt.stop_reason(), Some(reason));
    assert_eq!(rt.faults().safe_stops, 1);
    rt.reset();
    assert_eq!(rt.status(), Status::Running);
    assert_eq!(rt.stop_reason(), None);
}

/// What a [`priostack_engine::cycle::Pacer`] reports after a cycle that took
/// `ns`, for a stall of at least `stall_ns`: the stalled cycles are exactly
/// those the plugin slept in (a sleep never returns early), so the ticks do
/// not depend on this machine's speed.
struct FakePacer {
    consecutive: u32,
}

impl FakePacer {
    fn tick(&mut self, overrun: bool) -> Tick {
        if overrun {
            self.consecutive += 1;
        } else {
            self.consecutive = 0;
        }
        Tick {
            overrun,
            consecutive: self.consecutive,
        }
    }
}

#[test]
fn consecutive_overruns_from_a_stalling_plugin_stop_the_robot() {
    let dir = temp_dir("faults-overrun");
    build_c_posture(&dir, "posture_c", &[]);
    let stall_ms = 20u64;
    let mut rt = stack(
        &dir,
        &format!(
            "[limits]\nmax_overruns = 3\n\n[[task]]\nname = \"slow\"\nplugin = \"faulty\"\nparams = {{ fault = \"stall\", stall_ms = {stall_ms}, after = 50 }}\n\n[[task]]\nname = \"posture\"\nplugin = \"posture_c\"\nparams = {{ gain = 5.0 }}\n"
        ),
    );
    let dt = rt.dt();
    let mut q = READY;
    let mut pacer = FakePacer { consecutive: 0 };
    let mut late = false;
    let mut cmds: Vec<Vec<f64>> = Vec::new();
    let mut stop_cycle = None;
    for k in 0..500u64 {
        let tick = pacer.tick(late);
        let cmd = rt
            .step_paced(tick, k as f64 * dt, &q, &[])
            .unwrap()
            .to_vec();
        late = rt.last_cycle_ns() >= stall_ms * 1_000_000;
        for i in 0..7 {
            q[i] += cmd[i] * dt;
        }
        if rt.status() != Status::Running && stop_cycle.is_none() {
            stop_cycle = Some(k);
        }
        cmds.push(cmd);
    }
    // Cycles 50, 51, 52 stall; the ticks before cycles 51, 52, 53 are overruns
    // 1, 2, 3; the third begins the stop, after which the task no longer runs.
    assert_eq!(stop_cycle, Some(53));
    assert_eq!(rt.faults().overruns, 3);
    // The stop names the task that took the time.
    let Some(Fault::Overruns {
        consecutive: 3,
        slowest: Some((0, ns)),
    }) = rt.stop_reason()
    else {
        panic!("{:?}", rt.stop_reason());
    };
    assert!(ns >= stall_ms * 1_000_000, "{ns} ns");
    let text = rt.describe_fault(&rt.stop_reason().unwrap());
    assert!(
        text.contains("3 consecutive cycle overruns")
            && text.contains("slowest task of the cycle before: task `slow` (plugin faulty"),
        "{text}"
    );
    // Every late cycle still computed a fresh command: none repeats the one
    // before while the arm moves (a stale re-send would).
    for k in 1..cmds.len() {
        if cmds[k].iter().any(|v| *v != 0.0) {
            assert_ne!(
                cmds[k],
                cmds[k - 1],
                "cycle {k} re-sent the previous command"
            );
        }
    }
    assert_eq!(rt.status(), Status::Stopped);
}

#[test]
fn overruns_below_the_limit_are_counted_without_a_stop() {
    let dir = temp_dir("faults-overrun-ok");
    let mut rt = stack(
        &dir,
        "[limits]\nmax_overruns = 3\n\n[[task]]\nname = \"ok\"\nplugin = \"faulty\"\nparams = { fault = \"none\" }\n",
    );
    let dt = rt.dt();
    let mut pacer = FakePacer { consecutive: 0 };
    for (k, late) in [false, true, true, false, true, true, false, true]
        .into_iter()
        .enumerate()
    {
        rt.step_paced(pacer.tick(late), k as f64 * dt, &READY, &[])
            .unwrap();
    }
    assert_eq!(rt.status(), Status::Running, "never 3 in a row");
    assert_eq!(rt.faults().overruns, 5);
    assert!(
        matches!(
            rt.last_fault(),
            Some(Fault::Overruns { consecutive: 1, .. })
        ),
        "{:?}",
        rt.last_fault()
    );
}

fn bytes_input(dir: &Path, on_stale: &str) -> Runtime {
    stack(
        dir,
        &format!(
            "[inputs.aux]\ntransport = \"sim\"\ntopic = \"aux\"\nkind = \"bytes\"\nmax_age_ms = 50.0\non_stale = \"{on_stale}\"\n\n[[task]]\nname = \"ok\"\nplugin = \"faulty\"\nuses = [\"aux\"]\nparams = {{ fault = \"none\" }}\n"
        ),
    )
}

#[test]
fn duplicated_out_of_order_replayed_and_clock_jumped_frames_are_discarded_and_counted() {
    let dir = temp_dir("faults-frames");
    let mut rt = bytes_input(&dir, "hold");
    let payload = [7u8; 4];
    let dt = rt.dt();
    let s = |sequence: u64, stamp: f64| {
        Some(InputSample {
            sequence,
            stamp,
            data: SampleData::Bytes(&payload),
        })
    };
    let mut t = 0.0;
    let mut step = |rt: &mut Runtime, sample| {
        t += dt;
        rt.step(t, &READY, &[sample]).unwrap();
        t
    };
    // Accepted: sequence 10 at t.
    let t1 = step(&mut rt, None);
    step(&mut rt, s(10, t1));
    assert_eq!(rt.faults().rejected_samples, 0);
    // The same sample offered again (latest-sample semantics, or a duplicate
    // delivery): not a new frame, not acted on twice, not an error.
    for _ in 0..5 {
        step(&mut rt, s(10, t1));
    }
    assert_eq!(rt.faults().rejected_samples, 0);
    let t2 = step(&mut rt, None);
    step(&mut rt, s(11, t2));
    // Out of order: an older sequence; offered for 5 cycles, counted once.
    for _ in 0..5 {
        step(&mut rt, s(9, t2));
    }
    assert_eq!(rt.faults().rejected_samples, 1);
    assert_eq!(
        rt.last_fault(),
        Some(Fault::RejectedSample {
            input: 0,
            why: SampleFault::OutOfOrder
        })
    );
    // Replayed old frame: an old sequence with its old stamp.
    step(&mut rt, s(10, t1));
    assert_eq!(rt.faults().rejected_samples, 2);
    // Clock jumped into the future: a newer sequence stamped 1 h ahead.
    let now = step(&mut rt, None);
    step(&mut rt, s(12, now + 3600.0));
    assert_eq!(rt.faults().rejected_samples, 3);
    assert_eq!(
        rt.last_fault(),
        Some(Fault::RejectedSample {
            input: 0,
            why: SampleFault::BadStamp
        })
    );
    // Clock jumped far back: a newer sequence stamped before the last accepted one.
    step(&mut rt, s(13, t2 - 1e6));
    assert_eq!(rt.faults().rejected_samples, 4);
    // A non-finite stamp.
    step(&mut rt, s(14, f64::NAN));
    assert_eq!(rt.faults().rejected_samples, 5);
    // A good frame afterwards is accepted: the refusals did not wedge the input.
    let now = step(&mut rt, None);
    step(&mut rt, s(15, now));
    step(&mut rt, s(15, now));
    assert_eq!(rt.faults().rejected_samples, 5);
    assert!(!rt.input_stale(0));
    assert_eq!(rt.status(), Status::Running);
}

#[test]
fn a_late_subscriber_does_not_act_on_history_older_than_max_age() {
    let dir = temp_dir("faults-history");
    let urdf = repo().join("configs/robots/panda.urdf");
    let skin = repo().join("configs/skins/panda.toml");
    let body = format!(
        "[inputs.skin]\ntransport = \"sim\"\ntopic = \"skin\"\nkind = \"tactile\"\ncalibration = {:?}\nmax_age_ms = 50.0\non_stale = \"hold\"\n\n[perception.skin]\nthreshold = 150.0\nmin_taxels = 1\n\n[[task]]\nname = \"ok\"\nplugin = \"faulty\"\nuses = [\"skin\"]\nparams = {{ fault = \"none\" }}\n",
        skin.display().to_string()
    );
    let model =
        priostack_engine::robot::RobotModel::from_urdf_file(&urdf, "panda_link0", "panda_tcp")
            .unwrap();
    let cal = priostack_engine::perception::SkinCalibration::load(&skin, &|n| model.link_index(n))
        .unwrap();
    // Every taxel pressed well above threshold.
    let raw = vec![cal.baseline().saturating_add(2000); cal.taxels().len()];
    let frame = |sequence, stamp| {
        Some(InputSample {
            sequence,
            stamp,
            data: SampleData::Tactile(&raw),
        })
    };
    // Control: a fresh frame produces contacts.
    let mut rt = stack(&dir, &body);
    rt.step(1.0, &READY, &[frame(1, 0.999)]).unwrap();
    assert!(
        !rt.contacts(0).is_empty(),
        "a fresh pressed frame gives contacts"
    );
    // A subscriber joining late gets a frame 2 s old (beyond max_age 50 ms):
    // refused, counted, never turned into contacts.
    let mut rt = stack(&dir, &body);
    for k in 0..10 {
        rt.step(3.0 + k as f64 * 1e-3, &READY, &[frame(1, 1.0)])
            .unwrap();
        assert!(rt.contacts(0).is_empty(), "acted on history at cycle {k}");
    }
    assert_eq!(rt.faults().rejected_samples, 1);
    assert_eq!(
        rt.last_fault(),
        Some(Fault::RejectedSample {
            input: 0,
            why: SampleFault::BadStamp
        })
    );
    // The next fresh frame is used.
    rt.step(3.02, &READY, &[frame(2, 3.015)]).unwrap();
    assert!(!rt.contacts(0).is_empty());
}

#[test]
fn base_link_not_in_the_urdf_names_the_place_in_the_stack() {
    let dir = temp_dir("faults-base");
    let text = stack_text(&dir, "[[task]]\nname = \"x\"\nplugin = \"faulty\"\n")
        .replace("base = \"panda_link0\"", "base = \"panda_link99\"");
    let path = dir.join("stack.toml");
    std::fs::write(&path, &text).unwrap();
    let err = Runtime::new(Stack::load(&path).unwrap())
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("stack.toml:4:8") && err.contains("panda_link99"),
        "{err}"
    );
}
