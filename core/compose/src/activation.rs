//! The activation bells of Simetti & Casalino (the paper's ref. [31]): how a
//! task's rows fade in and out between two thresholds. The composer's
//! joint-limit task and every plugin (through `priostack_sdk::activation`)
//! use these same functions.

use core::f64::consts::PI;

/// Decreasing bell of Simetti & Casalino: 1 for `x ≤ x_min`, 0 for `x ≥ x_max`,
/// `½cos(π(x − x_min)/(x_max − x_min)) + ½` in between. NaN in, NaN out.
#[inline]
pub fn dec(x_min: f64, x_max: f64, x: f64) -> f64 {
    if x <= x_min {
        1.0
    } else if x >= x_max {
        0.0
    } else {
        0.5 * (PI * (x - x_min) / (x_max - x_min)).cos() + 0.5
    }
}

/// Increasing bell: 0 for `x ≤ x_min`, 1 for `x ≥ x_max`, the mirror of [`dec`] in between.
#[inline]
pub fn inc(x_min: f64, x_max: f64, x: f64) -> f64 {
    1.0 - dec(x_min, x_max, x)
}
