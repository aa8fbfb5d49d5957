//! Joint limits: the top-priority joint-limit task and the final command saturation.
//!
//! Two layers keep a command inside the robot's joint limits:
//! 1. [`joint_limit_level`], a reference-form task meant to be the first level of the
//!    composer. Row `i` is `e_iᵀ`; its activation rises with the Inc bell from 0 at `margin`
//!    inside a position limit to 1 at the limit, and its reference pushes the joint back to the
//!    edge of the margin zone (`ẋ_i = −gain·(q_i − (q_max,i − margin))` near `q_max`, mirrored
//!    near `q_min`, 0 elsewhere). With activation 1 no lower task can move the joint outward.
//! 2. [`Saturator`], applied to the composed `q̇` just before it is sent: it never lets
//!    velocity, braking distance or acceleration limits be exceeded, scaling whole vectors so
//!    the direction of motion is kept where possible (position limits win over direction).
//!    A safe stop is [`Saturator::brake`] every cycle: it decelerates within the acceleration
//!    limits and, when set, the jerk limits ([`franka_panda_jerk_max`] for a Panda).

use super::ComposeError;
use super::pinv::{dec, inc};

/// Joint limits of a robot (one entry per joint) plus the joint-limit task's tuning.
#[derive(Clone, Debug, PartialEq)]
pub struct JointLimitsConfig {
    /// Lower position limits (rad).
    pub q_min: Vec<f64>,
    /// Upper position limits (rad).
    pub q_max: Vec<f64>,
    /// Velocity limits (rad/s), > 0.
    pub qd_max: Vec<f64>,
    /// Acceleration limits (rad/s²), > 0.
    pub qdd_max: Vec<f64>,
    /// Width (rad) of the activation zone inside each position limit.
    pub margin: f64,
    /// Gain (1/s) of the joint-limit task's push-back reference.
    pub gain: f64,
}

/// Invalid [`JointLimitsConfig`] or saturator time step.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LimitsConfigError {
    /// A per-joint list has a different length from `q_min`.
    #[error("joint limits: {field} has {found} entries but q_min has {expected}")]
    Length {
        /// The list.
        field: &'static str,
        /// `q_min.len()`.
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// `q_min ≥ q_max` or a non-finite position limit.
    #[error("joint limits: joint {joint} has q_min = {q_min} not below q_max = {q_max}")]
    Range {
        /// Joint index.
        joint: usize,
        /// Lower limit.
        q_min: f64,
        /// Upper limit.
        q_max: f64,
    },
    /// A velocity or acceleration limit that is not finite and positive.
    #[error("joint limits: {field}[{joint}] = {value} must be finite and > 0")]
    NotPositive {
        /// `qd_max` or `qdd_max`.
        field: &'static str,
        /// Joint index.
        joint: usize,
        /// The value.
        value: f64,
    },
    /// `margin` not finite, negative, or not below half of a joint's range.
    #[error(
        "joint limits: margin = {margin} must be finite, ≥ 0 and below half of joint {joint}'s range"
    )]
    Margin {
        /// The margin.
        margin: f64,
        /// The joint with the narrowest range.
        joint: usize,
    },
    /// `gain` not finite or negative.
    #[error("joint limits: gain = {0} must be finite and ≥ 0")]
    Gain(f64),
    /// Saturator time step not finite and positive.
    #[error("saturator: dt = {0} must be finite and > 0")]
    Dt(f64),
}

impl JointLimitsConfig {
    /// Joints.
    pub fn dof(&self) -> usize {
        self.q_min.len()
    }

    /// Checks lengths, ordering and signs.
    pub fn validate(&self) -> Result<(), LimitsConfigError> {
        let n = self.q_min.len();
        for (field, len) in [
            ("q_max", self.q_max.len()),
            ("qd_max", self.qd_max.len()),
            ("qdd_max", self.qdd_max.len()),
        ] {
            if len != n {
                return Err(LimitsConfigError::Length {
                    field,
                    expected: n,
                    found: len,
                });
            }
        }
        for i in 0..n {
            let (lo, hi) = (self.q_min[i], self.q_max[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(LimitsConfigError::Range {
                    joint: i,
                    q_min: lo,
                    q_max: hi,
                });
            }
            for (field, v) in [("qd_max", self.qd_max[i]), ("qdd_max", self.qdd_max[i])] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(LimitsConfigError::NotPositive {
                        field,
                        joint: i,
                        value: v,
                    });
                }
            }
            if !(self.margin.is_finite() && self.margin >= 0.0 && 2.0 * self.margin < hi - lo) {
                return Err(LimitsConfigError::Margin {
                    margin: self.margin,
                    joint: i,
                });
            }
        }
        if !(self.gain.is_finite() && self.gain >= 0.0) {
            return Err(LimitsConfigError::Gain(self.gain));
        }
        Ok(())
    }
}

/// Franka Panda limits from the public datasheet (DESIGN appendix), `margin = 0.1` rad,
/// `gain = 1.0` /s.
///
/// 0.1 rad is under 4 % of the narrowest range (joint 2, 3.53 rad) yet, at the 1 rad/s² an
/// arm typically brakes with, leaves room to stop from ≈ 0.45 rad/s. With gain 1.0 the
/// push-back reference reaches `gain·margin = 0.1` rad/s at a limit: firm but gentle next to
/// the 2.175 rad/s velocity limit.
pub fn franka_panda_limits() -> JointLimitsConfig {
    JointLimitsConfig {
        q_min: vec![
            -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
        ],
        q_max: vec![2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
        qd_max: vec![2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100],
        qdd_max: vec![15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0],
        margin: 0.1,
        gain: 1.0,
    }
}

/// Fills the top-priority joint-limit task: `jacobian = I` (`dof × dof`), the push-back
/// `reference`, and the activation (0 outside the margin zones, 1 at and beyond a limit).
/// Returns the rows (`dof`). Allocation-free. A non-finite `q` yields non-finite outputs,
/// which [`Composer::add`](super::Composer::add) rejects.
///
/// # Panics
/// If `q`, `reference` or `activation` do not have `cfg.dof()` entries or `jacobian` not
/// `dof²` (buffers sized by the caller from the same configuration).
pub fn joint_limit_level(
    cfg: &JointLimitsConfig,
    q: &[f64],
    jacobian: &mut [f64],
    reference: &mut [f64],
    activation: &mut [f64],
) -> usize {
    let n = cfg.dof();
    assert!(
        q.len() == n && reference.len() == n && activation.len() == n && jacobian.len() == n * n,
        "joint_limit_level: buffers must have dof = {n} entries (jacobian dof²)"
    );
    jacobian.fill(0.0);
    for i in 0..n {
        jacobian[i * n + i] = 1.0;
        let (lo, hi, m) = (cfg.q_min[i], cfg.q_max[i], cfg.margin);
        let qi = q[i];
        let upper = inc(hi - m, hi, qi);
        let lower = dec(lo, lo + m, qi);
        activation[i] = upper.max(lower);
        reference[i] = if qi > hi - m {
            -cfg.gain * (qi - (hi - m))
        } else if qi < lo + m {
            cfg.gain * ((lo + m) - qi)
        } else if qi.is_nan() {
            f64::NAN
        } else {
            0.0
        };
        if qi.is_nan() {
            activation[i] = f64::NAN;
        }
    }
    n
}

/// Scale factors chosen by [`Saturator::apply`] (1 = not limiting) and the joint that set each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SaturationReport {
    /// Scale applied to the whole command for the velocity limits.
    pub velocity_scale: f64,
    /// Joint that set `velocity_scale`.
    pub velocity_joint: Option<usize>,
    /// Further scale so every joint can still brake before its position limit.
    pub position_scale: f64,
    /// Joint that set `position_scale`.
    pub position_joint: Option<usize>,
    /// Fraction of the change from the previous command that was allowed.
    pub acceleration_scale: f64,
    /// Joint that set `acceleration_scale`.
    pub acceleration_joint: Option<usize>,
    /// First joint that had to brake on its own for its position limit (the direction
    /// of the command was given up for it).
    pub braking_joint: Option<usize>,
}

impl SaturationReport {
    /// True when any limit changed the command.
    pub fn saturated(&self) -> bool {
        self.velocity_scale < 1.0
            || self.position_scale < 1.0
            || self.acceleration_scale < 1.0
            || self.braking_joint.is_some()
    }
}

/// Final safety stage: makes a composed `q̇` safe to send. Remembers the previous command.
#[derive(Clone, Debug)]
pub struct Saturator {
    cfg: JointLimitsConfig,
    dt: f64,
    last: Vec<f64>,
    /// `(last − the command before) / dt`: where a jerk-limited brake starts from.
    accel: Vec<f64>,
    jerk_max: Option<Vec<f64>>,
}

impl Saturator {
    /// A saturator at rest (previous command 0) for cycles of `dt` seconds.
    ///
    /// # Panics
    /// If `cfg` or `dt` is invalid; use [`Saturator::try_new`] for user-supplied values.
    pub fn new(cfg: JointLimitsConfig, dt: f64) -> Saturator {
        match Saturator::try_new(cfg, dt) {
            Ok(s) => s,
            Err(e) => panic!("Saturator::new: {e}"),
        }
    }

    /// Like [`Saturator::new`], validating `cfg` and `dt`.
    pub fn try_new(cfg: JointLimitsConfig, dt: f64) -> Result<Saturator, LimitsConfigError> {
        cfg.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(LimitsConfigError::Dt(dt));
        }
        let n = cfg.dof();
        Ok(Saturator {
            cfg,
            dt,
            last: vec![0.0; n],
            accel: vec![0.0; n],
            jerk_max: None,
        })
    }

    /// Sets the joint jerk limits (rad/s³) that [`brake`](Self::brake) respects; `None` =
    /// brake within the acceleration limits only.
    pub fn set_jerk_limits(&mut self, jerk_max: Option<Vec<f64>>) -> Result<(), LimitsConfigError> {
        if let Some(j) = &jerk_max {
            if j.len() != self.cfg.dof() {
                return Err(LimitsConfigError::Length {
                    field: "jerk_max",
                    expected: self.cfg.dof(),
                    found: j.len(),
                });
            }
            if let Some((joint, &value)) = j
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v > 0.0))
            {
                return Err(LimitsConfigError::NotPositive {
                    field: "jerk_max",
                    joint,
                    value,
                });
            }
        }
        self.jerk_max = jerk_max;
        Ok(())
    }

    /// The jerk limits [`brake`](Self::brake) respects.
    pub fn jerk_limits(&self) -> Option<&[f64]> {
        self.jerk_max.as_deref()
    }

    /// The acceleration of the last command, `(last − previous) / dt`.
    pub fn last_acceleration(&self) -> &[f64] {
        &self.accel
    }

    /// One cycle of a safe stop, written into `out`: decelerates the last command toward
    /// zero and returns true once every joint is at zero. Allocation-free.
    ///
    /// With jerk limits each joint follows the fastest discrete profile that changes its
    /// acceleration by at most `jerk_max_i·dt` per cycle, never exceeds `qdd_max_i`, and
    /// reaches zero velocity and zero acceleration together without reversing. Without
    /// them the whole vector is scaled down (direction kept) so that the fastest-braking
    /// joint decelerates at its acceleration limit.
    ///
    /// # Panics
    /// If `out` does not have `dof` entries.
    pub fn brake(&mut self, out: &mut [f64]) -> bool {
        let n = self.cfg.dof();
        assert_eq!(out.len(), n, "Saturator::brake: out length");
        let dt = self.dt;
        match &self.jerk_max {
            Some(jerk) => {
                for i in 0..n {
                    let v = if self.last[i].is_finite() {
                        self.last[i]
                    } else {
                        0.0
                    };
                    let a = if self.accel[i].is_finite() {
                        self.accel[i]
                    } else {
                        0.0
                    };
                    out[i] = brake_joint(v, a, self.cfg.qdd_max[i], jerk[i], dt);
                }
            }
            None => {
                // Scaling v by s changes joint i by |v_i|(1 − s) ≤ qdd_i·dt for all i
                // when s ≥ max_i (1 − qdd_i·dt/|v_i|): the fastest-braking joint sets it.
                let mut factor: f64 = 0.0;
                for (i, v) in self.last.iter().enumerate() {
                    if v.abs() > 0.0 {
                        factor = factor.max(1.0 - self.cfg.qdd_max[i] * dt / v.abs());
                    }
                }
                for (o, v) in out.iter_mut().zip(&self.last) {
                    *o = if v.is_finite() { v * factor } else { 0.0 };
                }
            }
        }
        self.remember(out);
        out.iter().all(|v| *v == 0.0)
    }

    /// Continue from `other`'s last command and acceleration (same joints), so that
    /// this saturator's next command blends from it within the acceleration limits.
    ///
    /// # Panics
    /// If the two have different joint counts.
    pub fn take_over(&mut self, other: &Saturator) {
        assert_eq!(
            other.last.len(),
            self.last.len(),
            "Saturator::take_over: dof"
        );
        self.last.copy_from_slice(&other.last);
        self.accel.copy_from_slice(&other.accel);
    }

    fn remember(&mut self, qdot: &[f64]) {
        for ((l, a), v) in self.last.iter_mut().zip(&mut self.accel).zip(qdot) {
            *a = (v - *l) / self.dt;
            *l = *v;
        }
    }

    /// The limits in use.
    pub fn config(&self) -> &JointLimitsConfig {
        &self.cfg
    }

    /// Cycle time.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Makes `qdot` safe to send, in place. Allocation-free.
    ///
    /// 1. Non-finite `q` or `qdot` → error (the caller stops; the state is unchanged).
    /// 2. Scales the whole vector so `|q̇_i| ≤ qd_max_i`.
    /// 3. Scales it further so that every joint moving toward a position limit at distance
    ///    `dist_i` can still stop before it: `|q̇_i| ≤ a(√(dt² + 2 dist_i/a) − dt)`,
    ///    `a = qdd_max_i`. That is `√(2 a dist_i)` tightened by the travel `q̇_i·dt` of the
    ///    cycle before braking can begin (0 at or beyond the limit).
    /// 4. Limits the change from the previous command to `qdd_max_i·dt`, scaling the change
    ///    vector as a whole (this wins over 2–3, so accelerations are never exceeded).
    pub fn apply(&mut self, q: &[f64], qdot: &mut [f64]) -> Result<SaturationReport, ComposeError> {
        let n = self.cfg.dof();
        if q.len() != n {
            return Err(ComposeError::Length {
                field: "q",
                expected: n,
                found: q.len(),
            });
        }
        if qdot.len() != n {
            return Err(ComposeError::Length {
                field: "qdot",
                expected: n,
                found: qdot.len(),
            });
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(ComposeError::NonFinite {
                field: "q",
                index: i,
                value: q[i],
            });
        }
        if let Some(i) = qdot.iter().position(|v| !v.is_finite()) {
            return Err(ComposeError::NonFinite {
                field: "qdot",
                index: i,
                value: qdot[i],
            });
        }
        let c = &self.cfg;

        let (mut sv, mut jv) = (1.0_f64, None);
        for (i, qd) in qdot.iter().enumerate() {
            let v = qd.abs();
            if v > c.qd_max[i] {
                let s = c.qd_max[i] / v;
                if s < sv {
                    (sv, jv) = (s, Some(i));
                }
            }
        }

        let (mut sp, mut jp) = (1.0_f64, None);
        for i in 0..n {
            let v = sv * qdot[i];
            let dist = if v > 0.0 {
                c.q_max[i] - q[i]
            } else if v < 0.0 {
                q[i] - c.q_min[i]
            } else {
                continue;
            };
            let vmax = braking_speed(c.qdd_max[i], dist, self.dt);
            if v.abs() > vmax {
                let s = vmax / v.abs();
                if s < sp {
                    (sp, jp) = (s, Some(i));
                }
            }
        }
        let scale = sv * sp;
        for v in qdot.iter_mut() {
            *v *= scale;
        }

        let (mut sa, mut ja) = (1.0_f64, None);
        for (i, (qd, last)) in qdot.iter().zip(&self.last).enumerate() {
            let delta = (qd - last).abs();
            let lim = c.qdd_max[i] * self.dt;
            if delta > lim {
                let s = lim / delta;
                if s < sa {
                    (sa, ja) = (s, Some(i));
                }
            }
        }
        if sa < 1.0 {
            for (v, l) in qdot.iter_mut().zip(&self.last) {
                *v = l + sa * (*v - l);
            }
        }
        // Scaling the change as a whole can leave a joint that must brake for its
        // position limit braking less than it can because another joint's change set
        // `sa`. Position limits win over direction: such a joint brakes on its own, as
        // hard as its acceleration limit allows, down to its braking speed.
        let mut braking_joint = None;
        for i in 0..n {
            let v = qdot[i];
            let dist = if v > 0.0 {
                c.q_max[i] - q[i]
            } else if v < 0.0 {
                q[i] - c.q_min[i]
            } else {
                continue;
            };
            let vmax = braking_speed(c.qdd_max[i], dist, self.dt);
            if v.abs() > vmax {
                let floor = if self.last[i] * v > 0.0 {
                    self.last[i].abs() - c.qdd_max[i] * self.dt
                } else {
                    0.0
                };
                qdot[i] = v.signum() * vmax.max(floor);
                braking_joint.get_or_insert(i);
            }
        }
        self.remember(qdot);
        Ok(SaturationReport {
            velocity_scale: sv,
            velocity_joint: jv,
            position_scale: sp,
            position_joint: jp,
            acceleration_scale: sa,
            acceleration_joint: ja,
            braking_joint,
        })
    }

    /// The last command returned by [`apply`](Self::apply) (or set by [`reset`](Self::reset)).
    pub fn last(&self) -> &[f64] {
        &self.last
    }

    /// Sets the previous command (e.g. the measured velocity when taking over a moving robot).
    /// Non-finite entries are stored as 0.
    ///
    /// # Panics
    /// If `qdot` does not have `dof` entries.
    /// The acceleration is taken as 0.
    pub fn reset(&mut self, qdot: &[f64]) {
        assert_eq!(qdot.len(), self.last.len(), "Saturator::reset: qdot length");
        for (l, v) in self.last.iter_mut().zip(qdot) {
            *l = if v.is_finite() { *v } else { 0.0 };
        }
        self.accel.fill(0.0);
    }
}

/// Franka Panda joint jerk limits (rad/s³) from the public datasheet (DESIGN appendix).
pub fn franka_panda_jerk_max() -> Vec<f64> {
    vec![7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
}

/// Next velocity of one joint braking from velocity `v` with acceleration `a` under
/// acceleration limit `amax` and jerk limit `jmax`, at cycle `dt`.
///
/// Works in the direction of motion (`w = |v| ≥ 0`, `b` the acceleration along it). The next
/// acceleration is `−m` with `m` within one jerk step `jd = jmax·dt` of `−b` and `|m| ≤ amax`;
/// the largest such `m` is taken for which ramping the deceleration back to 0 at full jerk
/// afterwards still ends at a velocity ≥ 0. That ramp from `m` sheds
/// `loss(m) = dt·Σ_{i≥1} max(m − i·jd, 0)`, so the profile lands exactly on (0, 0).
fn brake_joint(v: f64, a: f64, amax: f64, jmax: f64, dt: f64) -> f64 {
    if v == 0.0 && a == 0.0 {
        return 0.0;
    }
    let s = if v != 0.0 { v.signum() } else { a.signum() };
    let (w, b) = (s * v, s * a);
    let jd = jmax * dt;
    let loss = |m: f64| {
        if m <= 0.0 {
            0.0
        } else {
            let p = (m / jd).floor();
            dt * (p * m - jd * p * (p + 1.0) / 2.0)
        }
    };
    let f = |m: f64| w - m * dt - loss(m);
    let lo = (-b - jd).max(-amax);
    let hi = (-b + jd).min(amax).max(lo);
    let m = if f(hi) >= 0.0 {
        hi
    } else if f(lo) < 0.0 {
        lo
    } else {
        // f decreases with m: bisect for the largest m with f(m) ≥ 0.
        let (mut ok, mut bad) = (lo, hi);
        for _ in 0..60 {
            let mid = 0.5 * (ok + bad);
            if f(mid) >= 0.0 {
                ok = mid;
            } else {
                bad = mid;
            }
        }
        ok
    };
    let next = w - m * dt;
    // The exact profile ends on 0; rounding leaves crumbs that would never settle.
    if next.abs() <= 1e-12 * (1.0 + amax * dt) {
        0.0
    } else {
        s * next
    }
}

/// Largest speed from which a joint can still stop within `dist` at deceleration `a`, given
/// that it first travels one cycle `dt` at that speed.
fn braking_speed(a: f64, dist: f64, dt: f64) -> f64 {
    if dist <= 0.0 {
        0.0
    } else {
        a * ((dt * dt + 2.0 * dist / a).sqrt() - dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
                                (qd[i] - prev[i]).abs()
                                    <= cfg.qdd_max[i] * dt * (1.0 + 1e-9) + 1e-15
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
            Err(ComposeError::NonFinite {
                field: "qdot",
                index: 2,
                ..
            })
        ));
        let mut qd = [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(matches!(
            sat.apply(&q, &mut qd),
            Err(ComposeError::NonFinite { index: 1, .. })
        ));
        let mut bad_q = q;
        bad_q[6] = f64::NAN;
        let mut qd = [0.0; 7];
        assert!(matches!(
            sat.apply(&bad_q, &mut qd),
            Err(ComposeError::NonFinite {
                field: "q",
                index: 6,
                ..
            })
        ));
        let mut short = [0.0; 6];
        assert!(matches!(
            sat.apply(&q, &mut short),
            Err(ComposeError::Length {
                field: "qdot",
                expected: 7,
                found: 6
            })
        ));
        assert_eq!(sat.last(), &[0.0; 7]);
    }
}
