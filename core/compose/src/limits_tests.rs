//! Joint-limit task and saturator tests: limits never exceeded on random
//! inputs, direction kept, braking within acceleration and jerk limits.

use crate::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[42; 32]),
    )
}

#[test]
fn panda_limits_validate() {
    let cfg = franka_panda_limits();
    assert_eq!(cfg.dof(), 7);
    cfg.validate().expect("valid");
    let mut bad = cfg.clone();
    bad.q_max[3] = -3.5;
    assert!(matches!(
        bad.validate(),
        Err(LimitsConfigError::Range { joint: 3, .. })
    ));
    let mut bad = cfg.clone();
    bad.qdd_max.pop();
    assert!(matches!(
        bad.validate(),
        Err(LimitsConfigError::Length {
            field: "qdd_max",
            ..
        })
    ));
    let mut bad = cfg.clone();
    bad.qd_max[5] = 0.0;
    assert!(matches!(
        bad.validate(),
        Err(LimitsConfigError::NotPositive { joint: 5, .. })
    ));
    let mut bad = cfg;
    bad.margin = 2.0;
    assert!(matches!(
        bad.validate(),
        Err(LimitsConfigError::Margin { .. })
    ));
    assert!(matches!(
        Saturator::try_new(franka_panda_limits(), 0.0),
        Err(LimitsConfigError::Dt(_))
    ));
}

#[test]
fn joint_limit_activation_zero_in_middle_one_at_limit() {
    let cfg = franka_panda_limits();
    let n = cfg.dof();
    let (mut j, mut r, mut a) = (vec![9.0; n * n], vec![9.0; n], vec![9.0; n]);
    let mid: Vec<f64> = (0..n)
        .map(|i| 0.5 * (cfg.q_min[i] + cfg.q_max[i]))
        .collect();
    assert_eq!(joint_limit_level(&cfg, &mid, &mut j, &mut r, &mut a), n);
    for i in 0..n {
        for k in 0..n {
            assert_eq!(j[i * n + k], if i == k { 1.0 } else { 0.0 });
        }
    }
    assert!(a.iter().all(|&x| x == 0.0), "{a:?}");
    assert!(r.iter().all(|&x| x == 0.0), "{r:?}");
    // at the upper limit: fully active, pushing down by gain·margin
    joint_limit_level(&cfg, &cfg.q_max, &mut j, &mut r, &mut a);
    for i in 0..n {
        assert_eq!(a[i], 1.0);
        assert!((r[i] + cfg.gain * cfg.margin).abs() < 1e-12);
    }
    joint_limit_level(&cfg, &cfg.q_min, &mut j, &mut r, &mut a);
    for i in 0..n {
        assert_eq!(a[i], 1.0);
        assert!((r[i] - cfg.gain * cfg.margin).abs() < 1e-12);
    }
    // halfway into the margin zone: the bell's midpoint, reference continuous
    let half: Vec<f64> = (0..n).map(|i| cfg.q_max[i] - 0.5 * cfg.margin).collect();
    joint_limit_level(&cfg, &half, &mut j, &mut r, &mut a);
    for i in 0..n {
        assert!((a[i] - 0.5).abs() < 1e-9);
        assert!((r[i] + 0.5 * cfg.gain * cfg.margin).abs() < 1e-12);
    }
    // just outside the zone
    let edge: Vec<f64> = (0..n).map(|i| cfg.q_min[i] + cfg.margin + 1e-9).collect();
    joint_limit_level(&cfg, &edge, &mut j, &mut r, &mut a);
    assert!(a.iter().all(|&x| x == 0.0));
    // beyond the limit: still 1 and pushing back harder
    let beyond: Vec<f64> = (0..n).map(|i| cfg.q_max[i] + 0.05).collect();
    joint_limit_level(&cfg, &beyond, &mut j, &mut r, &mut a);
    for i in 0..n {
        assert_eq!(a[i], 1.0);
        assert!(r[i] < -cfg.gain * cfg.margin);
    }
    let mut nan = mid.clone();
    nan[2] = f64::NAN;
    joint_limit_level(&cfg, &nan, &mut j, &mut r, &mut a);
    assert!(a[2].is_nan() && r[2].is_nan());
}

#[test]
fn saturator_never_exceeds_limits_on_random_inputs() {
    let cfg = franka_panda_limits();
    let dt = 1e-3;
    let n = cfg.dof();
    let lo = cfg.q_min.clone();
    let hi = cfg.q_max.clone();
    let strat = proptest::collection::vec(
        (
            proptest::collection::vec(0.0..1.0f64, n),
            proptest::collection::vec(-10.0..10.0f64, n),
        ),
        1..40,
    );
    runner(128)
        .run(&strat, |steps| {
            let mut sat = Saturator::new(cfg.clone(), dt);
            for (u, cmd) in steps {
                let q: Vec<f64> = (0..n).map(|i| lo[i] + u[i] * (hi[i] - lo[i])).collect();
                let prev = sat.last().to_vec();
                let mut qd = cmd.clone();
                let rep = sat.apply(&q, &mut qd).expect("finite");
                for i in 0..n {
                    prop_assert!(qd[i].abs() <= cfg.qd_max[i] * (1.0 + 1e-12));
                    prop_assert!(
                        (qd[i] - prev[i]).abs() <= cfg.qdd_max[i] * dt * (1.0 + 1e-9) + 1e-15
                    );
                }
                prop_assert!(rep.velocity_scale <= 1.0 && rep.position_scale <= 1.0);
                prop_assert_eq!(sat.last(), &qd[..]);
            }
            Ok(())
        })
        .expect("saturator limits");
}

/// Closed loop over random task outputs and start states: integrating the saturated
/// command never leaves the position limits, never exceeds velocity or acceleration
/// limits, and the command keeps the direction of the task output (scaled by
/// `velocity_scale·position_scale`, then moved from the last command along the
/// straight line toward it).
#[test]
fn closed_loop_random_outputs_stay_in_limits_and_keep_direction() {
    let cfg = franka_panda_limits();
    let dt = 1e-3;
    let n = cfg.dof();
    let strat = (
        proptest::collection::vec(0.05..0.95f64, n),
        proptest::collection::vec(
            (proptest::collection::vec(-10.0..10.0f64, n), 1usize..200),
            1..8,
        ),
    );
    runner(96)
        .run(&strat, |(u, segments)| {
            let mut q: Vec<f64> = (0..n)
                .map(|i| cfg.q_min[i] + u[i] * (cfg.q_max[i] - cfg.q_min[i]))
                .collect();
            let mut sat = Saturator::new(cfg.clone(), dt);
            let mut braked = 0usize;
            let mut total = 0usize;
            for (cmd, cycles) in segments {
                for _ in 0..cycles {
                    total += 1;
                    let prev = sat.last().to_vec();
                    let mut qd = cmd.clone();
                    let rep = sat.apply(&q, &mut qd).expect("finite");
                    let c = rep.velocity_scale * rep.position_scale;
                    for i in 0..n {
                        prop_assert!(qd[i].abs() <= cfg.qd_max[i] * (1.0 + 1e-12));
                        prop_assert!(
                            (qd[i] - prev[i]).abs() <= cfg.qdd_max[i] * dt * (1.0 + 1e-9) + 1e-15
                        );
                        // On the segment from the last command to c·cmd, unless
                        // a position limit made the joint brake on its own.
                        let want = prev[i] + rep.acceleration_scale * (c * cmd[i] - prev[i]);
                        if rep.braking_joint.is_none() {
                            prop_assert!((qd[i] - want).abs() <= 1e-9, "direction");
                        } else {
                            braked += 1;
                        }
                    }
                    for i in 0..n {
                        q[i] += qd[i] * dt;
                        prop_assert!(
                            q[i] <= cfg.q_max[i] + 1e-9 && q[i] >= cfg.q_min[i] - 1e-9,
                            "joint {i} left its limits: {}",
                            q[i]
                        );
                    }
                }
            }
            // The override is for emergencies, not the rule.
            prop_assert!(
                braked <= total * n / 2,
                "braked {} of {}",
                braked,
                total * n
            );
            Ok(())
        })
        .expect("closed-loop limits");
}

/// Jerk-limited safe stop from random states within the limits: every cycle changes
/// velocity by ≤ qdd·dt and acceleration by ≤ jerk·dt, no joint reverses, and all
/// joints reach and hold zero within the time a jerk-limited stop needs.
#[test]
fn jerk_limited_brake_stays_in_limits_and_reaches_zero() {
    let cfg = franka_panda_limits();
    let jerk = franka_panda_jerk_max();
    let dt = 1e-3;
    let n = cfg.dof();
    let strat = (
        proptest::collection::vec(-1.0..1.0f64, n),
        proptest::collection::vec(-1.0..1.0f64, n),
    );
    runner(256)
        .run(&strat, |(v, a)| {
            let mut sat = Saturator::new(cfg.clone(), dt);
            sat.set_jerk_limits(Some(jerk.clone())).expect("valid");
            // Reach (v, a): last = v − a·dt then v, both within the limits.
            let v: Vec<f64> = (0..n).map(|i| v[i] * cfg.qd_max[i]).collect();
            let a: Vec<f64> = (0..n).map(|i| a[i] * cfg.qdd_max[i]).collect();
            let before: Vec<f64> = (0..n).map(|i| v[i] - a[i] * dt).collect();
            sat.reset(&before);
            sat.remember(&v);
            let mut out = vec![0.0; n];
            let (mut pv, mut pa) = (v.clone(), a.clone());
            let mut stopped_at = None;
            for k in 0..2000 {
                let done = sat.brake(&mut out);
                for i in 0..n {
                    let acc = (out[i] - pv[i]) / dt;
                    prop_assert!(
                        acc.abs() <= cfg.qdd_max[i] * (1.0 + 1e-9),
                        "cycle {} joint {}: acceleration {}",
                        k,
                        i,
                        acc
                    );
                    prop_assert!(
                        (acc - pa[i]).abs() <= jerk[i] * dt * (1.0 + 1e-6),
                        "cycle {} joint {}: jerk {}",
                        k,
                        i,
                        (acc - pa[i]) / dt
                    );
                    pa[i] = acc;
                }
                pv.copy_from_slice(&out);
                if done && stopped_at.is_none() {
                    stopped_at = Some(k);
                }
                if stopped_at.is_some() {
                    prop_assert!(done && out.iter().all(|x| *x == 0.0), "holds zero");
                }
            }
            // Upper bound of a jerk-limited stop: ramp to −qdd, cruise, ramp back, plus
            // the ramp from the initial acceleration (all per joint).
            let bound = (0..n)
                .map(|i| {
                    let (am, j) = (cfg.qdd_max[i], jerk[i]);
                    (v[i].abs() / am + 2.0 * am / j + 2.0 * am / j) / dt + 5.0
                })
                .fold(0.0, f64::max);
            let k = stopped_at.expect("stops");
            prop_assert!(
                (k as f64) <= bound,
                "stopped after {} cycles > {}",
                k,
                bound
            );
            Ok(())
        })
        .expect("jerk-limited brake");
}

#[test]
fn jerk_limited_brake_does_not_reverse_and_is_slower_than_acceleration_only() {
    let cfg = franka_panda_limits();
    let dt = 1e-3;
    let stop_cycles = |jerk: Option<Vec<f64>>| {
        let mut sat = Saturator::new(cfg.clone(), dt);
        sat.set_jerk_limits(jerk).expect("valid");
        sat.reset(&[1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mut out = [0.0; 7];
        let mut k = 0;
        while !sat.brake(&mut out) {
            assert!(out[0] >= 0.0 && out[1] <= 0.0, "reversed at {k}: {out:?}");
            k += 1;
            assert!(k < 10_000);
        }
        k
    };
    let plain = stop_cycles(None);
    let jerky = stop_cycles(Some(franka_panda_jerk_max()));
    // Joint 2 (7.5 rad/s², 3750 rad/s³) sets both: 1/7.5 s = 133.3 ms without jerk
    // limits, one 2 ms ramp (7.5/3750 s) longer with them, within a cycle of rounding.
    assert_eq!(plain, 133, "acceleration-only stop");
    assert!(
        (jerky as i64 - 135).abs() <= 1,
        "jerk-limited stop takes {jerky} cycles"
    );
    let mut sat = Saturator::new(cfg.clone(), dt);
    assert!(sat.set_jerk_limits(Some(vec![1.0; 6])).is_err());
    assert!(sat.set_jerk_limits(Some(vec![-1.0; 7])).is_err());
}

#[test]
fn saturator_keeps_direction_when_only_velocity_limited() {
    let cfg = franka_panda_limits();
    let n = cfg.dof();
    let q = vec![0.0, 0.0, 0.0, -1.5, 0.0, 1.8, 0.0];
    let mut sat = Saturator::new(cfg.clone(), 1e-3);
    let cmd = [3.0, -1.0, 0.5, 0.2, -0.1, 0.0, 0.4];
    sat.reset(&[
        2.175 * 3.0 / 3.0,
        -2.175 / 3.0,
        2.175 * 0.5 / 3.0,
        0.145,
        -0.0725,
        0.0,
        0.29,
    ]);
    let mut qd = cmd;
    let rep = sat.apply(&q, &mut qd).expect("finite");
    assert!((rep.velocity_scale - 2.175 / 3.0).abs() < 1e-12);
    assert_eq!(rep.velocity_joint, Some(0));
    assert_eq!(rep.position_scale, 1.0);
    assert_eq!(rep.acceleration_scale, 1.0, "{rep:?}");
    for i in 0..n {
        assert!((qd[i] - cmd[i] * 2.175 / 3.0).abs() < 1e-12);
    }
    assert!((qd[0] - 2.175).abs() < 1e-12);
}

#[test]
fn saturator_brakes_before_position_limit_and_ramps_acceleration() {
    let cfg = franka_panda_limits();
    let dt = 1e-3;
    // drive joint 2 (index 1) toward q_max at full speed and integrate: it must stop inside
    let mut sat = Saturator::new(cfg.clone(), dt);
    let mut q = vec![0.0, 1.0, 0.0, -1.5, 0.0, 1.8, 0.0];
    let mut peak: f64 = 0.0;
    for _ in 0..5000 {
        let mut qd = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        sat.apply(&q, &mut qd).expect("finite");
        peak = peak.max(qd[1]);
        for i in 0..7 {
            q[i] += qd[i] * dt;
        }
        assert!(q[1] <= cfg.q_max[1] + 1e-12, "q = {}", q[1]);
    }
    assert!(
        (peak - cfg.qd_max[1]).abs() < 1e-9,
        "reached the velocity limit: {peak}"
    );
    assert!(cfg.q_max[1] - q[1] < 1e-3, "ended near the limit: {}", q[1]);
    // safe stop: zero command decelerates at the acceleration limit
    let mut sat = Saturator::new(cfg.clone(), dt);
    sat.reset(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let mut qd = [0.0; 7];
    let rep = sat
        .apply(&[0.0, 0.0, 0.0, -1.5, 0.0, 1.8, 0.0], &mut qd)
        .expect("finite");
    assert!((qd[0] - (1.0 - 15.0 * dt)).abs() < 1e-12);
    assert_eq!(rep.acceleration_joint, Some(0));
}

#[test]
fn saturator_rejects_non_finite_and_wrong_sizes() {
    let cfg = franka_panda_limits();
    let mut sat = Saturator::new(cfg, 1e-3);
    let q = [0.0, 0.0, 0.0, -1.5, 0.0, 1.8, 0.0];
    let mut qd = [0.0, 0.1, f64::NAN, 0.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        sat.apply(&q, &mut qd),
        Err(SaturateError::NonFinite {
            field: "qdot",
            index: 2,
            ..
        })
    ));
    let mut qd = [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        sat.apply(&q, &mut qd),
        Err(SaturateError::NonFinite { index: 1, .. })
    ));
    let mut bad_q = q;
    bad_q[6] = f64::NAN;
    let mut qd = [0.0; 7];
    assert!(matches!(
        sat.apply(&bad_q, &mut qd),
        Err(SaturateError::NonFinite {
            field: "q",
            index: 6,
            ..
        })
    ));
    let mut short = [0.0; 6];
    assert!(matches!(
        sat.apply(&q, &mut short),
        Err(SaturateError::Length {
            field: "qdot",
            expected: 7,
            found: 6
        })
    ));
    assert_eq!(sat.last(), &[0.0; 7]);
}
