//! Activations: the bells of Simetti & Casalino (the composer's own
//! functions, so a task fades exactly as the host's joint-limit task does)
//! and the two ramps tasks read from their `params`.

pub use priostack_compose::activation::{dec, inc};

use crate::{TaskError, validate};
use serde::Deserialize;

/// A rising ramp, `params = { activation = { on = 400.0, full = 800.0 } }`:
/// 0 at or below `on`, 1 at or above `full` (a contact's force, say).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rising {
    /// The value at which the task starts to act.
    pub on: f64,
    /// The value from which it acts fully.
    pub full: f64,
}

impl Rising {
    /// Refuses `0 <= on < full` violated, with the parameter names.
    pub fn validate(&self) -> Result<(), TaskError> {
        validate::ramp("on", self.on, "full", self.full)
    }

    /// The activation at `x`.
    pub fn at(&self, x: f64) -> f64 {
        inc(self.on, self.full, x)
    }
}

/// A falling ramp, `params = { activation = { full = 0.2, off = 0.3 } }`: 1
/// at or below `full`, 0 at or above `off` (an obstacle's distance, say).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Falling {
    /// The value up to which the task acts fully.
    pub full: f64,
    /// The value from which it is off.
    pub off: f64,
}

impl Falling {
    /// Refuses `0 <= full < off` violated, with the parameter names.
    pub fn validate(&self) -> Result<(), TaskError> {
        validate::ramp("full", self.full, "off", self.off)
    }

    /// The activation at `x`.
    pub fn at(&self, x: f64) -> f64 {
        dec(self.full, self.off, x)
    }
}
