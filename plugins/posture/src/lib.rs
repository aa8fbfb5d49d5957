//! Posture: joint centring (or any target posture), meant as the lowest
//! priority task so it only uses the redundancy the tasks above leave.
//!
//! Reference form, one row per joint: `J = I`, `ẋ_j = −γ (q_j − q*_j)`, where
//! `q*` is `target` or, by default, the middle of each joint's range (0 for a
//! joint whose range is not finite or wider than 2π, such as the UR5's ±2π
//! joints). Row activations are the optional per-joint `weights` in [0, 1]
//! (default 1), so a lab can leave some joints free.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, validate};

/// `params` of a `posture` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ, 1/s.
    pub gain: f64,
    /// Target joint positions (default: mid-range).
    #[serde(default)]
    pub target: Option<Vec<f64>>,
    /// Per-joint activation in [0, 1] (default: all 1).
    #[serde(default)]
    pub weights: Option<Vec<f64>>,
}

/// The posture task.
pub struct Posture {
    gain: f64,
    target: Vec<f64>,
    weights: Vec<f64>,
}

/// Middle of `[lo, hi]`, or 0 for an unbounded or more-than-one-turn range.
pub fn mid_range(lo: f64, hi: f64) -> f64 {
    if lo.is_finite() && hi.is_finite() && hi - lo <= 2.0 * std::f64::consts::PI + 1e-9 {
        0.5 * (lo + hi)
    } else {
        0.0
    }
}

impl Task for Posture {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        let n = setup.dof;
        let target = match params.target {
            Some(t) if t.len() != n => {
                return Err(TaskError::msg(format!(
                    "target has {} entries, the robot has {n} joints",
                    t.len()
                )));
            }
            Some(t) => {
                for (j, v) in t.iter().enumerate() {
                    let (lo, hi) = (setup.q_min[j], setup.q_max[j]);
                    if !(v.is_finite() && *v >= lo && *v <= hi) {
                        return Err(TaskError::msg(format!(
                            "target[{j}] = {v} is outside the limits [{lo}, {hi}] of {}",
                            setup.joint_names[j]
                        )));
                    }
                }
                t
            }
            None => (0..n)
                .map(|j| mid_range(setup.q_min[j], setup.q_max[j]))
                .collect(),
        };
        let weights = match params.weights {
            Some(w) if w.len() != n => {
                return Err(TaskError::msg(format!(
                    "weights has {} entries, the robot has {n} joints",
                    w.len()
                )));
            }
            Some(w) => {
                if let Some((j, v)) = w
                    .iter()
                    .enumerate()
                    .find(|(_, v)| !(0.0..=1.0).contains(*v))
                {
                    return Err(TaskError::msg(format!(
                        "weights[{j}] = {v} is not in [0, 1]"
                    )));
                }
                w
            }
            None => vec![1.0; n],
        };
        Ok(Posture {
            gain: params.gain,
            target,
            weights,
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(self.target.len())
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let q = ctx.q();
        let n = self.target.len();
        if q.len() != n {
            return Err(TaskError::new("posture: q has the wrong length"));
        }
        let mut e2 = 0.0;
        for j in 0..n {
            let row = out.jacobian_row(j);
            row.fill(0.0);
            row[j] = 1.0;
            let e = q[j] - self.target[j];
            e2 += e * e;
            out.reference()[j] = -self.gain * e;
            out.activation()[j] = self.weights[j];
        }
        out.set_rows(n);
        out.set_residual(e2.sqrt());
        Ok(())
    }
}

priostack_sdk::export_task!(Posture, name = "posture");
