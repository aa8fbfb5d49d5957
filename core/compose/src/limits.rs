//! Joint limits: the top-priority joint-limit task and the final command saturation.
//!
//! Two layers keep a command inside the robot's joint limits:
//! 1. [`joint_limit_level`], a reference-form task meant to be the first level of the
//!    composer. Row `i` is `e_iᵀ`; its activation rises with the Inc bell from 0 at `margin`
//!    inside a position limit to 1 at the limit, and its reference pushes the joint back to the
//!    edge of the margin zone (`ẋ_i = −gain·(q_i − (q_max,i − margin))` near `q_max`, mirrored
//!    near `q_min`, 0 elsewhere). With activation 1 no lower task can move the joint outward.
//! 2. [`Saturator`](crate::Saturator), applied to the composed `q̇` just before it is sent: it never lets
//!    velocity, braking distance or acceleration limits be exceeded, scaling whole vectors so
//!    the direction of motion is kept where possible (position limits win over direction).
//!    A safe stop is [`Saturator::brake`](crate::Saturator::brake) every cycle: it decelerates within the acceleration
//!    limits and, when set, the jerk limits ([`franka_panda_jerk_max`](crate::franka_panda_jerk_max) for a Panda).
//!
//! The saturator is [`crate::saturator`]; the Franka Panda tables are [`crate::presets`].

use crate::activation::{dec, inc};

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

/// Fills the top-priority joint-limit task: `jacobian = I` (`dof × dof`), the push-back
/// `reference`, and the activation (0 outside the margin zones, 1 at and beyond a limit).
/// Returns the rows (`dof`). Allocation-free. A non-finite `q` yields non-finite outputs,
/// which [`Composer::add`](crate::Composer::add) rejects.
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

#[cfg(test)]
#[path = "limits_tests.rs"]
mod tests;
