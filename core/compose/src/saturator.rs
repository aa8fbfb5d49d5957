//! The final safety stage: [`Saturator`] makes a composed `q̇` safe to send
//! (velocity, braking distance and acceleration limits, direction kept where
//! possible) and performs the safe stop ([`Saturator::brake`], within the
//! acceleration and, when set, jerk limits).

use crate::limits::{JointLimitsConfig, LimitsConfigError};

/// Why [`Saturator::apply`] refused a command (the saturator's state is unchanged).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SaturateError {
    /// `q` or `qdot` has the wrong length.
    #[error("{field} has {found} entries, expected {expected}")]
    Length {
        /// `q` or `qdot`.
        field: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        found: usize,
    },
    /// An entry of `q` or `qdot` is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NonFinite {
        /// `q` or `qdot`.
        field: &'static str,
        /// Index.
        index: usize,
        /// The value.
        value: f64,
    },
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

    pub(crate) fn remember(&mut self, qdot: &[f64]) {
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
    pub fn apply(
        &mut self,
        q: &[f64],
        qdot: &mut [f64],
    ) -> Result<SaturationReport, SaturateError> {
        let n = self.cfg.dof();
        if q.len() != n {
            return Err(SaturateError::Length {
                field: "q",
                expected: n,
                found: q.len(),
            });
        }
        if qdot.len() != n {
            return Err(SaturateError::Length {
                field: "qdot",
                expected: n,
                found: qdot.len(),
            });
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(SaturateError::NonFinite {
                field: "q",
                index: i,
                value: q[i],
            });
        }
        if let Some(i) = qdot.iter().position(|v| !v.is_finite()) {
            return Err(SaturateError::NonFinite {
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
            let Some(vmax) = self.braking_limit(i, q[i], v) else {
                continue;
            };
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
            let Some(vmax) = self.braking_limit(i, q[i], v) else {
                continue;
            };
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

    /// The fastest joint `i` at `q` may move with velocity `v`'s sign and still
    /// stop before the limit it moves toward; `None` for `v = 0`.
    fn braking_limit(&self, i: usize, q: f64, v: f64) -> Option<f64> {
        let c = &self.cfg;
        let dist = if v > 0.0 {
            c.q_max[i] - q
        } else if v < 0.0 {
            q - c.q_min[i]
        } else {
            return None;
        };
        Some(braking_speed(c.qdd_max[i], dist, self.dt))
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
