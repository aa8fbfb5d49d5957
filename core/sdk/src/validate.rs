//! Checks plugins run on their parameters in `new`, with uniform messages.

use crate::TaskError;

/// `v` must be finite and > 0.
pub fn positive(name: &str, v: f64) -> Result<(), TaskError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(TaskError::msg(format!(
            "{name} must be finite and > 0, got {v}"
        )))
    }
}

/// An activation ramp between two thresholds: `0 <= lo < hi`, both finite.
pub fn ramp(lo_name: &str, lo: f64, hi_name: &str, hi: f64) -> Result<(), TaskError> {
    if lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo {
        Ok(())
    } else {
        Err(TaskError::msg(format!(
            "activation needs 0 <= {lo_name} < {hi_name}, got {lo_name} = {lo}, {hi_name} = {hi}"
        )))
    }
}

/// A count that must be at least 1.
pub fn at_least_one(name: &str, n: usize) -> Result<(), TaskError> {
    if n >= 1 {
        Ok(())
    } else {
        Err(TaskError::msg(format!("{name} must be at least 1")))
    }
}

/// A per-joint list of `len` values for a robot of `dof` joints.
pub fn per_joint(name: &str, len: usize, dof: usize) -> Result<(), TaskError> {
    if len == dof {
        Ok(())
    } else {
        Err(TaskError::msg(format!(
            "{name} has {len} entries, the robot has {dof} joints"
        )))
    }
}
