//! Limits of the Franka Panda from its public datasheet (the arm of the
//! paper), used when a stack does not give its own.

use crate::limits::JointLimitsConfig;

/// Franka Panda limits from the public datasheet (docs/ARCHITECTURE.md, appendix), `margin = 0.1` rad,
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

/// Franka Panda joint jerk limits (rad/s³) from the public datasheet (docs/ARCHITECTURE.md, appendix).
pub fn franka_panda_jerk_max() -> Vec<f64> {
    vec![7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
}
