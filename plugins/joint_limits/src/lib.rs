//! Joint-limit avoidance with smooth activation, as a task a stack can place
//! anywhere (the engine's own joint-limit layer stays on top regardless).
//!
//! Reference form, one row per joint: row j is `e_jᵀ`. Near the upper limit,
//! `ẋ_j = γ ((q_max − margin) − q_j)` (back into the safe band) with
//! activation `Inc(q_max − margin, q_max − buffer, q_j)`; near the lower
//! limit the mirror image. Away from both the row is inactive (activation 0,
//! reference 0), so the task is invisible in the middle of the range and
//! fades in continuously (Simetti & Casalino's bell) over `margin − buffer`.
//! The residual is the smallest distance to a limit over all joints.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, activation, validate};

/// `params` of a `joint_limits` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ, 1/s.
    pub gain: f64,
    /// Width of the band, inside each limit, where the task acts, rad.
    pub margin: f64,
    /// Distance from the limit at which the task acts fully, rad (< margin).
    #[serde(default)]
    pub buffer: f64,
}

/// The joint-limit avoidance task.
pub struct JointLimits {
    params: Params,
    q_min: Vec<f64>,
    q_max: Vec<f64>,
}

impl JointLimits {
    /// Activation and reference of joint `j` at position `q`.
    pub fn row(&self, j: usize, q: f64) -> (f64, f64) {
        let Params {
            gain,
            margin,
            buffer,
        } = self.params;
        let (lo, hi) = (self.q_min[j], self.q_max[j]);
        let a_hi = if hi.is_finite() {
            activation::inc(hi - margin, hi - buffer, q)
        } else {
            0.0
        };
        let a_lo = if lo.is_finite() {
            activation::dec(lo + buffer, lo + margin, q)
        } else {
            0.0
        };
        if a_hi >= a_lo && a_hi > 0.0 {
            (a_hi, gain * ((hi - margin) - q))
        } else if a_lo > 0.0 {
            (a_lo, gain * ((lo + margin) - q))
        } else {
            (0.0, 0.0)
        }
    }
}

impl Task for JointLimits {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        validate::ramp("buffer", params.buffer, "margin", params.margin)?;
        for j in 0..setup.dof {
            let (lo, hi) = (setup.q_min[j], setup.q_max[j]);
            if lo.is_finite() && hi.is_finite() && 2.0 * params.margin >= hi - lo {
                return Err(TaskError::msg(format!(
                    "margin = {} must be below half of the range [{lo}, {hi}] of {}",
                    params.margin, setup.joint_names[j]
                )));
            }
        }
        Ok(JointLimits {
            params,
            q_min: setup.q_min.clone(),
            q_max: setup.q_max.clone(),
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(self.q_min.len())
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let q = ctx.q();
        let n = self.q_min.len();
        if q.len() != n {
            return Err(TaskError::new("joint_limits: q has the wrong length"));
        }
        let mut closest = f64::INFINITY;
        for (j, &qj) in q.iter().enumerate() {
            let row = out.jacobian_row(j);
            row.fill(0.0);
            row[j] = 1.0;
            let (a, r) = self.row(j, qj);
            out.activation()[j] = if a.is_finite() { a } else { 0.0 };
            out.reference()[j] = if r.is_finite() { r } else { 0.0 };
            closest = closest.min((qj - self.q_min[j]).min(self.q_max[j] - qj));
        }
        out.set_rows(n);
        out.set_residual(if closest.is_finite() { closest } else { 0.0 });
        Ok(())
    }
}

priostack_sdk::export_task!(JointLimits, name = "joint_limits");
